#!/usr/bin/env bash
# The exact commands of benchmarks/results/reward_prediction/ (run from the repository root, on the
# shared 2-core CPU, in the background: OMP_NUM_THREADS=1 nice). Random episodes are collected once per
# env into runs/rp_cache (data_cache=, not committed) and reused by every run of the sweep.
# The DreamerV3 runs here used `tiny` in float32 (its precision until 2026-12-21); since 2026-12-22 the
# preset's precision is auto (bfloat16 on a CPU with native bfloat16 matmuls): add algo.precision=float32
# to the DreamerV3 commands to regenerate them exactly. (Offline runs: the train ratio does not apply.)
set -euo pipefail
export OMP_NUM_THREADS=1
OUT=benchmarks/results/reward_prediction
ENV=dmc-cartpole-balance_sparse   # random play reaches its sparse reward in every episode (its first steps)
COMMON="episodes=24 heldout=8 updates=300 data_cache=runs/rp_cache"

# fill the cache once (one process), so that the two parallel jobs of the sweep do not both collect
nice python benchmarks/reward_prediction.py algo=tdmpc2 env=$ENV smooth=none $COMMON updates=1 plot=false \
    hydra.run.dir=runs/rp_cache/warm
nice python benchmarks/reward_prediction.py -m algo=tdmpc2,mbpo,dreamer env=$ENV smooth=none,gaussian seed=0,1,2 \
    $COMMON hydra.sweep.dir=$OUT/$ENV hydra.launcher.n_jobs=2

# budget check of the explanation (one seed, after the sweep above): TD-MPC2 and MBPO with 2000 updates
nice python benchmarks/reward_prediction.py -m algo=tdmpc2,mbpo env=$ENV smooth=none,gaussian seed=0 \
    $COMMON updates=2000 hydra.sweep.dir=$OUT/${ENV}_updates2000 hydra.launcher.n_jobs=2
# TD-MPC2's two more seeds at 2000 updates (started once the machine's load had dropped)
nice python benchmarks/reward_prediction.py -m algo=tdmpc2 env=$ENV smooth=none,gaussian seed=1,2 \
    episodes=24 heldout=8 data_cache=runs/rp_cache updates=2000 \
    hydra.sweep.dir=$OUT/${ENV}_updates2000_tdmpc2_seeds12 hydra.launcher.n_jobs=2

# Crafter (pixels, 17 discrete actions: DreamerV3 only; TD-MPC2 and MBPO are continuous-action backends;
# random play unlocks the easy achievements). Fewer, shorter episodes than DMC: pixel updates cost more.
CRAFTER="episodes=16 heldout=4 updates=300 data_cache=runs/rp_cache"
nice python benchmarks/reward_prediction.py algo=dreamer env=crafter smooth=none $CRAFTER updates=1 plot=false \
    hydra.run.dir=runs/rp_cache/warm_crafter
# seed 0 only: at about 15+ min per run on the loaded CPU, three seeds did not fit the time available
nice python benchmarks/reward_prediction.py -m algo=dreamer env=crafter smooth=none,gaussian seed=0 \
    $CRAFTER hydra.sweep.dir=$OUT/crafter hydra.launcher.n_jobs=2

nice python benchmarks/reward_prediction.py summarize $OUT

# MBPO with the whole training split in its real-data copy (observe_demonstrations, commit 2bb38f9):
# before that commit the offline study fitted MBPO's model only on the transitions of the batches
# sampled so far (MBPO fills its own copy from the loop's batches)
nice python benchmarks/reward_prediction.py -m algo=mbpo env=$ENV smooth=none,gaussian seed=0,1,2 \
    $COMMON hydra.sweep.dir=$OUT/${ENV}_mbpo_fullsplit hydra.launcher.n_jobs=1
python benchmarks/reward_prediction.py summarize $OUT

