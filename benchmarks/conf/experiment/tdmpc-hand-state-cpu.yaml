# @package _global_
# CPU variant of tdmpc-hand-state: the same design (algorithm, kernels, factors) at the tiny preset, Hand, 3000 agent steps, 2 seeds,
# sized for under an hour on the 2-core CPU with joblib's 2 parallel jobs (cost: benchmarks/README).
#   python benchmarks/run.py -m +experiment=tdmpc-hand-state-cpu
defaults:
  - tdmpc-hand-state
  - _self_

# what benchmarks/plot.py writes on this config's figures: the paper's figure and settings not from the
# paper (inherited from tdmpc-hand-state.yaml), and this variant's CPU size
figure:
  config: tdmpc-hand-state-cpu
  cpu_size: "the tiny preset, Hand, 3000 agent steps, 2 seeds"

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
      smooth: none,gaussian
      seed: 0,1
