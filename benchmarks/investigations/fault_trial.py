"""Does a run dir survive what users do to it? Run-level faults replayed against real tiny runs.

Each fault is done to a real run of the harness (benchmarks/run.py: TD-MPC2 tiny on the ``spike``
env, a few dozen agent steps), then the run is started again as a user would, and the outcome is
classified from what is on disk afterwards:

- ``survived``: the run went on correctly and every earlier file is still there (resumed from its
  checkpoint, or the damaged part was kept aside);
- ``refused``: the start was refused with an error naming the key or file at fault, nothing in the
  run dir was changed (a line more in ``starts.log`` aside), and the way out the error gives was
  then followed literally and lost nothing;
- ``data lost``: files were deleted or rewritten, a run resumed another run's state, or a wrong
  result was produced silently (what this trial looks for).

Faults: another seed's / env option's checkpoint copied in; ``config.yaml`` deleted or emptied
(then another seed); every checkpoint damaged; metrics without a checkpoint; a smaller budget after
an extension; another algo's checkpoint; a changed ``replay.*`` setting; a config error in a folder
of the user's; one bad job in a sweep; a damaged ``metrics.csv`` (garbage row, NUL bytes, extra
fields, cut mid-row) on resume and in ``plot.py``; a path in an override value; SIGKILL during a run
(after a checkpoint, and before the first one), then the same command again.

    python benchmarks/investigations/fault_trial.py [--keep DIR]

Prints one line per fault and the counts; exits 1 if any fault lost data.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import os
import pathlib
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
import warnings

HERE = pathlib.Path(__file__).resolve().parent
BENCH = HERE.parent
sys.path.insert(0, str(BENCH))

import run as run_mod  # noqa: E402
import plot as plot_mod  # noqa: E402
from hydra import compose, initialize_config_dir  # noqa: E402
from hydra.core.hydra_config import HydraConfig  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

from dreamsmooth.backends.common import checkpoint  # noqa: E402
from dreamsmooth.backends.common.run_logger import read_metrics  # noqa: E402

FAST = ["algo=tdmpc2", "env=spike", "+env.options.length=30", "steps=60", "eval_every=60", "checkpoint_every=30",
        "eval_episodes=1", "progress=false", "plot=false", "threads=1", "device=cpu", "logger=csv", "video=false"]
REFUSALS = (ValueError, RuntimeError)  # ConfigError, RunIdentityError, CheckpointError


def cfg(*overrides: str):
    run_mod.isolate_config_store()
    with initialize_config_dir(config_dir=str(BENCH / "conf"), version_base="1.3"):
        return compose(config_name="config", overrides=[*FAST, *overrides])


def files_of(d: pathlib.Path, skip=("archive", ".lock")) -> dict[str, str]:
    out = {}
    for p in sorted(d.rglob("*")) if d.is_dir() else []:
        rel = p.relative_to(d)
        if p.is_file() and rel.parts[0] not in skip:
            out[rel.as_posix()] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def unchanged(before: dict, after: dict) -> bool:
    return {k: v for k, v in before.items() if k != "starts.log"} == {k: after.get(k) for k in before if k != "starts.log"}


def quiet_run(c, run_dir):
    with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return run_mod.run(c, run_dir)


def attempt(c, run_dir):
    """``None`` if the run went through, else the exception it raised."""
    try:
        quiet_run(c, run_dir)
    except REFUSALS as e:
        return e
    return None


def restart_keeps(run_dir, before, *overrides) -> bool:
    """Follow the advice ``resume=restart``: the run starts anew and the archive holds every earlier file."""
    quiet_run(cfg(*overrides, "resume=restart"), run_dir)
    archives = sorted((run_dir / "archive").iterdir())
    return bool(archives) and unchanged(before, files_of(archives[-1])) and checkpoint.saved_step(run_dir) is not None


def refusal(run_dir, c, pattern, before=None, follow=None) -> tuple[str, str]:
    before = files_of(run_dir) if before is None else before
    err = attempt(c, run_dir)
    if err is None:
        return "data lost", "accepted silently"
    msg = str(err)
    if not re.search(pattern, msg):
        return "data lost" if not unchanged(before, files_of(run_dir)) else "refused-unnamed", msg[:150]
    if not unchanged(before, files_of(run_dir)):
        return "data lost", f"refused, but files changed: {msg[:100]}"
    if follow is not None and not follow(before):
        return "data lost", f"the advice lost files: {msg[:100]}"
    return "refused", f"{type(err).__name__}: {msg[:150]}"


def copy_checkpoint(src, dst):
    for p in src.iterdir():
        if p.name.startswith("checkpoint") or p.name == "replay_log":
            if (dst / p.name).exists():
                shutil.rmtree(dst / p.name)
            shutil.copytree(p, dst / p.name)


# ---------------------------------------------------------------------------- faults

def other_run_copied_in(root, override, pattern):
    a, b = root / "a", root / "b"
    quiet_run(cfg(), a)
    quiet_run(cfg(override), b)
    copy_checkpoint(a, b)
    return refusal(b, cfg(override), pattern, follow=lambda before: restart_keeps(b, before, override))


def config_yaml(root, how):
    d = root / "run"
    quiet_run(cfg(), d)
    if how == "delete":
        (d / "config.yaml").unlink()
    else:
        (d / "config.yaml").write_text("")
    return refusal(d, cfg("seed=1"), r"config\.yaml is missing or empty",
                   follow=lambda before: restart_keeps(d, before, "seed=1"))


def damaged_checkpoints(root):
    d = root / "run"
    quiet_run(cfg(), d)
    for g in checkpoint.generations(d):
        s = g.path / checkpoint.STATE
        s.write_bytes(s.read_bytes()[: s.stat().st_size // 2])
    return refusal(d, cfg(), r"state\.pt.*resume=restart", follow=lambda before: restart_keeps(d, before))


def metrics_without_checkpoint(root):
    d = root / "run"
    quiet_run(cfg(), d)
    for p in [*d.glob("checkpoint*"), d / "replay_log"]:
        shutil.rmtree(p)
    return refusal(d, cfg(), r"holds metrics from an earlier run", follow=lambda before: restart_keeps(d, before))


def smaller_budget(root):
    d = root / "run"
    quiet_run(cfg(), d)
    quiet_run(cfg("steps=90"), d)
    rows = read_metrics(d / "metrics.csv").rows

    def follow(before):
        quiet_run(cfg("steps=90"), d)
        return read_metrics(d / "metrics.csv").rows[: len(rows)] == rows

    return refusal(d, cfg(), r"steps>=90", follow=follow)


def another_algo(root):
    a, b = root / "a", root / "b"
    quiet_run(cfg(), a)
    quiet_run(cfg("algo=tdmpc"), b)
    copy_checkpoint(a, b)
    return refusal(b, cfg("algo=tdmpc"), r"written by algo 'tdmpc2'",
                   follow=lambda before: restart_keeps(b, before, "algo=tdmpc"))


def replay_changed(root):
    d = root / "run"
    quiet_run(cfg(), d)
    return refusal(d, cfg("replay.oversample_sparse=0.5"), r"replay\.oversample_sparse",
                   follow=lambda before: restart_keeps(d, before, "replay.oversample_sparse=0.5"))


def cli(*args, timeout=900):
    return subprocess.run([sys.executable, str(BENCH / "run.py"), *args], capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, "OMP_NUM_THREADS": "1"})


def config_error_in_users_folder(root):
    folder = root / "mine"
    folder.mkdir()
    (folder / "notes.log").write_text("mine\n")
    before = files_of(folder)
    proc = cli("steps=0", f"hydra.run.dir={folder}")
    if not folder.is_dir() or not unchanged(before, files_of(folder)):
        return "data lost", "the folder or its files are gone"
    ok = proc.returncode == 2 and "config error: steps" in proc.stderr
    return ("refused" if ok else "refused-unnamed"), proc.stderr.strip().splitlines()[-1][:150]


def sweep_with_a_bad_job(root):
    sweep = root / "sweep"
    proc = cli("-m", *FAST, "seed=0", "smooth.sigma=3,300", f"hydra.sweep.dir={sweep}", "hydra.launcher.n_jobs=2")
    starts = list(sweep.rglob("starts.log"))
    good = len(starts) == 1 and " finished after " in starts[0].read_text()
    named = re.search(r"job #1 .*smooth\.sigma=300.* failed: config error", proc.stderr) is not None
    if not good:
        return "data lost", f"the good job did not finish (rc {proc.returncode})"
    if proc.returncode == 0 or not named:
        return "refused-unnamed", f"rc {proc.returncode}, the bad job not named"
    return "survived", "sigma=3 finished; " + next(ln for ln in proc.stderr.splitlines() if "job #" in ln).strip()[:120]


DAMAGES = {"garbage row": lambda b: b + b"hello world\r\n", "NUL bytes": lambda b: b[:-12] + b"\x00" * 10 + b"\r\n",
           "extra fields": lambda b: b + b.rstrip(b"\r\n").rsplit(b"\n", 1)[-1] + b",1,2\r\n",
           "cut mid-row": lambda b: b[:-7]}


def damaged_metrics_on_resume(root, damage):
    d = root / "run"
    quiet_run(cfg(), d)
    original = (d / "metrics.csv").read_bytes()
    (d / "metrics.csv").write_bytes(DAMAGES[damage](original))
    damaged = (d / "metrics.csv").read_bytes()
    err = attempt(cfg("steps=90"), d)
    if err is not None:
        return "refused-unnamed" if "metrics.csv" not in str(err) else "refused", str(err)[:150]
    aside = list(d.glob("metrics.csv.damaged-*"))
    rows = read_metrics(d / "metrics.csv")
    if len(aside) != 1 or aside[0].read_bytes() != damaged or rows.problem is not None:
        return "data lost", "the damaged file was not kept aside"
    return "survived", f"{len(rows.rows)} rows kept, the damaged file kept as {aside[0].name}"


def damaged_metrics_in_plot(root, damage):
    good, bad = root / "good", root / "bad"
    quiet_run(cfg(), good)
    quiet_run(cfg("seed=1"), bad)
    (bad / "metrics.csv").write_bytes(DAMAGES[damage]((bad / "metrics.csv").read_bytes()))
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            runs = plot_mod.find_runs(root)
    except Exception as e:  # noqa: BLE001 - the fault this case looks for
        return "refused-unnamed" if "metrics.csv" not in str(e) else "refused", f"{type(e).__name__}: {str(e)[:120]}"
    names = [r.path.name for r in runs]
    if "bad" in names:
        return "data lost", "the damaged run was plotted"
    if str(bad / "metrics.csv") not in err.getvalue():
        return "refused-unnamed", "skipped without naming the file"
    return "survived", f"plotted {names}; {err.getvalue().strip()[:110]}"


def path_in_override(root):
    run_mod.isolate_config_store()
    with initialize_config_dir(config_dir=str(BENCH / "conf"), version_base="1.3"):
        c = compose(config_name="config", overrides=["algo=mbpo", "algo.demos=../../..", "seed=1"], return_hydra_config=True)
    HydraConfig.instance().set_config(c)
    run_dir = pathlib.Path(OmegaConf.select(c, "hydra.run.dir"))
    inside = (pathlib.Path.cwd() / run_dir).resolve().is_relative_to((pathlib.Path.cwd() / "runs").resolve())
    return ("survived" if inside else "data lost"), f"run dir {run_dir}"


RUNNER = textwrap.dedent("""
    import sys
    sys.path.insert(0, sys.argv[1])
    import run as run_mod
    from omegaconf import OmegaConf
    run_mod.run(OmegaConf.load(sys.argv[2]), sys.argv[3])
