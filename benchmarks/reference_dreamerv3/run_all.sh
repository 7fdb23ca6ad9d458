#!/usr/bin/env bash
# Reference DreamerV3 (1.5.0, tiny-matched) on dmc cartpole-balance and cartpole-swingup, 3 seeds each,
# in the background. From the repo root:
#
#   nohup bash benchmarks/reference_dreamerv3/run_all.sh > benchmarks/results/dreamer_vs_reference/reference/run_all.log 2>&1 &
#
# Env overrides: STEPS (policy steps per run, our `steps`; 20000 = 40000 env frames), SEEDS ("0 1 2"),
# TASKS ("cartpole_balance cartpole_swingup"), CORES ("1": all runs one after another on core 1;
# "0 1": two queues, one per core), VENV (refvenv), OUT (benchmarks/results/dreamer_vs_reference/reference),
# EXTRA (more reference flags, e.g. "--run.train_ratio 128").
# Each run writes OUT/<task>/seed<N>/{eval.csv,train.csv,timing.json,config.yaml,metrics.jsonl,run.log}
# (task in our spelling: cartpole-balance). A run whose timing.json exists is skipped (rerun-safe).
set -uo pipefail
cd "$(dirname "$0")/../.."
STEPS=${STEPS:-20000}
SEEDS=${SEEDS:-"0 1 2"}
TASKS=${TASKS:-"cartpole_balance cartpole_swingup"}
CORES=${CORES:-"1"}
VENV=${VENV:-refvenv}
OUT=${OUT:-benchmarks/results/dreamer_vs_reference/reference}
EXTRA=${EXTRA:-}
export XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 TF_CPP_MIN_LOG_LEVEL=2

runs=()
for task in $TASKS; do for seed in $SEEDS; do runs+=("$task $seed"); done; done
cores=($CORES)

queue() {  # queue <core> <index of this queue>: every len(cores)-th run, one after another
  local core=$1 q=$2 i
  for ((i = q; i < ${#runs[@]}; i += ${#cores[@]})); do
    set -- ${runs[$i]}
    local task=$1 seed=$2
    local dir="$OUT/${task//_/-}/seed$seed"
    if [[ -f "$dir/timing.json" ]]; then echo "skip $dir (done)"; continue; fi
    mkdir -p "$dir"
    echo "$(date -u +%FT%TZ) start $task seed $seed on core $core -> $dir"
    nice -n 19 taskset -c "$core" "$VENV/bin/python" benchmarks/reference_dreamerv3/run_reference.py \
      --task "$task" --seed "$seed" --out "$dir" --run.steps "$STEPS" $EXTRA > "$dir/run.log" 2>&1
    echo "$(date -u +%FT%TZ) end $task seed $seed rc=$?"
  done
}

for q in "${!cores[@]}"; do queue "${cores[$q]}" "$q" & done
wait
echo "$(date -u +%FT%TZ) all done"
