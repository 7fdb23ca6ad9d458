# @package _global_
# Paper Fig. 9 (b): TD-MPC (2022) with and without DreamSmooth-Gaussian on Hand (state), goals completed,
# median of 3 seeds. Table 2 settings (algo.preset=paper). Budget: 4M env frames, action repeat 1 (the paper's x-axis).
# algo=tdmpc is TD-MPC 2022 (backends/tdmpc); algo=tdmpc2 runs the same design with TD-MPC2.
#   python benchmarks/run.py -m +experiment=tdmpc-hand-state   (cluster: add hydra/launcher=submitit_slurm)
#   python benchmarks/plot.py multirun/<date>   (the sweep dir Hydra prints)
defaults:
  - override /algo: tdmpc
  - override /env: hand
  - override /smooth: gaussian
  - _self_

# The paper's figure and the settings not from the paper (differing from it, or not given by it):
# benchmarks/plot.py writes them on every figure drawn from this config's runs.
figure:
  config: tdmpc-hand-state
  paper: "Fig. 9b"
  not_from_paper:
    - "the evaluation schedule (eval_every, eval_episodes; the paper does not state its own)"

algo:
  preset: paper
smooth:
  boundary: reference           # the paper's smoothing: scipy mode="nearest" from the reset step's 0
steps: 4000000                # 4M env frames, action repeat 1 (the paper's x-axis)
eval_every: 20000
eval_episodes: 10
checkpoint_every: 100000
log_every: 5000

hydra:
  sweeper:
    params:
      smooth: none,gaussian
      seed: 0,1,2
