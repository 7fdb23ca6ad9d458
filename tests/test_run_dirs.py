"""A run dir belongs to one run, and nothing a user owns is lost: a checkpoint is resumed only by
the run that wrote it (algo, env and its options, smoothing, seed, preset, replay settings), a run
dir holding an earlier run's files is refused with a way out that keeps them (each way out is
followed here, literally, and the earlier files are checked to be all there), a config error
deletes only the directory Hydra made for it, a sweep job's config error fails that job alone,
damaged ``metrics.csv`` files are named, and run dir names cannot leave ``runs/``.

Runs are real and tiny: TD-MPC2 (tiny preset) on the ``spike`` env, a few dozen agent steps.
"""

from __future__ import annotations

import hashlib
import pathlib
import re
import shutil
import subprocess
import sys
import pytest
from hydra import compose, initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from omegaconf import OmegaConf

from dreamsmooth.backends import registry
from dreamsmooth.backends.common import checkpoint
from dreamsmooth.backends.common.checkpoint import CheckpointError
from dreamsmooth.backends.common.run_identity import RunIdentityError, check_resume, run_identity
from dreamsmooth.backends.common.run_logger import MetricsFileWarning, RunLogger, read_metrics

import benchmark_scripts
from test_backends import make_cfg as loop_cfg

ROOT = pathlib.Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"
CONF = BENCH / "conf"
run_mod = benchmark_scripts.load("run")
plot_mod = benchmark_scripts.load("plot")

#: a harness run of a few seconds: TD-MPC2 tiny on spike episodes of 30 steps
FAST = ["algo=tdmpc2", "env=spike", "+env.options.length=30", "steps=60", "eval_every=60", "checkpoint_every=30",
        "eval_episodes=1", "progress=false", "plot=false", "threads=1", "device=cpu", "logger=csv", "video=false"]


def harness_cfg(*overrides: str):
    run_mod.isolate_config_store()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="config", overrides=[*FAST, *overrides])


def files_of(run_dir: pathlib.Path, skip=("archive", ".lock")) -> dict[str, str]:
    """``{relative path: sha256}`` of every file under ``run_dir`` (outside ``skip``)."""
    out = {}
    for p in sorted(run_dir.rglob("*")):
        rel = p.relative_to(run_dir)
        if p.is_file() and rel.parts[0] not in skip:
            out[rel.as_posix()] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def the_archive(run_dir: pathlib.Path) -> pathlib.Path:
    (archived,) = (run_dir / "archive").iterdir()
    return archived


def train_loop(cfg, run_dir):
    return registry.train_fn(str(cfg.algo.name))(cfg, run_dir)


# ============================================================================ identity (the loop)

def test_identity_holds_the_settings_that_define_a_run():
    cfg = OmegaConf.create({"algo": {"name": "tdmpc2", "preset": "tiny", "lr": 1e-3},
                            "env": {"name": "spike", "options": {"length": 30}},
                            "smooth": {"kernel": "gaussian", "sigma": 3.0}, "seed": 4, "steps": 99,
                            "replay": {"oversample_sparse": 0.5}})
    assert run_identity(cfg) == {
        "algo.name": "tdmpc2", "algo.preset": "tiny", "env.name": "spike", "env.options": {"length": 30},
        "seed": 4, "smooth.kernel": "gaussian", "smooth.sigma": 3.0, "replay.oversample_sparse": 0.5,
        "replay.sparse_threshold": 50.0, "replay.sparse_reward": "smoothed"}


@pytest.mark.parametrize("change,key", [
    ({"seed": 1}, r"seed: 0 \(its checkpoint\) vs 1 \(this run\)"),
    ({"env_options": {"length": 60}}, r"env\.options: \{'length': 50\} \(its checkpoint\) vs \{'length': 60\}"),
    ({"replay": {"oversample_sparse": 0.5}}, r"replay\.oversample_sparse: 0\.0 \(its checkpoint\) vs 0\.5"),
], ids=["seed", "env-option", "replay"])
def test_a_checkpoint_copied_from_another_run_is_refused_naming_the_key(tmp_path, change, key):
    first, second = tmp_path / "first", tmp_path / "second"
    train_loop(loop_cfg("tdmpc2", steps=60), first)
    second.mkdir()
    for p in first.iterdir():  # the finding: copy checkpoint* and replay_log into another run dir
        if p.name.startswith("checkpoint") or p.name == "replay_log":
            shutil.copytree(p, second / p.name)
    with pytest.raises(RunIdentityError, match=key):
        train_loop(loop_cfg("tdmpc2", steps=90, **change), second)
    assert not (second / "metrics.csv").exists()  # refused before anything was written


