# @package _global_
# Paper Fig. 8a: DreamerV3 vs DreamSmooth-Gaussian/-Uniform/-EMA on RoboDesk (pixels), tasks completed; min-max over 3 seeds.
# Table 1 settings (model size and train ratio per env family: algo.preset=paper), smoothing with the
# reference's boundary (smooth.boundary=reference). Budget: 24M env frames / action repeat 8 (reference robodesk run.steps 3e6).
#   python benchmarks/run.py -m +experiment=main-robodesk   (cluster: add hydra/launcher=submitit_slurm)
#   python benchmarks/plot.py multirun/<date>   (the sweep dir Hydra prints)
# The library's default boundary is one extra row (same sweep dir layout):
#   python benchmarks/run.py -m +experiment=main-robodesk smooth=gaussian smooth.boundary=return_preserving
defaults:
  - override /algo: dreamer
  - override /env: robodesk-pixel
  - override /smooth: gaussian
  - _self_

# The paper's figure and the settings not from the paper (differing from it, or not given by it):
# benchmarks/plot.py writes them on every figure drawn from this config's runs.
figure:
  config: main-robodesk
  paper: "Figs. 8a and 3 (per task)"
  not_from_paper:
    - "the evaluation schedule (eval_every, eval_episodes; the paper does not state its own)"
    - "Fig. 8c (Earthmoving) is not drawn: its AGX Dynamics simulator is proprietary (envs/earthmoving.py), and no stand-in env replaces it"

algo:
  preset: paper
smooth:
  boundary: reference           # the paper's smoothing: scipy mode="nearest" from the reset step's 0
steps: 3000000                # 24M env frames / action repeat 8 (reference robodesk run.steps 3e6)
eval_every: 25000             # agent steps
eval_episodes: 10
checkpoint_every: 100000
log_every: 5000

hydra:
  sweeper:
    params:
      smooth: none,gaussian,uniform,ema
      seed: 0,1,2
