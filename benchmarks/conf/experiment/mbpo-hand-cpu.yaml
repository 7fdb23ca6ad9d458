# @package _global_
# CPU variant of mbpo-hand: the same design (algorithm, kernels, factors) at the tiny preset, Hand from states, no demonstrations by default, 3000 agent steps, 2 seeds,
# sized for under an hour on the 2-core CPU with joblib's 2 parallel jobs (cost: benchmarks/README).
#   python benchmarks/run.py -m +experiment=mbpo-hand-cpu
# With demonstrations, the pipeline of mbpo-hand at CPU scale (a tiny teacher; its episodes are far from expert):
#   python benchmarks/run.py +experiment=main-hand-cpu smooth=gaussian seed=0 env.record_state=true hydra.run.dir=runs/teachers/dreamer-hand-cpu
#   python benchmarks/export_demos.py run_dir=runs/teachers/dreamer-hand-cpu out=demos/hand-cpu.pt source=greedy episodes=10
#   python benchmarks/run.py -m +experiment=mbpo-hand-cpu algo.demos=demos/hand-cpu.pt
defaults:
  - mbpo-hand
  - _self_

# what benchmarks/plot.py writes on this config's figures: the paper's figure and settings not from the
# paper (inherited from mbpo-hand.yaml), and this variant's CPU size
figure:
  config: mbpo-hand-cpu
  cpu_size: "the tiny preset, Hand from states, no demonstrations by default, 3000 agent steps, 2 seeds"

algo:
  preset: tiny
  demos: null
steps: 3000
eval_every: 1500
eval_episodes: 2
checkpoint_every: 3000
log_every: 500

hydra:
  sweeper:
    params:
      smooth: none,gaussian
      seed: 0,1