def test_a_checkpoint_of_another_algo_names_the_algo_that_wrote_it(tmp_path):
    train_loop(loop_cfg("tdmpc2", steps=60), tmp_path)
    with pytest.raises(RunIdentityError, match=r"written by algo 'tdmpc2', not by this run's algo 'tdmpc'"):
        train_loop(loop_cfg("tdmpc", steps=90), tmp_path)


def test_a_checkpoint_without_identity_needs_a_matching_config_yaml(tmp_path):
    cfg = loop_cfg("tdmpc2", steps=60)
    legacy = {"step": 60}  # a checkpoint state written before identities were recorded
    with pytest.raises(RunIdentityError, match="records no run identity.*config.yaml is missing or empty"):
        check_resume(legacy, cfg, tmp_path)
    (tmp_path / "config.yaml").write_text("")
    with pytest.raises(RunIdentityError, match="config.yaml is missing or empty"):
        check_resume(legacy, cfg, tmp_path)
    (tmp_path / "config.yaml").write_text(OmegaConf.to_yaml(cfg))
    check_resume(legacy, cfg, tmp_path)  # config.yaml says it is this run
    other = loop_cfg("tdmpc2", steps=60, seed=3)
    with pytest.raises(RunIdentityError, match=r"seed: 0 \(.*config.yaml\) vs 3 \(this run\)"):
        check_resume(legacy, other, tmp_path)


def test_resuming_with_a_smaller_budget_says_the_steps_to_pass(tmp_path):
    train_loop(loop_cfg("tdmpc2", steps=120, eval_every=0), tmp_path)
    with pytest.raises(ValueError, match=r"reached agent step 120.* steps>=120"):
        train_loop(loop_cfg("tdmpc2", steps=30, eval_every=0), tmp_path)
    rows = (tmp_path / "metrics.csv").read_bytes()
    train_loop(loop_cfg("tdmpc2", steps=120, eval_every=0), tmp_path)  # the advice, followed: it resumes
    assert (tmp_path / "metrics.csv").read_bytes().startswith(rows.split(b"\n")[0])
    assert checkpoint.saved_step(tmp_path) == 120


# ============================================================================ the harness's run dir checks

def test_a_run_dir_without_its_config_yaml_is_refused_and_restart_keeps_everything(tmp_path, capsys):
    run_dir = tmp_path / "run"
    run_mod.run(harness_cfg(), run_dir)
    line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("dreamsmooth: "))
    assert line.startswith("dreamsmooth: algo=tdmpc2 env=spike smooth=gaussian(sigma=3.0, ") and \
        line.endswith(f"seed=0 device=cpu run dir: {run_dir} (new run)")
    for damage in ("delete", "empty"):
        if damage == "delete":
            (run_dir / "config.yaml").unlink()
        else:
            (run_dir / "config.yaml").write_text("")
        before = files_of(run_dir)
        with pytest.raises(run_mod.ConfigError, match=r"config\.yaml is missing or empty beside the checkpoint"):
            run_mod.run(harness_cfg("seed=1"), run_dir)
        assert files_of(run_dir) == before  # nothing written, seed: 1 not recorded
    # the advice, followed: resume=restart moves every file into archive/<time>/ and starts anew
    run_mod.run(harness_cfg("seed=1", "resume=restart"), run_dir)
    archived = the_archive(run_dir)
    assert files_of(archived) == before
    assert OmegaConf.load(run_dir / "config.yaml").seed == 1 and checkpoint.saved_step(run_dir) == 60


def test_a_run_dir_of_another_seed_is_refused_with_its_settings_to_resume_it(tmp_path):
    run_dir = tmp_path / "run"
    run_mod.run(harness_cfg(), run_dir)
    with pytest.raises(run_mod.ConfigError, match=r"seed: 0 -> 1.* run with its settings \(seed=0\).*resume=restart"):
        run_mod.run(harness_cfg("seed=1"), run_dir)
    before = files_of(run_dir)
    run_mod.run(harness_cfg("seed=0"), run_dir)  # the first way out: its settings resume it
    assert "resumed=True" in (run_dir / "starts.log").read_text().splitlines()[-1]
    assert files_of(run_dir)["metrics.csv"] == before["metrics.csv"]


def test_metrics_without_a_checkpoint_are_refused_then_archived_by_restart(tmp_path):
    run_dir = tmp_path / "run"
    run_mod.run(harness_cfg(), run_dir)
    for p in run_dir.glob("checkpoint*"):  # as a run killed before its first checkpoint
        shutil.rmtree(p)
    shutil.rmtree(run_dir / "replay_log")
    before = files_of(run_dir)
    with pytest.raises(run_mod.ConfigError, match=r"holds metrics from an earlier run .* resume=restart"):
        run_mod.run(harness_cfg(), run_dir)
    assert files_of(run_dir) == before
    run_mod.run(harness_cfg("resume=restart"), run_dir)
    assert files_of(the_archive(run_dir)) == before
    rows = [r for r in read_metrics(run_dir / "metrics.csv").rows]
    assert rows and int(rows[-1]["step"]) == 60


