#!/usr/bin/env bash
# the study part 2: learning curves at CPU scale, smooth=none vs smooth=gaussian, 3 seeds, each
# backend's tiny preset. From the repo root: `bash benchmarks/results/cpu_learning_sweeps/commands.sh
# [tdmpc2] [mbpo] [tdmpc] [mbpo_betanll] [tdmpc2_swingup_sparse] [tdmpc_balance] [dreamer] [dreamer_balance] [dreamer_balance_sparse] [mbpo_hand_demos] [dreamer_crafter] [tdmpc2_cup_eval10]` (default: all twelve). Every sweep is a plain harness multirun (JOBS jobs at once, default
# 2: one per core; run the same command again to resume a stopped sweep), then benchmarks/plot.py.
set -euo pipefail
OUT=benchmarks/results/cpu_learning_sweeps
COMMON="eval_every=2000 eval_episodes=2 logger=csv progress=false plot=false hydra.launcher.n_jobs=${JOBS:-2}"
export OMP_NUM_THREADS=1
# DreamerV3 `tiny` as these sweeps ran it (2026-12-18 to 2026-12-21): train ratio 64 in float32. Since 2026-12-22
# the preset's defaults are ratio 128 and precision auto (backends/dreamer/presets.py).
DREAMER_TINY_S16="algo.train_ratio=64 algo.precision=float32"

tdmpc2() {  # TD-MPC2 tiny: two sparse DMC tasks and the dense control, 8000 agent steps (16k frames)
  python benchmarks/run.py -m seed=0,1,2 algo=tdmpc2 \
    env=dmc-cartpole-balance_sparse,dmc-ball_in_cup-catch,dmc-cartpole-balance smooth=none,gaussian \
    steps=8000 $COMMON hydra.sweep.dir=$OUT/tdmpc2
  python benchmarks/plot.py $OUT/tdmpc2
}

mbpo() {  # MBPO tiny: the sparse balance task, 8000 agent steps
  python benchmarks/run.py -m seed=0,1,2 algo=mbpo env=dmc-cartpole-balance_sparse smooth=none,gaussian \
    steps=8000 $COMMON hydra.sweep.dir=$OUT/mbpo
  python benchmarks/plot.py $OUT/mbpo
}

tdmpc() {  # TD-MPC (2022) tiny: ball_in_cup-catch, 8000 agent steps (2026-12-15 ran seed 0, then seeds 1,2)
  python benchmarks/run.py -m seed=0,1,2 algo=tdmpc env=dmc-ball_in_cup-catch smooth=none,gaussian \
    steps=8000 $COMMON hydra.sweep.dir=$OUT/tdmpc
  python benchmarks/plot.py $OUT/tdmpc
}

mbpo_betanll() {  # MBPO tiny with beta-NLL (model_nll_beta 0.5, outside the paper; 2026-12-15): two sparse tasks, the dense control
  python benchmarks/run.py -m seed=0,1,2 algo=mbpo env=dmc-cartpole-balance_sparse,dmc-ball_in_cup-catch,dmc-cartpole-balance smooth=none,gaussian \
    algo.model_nll_beta=0.5 steps=8000 $COMMON hydra.sweep.dir=$OUT/mbpo_betanll
  python benchmarks/plot.py $OUT/mbpo_betanll
}

tdmpc2_swingup_sparse() {  # 2026-12-18: TD-MPC2 tiny on swingup_sparse, one seed, 20k agent steps (does it find the reward at all?)
  python benchmarks/run.py -m seed=0 algo=tdmpc2 env=dmc-cartpole-swingup_sparse smooth=none,gaussian \
    steps=20000 $COMMON hydra.sweep.dir=$OUT/tdmpc2_swingup_sparse
  python benchmarks/plot.py $OUT/tdmpc2_swingup_sparse
}

tdmpc_balance() {  # 2026-12-18: TD-MPC (2022) tiny on the sparse balance task (3 seeds) and the dense control (seed 0; seeds 1-2 on 2026-12-18), 8000 agent steps
  python benchmarks/run.py -m seed=0,1,2 algo=tdmpc env=dmc-cartpole-balance_sparse smooth=none,gaussian \
    steps=8000 $COMMON hydra.sweep.dir=$OUT/tdmpc_balance
  python benchmarks/run.py -m seed=0,1,2 algo=tdmpc env=dmc-cartpole-balance smooth=none,gaussian \
    steps=8000 $COMMON hydra.sweep.dir=$OUT/tdmpc_balance
  python benchmarks/plot.py $OUT/tdmpc_balance
}

