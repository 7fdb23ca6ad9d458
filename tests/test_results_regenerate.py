"""The figures in benchmarks/results regenerate from the stored CSVs with the commands their
READMEs give: each command, run on a small copy of a stored study, writes its figures, and its
numbers are the stored runs' own (read here from the CSVs directly)."""

from __future__ import annotations

import csv
import shutil
import statistics
from pathlib import Path

import pytest

import benchmark_scripts

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def _copy(src: Path, dst: Path, *runs: str) -> Path:
    """The run dirs ``runs`` of the study ``src`` (and its top-level json, if any) under ``dst``."""
    for run in runs:
        shutil.copytree(src / run, dst / run)
    for extra in src.glob("*.json"):
        shutil.copy(extra, dst / extra.name)
    return dst


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_main_job_report_from_the_stored_rates(tmp_path):
    main_job = benchmark_scripts.load("main_job")
    out = _copy(RESULTS / "main_job", tmp_path / "mj", "none_seed0", "gaussian_seed0")
    assert main_job.main(["--report-only", "--out", str(out)]) == 0
    assert (out / "plots" / "rate_by_updates.png").stat().st_size > 0
    assert (out / "plots" / "reward_prediction_rates.png").stat().st_size > 0
    stored = {r["smooth"]: float(r["rate"]) for r in _rows(RESULTS / "main_job" / "none_seed0" / "rates.csv")
              + _rows(RESULTS / "main_job" / "gaussian_seed0" / "rates.csv") if r["source"] == "all"}
    assert stored == {"none": 0.0, "gaussian": pytest.approx(10 / 12)}
    assert f"| 0 | 0 | {stored['gaussian']:.4g} | gaussian |" in (out / "results.md").read_text()


def test_plot_from_stored_metrics(tmp_path):
    plot = benchmark_scripts.load("plot")
    study = RESULTS / "cpu_learning_sweeps" / "tdmpc2" / "tdmpc2" / "dmc-ball_in_cup-catch"
    runs = ["eval_every=2000,seed=0,smooth=none", "eval_every=2000,seed=0,smooth=gaussian"]
    root = _copy(study, tmp_path / "sweep", *runs)
    assert plot.main([str(root), "--out", str(tmp_path / "plots")]) == 0
    assert (tmp_path / "plots" / "learning_curves.png").stat().st_size > 0
    table = (tmp_path / "plots" / "final_scores.md").read_text()
    for run in runs:
        finals = [r["eval/return"] for r in _rows(study / run / "metrics.csv") if r.get("eval/return")]
        assert f"| {float(finals[-1]):.4g} (return)" in table


def test_dreamer_vs_reference_from_stored_csvs(tmp_path):
    compare = benchmark_scripts.load("dreamer_vs_reference")
    study = RESULTS / "dreamer_vs_reference"
    ours, ref = study / "ours" / "balance" / "seed1", study / "reference" / "balance" / "seed1"
    compare.main(["--ours", str(ours), "--reference", str(ref), "--out", str(tmp_path), "--at", "40000"])
    assert (tmp_path / "curves.png").stat().st_size > 0 and (tmp_path / "diagnostics.png").stat().st_size > 0
    # the eval column at 40k frames: the mean of the evaluations logged within +-4000 frames of it
    ours_eval = [float(r["eval/return"]) for r in _rows(ours / "metrics.csv")
                 if r.get("eval/return") and abs(float(r["env_steps"]) - 40000) <= 4000]
    ref_eval = [float(r["eval_return_greedy"]) for r in _rows(ref / "eval.csv") if abs(float(r["env_frames"]) - 40000) <= 4000]
    ref_loss = [float(r["reward loss"]) for r in _rows(ref / "diagnostics.csv")
                if r["reward loss"] and abs(float(r["env_frames"]) - 40000) <= 4000]
    lines = (tmp_path / "summary.md").read_text().splitlines()
    ours_row = next(line for line in lines if line.startswith("| ours seed1 |")).split("|")
    ref_row = next(line for line in lines if line.startswith("| reference seed1 |")).split("|")
    assert float(ours_row[2]) == pytest.approx(statistics.mean(ours_eval), rel=1e-3)
    assert float(ref_row[2]) == pytest.approx(statistics.mean(ref_eval), rel=1e-3)
    assert float(ref_row[-3]) == pytest.approx(statistics.mean(ref_loss), rel=1e-3)  # reward loss, from diagnostics.csv


def test_reward_prediction_summary_from_stored_rates(tmp_path):
    rp = benchmark_scripts.load("reward_prediction")
    study = RESULTS / "reward_prediction" / "dmc-cartpole-balance_sparse_tdmpc" / "tdmpc" / "dmc-cartpole-balance_sparse"
    runs = sorted(p.name for p in study.iterdir() if "seed=0" in p.name)
    assert len(runs) == 2
    root = _copy(study, tmp_path / "rp", *runs)
    rp.summarize(root)
    assert (root / "plots" / "reward_prediction_rates.png").stat().st_size > 0
    gathered = {(r["smooth"], r["source"]): float(r["rate"]) for r in _rows(root / "rates.csv")}
    stored = {(r["smooth"], r["source"]): float(r["rate"]) for run in runs for r in _rows(study / run / "rates.csv")}
    assert gathered == stored and len(stored) >= 2
