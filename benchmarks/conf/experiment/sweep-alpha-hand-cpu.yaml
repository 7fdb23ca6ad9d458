# @package _global_
# CPU variant of sweep-alpha-hand: the same design (algorithm, kernels, factors) at the tiny preset, Hand from states, 3000 agent steps, 1 seed,
# sized for under an hour on the 2-core CPU with joblib's 2 parallel jobs (cost: benchmarks/README).
#   python benchmarks/run.py -m +experiment=sweep-alpha-hand-cpu
defaults:
  - sweep-alpha-hand
  - _self_

# what benchmarks/plot.py writes on this config's figures: the paper's figure and settings not from the
# paper (inherited from sweep-alpha-hand.yaml), and this variant's CPU size
figure:
  config: sweep-alpha-hand-cpu
  cpu_size: "the tiny preset, Hand from states, 3000 agent steps, 1 seed"

env:
  name: hand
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
      smooth.alpha: 0.1,0.2,0.3,0.5,0.7
      seed: 0
