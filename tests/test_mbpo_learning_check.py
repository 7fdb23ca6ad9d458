"""benchmarks/investigations/mbpo_learning_check.py: run dirs -> per-group CSV, medians and counts."""

import csv

import pytest

import benchmark_scripts

check = benchmark_scripts.load("mbpo_learning_check")


def _run_dir(root, name, seed, evals):
    """A run dir as benchmarks/run.py leaves it: metrics.csv with training rows (no eval) between
    the evaluations, and config.yaml with the seed among other keys."""
    d = root / name
    d.mkdir()
    (d / "config.yaml").write_text(f"algo:\n  name: mbpo\n  seed_offset: 7\nseed: {seed}\nsteps: 20000\n")
    with (d / "metrics.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["step", "train/return", "agent_steps", "eval/return"])
        for steps, ret in evals:
            w.writerow([steps * 2 - 500, 1.0, steps - 250, ""])
            w.writerow([steps * 2, "", steps, ret])
    return d


def test_groups_give_their_final_returns_medians_and_threshold_counts(tmp_path, capsys):
    a = [_run_dir(tmp_path, f"a{s}", s, [(2000, 300.0), (4000, v)]) for s, v in ((0, 700.0), (1, 400.0), (2, 650.0))]
    b = [_run_dir(tmp_path, f"b{s}", s, [(2000, 100.0), (4000, v)]) for s, v in ((0, 900.0), (1, 500.0))]
    out = tmp_path / "out.csv"
    assert check.main(["--group", "before", *map(str, a), "--group", "after", *map(str, b),
                       "--csv", str(out), "--png", str(tmp_path / "out.png")]) == 0
    printed = capsys.readouterr().out.splitlines()
    # by hand: medians of the last evaluations, 650 and 700; >= 600: 2 of 3 and 1 of 2
    assert printed[0] == "before: final seed 0 700, seed 1 400, seed 2 650; median 650; >= 600: 2 of 3"
    assert printed[1] == "after: final seed 0 900, seed 1 500; median 700; >= 600: 1 of 2"
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 10  # every evaluation of every run, none of the training rows
    assert {(r["group"], r["seed"], r["agent_steps"], r["eval_return"]) for r in rows if r["seed"] == "1"} == {
        ("before", "1", "2000", "300.0"), ("before", "1", "4000", "400.0"),
        ("after", "1", "2000", "100.0"), ("after", "1", "4000", "500.0")}
    assert (tmp_path / "out.png").stat().st_size > 0


def test_a_folder_that_is_not_a_run_dir_is_refused_by_name(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(SystemExit, match="empty: no metrics.csv"):
        check.main(["--group", "x", str(tmp_path / "empty"), "--csv", str(tmp_path / "o.csv")])
    d = _run_dir(tmp_path, "noeval", 0, [])
    with pytest.raises(SystemExit, match="no eval/return rows"):
        check.main(["--group", "x", str(d), "--csv", str(tmp_path / "o.csv")])
