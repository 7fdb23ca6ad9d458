# @package _global_
# Paper Fig. 18 (DMC panels): MBPO with and without DreamSmooth-Gaussian on walker-walk, cheetah-run,
# reacher-easy, cartpole-swingup (state; no demonstrations, Table 3), min-max over 3 seeds. Budget:
# 250k agent steps = 500k env frames at action repeat 2 (our choice: not stated in the text).
#   python benchmarks/run.py -m +experiment=mbpo-dmc   (cluster: add hydra/launcher=submitit_slurm)
#   python benchmarks/plot.py multirun/<date>   (the sweep dir Hydra prints)
defaults:
  - override /algo: mbpo
  - override /env: dmc-walker-walk
  - override /smooth: gaussian
  - _self_

# The paper's figure and the settings not from the paper (differing from it, or not given by it):
# benchmarks/plot.py writes them on every figure drawn from this config's runs.
figure:
  config: mbpo-dmc
  paper: "Fig. 18 (DMC panels)"
  not_from_paper:
    - "budget 250k agent steps = 500k env frames (the MBPO budget is not stated)"
    - "action repeat 2 (not given for MBPO)"
    - "Table 3's sizes read as SAC width 256 (layer size) and model width 200 (prediction head size)"
    - "the evaluation schedule (eval_every, eval_episodes; the paper does not state its own)"

algo:
  preset: paper
smooth:
  boundary: reference           # the paper's smoothing: scipy mode="nearest" from the reset step's 0
steps: 250000
eval_every: 5000
eval_episodes: 10
checkpoint_every: 50000
log_every: 5000

hydra:
  sweeper:
    params:
      env: dmc-walker-walk,dmc-cheetah-run,dmc-reacher-easy,dmc-cartpole-swingup
      smooth: none,gaussian
      seed: 0,1,2
