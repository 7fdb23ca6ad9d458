# @package _global_
# Paper Fig. 9c and 18: MBPO with and without DreamSmooth-Gaussian on Hand (state), min-max over 3 seeds;
# demonstrations of a trained pixel DreamerV3 policy first, replayed from its states (Table 3: 100 Hand episodes,
# 30000 pre-training steps; algo.num_demos / algo.pretrain_steps default to them). Budget: 1000000 agent steps (our choice: the MBPO budget is not stated in the text).
# The pipeline: 1. the teacher, a pixel DreamerV3 run that records the env's state beside the pixels
# (unseen by the agent); 2. its greedy episodes exported as states; 3. the MBPO sweep on them:
#   python benchmarks/run.py +experiment=main-hand smooth=gaussian seed=0 env.record_state=true hydra.run.dir=runs/teachers/dreamer-hand
#   python benchmarks/export_demos.py run_dir=runs/teachers/dreamer-hand out=demos/hand.pt source=greedy episodes=100
#   python benchmarks/run.py -m +experiment=mbpo-hand   (cluster: add hydra/launcher=submitit_slurm)
#   python benchmarks/plot.py multirun/<date>   (the sweep dir Hydra prints)
defaults:
  - override /algo: mbpo
  - override /env: hand
  - override /smooth: gaussian
  - _self_

# The paper's figure and the settings not from the paper (differing from it, or not given by it):
# benchmarks/plot.py writes them on every figure drawn from this config's runs.
figure:
  config: mbpo-hand
  paper: "Figs. 9c and 18 (Hand)"
  not_from_paper:
    - "budget 1M agent steps (the MBPO budget is not stated)"
    - "Table 3's sizes read as SAC width 512 (layer size) and model width 400 (prediction head size)"
    - "the evaluation schedule (eval_every, eval_episodes; the paper does not state its own)"

algo:
  preset: paper
  demos: demos/hand.pt          # what step 2 writes (a .pt of episodes with state observations, or a run dir)
smooth:
  boundary: reference           # the paper's smoothing: scipy mode="nearest" from the reset step's 0
steps: 1000000
eval_every: 10000
eval_episodes: 10
checkpoint_every: 50000
log_every: 5000

hydra:
  sweeper:
    params:
      smooth: none,gaussian
      seed: 0,1,2
