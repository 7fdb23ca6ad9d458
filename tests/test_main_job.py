"""benchmarks/main_job.py: the sweep it launches and the per-seed comparison it reports."""

from __future__ import annotations

import json
import pathlib
import types

import numpy as np
import pandas as pd

from dreamsmooth.backends.common import metrics

import benchmark_scripts

main_job = benchmark_scripts.load("main_job")


def _run(kernel: str, seed: int, returns: list[float]):
    """A finished run as plot.find_runs gives it: evaluation rows with NaN between them."""
    rows = []
    for i, value in enumerate(returns):
        rows.append({"step": 1000 * (2 * i + 1), metrics.EVAL_RETURN: np.nan})
        rows.append({"step": 1000 * (2 * i + 2), metrics.EVAL_RETURN: value})
    return types.SimpleNamespace(kernel=kernel, seed=seed, metrics=pd.DataFrame(rows))


def test_sweep_command_overrides_replace_defaults():
    for learning, script, algo in ((False, "reward_prediction.py", "algo=tdmpc"), (True, "run.py", "algo=mbpo")):
        cmd = main_job.sweep_command(pathlib.Path("/tmp/out"), ["seed=5", "algo=tdmpc2"], jobs=2, learning=learning)
        assert cmd[1].endswith(script) and cmd[2] == "-m"
        assert "seed=5" in cmd and "seed=0,1,2" not in cmd
        assert "algo=tdmpc2" in cmd and algo not in cmd
        assert "smooth=none,gaussian" in cmd and "hydra.launcher.n_jobs=2" in cmd
        # one run dir per kernel and seed, so the seeds of a kernel do not overwrite each other
        assert "hydra.sweep.subdir=${smooth.kernel}_seed${seed}" in cmd


def test_per_seed_table_counts_seeds_and_marks_missing_pairs():
    finals = {(0, "none"): 50.0, (0, "gaussian"): 60.0, (1, "none"): 70.0, (1, "gaussian"): 30.0,
              (2, "none"): 40.0, (2, "gaussian"): 40.0, (3, "gaussian"): 5.0, (4, "none"): None,
              (4, "gaussian"): 1.0, (5, "none"): float("nan"), (5, "gaussian"): 2.0}
    lines = main_job.per_seed_table(finals, "final return")
    table = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]]
             for line in lines if line.startswith("| ") and line[2].isdigit()}
    assert lines[0] == "## Final return per seed"
    assert table["0"] == ["50", "60", "gaussian"]
    assert table["1"] == ["70", "30", "none"]
    assert table["2"] == ["40", "40", "equal"]
    assert table["3"] == ["n/a", "5", "n/a"]
    assert table["4"] == ["n/a", "1", "n/a"]
    assert table["5"] == ["n/a", "2", "n/a"]  # a rate of NaN: no events to predict
    assert "smooth=gaussian: final return above smooth=none in 1 of 3 seeds." in lines


def test_final_return_is_the_last_evaluation():
    run = _run("none", 0, [80, 50])
    assert main_job.final_return(run) == 50


def test_final_return_before_first_evaluation_is_none():
    run = types.SimpleNamespace(kernel="none", seed=0,
                                metrics=pd.DataFrame({"step": [1, 2], metrics.EVAL_RETURN: [np.nan, np.nan]}))
    assert main_job.final_return(run) is None


def test_study_main_job_end_to_end(tmp_path, capfd):
    """The default main job, shrunk: a real reward_prediction.py sweep (joblib, 2 kernels x 2 seeds) on
    the spike env, then the report. The per-seed rates must be the study's own rows (its rates.csv);
    the episodes are collected once for the four runs."""
    out = tmp_path / "mj"
    assert main_job.main(["--out", str(out), "--jobs", "2", "algo=mbpo", "env=spike", "data=random", "episodes=12",
                          "heldout=4", "updates=20", "measure_at=[10]", "seed=0,1",
                          f"data_cache={tmp_path / 'cache'}"]) == 0
    printed = capfd.readouterr().out  # the sweep's processes print to the same stdout
    assert printed.count("collecting spike (data=random, data_seed=0): 12 episodes into") == 1, printed
    assert f"the episodes are collected once into {tmp_path / 'cache'}" in printed
    summaries = [json.loads(p.read_text()) for p in out.glob("*/summary.json")]
    assert sorted(s["episodes_from"] for s in summaries) == ["collected", "read", "read", "read"]
    text = (out / "results.md").read_text()
    assert "Collecting the episodes: " in text and " in 1 run(s) of 4, the others read them from the cache" in text
    assert text.startswith("# Main job: the reward model with reward smoothing off and on")
    assert "after 20 updates" in text and "## Rate against updates" in text
    rates = pd.read_csv(out / "rates.csv")
    rates = rates[rates["source"] == "all"]
    assert (rates["events"] > 0).all()  # the held-out random episodes reach the target
    assert sorted(rates["smooth"].unique()) == ["gaussian", "none"] and sorted(rates["seed"].unique()) == [0, 1]
    for seed in (0, 1):
        row = next(line for line in text.splitlines() if line.startswith(f"| {seed} | "))
        cells = [c.strip() for c in row.split("|")[2:4]]
        want = [rates[(rates.seed == seed) & (rates.smooth == k)]["rate"].item() for k in ("none", "gaussian")]
        assert [float(c) for c in cells] == [float(f"{w:.4g}") for w in want]
    assert (out / "plots" / "rate_by_updates.png").is_file()
    assert (out / "plots" / "reward_prediction_rates.png").is_file()
    assert json.loads((out / "main_job.json").read_text())["seconds"] > 0


def test_time_breakdown_sums_the_collection_and_spans_the_fitting(tmp_path):
    """Three runs: one collected the episodes (240 s of its 290), one waited 200 s for them, one read
    them; training and measuring = total - data per run: 50, 40, 45 s."""
    runs = [("collected", 240.0, 0.0, 290.0, 230.0, 275.0), ("read", 201.0, 200.0, 241.0, 1.0, 39.0),
            ("read", 1.0, 0.0, 46.0, 1.0, 42.0)]
    dirs = []
    for i, (source, data, waited, total, cpu_data, cpu_total) in enumerate(runs):
        d = tmp_path / str(i)
        d.mkdir()
        (d / "summary.json").write_text(json.dumps({
            "episodes_from": source, "seconds": {"data": data, "waiting_for_data": waited, "total": total},
            "cpu_seconds": {"data": cpu_data, "total": cpu_total}}))
        dirs.append(d)
    assert main_job.time_breakdown(dirs) == [
        "Collecting the episodes: 4.0 min in 1 run(s) of 3, the others read them from the cache "
        "(waiting up to 3.3 min for the collection).",
        "Training and measuring: 40-50 s per run (median 45 s).",
        "CPU time of the runs' processes: collecting 3.8 min, training and measuring 38-45 s per run (median 41 s).",
        ""]
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "summary.json").write_text(json.dumps({"seconds": {"data": 1.0, "total": 2.0}}))
    assert main_job.time_breakdown([tmp_path / "old"]) == []  # a run of an older version records no source