# DreamerV3 with 2000 updates (seed 0, then seeds 1 and 2), after the machine's load had dropped
nice python benchmarks/reward_prediction.py -m algo=dreamer env=$ENV smooth=none,gaussian seed=0 \
    $COMMON updates=2000 hydra.sweep.dir=$OUT/${ENV}_dreamer_updates2000 hydra.launcher.n_jobs=1
nice python benchmarks/reward_prediction.py -m algo=dreamer env=$ENV smooth=none,gaussian seed=1,2 \
    $COMMON updates=2000 hydra.sweep.dir=$OUT/${ENV}_dreamer_updates2000_seeds12 hydra.launcher.n_jobs=2
python benchmarks/reward_prediction.py summarize $OUT

# TD-MPC (2022) tiny, 300 updates, 3 seeds (2026-12-15; the study samples its prioritized windows
# and writes the priorities back, as the loop does)
nice python benchmarks/reward_prediction.py -m algo=tdmpc env=$ENV smooth=none,gaussian seed=0,1,2 \
    $COMMON hydra.sweep.dir=$OUT/${ENV}_tdmpc hydra.launcher.n_jobs=1
python benchmarks/reward_prediction.py summarize $OUT

# DreamerV3 with the uniform and EMA kernels, 2000 updates, seed 0 (2026-12-15; seeds 1 and 2 did not fit).
# The EMA job of this sweep first failed on `alpha: auto` (the study did not resolve it yet); it was
# rerun alone with `smooth=ema` into the same sweep dir after the fix.
nice python benchmarks/reward_prediction.py -m algo=dreamer env=$ENV smooth=uniform,ema seed=0 \
    $COMMON updates=2000 hydra.sweep.dir=$OUT/${ENV}_dreamer_updates2000_uniform_ema hydra.launcher.n_jobs=1
python benchmarks/reward_prediction.py summarize $OUT

# ---- 2026-12-15 ----
# The dense control (dmc-cartpole-balance: "events" = agent steps with reward >= 1 = 0.5 x action
# repeat, envs/dmc.py), every backend: TD-MPC2 and DreamerV3 (seed 0) at 2000 updates, TD-MPC and MBPO at 300
DENSE=dmc-cartpole-balance
nice python benchmarks/reward_prediction.py algo=tdmpc2 env=$DENSE smooth=none $COMMON updates=1 plot=false \
    hydra.run.dir=runs/rp_cache/warm_dense
nice python benchmarks/reward_prediction.py -m algo=tdmpc2 env=$DENSE smooth=none,gaussian seed=0,1,2 \
    $COMMON updates=2000 hydra.sweep.dir=$OUT/${DENSE}_tdmpc2_updates2000 hydra.launcher.n_jobs=1
nice python benchmarks/reward_prediction.py -m algo=tdmpc,mbpo env=$DENSE smooth=none,gaussian seed=0,1,2 \
    $COMMON hydra.sweep.dir=$OUT/${DENSE}_tdmpc_mbpo hydra.launcher.n_jobs=1
nice python benchmarks/reward_prediction.py -m algo=dreamer env=$DENSE smooth=none,gaussian seed=0 \
    $COMMON updates=2000 hydra.sweep.dir=$OUT/${DENSE}_dreamer_updates2000 hydra.launcher.n_jobs=1

# MBPO's zero rate: the ensemble's loss variants on the same data (prints; output in mbpo_nll_diagnosis/output.txt)
nice python $OUT/mbpo_nll_diagnosis/diagnose.py
# MBPO with beta-NLL (model_nll_beta 0.5 and 1.0; outside the paper), balance_sparse, 3 seeds
nice python benchmarks/reward_prediction.py -m algo=mbpo env=$ENV smooth=none,gaussian seed=0,1,2 \
    algo.model_nll_beta=0.5,1.0 $COMMON hydra.sweep.dir=$OUT/${ENV}_mbpo_betanll hydra.launcher.n_jobs=1

