# @package _global_
# CPU variant of mbpo-dmc: the same design (algorithm, kernels, factors) at the tiny preset, 2 of the 4 tasks (reacher-easy, cartpole-swingup), 4000 agent steps, 1 seed,
# sized for under an hour on the 2-core CPU with joblib's 2 parallel jobs (cost: benchmarks/README).
#   python benchmarks/run.py -m +experiment=mbpo-dmc-cpu
defaults:
  - mbpo-dmc
  - _self_

# what benchmarks/plot.py writes on this config's figures: the paper's figure and settings not from the
# paper (inherited from mbpo-dmc.yaml), and this variant's CPU size
figure:
  config: mbpo-dmc-cpu
  cpu_size: "the tiny preset, 2 of the 4 tasks (reacher-easy, cartpole-swingup), 4000 agent steps, 1 seed"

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
      env: dmc-reacher-easy,dmc-cartpole-swingup
      smooth: none,gaussian
      seed: 0
