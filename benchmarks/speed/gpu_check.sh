#!/usr/bin/env bash
# The GPU check: every backend's paper preset on one CUDA GPU (updates/s, env steps/s at the paper's
# train ratio with env.workers=auto, peak GPU memory, DreamerV3 L's update time), written to one JSON.
# Without a GPU it runs the CPU dry-run (--dry-run: tiny preset, 2 updates), which the slow suite runs.
#   bash benchmarks/speed/gpu_check.sh [out.json] [gpu_check.py options]
# The work is in gpu_check.py (its docstring says what each number is).
set -euo pipefail
cd "$(dirname "$0")/../.."
out="${1:-gpu_check.json}"
shift || true
if python -c "import sys, torch; sys.exit(0 if torch.cuda.is_available() else 1)"; then
  exec python benchmarks/speed/gpu_check.py --out "$out" "$@"
fi
echo "gpu_check: no CUDA device here; running the CPU dry-run" >&2
exec python benchmarks/speed/gpu_check.py --dry-run --out "$out" "$@"
