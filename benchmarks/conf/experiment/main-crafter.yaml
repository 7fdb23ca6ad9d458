# @package _global_
# Paper Fig. 8d: DreamerV3 vs DreamSmooth-Gaussian/-Uniform/-EMA on Crafter, score; min-max over 3 seeds.
# Table 1 settings (model size and train ratio per env family: algo.preset=paper), smoothing with the
# reference's boundary (smooth.boundary=reference). Budget: 6M env frames, action repeat 1 (the paper's x-axis).
#   python benchmarks/run.py -m +experiment=main-crafter   (cluster: add hydra/launcher=submitit_slurm)
#   python benchmarks/plot.py multirun/<date>   (the sweep dir Hydra prints)
# The library's default boundary is one extra row (same sweep dir layout):
#   python benchmarks/run.py -m +experiment=main-crafter smooth=gaussian smooth.boundary=return_preserving
defaults:
  - override /algo: dreamer
  - override /env: crafter
  - override /smooth: gaussian
  - _self_

# The paper's figure and the settings not from the paper (differing from it, or not given by it):
# benchmarks/plot.py writes them on every figure drawn from this config's runs.
figure:
  config: main-crafter
  paper: "Fig. 8d"
  # y-axes: train/score (the benchmark's score: over all training episodes so far), eval/score (greedy evaluation episodes)
  metrics: [train/score, eval/score]
  not_from_paper:
    - "budget 6M env frames (the figure's x-axis; not stated in the text)"
    - "the evaluation schedule (eval_every, eval_episodes; the paper does not state its own)"

algo:
  preset: paper
smooth:
  boundary: reference           # the paper's smoothing: scipy mode="nearest" from the reset step's 0
steps: 6000000                # 6M env frames, action repeat 1 (the paper's x-axis)
eval_every: 25000             # agent steps
eval_episodes: 10
checkpoint_every: 100000
log_every: 5000

hydra:
  sweeper:
    params:
      smooth: none,gaussian,uniform,ema
      seed: 0,1,2