# Hand (state) with the best data this CPU has: the 64 complete episodes of the TD-MPC2 tiny hand run of
# ../mbpo_hand_demos/README.md (19408 agent steps; 3 goals in all: episodes 42 (step 127), 47 (step 1)
# and 58 (step 113) of the 64, so the 8 held-out episodes hold ONE event). The run dir is outside
# the repository (runs/tdmpc2_hand: its replay is not committed); the command that
# makes it is in ../mbpo_hand_demos/README.md.
HAND="data=runs/tdmpc2_hand episodes=64 heldout=8"
nice python benchmarks/reward_prediction.py -m algo=tdmpc2 env=hand smooth=none,gaussian seed=0,1,2 $HAND \
    updates=2000 hydra.sweep.dir=$OUT/hand_tdmpc2run_tdmpc2 hydra.launcher.n_jobs=1
nice python benchmarks/reward_prediction.py -m algo=mbpo env=hand smooth=none,gaussian seed=0,1,2 \
    algo.model_nll_beta=0.0,0.5 $HAND updates=300 hydra.sweep.dir=$OUT/hand_tdmpc2run_mbpo hydra.launcher.n_jobs=1

# DreamerV3 uniform and EMA, seeds 1 and 2 (2000 updates)
nice python benchmarks/reward_prediction.py -m algo=dreamer env=$ENV smooth=uniform,ema seed=1,2 \
    $COMMON updates=2000 hydra.sweep.dir=$OUT/${ENV}_dreamer_updates2000_uniform_ema_seeds12 hydra.launcher.n_jobs=1

# --- 2026-12-18: RoboDesk (state) with scripted demonstrations (envs/robodesk_scripted.py:
# data=scripted, exploration noise 0.3). 60 episodes collected once into the cache (20 held out).
# These ran with the controller's version 1 (flat block only; script_version=1 was its only
# version then, so the committed run dirs' names lack it).
RD="data=scripted script_version=1 episodes=60 heldout=20 data_cache=runs/rp_cache"
nice python benchmarks/reward_prediction.py algo=tdmpc2 env=robodesk smooth=none $RD updates=1 plot=false \
    hydra.run.dir=runs/rp_cache/warm_robodesk
nice python benchmarks/reward_prediction.py -m algo=mbpo env=robodesk smooth=none,gaussian seed=0,1,2 \
    algo.model_nll_beta=0.0,0.5 $RD updates=300 hydra.sweep.dir=$OUT/robodesk_scripted_mbpo hydra.launcher.n_jobs=1
nice python benchmarks/reward_prediction.py -m algo=tdmpc env=robodesk smooth=none,gaussian seed=0,1,2 \
    $RD updates=300 hydra.sweep.dir=$OUT/robodesk_scripted_tdmpc hydra.launcher.n_jobs=1
nice python benchmarks/reward_prediction.py -m algo=tdmpc2 env=robodesk smooth=none,gaussian seed=0,1,2 \
    $RD updates=2000 hydra.sweep.dir=$OUT/robodesk_scripted_tdmpc2 hydra.launcher.n_jobs=1
nice python benchmarks/reward_prediction.py -m algo=dreamer env=robodesk smooth=none,gaussian seed=0 \
    $RD updates=2000 hydra.sweep.dir=$OUT/robodesk_scripted_dreamer hydra.launcher.n_jobs=1
nice python benchmarks/reward_prediction.py -m algo=dreamer env=robodesk smooth=none,gaussian seed=1 \
    $RD updates=2000 hydra.sweep.dir=$OUT/robodesk_scripted_dreamer_seed1 hydra.launcher.n_jobs=1
nice python benchmarks/reward_prediction.py -m algo=dreamer env=robodesk smooth=none,gaussian seed=2 \
    $RD updates=2000 hydra.sweep.dir=$OUT/robodesk_scripted_dreamer_seed2 hydra.launcher.n_jobs=2
