# @package _global_
# Paper Figs. 8f and 17 (Atari 100k): DreamerV3 vs DreamSmooth on 6 Atari games (size S, train ratio 1024,
# float32, action repeat 4), as the reference's atari100k config: no sticky actions, up to 30 no-ops,
# 100 evaluation episodes at 100k agent steps (400k frames). The six games are not named in the paper's
# text: this list is our choice (unverified) until the figure files are read (see envs/README).
#   python benchmarks/run.py -m +experiment=main-atari   (cluster: add hydra/launcher=submitit_slurm)
#   python benchmarks/plot.py multirun/<date>   (the sweep dir Hydra prints)
# The library's default boundary is one extra row:
#   python benchmarks/run.py -m +experiment=main-atari smooth=gaussian smooth.boundary=return_preserving
defaults:
  - override /algo: dreamer
  - override /env: atari-pong
  - override /smooth: gaussian
  - _self_

# The paper's figure and the settings not from the paper (differing from it, or not given by it):
# benchmarks/plot.py writes them on every figure drawn from this config's runs.
figure:
  config: main-atari
  paper: "Figs. 8f (mean over games) and 17 (per game)"
  not_from_paper:
    - "the 6 Atari games (the paper names none)"
    - "the aggregate's normalisation: human-normalised score (the Atari 100k literature's random and human scores), mean +- std over games"

algo:
  preset: paper
smooth:
  boundary: reference           # the paper's smoothing: scipy mode="nearest" from the reset step's 0
steps: 100000                 # 100k agent steps = 400k env frames (Atari 100k)
eval_every: 100000            # agent steps
eval_episodes: 100
checkpoint_every: 100000
log_every: 5000
env:
  options:
    sticky: 0.0                   # reference atari100k: sticky actions off
    noops: 30                     # up to 30 no-ops

hydra:
  sweeper:
    params:
      env: atari-pong,atari-breakout,atari-boxing,atari-krull,atari-ms_pacman,atari-seaquest
      smooth: none,gaussian,uniform,ema
      seed: 0,1,2
