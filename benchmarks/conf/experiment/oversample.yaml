# @package _global_
# Paper Fig. 10: oversampling sparse rewards (the reference's PrioritizeSparseReward, p = 0.5, |reward| >= 50)
# vs DreamerV3 vs DreamSmooth-Gaussian on RoboDesk (pixels), 3 seeds. The grid also holds Gaussian +
# oversampling (an extra row: with the threshold on the smoothed reward, as in the reference, a smoothed
# 300 stays below 50, so it samples uniformly). Budget: 24M env frames = 3M agent steps.
#   python benchmarks/run.py -m +experiment=oversample   (cluster: add hydra/launcher=submitit_slurm)
#   python benchmarks/plot.py multirun/<date>   (the sweep dir Hydra prints)
defaults:
  - override /algo: dreamer
  - override /env: robodesk-pixel
  - override /smooth: none
  - _self_

# The paper's figure and the settings not from the paper (differing from it, or not given by it):
# benchmarks/plot.py writes them on every figure drawn from this config's runs.
figure:
  config: oversample
  paper: "Fig. 10"
  not_from_paper:
    - "the Gaussian + oversampling row (an extra row)"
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
replay:
  sparse_threshold: 50          # the reference's replay_priority_thresh (500 Earthmoving)

hydra:
  sweeper:
    params:
      smooth: none,gaussian
      replay.oversample_sparse: 0.0,0.5
      seed: 0,1,2
