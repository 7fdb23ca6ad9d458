# @package _global_
# CPU variant of main-robodesk: the same design (algorithm, kernels, factors) at the tiny preset, RoboDesk from states (robodesk: the pixel renderer is the cost), 3000 agent steps, 2 seeds,
# sized for under an hour on the 2-core CPU with joblib's 2 parallel jobs (cost: benchmarks/README).
#   python benchmarks/run.py -m +experiment=main-robodesk-cpu
defaults:
  - main-robodesk
  - _self_

# what benchmarks/plot.py writes on this config's figures: the paper's figure and settings not from the
# paper (inherited from main-robodesk.yaml), and this variant's CPU size
figure:
  config: main-robodesk-cpu
  cpu_size: "the tiny preset, RoboDesk from states (robodesk: the pixel renderer is the cost), 3000 agent steps, 2 seeds"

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
      smooth: none,gaussian,uniform,ema
      seed: 0,1