def test_damaged_checkpoints_advice_is_followed_without_losing_a_file(tmp_path):
    run_dir = tmp_path / "run"
    run_mod.run(harness_cfg(), run_dir)
    for g in checkpoint.generations(run_dir):
        state = g.path / checkpoint.STATE
        state.write_bytes(state.read_bytes()[: state.stat().st_size // 2])
    before = files_of(run_dir)
    with pytest.raises(CheckpointError) as err:
        run_mod.run(harness_cfg(), run_dir)
    after = files_of(run_dir)
    assert {k for k in before if after.get(k) != before[k]} <= {"starts.log"}  # a line more in the log of starts
    advice = str(err.value)
    assert "resume=restart" in advice and "aside" not in advice and "metrics and curves stay" not in advice
    run_mod.run(harness_cfg("resume=restart"), run_dir)
    archived = files_of(the_archive(run_dir))
    assert {k: archived[k] for k in before if k != "starts.log"} == {k: v for k, v in before.items() if k != "starts.log"}
    assert checkpoint.saved_step(run_dir) == 60


def test_a_smaller_budget_is_refused_naming_the_steps_and_the_start_line_says_resuming(tmp_path, capsys):
    run_dir = tmp_path / "run"
    run_mod.run(harness_cfg("steps=90"), run_dir)
    before, rows = files_of(run_dir), read_metrics(run_dir / "metrics.csv").rows
    with pytest.raises(run_mod.ConfigError, match=r"steps: .*reached agent step 90, beyond steps=60: pass steps>=90"):
        run_mod.run(harness_cfg(), run_dir)
    assert files_of(run_dir) == before
    capsys.readouterr()
    run_mod.run(harness_cfg("steps=90"), run_dir)  # the advice, followed
    assert "(resuming from agent step 90 of 90)" in capsys.readouterr().out
    assert read_metrics(run_dir / "metrics.csv").rows[: len(rows)] == rows


def test_resume_accepts_only_its_values():
    with pytest.raises(run_mod.ConfigError, match="resume: expected one of auto, restart, got 'always'"):
        run_mod.validate(harness_cfg("resume=always"), build_env=False)


# ============================================================================ run dir names

@pytest.mark.parametrize("value", ["../../..", "/etc", "..", "a/../../b"])
def test_run_dir_names_stay_inside_runs(tmp_path, value):
    run_mod.isolate_config_store()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["algo=mbpo", f"algo.demos={value}", "seed=1"],
                      return_hydra_config=True)
    HydraConfig.instance().set_config(cfg)
    run_dir = pathlib.Path(OmegaConf.select(cfg, "hydra.run.dir"))
    assert run_dir.parts[:3] == ("runs", "mbpo", cfg.env.name) and len(run_dir.parts) == 4
    assert run_dir.name not in (".", "..") and not re.search(r"[=,/]", run_dir.name)
    subdir = pathlib.Path(OmegaConf.select(cfg, "hydra.sweep.subdir"))
    assert len(subdir.parts) == 3 and subdir.name == run_dir.name


def test_run_names_are_readable_and_an_earlier_named_run_dir_still_resumes(tmp_path, monkeypatch):
    assert run_mod.run_name("seed=1,smooth=gaussian") == "seed-1_smooth-gaussian"
    assert run_mod.run_name("") == "default"
    assert run_mod.run_name("algo.x=[1,2],seed=0") == "algo.x-%5B1%2C2%5D_seed-0"
    monkeypatch.chdir(tmp_path)
    assert run_mod.run_dir_path("runs", "tdmpc2", "hand", "seed=1") == "runs/tdmpc2/hand/seed-1"
    legacy = tmp_path / "runs" / "tdmpc2" / "hand" / "seed=1"
    legacy.mkdir(parents=True)
    (legacy / "config.yaml").write_text("seed: 1\n")
    assert run_mod.run_dir_path("runs", "tdmpc2", "hand", "seed=1") == "runs/tdmpc2/hand/seed=1"


# ============================================================================ config errors and sweeps

def test_only_a_folder_holding_just_what_hydra_wrote_at_this_start_is_a_stub(tmp_path):
    def folder(name, logs=(), hydra=("config.yaml", "hydra.yaml", "overrides.yaml"), job_log=""):
        d = tmp_path / name
        (d / ".hydra").mkdir(parents=True)
        for f in hydra:
            (d / ".hydra" / f).write_text("x: 1\n")
        (d / "run.log").write_text(job_log)
        for f in logs:
            (d / f).write_text("mine\n")
        return d

    assert run_mod.is_hydra_stub(folder("fresh"), "run.log")
    assert not run_mod.is_hydra_stub(folder("user-logs", logs=("notes.log",)), "run.log")
    assert not run_mod.is_hydra_stub(folder("user-run-log", job_log="an earlier log\n"), "run.log")
    assert not run_mod.is_hydra_stub(folder("user-hydra", hydra=("config.yaml", "mine.txt")), "run.log")


@pytest.mark.slow
def test_a_config_error_in_a_users_folder_deletes_nothing(tmp_path):
    folder = tmp_path / "logs"
    folder.mkdir()
    (folder / "notes.log").write_text("mine\n")
    (folder / "old.log").write_text("also mine\n")
    proc = subprocess.run([sys.executable, str(BENCH / "run.py"), "steps=0", f"hydra.run.dir={folder}"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2 and "config error: steps: must be an integer >= 1" in proc.stderr
    assert (folder / "notes.log").read_text() == "mine\n" and (folder / "old.log").read_text() == "also mine\n"


@pytest.mark.slow
def test_a_sweep_jobs_config_error_fails_that_job_alone(tmp_path):
    sweep = tmp_path / "sweep"
    proc = subprocess.run([sys.executable, str(BENCH / "run.py"), "-m", *FAST, "seed=0", "smooth.sigma=3,300",
                           f"hydra.sweep.dir={sweep}", "hydra.launcher.n_jobs=2"],
                          capture_output=True, text=True, timeout=1200)
    assert proc.returncode != 0
    assert re.search(r"job #1 \(.*smooth\.sigma=300.*\) failed: config error: smooth: sigma=300", proc.stderr), proc.stderr[-3000:]
    assert "sweep: 1 of 2 jobs finished, 1 failed" in proc.stderr
    (good,) = [p.parent for p in sweep.rglob("starts.log")]
    assert "smooth.sigma-3" in good.name and " finished after " in (good / "starts.log").read_text()
    (bad,) = [p for p in sweep.rglob("run.log") if "sigma-300" in str(p)]
    assert "config error: smooth: sigma=300" in bad.read_text()  # the job's error in its own log


# ============================================================================ damaged metrics.csv

GOOD = b"step,a,b\r\n10,1.0,2.0\r\n20,2.0,4.0\r\n30,3.0,6.0\r\n"
DAMAGES = {"garbage-row": GOOD + b"hello world\r\n40,4.0,8.0\r\n", "nul-bytes": GOOD + b"\x00\x00\x00\x00\r\n",
           "extra-fields": GOOD + b"40,4.0,8.0,1.0\r\n", "cut-mid-row": GOOD + b"40,4.0,8"}


@pytest.mark.parametrize("damage", DAMAGES)
def test_a_damaged_metrics_csv_keeps_its_intact_rows_and_the_whole_file(tmp_path, damage):
    path = tmp_path / "metrics.csv"
    path.write_bytes(DAMAGES[damage])
    with pytest.warns(MetricsFileWarning, match=re.escape(str(path)) + r" line 5 is damaged"):
        logger = RunLogger(tmp_path, "csv", resume=True, resume_step=100)
    logger.log(40, {"a": 9.0})
    logger.close()
    assert [r["step"] for r in logger.rows] == [10.0, 20.0, 30.0, 40.0]
    (aside,) = tmp_path.glob("metrics.csv.damaged-*")
    assert aside.read_bytes() == DAMAGES[damage]


def test_a_new_run_moves_an_earlier_metrics_csv_aside(tmp_path):
    (tmp_path / "metrics.csv").write_bytes(GOOD)
    with pytest.warns(MetricsFileWarning, match="held rows of an earlier run"):
        RunLogger(tmp_path, "csv").close()
    (aside,) = tmp_path.glob("metrics.csv.earlier-*")
    assert aside.read_bytes() == GOOD and read_metrics(tmp_path / "metrics.csv").rows == []


@pytest.mark.parametrize("damage", DAMAGES)
def test_plot_skips_a_damaged_run_naming_its_file(tmp_path, damage, capsys):
    cfg = harness_cfg()
    for name, data in (("good", GOOD), ("bad", DAMAGES[damage])):
        (tmp_path / name).mkdir()
        (tmp_path / name / "config.yaml").write_text(OmegaConf.to_yaml(cfg))
        (tmp_path / name / "metrics.csv").write_bytes(data)
    runs = plot_mod.find_runs(tmp_path)
    assert [r.path.name for r in runs] == ["good"]
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(tmp_path / "bad" / "metrics.csv") in err[0]


def test_plot_ignores_the_runs_restart_archived(tmp_path):
    cfg = harness_cfg()
    for d in (tmp_path / "run", tmp_path / "run" / "archive" / "20260101-000000"):
        d.mkdir(parents=True)
        (d / "config.yaml").write_text(OmegaConf.to_yaml(cfg))
        (d / "metrics.csv").write_bytes(GOOD)
    assert [r.path for r in plot_mod.find_runs(tmp_path)] == [tmp_path / "run"]