# --- 2026-12-18: DreamerV3's other kernels on the RoboDesk data above, and one longer DreamerV3 run
nice python benchmarks/reward_prediction.py -m algo=dreamer env=robodesk smooth=uniform,ema seed=0,1,2 \
    $RD updates=2000 hydra.sweep.dir=$OUT/robodesk_scripted_dreamer_uniform_ema hydra.launcher.n_jobs=1
nice python benchmarks/reward_prediction.py -m algo=dreamer env=robodesk smooth=gaussian seed=0 \
    $RD updates=5000 hydra.sweep.dir=$OUT/robodesk_scripted_dreamer_updates5000 hydra.launcher.n_jobs=1
# the paper's padding (scipy mode="nearest") as a third arm; the 5000-update run above was not run (time)
nice python benchmarks/reward_prediction.py -m algo=tdmpc env=robodesk smooth=gaussian smooth.boundary=nearest seed=0,1,2 \
    $RD updates=300 hydra.sweep.dir=$OUT/robodesk_scripted_boundary_nearest_tdmpc hydra.launcher.n_jobs=1
nice python benchmarks/reward_prediction.py -m algo=mbpo env=robodesk smooth=gaussian smooth.boundary=nearest seed=0,1,2 \
    algo.model_nll_beta=0.0,0.5 $RD updates=300 hydra.sweep.dir=$OUT/robodesk_scripted_boundary_nearest_mbpo hydra.launcher.n_jobs=1
nice python benchmarks/reward_prediction.py -m algo=tdmpc2 env=robodesk smooth=gaussian smooth.boundary=nearest seed=0,1,2 \
    $RD updates=2000 hydra.sweep.dir=$OUT/robodesk_scripted_boundary_nearest_tdmpc2 hydra.launcher.n_jobs=1  # 2026-12-18
# predicted / target at the held-out events (how far below the rate's 0.5 threshold a head is):
python benchmarks/results/reward_prediction/event_ratio.py $OUT/robodesk_scripted_*

# --- 2026-12-18: RoboDesk data from the controller's version 2, which also pushes the upright block
# off the table and presses the green button (three reward sources); same episode counts.
RD2="data=scripted script_version=2 episodes=60 heldout=20 data_cache=runs/rp_cache"
nice python benchmarks/reward_prediction.py algo=tdmpc env=robodesk smooth=none $RD2 updates=1 plot=false \
    hydra.run.dir=runs/rp_cache/warm_robodesk_v2
nice python benchmarks/reward_prediction.py -m algo=tdmpc env=robodesk smooth=none,gaussian seed=0,1,2 \
    $RD2 updates=300 hydra.sweep.dir=$OUT/robodesk_v2_tdmpc hydra.launcher.n_jobs=1
nice python benchmarks/reward_prediction.py -m algo=mbpo env=robodesk smooth=none,gaussian seed=0,1,2 \
    algo.model_nll_beta=0.0,0.5 $RD2 updates=300 hydra.sweep.dir=$OUT/robodesk_v2_mbpo hydra.launcher.n_jobs=1
nice python benchmarks/reward_prediction.py -m algo=tdmpc2 env=robodesk smooth=none,gaussian seed=0,1,2 \
    $RD2 updates=2000 hydra.sweep.dir=$OUT/robodesk_v2_tdmpc2 hydra.launcher.n_jobs=1
nice python benchmarks/reward_prediction.py -m algo=dreamer env=robodesk smooth=none,gaussian,uniform seed=0 \
    $RD2 updates=2000 hydra.sweep.dir=$OUT/robodesk_v2_dreamer hydra.launcher.n_jobs=1
python benchmarks/results/reward_prediction/event_ratio.py $OUT/robodesk_v2_*
python benchmarks/reward_prediction.py summarize $OUT

