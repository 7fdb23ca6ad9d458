# @package _global_
# Paper Fig. 19 (Crafter appendix): Uniform[-4, 0] (past), symmetric Uniform (delta 9) and Uniform[0, 4]
# (future) vs DreamerV3 on Crafter, score; 3 seeds. Size XL, train ratio 64. Budget: 6M env frames.
#   python benchmarks/run.py -m +experiment=crafter-onesided   (cluster: add hydra/launcher=submitit_slurm)
#   python benchmarks/plot.py multirun/<date>   (the sweep dir Hydra prints)
defaults:
  - override /algo: dreamer
  - override /env: crafter
  - override /smooth: uniform
  - _self_

# The paper's figure and the settings not from the paper (differing from it, or not given by it):
# benchmarks/plot.py writes them on every figure drawn from this config's runs.
figure:
  config: crafter-onesided
  paper: "Fig. 19"
  # y-axes: train/score (the benchmark's score: over all training episodes so far), eval/score (greedy evaluation episodes)
  metrics: [train/score, eval/score]
  not_from_paper:
    - "budget 6M env frames (as Fig. 8d; not stated for this figure)"
    - "the evaluation schedule (eval_every, eval_episodes; the paper does not state its own)"

algo:
  preset: paper
smooth:
  boundary: reference           # the paper's smoothing: scipy mode="nearest" from the reset step's 0
steps: 6000000                # 6M env frames, action repeat 1
eval_every: 25000             # agent steps
eval_episodes: 10
checkpoint_every: 100000
log_every: 5000

hydra:
  sweeper:
    params:
      smooth: none,uniform_past,uniform,uniform_future
      seed: 0,1,2
