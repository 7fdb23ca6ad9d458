"""benchmarks/speed/gpu_check.sh without a GPU: its CPU dry-run writes the JSON of a GPU run, with
every backend's numbers (slow: it builds and updates each backend and runs the harness for each)."""

import json
import math
import os
import pathlib
import subprocess

import pytest
import torch

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "speed" / "gpu_check.sh"

BACKEND_KEYS = {"updates_per_s", "update_ms", "peak_memory_mb", "precision", "batch_size", "length", "update_ratio",
                "env_steps_per_s", "env_workers", "env_run_agent_steps"}


@pytest.mark.slow
@pytest.mark.skipif(torch.cuda.is_available(), reason="with a GPU the script runs the GPU check, not the dry-run")
def test_dry_run_writes_every_backends_numbers(tmp_path):
    from dreamsmooth.backends import registry

    out = tmp_path / "gpu_check.json"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(["bash", str(SCRIPT), str(out)], capture_output=True, text=True, timeout=3000, env=env)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-4000:]
    assert "running the CPU dry-run" in proc.stderr
    report = json.loads(out.read_text())
    assert report["device"] == "cpu" and report["dry_run"] is True
    assert set(report["backends"]) == set(registry.names())
    for name, entry in report["backends"].items():
        assert "error" not in entry, (name, entry)
        assert BACKEND_KEYS <= set(entry), (name, sorted(BACKEND_KEYS - set(entry)))
        for key in ("updates_per_s", "update_ms", "env_steps_per_s"):
            assert math.isfinite(entry[key]) and entry[key] > 0, (name, key, entry[key])
        assert math.isclose(entry["updates_per_s"] * entry["update_ms"], 1000.0, rel_tol=1e-6)
        assert entry["peak_memory_mb"] is None  # GPU memory: none on the CPU
        assert entry["precision"] in ("float32", "bfloat16")
    big = report["dreamer_L"]
    assert "error" not in big and big["update_ms"] > 0