# --- 2026-12-18: the budget. The same version-2 data, one seed per kernel, measured after several
# update counts within one run (measure_at: random states restored after each measurement, so a
# point equals a run of that length: the 2000-update points equal the 2026-12-18 runs exactly).
python benchmarks/reward_prediction.py -m algo=dreamer env=robodesk smooth=none,gaussian seed=0 \
    $RD2 updates=8000 "measure_at=[1000,2000,3000,4000,6000]" \
    hydra.sweep.dir=$OUT/robodesk_v2_dreamer_updates8000 hydra.launcher.n_jobs=2
nice python benchmarks/reward_prediction.py -m algo=tdmpc env=robodesk smooth=none,gaussian seed=0 \
    $RD2 updates=3000 "measure_at=[100,300,1000,2000]" \
    hydra.sweep.dir=$OUT/robodesk_v2_tdmpc_updates3000 hydra.launcher.n_jobs=1
python benchmarks/reward_prediction.py -m algo=tdmpc2 env=robodesk smooth=none,gaussian seed=0 \
    $RD2 updates=4000 "measure_at=[300,1000,2000]" \
    hydra.sweep.dir=$OUT/robodesk_v2_tdmpc2_updates4000 hydra.launcher.n_jobs=2
python benchmarks/reward_prediction.py -m algo=dreamer env=robodesk smooth=none,gaussian seed=1 \
    $RD2 updates=6000 "measure_at=[1000,2000,3000,4000]" \
    hydra.sweep.dir=$OUT/robodesk_v2_dreamer_updates6000_seed1 hydra.launcher.n_jobs=2
python benchmarks/results/reward_prediction/event_ratio.py $OUT/robodesk_v2_*_updates*
python benchmarks/reward_prediction.py summarize $OUT   # + "Rate against updates" table, plots/rate_by_updates.png

# --- 2026-12-18: the budget curves at 3 seeds (seeds 1-2 of TD-MPC and TD-MPC2, seed 2 of DreamerV3
# to 4000 updates; seeds 0-1 above). results.md "Rate against updates" pools the seeds per point.
python benchmarks/reward_prediction.py -m algo=tdmpc env=robodesk smooth=none,gaussian seed=1,2 \
    $RD2 updates=3000 "measure_at=[100,300,1000,2000]" \
    hydra.sweep.dir=$OUT/robodesk_v2_tdmpc_updates3000_seeds12 hydra.launcher.n_jobs=1
python benchmarks/reward_prediction.py -m algo=tdmpc2 env=robodesk smooth=none,gaussian seed=1,2 \
    $RD2 updates=4000 "measure_at=[300,1000,2000]" \
    hydra.sweep.dir=$OUT/robodesk_v2_tdmpc2_updates4000_seeds12 hydra.launcher.n_jobs=1
# (2026-12-18 ran the two kernels of this one as two processes side by side, smooth=none and smooth=gaussian)
python benchmarks/reward_prediction.py -m algo=dreamer env=robodesk smooth=none,gaussian seed=2 \
    $RD2 updates=4000 "measure_at=[1000,2000,3000]" \
    hydra.sweep.dir=$OUT/robodesk_v2_dreamer_updates4000_seed2 hydra.launcher.n_jobs=2
python benchmarks/results/reward_prediction/event_ratio.py $OUT/robodesk_v2_*_updates*
python benchmarks/reward_prediction.py summarize $OUT
# MBPO (its own NLL, algo.model_nll_beta=0.0, the paper's loss) against the budget, seeds 0-2
python benchmarks/reward_prediction.py -m algo=mbpo env=robodesk smooth=none,gaussian seed=0 algo.model_nll_beta=0.0 \
    $RD2 updates=2000 "measure_at=[300,1000]" \
    hydra.sweep.dir=$OUT/robodesk_v2_mbpo_updates2000 hydra.launcher.n_jobs=2
python benchmarks/reward_prediction.py -m algo=mbpo env=robodesk smooth=none,gaussian seed=1,2 algo.model_nll_beta=0.0 \
    $RD2 updates=2000 "measure_at=[300,1000]" \
    hydra.sweep.dir=$OUT/robodesk_v2_mbpo_updates2000_seeds12 hydra.launcher.n_jobs=2
