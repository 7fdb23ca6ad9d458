# @package _global_
# CPU variant of crafter-onesided: the same design (algorithm, kernels, factors) at the tiny preset, 3000 agent steps, 2 seeds,
# sized for under an hour on the 2-core CPU with joblib's 2 parallel jobs (cost: benchmarks/README).
#   python benchmarks/run.py -m +experiment=crafter-onesided-cpu
defaults:
  - crafter-onesided
  - _self_

# what benchmarks/plot.py writes on this config's figures: the paper's figure and settings not from the
# paper (inherited from crafter-onesided.yaml), and this variant's CPU size
figure:
  config: crafter-onesided-cpu
  cpu_size: "the tiny preset, 3000 agent steps, 2 seeds"

algo:
  preset: tiny
steps: 3000
eval_every: 1500
eval_episodes: 2
checkpoint_every: 3000
log_every: 500

hydra:
  sweeper:
    params:
      smooth: none,uniform_past,uniform,uniform_future
      seed: 0,1
