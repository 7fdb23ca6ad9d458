# @package _global_
# CPU variant of rewmodel-size-robodesk: the same design (algorithm, kernels, factors) at the tiny preset, Robodesk from states, reward heads 1x128 (tiny's own), 2x256, 3x384, 3000 agent steps, 1 seed,
# sized for under an hour on the 2-core CPU with joblib's 2 parallel jobs (cost: benchmarks/README).
#   python benchmarks/run.py -m +experiment=rewmodel-size-robodesk-cpu
defaults:
  - rewmodel-size-robodesk
  - override /reward_head: 1x128
  - _self_

# what benchmarks/plot.py writes on this config's figures: the paper's figure and settings not from the
# paper (inherited from rewmodel-size-robodesk.yaml), and this variant's CPU size
figure:
  config: rewmodel-size-robodesk-cpu
  cpu_size: "the tiny preset, Robodesk from states, reward heads 1x128 (tiny's own), 2x256, 3x384, 3000 agent steps, 1 seed"

env:
  name: robodesk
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
      reward_head: 1x128,2x256,3x384
      smooth: none,gaussian
      seed: 0
