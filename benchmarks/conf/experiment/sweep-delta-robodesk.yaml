# @package _global_
# Paper Fig. 13: DreamSmooth-Uniform with delta in {3,5,9,13,17} on Robodesk (pixels); median, min-max
# over 3 seeds. The paper gives the values only in its figure: these are our choice around Table 1's
# (delta 9); even deltas are allowed (one more future tap, as the reference's scipy).
# Budget: 24M env frames / action repeat 8.
#   python benchmarks/run.py -m +experiment=sweep-delta-robodesk   (cluster: add hydra/launcher=submitit_slurm)
#   python benchmarks/plot.py multirun/<date>   (the sweep dir Hydra prints)
defaults:
  - override /algo: dreamer
  - override /env: robodesk-pixel
  - override /smooth: uniform
  - _self_

# The paper's figure and the settings not from the paper (differing from it, or not given by it):
# benchmarks/plot.py writes them on every figure drawn from this config's runs.
figure:
  config: sweep-delta-robodesk
  paper: "Fig. 13 (delta, RoboDesk)"
  not_from_paper:
    - "the swept values delta 3, 5, 9, 13, 17 (the paper gives them only in its figure)"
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
      smooth.delta: 3,5,9,13,17
      seed: 0,1,2