python benchmarks/results/reward_prediction/event_ratio.py $OUT/robodesk_v2_mbpo_updates2000*
python benchmarks/reward_prediction.py summarize $OUT

# --- 2026-12-21: Crafter with 6x the held-out events (96 random episodes, 32 held out: 61 achievement
# events of 6 kinds), 3 seeds, 1000 updates (rates also at 300). The warm run fills the data cache once.
CRAFTER96="episodes=96 heldout=32 data_cache=runs/rp_cache"
python benchmarks/reward_prediction.py algo=dreamer env=crafter smooth=none $CRAFTER96 updates=1 plot=false \
    hydra.run.dir=runs/rp_cache/warm_crafter96
python benchmarks/reward_prediction.py -m algo=dreamer env=crafter smooth=none,gaussian seed=0,1,2 \
    $CRAFTER96 updates=1000 "measure_at=[300]" \
    hydra.sweep.dir=$OUT/crafter_e96_updates1000 hydra.launcher.n_jobs=2
# seed 0 to 3000 updates (the 1000-update point must equal the run above: measure_at keeps the random states)
python benchmarks/reward_prediction.py -m algo=dreamer env=crafter smooth=none,gaussian seed=0 \
    $CRAFTER96 updates=3000 "measure_at=[1000,2000]" \
    hydra.sweep.dir=$OUT/crafter_e96_updates3000 hydra.launcher.n_jobs=2
python benchmarks/results/reward_prediction/event_ratio.py $OUT/crafter_e96_updates1000 $OUT/crafter_e96_updates3000
python benchmarks/reward_prediction.py summarize $OUT

# --- 2026-12-21: Hand with demonstrations from a planner on the simulator (envs/hand_scripted.py:
# predictive sampling, 16 sequences x 6 steps, noise 0.3); 48 episodes of env seed 0, the last 16
# held out (15 held-out goals: goal_0 9, goal_1 6; 33 in training). The data takes about 30 min (one process).
HANDS="data=scripted episodes=48 heldout=16 data_cache=runs/rp_cache"
nice python benchmarks/reward_prediction.py algo=tdmpc2 env=hand smooth=none $HANDS updates=1 plot=false \
    hydra.run.dir=runs/rp_cache/warm_hand_scripted
nice python benchmarks/reward_prediction.py -m algo=tdmpc env=hand smooth=none,gaussian seed=0,1,2 $HANDS \
    updates=1000 "measure_at=[100,300]" hydra.sweep.dir=$OUT/hand_scripted_tdmpc hydra.launcher.n_jobs=1
nice python benchmarks/reward_prediction.py -m algo=mbpo env=hand smooth=none,gaussian seed=0,1,2 $HANDS \
    algo.model_nll_beta=0.0 updates=1000 "measure_at=[300]" hydra.sweep.dir=$OUT/hand_scripted_mbpo hydra.launcher.n_jobs=1
nice python benchmarks/reward_prediction.py -m algo=tdmpc2 env=hand smooth=none,gaussian seed=0,1,2 $HANDS \
    updates=2000 "measure_at=[300,1000]" hydra.sweep.dir=$OUT/hand_scripted_tdmpc2 hydra.launcher.n_jobs=1
nice python benchmarks/reward_prediction.py -m algo=dreamer env=hand smooth=none,gaussian seed=0 $HANDS \
    updates=2000 "measure_at=[1000]" hydra.sweep.dir=$OUT/hand_scripted_dreamer hydra.launcher.n_jobs=1
# TD-MPC's budget check (its 1000-update runs above predict little with either kernel)
nice python benchmarks/reward_prediction.py -m algo=tdmpc env=hand smooth=none,gaussian seed=0,1,2 $HANDS \
    updates=4000 "measure_at=[2000]" hydra.sweep.dir=$OUT/hand_scripted_tdmpc_updates4000 hydra.launcher.n_jobs=1