dreamer() {  # 2026-12-18: DreamerV3 tiny on ball_in_cup-catch, 8000 agent steps (the TD-MPC / TD-MPC2 / MBPO budget), 3 seeds
  python benchmarks/run.py -m seed=0,1,2 algo=dreamer env=dmc-ball_in_cup-catch smooth=none,gaussian \
    steps=8000 $DREAMER_TINY_S16 $COMMON hydra.sweep.dir=$OUT/dreamer
  python benchmarks/plot.py $OUT/dreamer
}

dreamer_balance() {  # 2026-12-21: DreamerV3 tiny on the dense control (cartpole-balance), 8000 agent steps, 3 seeds
  python benchmarks/run.py -m seed=0,1,2 algo=dreamer env=dmc-cartpole-balance smooth=none,gaussian \
    steps=8000 $DREAMER_TINY_S16 $COMMON hydra.sweep.dir=$OUT/dreamer_balance
  python benchmarks/plot.py $OUT/dreamer_balance
}

dreamer_balance_sparse() {  # 2026-12-21: DreamerV3 tiny on a second sparse task, 8000 agent steps (2026-12-21 ran SEEDS=0 only)
  python benchmarks/run.py -m seed=${SEEDS:-0,1,2} algo=dreamer env=dmc-cartpole-balance_sparse smooth=none,gaussian \
    steps=8000 $DREAMER_TINY_S16 $COMMON hydra.sweep.dir=$OUT/dreamer_balance_sparse
  python benchmarks/plot.py $OUT/dreamer_balance_sparse
}

mbpo_hand_demos() {  # 2026-12-21: MBPO tiny (its own NLL, the paper's) on hand with 48 planner demonstrations (Table 3's pre-training)
  # the demonstrations: the reward-model study's planner episodes (envs/hand_scripted.py; about 30 min to collect once)
  python benchmarks/reward_prediction.py algo=mbpo env=hand smooth=none data=scripted episodes=48 heldout=16 \
    data_cache=runs/rp_cache updates=1 plot=false export_demos=runs/demos/hand_planner48.pt hydra.run.dir=runs/rp_export_hand
  python benchmarks/run.py -m seed=${SEEDS:-0,1,2} algo=mbpo env=hand smooth=none,gaussian algo.demos=runs/demos/hand_planner48.pt \
    steps=3000 $COMMON eval_every=1000 hydra.sweep.dir=$OUT/mbpo_hand_demos 'hydra.sweep.subdir=${smooth.kernel}_seed${seed}'
  python benchmarks/plot.py $OUT/mbpo_hand_demos
}

dreamer_crafter() {  # 2026-12-21: DreamerV3 tiny on Crafter (pixels), the main-crafter-cpu experiment (paper boundary) at 6000 agent steps = 3000 updates (the study's budget), 3 seeds
  python benchmarks/run.py -m +experiment=main-crafter-cpu seed=${SEEDS:-0,1,2} smooth=none,gaussian \
    steps=6000 $DREAMER_TINY_S16 $COMMON eval_every=1500 hydra.sweep.dir=$OUT/dreamer_crafter 'hydra.sweep.subdir=${smooth.kernel}_seed${seed}'
  python benchmarks/plot.py $OUT/dreamer_crafter
}

tdmpc2_cup_eval10() {  # 2026-12-21: TD-MPC2 tiny on ball_in_cup-catch as in `tdmpc2`, but 10 evaluation episodes per point (the 2-episode evaluations are the main noise)
  python benchmarks/run.py -m seed=0,1,2 algo=tdmpc2 env=dmc-ball_in_cup-catch smooth=none,gaussian \
    steps=8000 $COMMON eval_episodes=10 hydra.sweep.dir=$OUT/tdmpc2_cup_eval10 'hydra.sweep.subdir=${smooth.kernel}_seed${seed}'
  python benchmarks/plot.py $OUT/tdmpc2_cup_eval10
}

# 2026-12-15 ran `tdmpc2` with JOBS=1 beside other jobs, and a second process for seed 2 in reverse order
# into the same sweep dir (each run dir is locked by the process training it, so the two never
# train the same run; the first to reach a run the other holds stops):
#   python benchmarks/run.py -m seed=2 algo=tdmpc2 env=dmc-cartpole-balance,dmc-ball_in_cup-catch,dmc-cartpole-balance_sparse \
#     smooth=gaussian,none steps=8000 $COMMON hydra.sweep.dir=$OUT/tdmpc2

for what in ${@:-tdmpc2 mbpo tdmpc mbpo_betanll tdmpc2_swingup_sparse tdmpc_balance dreamer dreamer_balance dreamer_balance_sparse mbpo_hand_demos dreamer_crafter tdmpc2_cup_eval10}; do "$what"; done
python benchmarks/plot.py $OUT  # every sweep together: plots/ (final_scores.md, learning_curves.png, ...)
