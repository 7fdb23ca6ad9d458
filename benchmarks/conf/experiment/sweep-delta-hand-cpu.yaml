# @package _global_
# CPU variant of sweep-delta-hand: the same design (algorithm, kernels, factors) at the tiny preset, Hand from states, 3000 agent steps, 1 seed,
# sized for under an hour on the 2-core CPU with joblib's 2 parallel jobs (cost: benchmarks/README).
#   python benchmarks/run.py -m +experiment=sweep-delta-hand-cpu
defaults:
  - sweep-delta-hand
  - _self_

# what benchmarks/plot.py writes on this config's figures: the paper's figure and settings not from the
# paper (inherited from sweep-delta-hand.yaml), and this variant's CPU size
figure:
  config: sweep-delta-hand-cpu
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
      smooth.delta: 3,5,9,13,17
      seed: 0