python benchmarks/results/reward_prediction/event_ratio.py $OUT/hand_scripted_tdmpc $OUT/hand_scripted_tdmpc_updates4000 \
    $OUT/hand_scripted_mbpo $OUT/hand_scripted_tdmpc2 $OUT/hand_scripted_dreamer

# Crafter, deterministic since 2026-12-21 (envs/crafter.py: upstream's creature order was memory-address
# order, so the data of 2026-12-15 to 2026-12-21 cannot be regenerated exactly): all four kernels on the same
# 96 episodes (64 trained on, 32 held out), seed 0, to 3000 updates
nice python benchmarks/reward_prediction.py algo=dreamer env=crafter smooth=none $CRAFTER96 updates=1 plot=false \
    hydra.run.dir=runs/rp_cache/warm_crafter96_deterministic
nice python benchmarks/reward_prediction.py -m algo=dreamer env=crafter smooth=none,gaussian,uniform,ema seed=0 \
    $CRAFTER96 updates=3000 "measure_at=[1000,2000]" \
    hydra.sweep.dir=$OUT/crafter_deterministic_e96_updates3000 hydra.launcher.n_jobs=2
# none and gaussian, seeds 1 and 2 (two at a time, about 20 min per run here)
nice python benchmarks/reward_prediction.py -m algo=dreamer env=crafter smooth=none,gaussian seed=1,2 \
    $CRAFTER96 updates=3000 "measure_at=[1000,2000]" \
    hydra.sweep.dir=$OUT/crafter_deterministic_e96_updates3000_seeds12 hydra.launcher.n_jobs=2
python benchmarks/results/reward_prediction/event_ratio.py $OUT/crafter_deterministic_e96_updates3000 \
    $OUT/crafter_deterministic_e96_updates3000_seeds12
python benchmarks/reward_prediction.py summarize $OUT

# the dense control for DreamerV3, seeds 1 and 2 (seed 0: ${DENSE}_dreamer_updates2000, 2026-12-15)
nice python benchmarks/reward_prediction.py -m algo=dreamer env=dmc-cartpole-balance smooth=none,gaussian seed=1,2 \
    episodes=24 heldout=8 updates=2000 data_cache=runs/rp_cache \
    hydra.sweep.dir=$OUT/dmc-cartpole-balance_dreamer_updates2000_seeds12 hydra.launcher.n_jobs=2
python benchmarks/reward_prediction.py summarize $OUT

# --- 2026-12-21: the missing seeds, same data and settings as 2026-12-21 ($HANDS, $CRAFTER96 above)
nice python benchmarks/reward_prediction.py -m algo=dreamer env=hand smooth=none,gaussian seed=1,2 $HANDS \
    updates=2000 "measure_at=[1000]" hydra.sweep.dir=$OUT/hand_scripted_dreamer_seeds12 hydra.launcher.n_jobs=1
nice python benchmarks/reward_prediction.py -m algo=dreamer env=hand smooth=uniform,ema seed=0,1,2 $HANDS \
    updates=2000 "measure_at=[1000]" hydra.sweep.dir=$OUT/hand_scripted_dreamer_uniform_ema hydra.launcher.n_jobs=1
nice python benchmarks/reward_prediction.py -m algo=dreamer env=crafter smooth=uniform,ema seed=1,2 \
    $CRAFTER96 updates=3000 "measure_at=[1000,2000]" \
    hydra.sweep.dir=$OUT/crafter_deterministic_e96_updates3000_uniform_ema_seeds12 hydra.launcher.n_jobs=1
python benchmarks/results/reward_prediction/event_ratio.py $OUT/hand_scripted_dreamer $OUT/hand_scripted_dreamer_seeds12 \
    $OUT/hand_scripted_dreamer_uniform_ema
python benchmarks/reward_prediction.py summarize $OUT
