# @package _global_
# Paper Fig. 11: DreamerV3 with a larger reward model only (reward head 4x768 = L's own, 5x1024, 6x1280;
# the reference's largerew / xlargerew) vs DreamSmooth-Gaussian on Hand (pixels), 3 seeds. The grid
# also runs DreamSmooth with each head size (extra rows). Budget: 20M env frames, action repeat 1.
#   python benchmarks/run.py -m +experiment=rewmodel-size-hand   (cluster: add hydra/launcher=submitit_slurm)
#   python benchmarks/plot.py multirun/<date>   (the sweep dir Hydra prints)
defaults:
  - /reward_head: 4x768
  - override /algo: dreamer
  - override /env: hand-pixel
  - override /smooth: none
  - _self_

# The paper's figure and the settings not from the paper (differing from it, or not given by it):
# benchmarks/plot.py writes them on every figure drawn from this config's runs.
figure:
  config: rewmodel-size-hand
  paper: "Fig. 11 (Hand)"
  not_from_paper:
    - "the DreamSmooth rows at each reward-head size (extra rows)"
    - "the evaluation schedule (eval_every, eval_episodes; the paper does not state its own)"

algo:
  preset: paper
smooth:
  boundary: reference           # the paper's smoothing: scipy mode="nearest" from the reset step's 0
steps: 20000000               # 20M env frames, action repeat 1
eval_every: 25000             # agent steps
eval_episodes: 10
checkpoint_every: 100000
log_every: 5000

hydra:
  sweeper:
    params:
      reward_head: 4x768,5x1024,6x1280
      smooth: none,gaussian
      seed: 0,1,2
