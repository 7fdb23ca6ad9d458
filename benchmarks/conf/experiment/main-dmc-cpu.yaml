# @package _global_
# CPU variant of main-dmc: the same design (algorithm, kernels, factors) at the tiny preset, 2 of the 7 tasks (cartpole-swingup_sparse, cheetah-run) from states, 4000 agent steps, 1 seed,
# sized for under an hour on the 2-core CPU with joblib's 2 parallel jobs (cost: benchmarks/README).
#   python benchmarks/run.py -m +experiment=main-dmc-cpu
defaults:
  - main-dmc
  - _self_

# what benchmarks/plot.py writes on this config's figures: the paper's figure and settings not from the
# paper (inherited from main-dmc.yaml), and this variant's CPU size
figure:
  config: main-dmc-cpu
  cpu_size: "the tiny preset, 2 of the 7 tasks (cartpole-swingup_sparse, cheetah-run) from states, 4000 agent steps, 1 seed"

algo:
  preset: tiny
steps: 4000
eval_every: 2000
eval_episodes: 2
checkpoint_every: 4000
log_every: 500

hydra:
  sweeper:
    params:
      env: dmc-cartpole-swingup_sparse,dmc-cheetah-run
      smooth: none,gaussian,uniform,ema
      seed: 0
