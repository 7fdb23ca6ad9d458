# @package _global_
# Paper Fig. 8b: DreamerV3 vs DreamSmooth-Gaussian/-Uniform/-EMA on Hand (pixels), goals completed; min-max over 3 seeds.
# Table 1 settings (model size and train ratio per env family: algo.preset=paper), smoothing with the
# reference's boundary (smooth.boundary=reference). Budget: 20M env frames, action repeat 1 (reference hand run.steps 20e6).
#   python benchmarks/run.py -m +experiment=main-hand   (cluster: add hydra/launcher=submitit_slurm)
#   python benchmarks/plot.py multirun/<date>   (the sweep dir Hydra prints)
# The library's default boundary is one extra row (same sweep dir layout):
#   python benchmarks/run.py -m +experiment=main-hand smooth=gaussian smooth.boundary=return_preserving
defaults:
  - override /algo: dreamer
  - override /env: hand-pixel
  - override /smooth: gaussian
  - _self_

# The paper's figure and the settings not from the paper (differing from it, or not given by it):
# benchmarks/plot.py writes them on every figure drawn from this config's runs.
figure:
  config: main-hand
  paper: "Fig. 8b; per-goal success as Fig. 3 shows it for RoboDesk"
  not_from_paper:
    - "the per-goal success panels (the paper's Fig. 3 shows RoboDesk and Earthmoving only)"
    - "the evaluation schedule (eval_every, eval_episodes; the paper does not state its own)"
    - "Fig. 8c (Earthmoving) is not drawn: its AGX Dynamics simulator is proprietary (envs/earthmoving.py), and no stand-in env replaces it"

algo:
  preset: paper
smooth:
  boundary: reference           # the paper's smoothing: scipy mode="nearest" from the reset step's 0
steps: 20000000               # 20M env frames, action repeat 1 (reference hand run.steps 20e6)
eval_every: 25000             # agent steps
eval_episodes: 10
checkpoint_every: 100000
log_every: 5000

hydra:
  sweeper:
    params:
      smooth: none,gaussian,uniform,ema
      seed: 0,1,2
