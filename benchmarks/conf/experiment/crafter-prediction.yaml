# @package _global_
# Paper Fig. 7: prediction rate of each Crafter achievement's reward (the reward model predicts more than half
# of the target at its step), DreamerV3 vs DreamSmooth-Gaussian, from the evaluation episodes (eval/rate/*;
# benchmarks/plot.py draws reward_prediction_rates). Size XL, train ratio 64. Budget: 6M env frames.
#   python benchmarks/run.py -m +experiment=crafter-prediction   (cluster: add hydra/launcher=submitit_slurm)
#   python benchmarks/plot.py multirun/<date>   (the sweep dir Hydra prints)
defaults:
  - override /algo: dreamer
  - override /env: crafter
  - override /smooth: gaussian
  - _self_

# The paper's figure and the settings not from the paper (differing from it, or not given by it):
# benchmarks/plot.py writes them on every figure drawn from this config's runs.
figure:
  config: crafter-prediction
  paper: "Figs. 7 (rates) and 20-21 (5 evaluation episodes)"
  not_from_paper:
    - "the evaluation schedule (eval_every, eval_episodes; the paper does not state its own)"

algo:
  preset: paper
smooth:
  boundary: reference           # the paper's smoothing: scipy mode="nearest" from the reset step's 0
steps: 6000000                # 6M env frames, action repeat 1
eval_every: 100000            # agent steps
eval_episodes: 20
checkpoint_every: 100000
log_every: 5000

hydra:
  sweeper:
    params:
      smooth: none,gaussian
      seed: 0,1,2
