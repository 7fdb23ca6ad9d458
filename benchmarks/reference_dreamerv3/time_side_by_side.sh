#!/usr/bin/env bash
# Our DreamerV3 `tiny` and the reference (1.5.0, JAX CPU, float32) at the same config (tiny.yaml + train
# ratio RATIO, no carried state = our tiny), trained at the same time, one per core (taskset), 1 thread each,
# on dmc-cartpole-balance; then the training-loop speed of both (agent steps/s after prefill, eval
# excluded, the reference's first, compiling update excluded) and the reference's update time.
# Usage (repo root, machine otherwise idle): [RATIO=128] bash benchmarks/reference_dreamerv3/time_side_by_side.sh [OUT] [STEPS]
# Ours runs at the preset's precision (`auto`: bfloat16 on a CPU with native bfloat16 matmuls); the
# summary names the precision each side ran with.
set -euo pipefail
OUT=${1:-runs/side_by_side_tiny}
STEPS=${2:-3000}
RATIO=${RATIO:-128}
REFPY=${REFPY:-refvenv/bin/python}
mkdir -p "$OUT"
export OMP_NUM_THREADS=1
uptime > "$OUT/load_before.txt"
taskset -c 0 python benchmarks/run.py algo=dreamer algo.preset=tiny env=dmc-cartpole-balance smooth=none seed=0 \
  steps=$STEPS eval_every=$STEPS eval_episodes=1 log_every=250 checkpoint_every=$STEPS threads=1 progress=false logger=csv \
  algo.train_ratio=$RATIO plot=false hydra.run.dir="$OUT/ours" > "$OUT/ours.log" 2>&1 &
OURS=$!
XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1" taskset -c 1 "$REFPY" \
  benchmarks/reference_dreamerv3/run_reference.py --task cartpole_balance --seed 0 --out "$OUT/reference" \
  --run.steps $STEPS --run.train_ratio $RATIO --carry_state 0 --run.eval_every 0 --greedy_eval 0 > "$OUT/reference.log" 2>&1 &
REF=$!
wait $OURS $REF
uptime > "$OUT/load_after.txt"
python - "$OUT" <<'PY'
import csv, json, re, statistics, sys
from pathlib import Path
out = Path(sys.argv[1])
rows = [r for r in csv.DictReader(open(out / "ours" / "metrics.csv")) if r.get("fps")]
ours = [float(r["fps"]) for r in rows if float(r["step"]) > 1000]  # after prefill (500) and the first updates
ref = json.loads((out / "reference" / "timing.json").read_text())
ours_med = statistics.median(ours)
picked = re.search(r"precision auto -> (\w+)", (out / "ours.log").read_text())
ours_precision = picked.group(1) if picked else "precision of ours/config.yaml"
ref_rate = ref["agent_steps_per_s_train_loop_excl_first_update_and_policy_call"]
lines = [
    f"| | ours (PyTorch, {ours_precision}) | reference 1.5.0 (JAX 0.4.13, float32) |",
    "|---|---:|---:|",
    f"| training loop, agent steps/s (after prefill, eval excluded) | {ours_med:.2f} (median of {len(ours)} log rows after step 1000) | {ref_rate:.2f} (whole loop after prefill, first update excluded) |",
    f"| updates | {rows[-1]['updates']} | {ref['updates']} |",
    f"| reference update, median / mean s | | {ref['update_s_median']:.3f} / {ref['update_s_mean']:.3f} |",
    f"| first update incl. compile, s | | {ref['update_s_first_incl_compile']:.1f} |",
    "",
    f"ours / reference agent steps per second: **{ours_med / ref_rate:.2f}x**",
]
(out / "summary.md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))
PY
