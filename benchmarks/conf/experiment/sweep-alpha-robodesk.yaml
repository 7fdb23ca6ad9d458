# @package _global_
# Paper Fig. 13: DreamSmooth-Ema with alpha in {0.1,0.2,0.3,0.5,0.7} on Robodesk (pixels); median, min-max
# over 3 seeds. The paper gives the values only in its figure: these are our choice around Table 1's
# (alpha 0.3); even deltas are allowed (one more future tap, as the reference's scipy).
# Budget: 24M env frames / action repeat 8.
#   python benchmarks/run.py -m +experiment=sweep-alpha-robodesk   (cluster: add hydra/launcher=submitit_slurm)
#   python benchmarks/plot.py multirun/<date>   (the sweep dir Hydra prints)
defaults:
  - override /algo: dreamer
  - override /env: robodesk-pixel
  - override /smooth: ema
  - _self_

# The paper's figure and the settings not from the paper (differing from it, or not given by it):
# benchmarks/plot.py writes them on every figure drawn from this config's runs.
figure:
  config: sweep-alpha-robodesk
  paper: "Fig. 13 (alpha, RoboDesk)"
  not_from_paper:
    - "the swept values alpha 0.1, 0.2, 0.3, 0.5, 0.7 (the paper gives them only in its figure)"
    - "the evaluation schedule (eval_every, eval_episodes; the paper does not state its own)"

algo:
  preset: paper
smooth:
  boundary: reference           # the paper's smoothing: scipy mode="nearest" from the reset step's 0
steps: 3000000                # 24M env frames / action repeat 8
eval_every: 25000             # agent steps
eval_episodes: 10
checkpoint_every: 100000
log_every: 5000

hydra:
  sweeper:
    params:
      smooth.alpha: 0.1,0.2,0.3,0.5,0.7
      seed: 0,1,2
