# @package _global_
# Paper Fig. 12: reward loss two-hot (DreamerV3's), L1 and L2 on the symlog target, each with and without
# DreamSmooth-Gaussian, on RoboDesk (pixels); median of 3 seeds. Budget: 24M env frames = 3M agent steps.
#   python benchmarks/run.py -m +experiment=loss   (cluster: add hydra/launcher=submitit_slurm)
#   python benchmarks/plot.py multirun/<date>   (the sweep dir Hydra prints)
defaults:
  - override /algo: dreamer
  - override /env: robodesk-pixel
  - override /smooth: gaussian
  - _self_

# The paper's figure and the settings not from the paper (differing from it, or not given by it):
# benchmarks/plot.py writes them on every figure drawn from this config's runs.
figure:
  config: loss
  paper: "Fig. 12"
  not_from_paper:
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
      algo.reward_loss: twohot,l1,l2
      smooth: none,gaussian
      seed: 0,1,2
