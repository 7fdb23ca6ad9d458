# @package _global_
# CPU variant of main-atari: the same design (algorithm, kernels, factors) at the tiny preset, 2 of the 6 games (pong, breakout), 2000 agent steps, 2 evaluation episodes, 1 seed,
# sized for under an hour on the 2-core CPU with joblib's 2 parallel jobs (cost: benchmarks/README).
#   python benchmarks/run.py -m +experiment=main-atari-cpu
defaults:
  - main-atari
  - _self_

# what benchmarks/plot.py writes on this config's figures: the paper's figure and settings not from the
# paper (inherited from main-atari.yaml), and this variant's CPU size
figure:
  config: main-atari-cpu
  cpu_size: "the tiny preset, 2 of the 6 games (pong, breakout), 2000 agent steps, 2 evaluation episodes, 1 seed"

algo:
  preset: tiny
steps: 2000
eval_every: 2000
eval_episodes: 2
checkpoint_every: 2000
log_every: 500

hydra:
  sweeper:
    params:
      env: atari-pong,atari-breakout
      smooth: none,gaussian,uniform,ema
      seed: 0