""")


def sigkill(root, after_checkpoint: bool):
    d, cfg_path = root / "run", root / "cfg.yaml"
    every = "60" if after_checkpoint else "300"  # before: a kill between the first logged rows and the first checkpoint
    OmegaConf.save(cfg("steps=600", "eval_every=300", f"checkpoint_every={every}"), cfg_path)
    cmd = [sys.executable, "-c", RUNNER, str(BENCH), str(cfg_path), str(d)]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        step = checkpoint.saved_step(d)
        if (after_checkpoint and step is not None and step >= 120) or (
                not after_checkpoint and (d / "metrics.csv").exists() and read_metrics(d / "metrics.csv").rows):
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    killed_at = checkpoint.saved_step(d)
    rows = read_metrics(d / "metrics.csv").rows if (d / "metrics.csv").exists() else []
    kept = [r for r in rows if killed_at is not None and float(r["step"]) <= killed_at]
    before = files_of(d)
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    if again.returncode != 0:
        last = (again.stderr.strip().splitlines() or ["?"])[-1]
        if "holds metrics from an earlier run" in again.stderr and unchanged(before, files_of(d)):
            return "refused", f"killed before the first checkpoint ({len(rows)} rows): {last[:110]}"
        return "data lost", f"rerun failed: {last[:120]}"
    after = read_metrics(d / "metrics.csv").rows
    starts = (d / "starts.log").read_text()
    if checkpoint.saved_step(d) != 600 or after[: len(kept)] != kept:
        return "data lost", "the rerun did not keep the rows before the checkpoint or did not reach 600"
    how = f"resumed from agent step {killed_at}" if killed_at else "a new run (nothing had been logged)"
    return "survived", f"killed at checkpoint {killed_at}, {how}; {len(kept)} rows kept; " \
        f"{'resumed=True' if 'resumed=True' in starts else 'resumed=False'}"


CASES = [
    ("D2 another seed's checkpoint copied in", lambda r: other_run_copied_in(r, "seed=1", r"seed: 0 \(its checkpoint\) vs 1")),
    ("D2 another env option's checkpoint copied in", lambda r: other_run_copied_in(
        r, "env.options.length=40", r"env\.options")),
    ("D2 config.yaml deleted, then seed=1", lambda r: config_yaml(r, "delete")),
    ("D2 config.yaml emptied, then seed=1", lambda r: config_yaml(r, "empty")),
    ("D3 every checkpoint damaged, advice followed", damaged_checkpoints),
    ("metrics.csv without a checkpoint", metrics_without_checkpoint),
    ("D13 steps=60 after extending to 90", smaller_budget),
    ("another algo's checkpoint", another_algo),
    ("replay.* changed on resume", replay_changed),
    ("D4 config error in a folder of the user's", config_error_in_users_folder),
    ("D5 sweep sigma=3,300", sweep_with_a_bad_job),
    *[(f"D7 metrics.csv {k}, resumed", lambda r, k=k: damaged_metrics_on_resume(r, k)) for k in DAMAGES],
    *[(f"D9 metrics.csv {k}, plot.py", lambda r, k=k: damaged_metrics_in_plot(r, k)) for k in DAMAGES],
    ("D11 algo.demos=../../.. in the run dir name", path_in_override),
    ("SIGKILL after a checkpoint, rerun", lambda r: sigkill(r, True)),
    ("SIGKILL before the first checkpoint, rerun", lambda r: sigkill(r, False)),
]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keep", default=None, help="leave the trial's run dirs in this directory")
    parser.add_argument("--only", default=None, help="run only the faults whose name contains this text")
    args = parser.parse_args(argv)
    base = pathlib.Path(args.keep or tempfile.mkdtemp(prefix="fault_trial-"))
    base.mkdir(parents=True, exist_ok=True)
    counts: dict[str, int] = {}
    t0 = time.time()
    print("| fault | outcome | detail |\n|---|---|---|", flush=True)
    for i, (name, case) in enumerate(CASES):
        if args.only and args.only not in name:
            continue
        root = base / f"case{i:02d}"
        root.mkdir()
        cwd = os.getcwd()
        try:
            outcome, detail = case(root)
        except Exception as e:  # noqa: BLE001 - an unexpected crash is a finding, not the trial's end
            outcome, detail = "crashed", f"{type(e).__name__}: {str(e)[:140]}"
        finally:
            os.chdir(cwd)
        counts[outcome] = counts.get(outcome, 0) + 1
        print(f"| {name} | {outcome} | {detail.replace('|', '/')} |", flush=True)
    print("\n" + ", ".join(f"{k}: {v}" for k, v in sorted(counts.items())) + f" ({time.time() - t0:.0f} s)")
    if args.keep is None:
        shutil.rmtree(base, ignore_errors=True)
    return 1 if counts.get("data lost") or counts.get("crashed") else 0


if __name__ == "__main__":
    raise SystemExit(main())
