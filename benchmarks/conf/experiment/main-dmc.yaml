# @package _global_
# Paper Figs. 8e and 17 (DMC): DreamerV3 vs DreamSmooth on 7 DMC tasks from pixels (size S, train ratio 512,
# action repeat 2); mean over tasks +- std. The 7 task names are not in the paper's text: this list is
# dreamsmooth.envs.dmc.PAPER_TASKS (our choice, see envs/README). Budget: 1M env frames = 500k agent steps
# (action repeat 2; DreamerV3's DMC budget, not stated in the DreamSmooth text).
#   python benchmarks/run.py -m +experiment=main-dmc   (cluster: add hydra/launcher=submitit_slurm)
#   python benchmarks/plot.py multirun/<date>   (the sweep dir Hydra prints)
# The library's default boundary is one extra row:
#   python benchmarks/run.py -m +experiment=main-dmc smooth=gaussian smooth.boundary=return_preserving
defaults:
  - override /algo: dreamer
  - override /env: dmc-acrobot-swingup-pixel
  - override /smooth: gaussian
  - _self_

# The paper's figure and the settings not from the paper (differing from it, or not given by it):
# benchmarks/plot.py writes them on every figure drawn from this config's runs.
figure:
  config: main-dmc
  paper: "Figs. 8e (mean over tasks) and 17 (per task)"
  not_from_paper:
    - "the 7 DMC tasks (dreamsmooth.envs.dmc.PAPER_TASKS: the paper names none)"
    - "budget 1M env frames (DreamerV3's DMC budget; not stated in the paper)"
    - "the aggregate's normalisation: return / 1000, mean +- std over tasks"
    - "the evaluation schedule (eval_every, eval_episodes; the paper does not state its own)"

algo:
  preset: paper
smooth:
  boundary: reference           # the paper's smoothing: scipy mode="nearest" from the reset step's 0
steps: 500000                 # 1M env frames / action repeat 2
eval_every: 10000             # agent steps
eval_episodes: 10
checkpoint_every: 100000
log_every: 5000

hydra:
  sweeper:
    params:
      env: dmc-acrobot-swingup-pixel,dmc-cartpole-swingup_sparse-pixel,dmc-cheetah-run-pixel,dmc-finger-turn_hard-pixel,dmc-hopper-hop-pixel,dmc-quadruped-run-pixel,dmc-walker-run-pixel
      smooth: none,gaussian,uniform,ema
      seed: 0,1,2
