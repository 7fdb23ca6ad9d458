"""Deliberate stops (SIGINT/SIGTERM) in every phase of a run, and the progress a run reports.

The stop request (backends/common/interrupt.py) is polled by collection (per lockstep step), the
update burst (per update), the MBPO model fit (per minibatch) and evaluation (per env step); the
loop checkpoints where it stopped (its cursor: the chunk's steps left, the updates owed, the
evaluation and checkpoint due) and the resumed run goes on from there. These tests send real
signals to real runs and time the stop from the signal to the process's exit.
"""

from __future__ import annotations

import io
import json
import os
import random
import re
import signal
import subprocess
import sys
import textwrap
import time

import pytest
import torch
from omegaconf import OmegaConf

from dreamsmooth.backends import registry
from dreamsmooth.backends.common import checkpoint, interrupt, metrics, progress
from dreamsmooth.backends.common.replay import STEP_KEY, STREAM_KEY, stored_steps
from dreamsmooth.backends.common.schedules import Ratio

from test_backends import SMALL, make_cfg, stored
from runner_processes import start_run

#: the longest a stop may take, from the signal to the process's exit (seconds)
STOP_LATENCY_S = 10.0

RUNNER = textwrap.dedent(
    """
    import sys, time
    from omegaconf import OmegaConf
    from dreamsmooth.backends import registry
    from dreamsmooth.backends.common import progress

    last = [None]
    def show_phase(step, m):
        phase = progress.status().phase
        if phase != last[0]:
            last[0] = phase
            print(f"PHASE {phase}", flush=True)
    progress.set_reporter(show_phase)
    cfg = OmegaConf.load(sys.argv[1])
    try:
        out = registry.train_fn(cfg.algo.name)(cfg, sys.argv[2])
        print("FINAL " + " ".join(f"{k}={v}" for k, v in out.items()), flush=True)
    except KeyboardInterrupt as e:
        print("interrupted:", e, file=sys.stderr, flush=True)
        sys.exit(130)
    """
)


# ------------------------------------------------------------------------ the pieces

def test_ratio_owes_the_burst_until_each_update_is_paid():
    r = Ratio(0.5, burst=4)
    assert r(10) == 4 and r.owed == 4  # the burst, nothing owed for the first call's steps
    r.paid(), r.paid()
    saved = r.state_dict()
    resumed = Ratio(0.5, burst=4)
    resumed.load_state_dict(saved)
    assert resumed.owed == 2 and resumed.started  # the rest of the burst, not the burst again
    assert resumed(3) == 1 and resumed.owed == 3 and resumed.debt == 0.5  # 1.5 owed: 1 now, 0.5 carried
    for _ in range(3):
        resumed.paid()
    with pytest.raises(RuntimeError, match="no update is owed"):
        resumed.paid()
    old = Ratio(0.5)
    old.load_state_dict({"debt": 0.25, "started": True})  # a checkpoint from before `owed` existed
    assert old.owed == 0 and old(1) == 0 and old(1) == 1


def test_a_signal_is_a_request_and_a_later_second_one_stops_at_once(monkeypatch):
    monkeypatch.setattr(interrupt, "ESCALATE_AFTER_S", 0.2)
    before = signal.getsignal(signal.SIGINT)
    with interrupt.StopRequest():
        assert not interrupt.requested()
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.01)  # the handler runs between bytecodes
        assert interrupt.requested() and interrupt.signal_name() == "SIGINT"
        os.kill(os.getpid(), signal.SIGTERM)  # the same stop delivered twice (terminal and sweep parent)
        time.sleep(0.01)
        assert interrupt.signal_name() == "SIGINT"
        with pytest.raises(interrupt.Stopped):
            interrupt.raise_if_requested()
        time.sleep(0.25)
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
    assert not interrupt.requested() and signal.getsignal(signal.SIGINT) is before


def test_update_means_carry_the_checkpointed_sums():
    """A log row's update means: over the rows since the last log row plus what a checkpoint
    carried over (a stop inside the updates), non-finite values and None left out; hand-computed."""
    from dreamsmooth.backends.common.loop import _mean, _sums

    before = [{"loss": torch.tensor(1.0), "kl": 4.0}, {"loss": 2.0, "kl": float("nan")}]
    carried = _sums(before)
    assert carried == {"loss": [3.0, 2], "kl": [4.0, 1]}
    after = [{"loss": 6.0, "kl": None}, {"loss": float("inf"), "kl": 2.0}]
    assert _mean(after, carried) == {"loss": 3.0, "kl": 3.0}  # (1 + 2 + 6) / 3, (4 + 2) / 2
    assert _mean(after) == {"loss": 6.0, "kl": 2.0} and _mean([]) == {}


def test_rates_are_over_the_recent_window_not_the_run():
    w = progress._Window(10.0)
    w.reset(0, now=0.0)
    w.add(1000, now=10.0)  # 100/s for the first 10 s
    w.add(1000, now=15.0)
    w.add(1010, now=20.0)  # then 10 units in 10 s
    assert w.rate(now=20.0) == pytest.approx(1.0, rel=0.01)  # the run's average would be 50.5/s
    w.add(1010, now=45.0)  # idle for more than a window: it starts again
    assert w.rate(now=45.2) is None


def test_the_plain_line_shows_the_phase_its_progress_and_its_current_rate():
    out = io.StringIO()
    display = progress.Display(1000, 0, name="seed-0", plain=True, interval=0.0, stream=out)
    previous = progress.set_reporter(display)
    try:
        progress.report(200, {"train/return": 3.5})
        progress.phase("pre-training burst", done=0, total=50, unit="updates")
        for i in range(1, 11):
            time.sleep(0.06)
            progress.tick(1, done=i)
    finally:
        progress.set_reporter(previous)
    line = out.getvalue().splitlines()[-1]
    assert line.startswith("[seed-0] 200/1000 steps (20%) | pre-training burst 10/50, ")
    rate = float(line.split("pre-training burst 10/50, ")[1].split(" updates/s")[0])
    assert 8 < rate < 17, line  # 10 updates in about 0.6 s
    assert "train_return 3.5" in line


# ------------------------------------------------------------------------ stops of real runs

def _start(tmp_path, cfg):
    return start_run(tmp_path, cfg, RUNNER, stdout=True)


def stop_in_phase(tmp_path, cfg, phase: str, delay=(0.2, 1.5), sig=signal.SIGINT, timeout=300):
    """Start the run ``cfg``, send ``sig`` a random ``delay`` after it enters ``phase``; returns
    (seconds from the signal to the exit, stderr, the command). The run must still be in
    ``phase`` when the signal arrives."""
    cmd, env, proc = _start(tmp_path, cfg)
    try:
        deadline = time.time() + timeout
        while time.time() < deadline:
            line = proc.stdout.readline()
            assert line, f"the run ended before its {phase!r} phase: {proc.stderr.read()[-3000:]}"
            if line.strip() == f"PHASE {phase}":
                break
        time.sleep(random.uniform(*delay))
        t0 = time.monotonic()
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=60)
        latency = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-3000:]
    assert f"{signal.Signals(sig).name}: stopped at agent step" in err and "Traceback" not in err, err[-3000:]
    assert "FINAL" not in out, "the signal came after the run's end"
    return latency, err, cmd


def _final(out: str) -> dict[str, float]:
    (line,) = [x for x in out.splitlines() if x.startswith("FINAL ")]
    return {k: float(v) for k, v in (kv.split("=", 1) for kv in line[6:].split())}


def _every_step_once(cfg, run_dir, total):
    data, transform, state = stored(cfg, run_dir)
    assert state["step"] == total and len(stored_steps(data)) + transform.pending_steps == total
    for sid in range(int(cfg.algo.get("num_envs", 1))):
        ids = data.get(STEP_KEY)[data.get(STREAM_KEY) == sid]
        assert ids.numel() > 0 and ids.unique().numel() == ids.numel()


#: a burst of a few seconds and a short run after it, per backend: (overrides, the updates an
#: uninterrupted run makes, by hand). The bursts outlast the signal's delay on an idle machine
#: (40 TD-MPC updates did not). TD-MPC/TD-MPC2: `pretrain_updates` at the 100th step, then
#: 0.1 per step of the 5 chunks of 10 after it. DreamerV3 (no pre-training burst): the first
#: chunk's updates at `prefill` (counted by an uninterrupted run). MBPO: 2 per step of the chunk
#: that reaches step 100 and of the 5 after it; its first update fits the model (until the
#: held-out loss stops improving).
BURSTS = {
    "tdmpc": (dict(pretrain_updates=300), 300 + 5),
    "tdmpc2": (dict(pretrain_updates=300), 300 + 5),
    "dreamer": (dict(prefill=100, collect_chunk=50, train_ratio=64.0), None),
    "mbpo": (dict(update_ratio=2.0, max_model_epochs=None, model_train_every=1000), 2 * 10 + 2 * 50),
}


def _burst_case(algo):
    overrides, updates = BURSTS[algo]
    cfg = make_cfg(algo, steps=150, eval_every=0, checkpoint_every=1000, algo_overrides=overrides)
    return cfg, updates


def _uninterrupted_updates(tmp_path, cfg) -> float:
    ref = tmp_path / "uninterrupted"
    ref.mkdir()
    return registry.train_fn(cfg.algo.name)(cfg, ref)[metrics.UPDATES]


def check_burst_stop_and_resume(tmp_path, algo, phase):
    cfg, updates = _burst_case(algo)
    latency, err, cmd = stop_in_phase(tmp_path, cfg, phase)
    run_dir = tmp_path / "run"
    state = checkpoint.load(run_dir)
    owed = state["schedules"]["ratio"]["owed"]
    assert owed > 0, "the stop did not come inside the burst"
    # the updates made before the stop (none logged yet: the burst is the run's first updates) are
    # carried in the checkpoint, so the resumed run's next log row averages over them too
    counts = {k: c for k, (_, c) in state["update_metrics"].items()}
    assert counts and max(counts.values()) == state["counters"]["updates"] > 0, (counts, state["counters"])
    assert latency < STOP_LATENCY_S, f"{algo}: {latency:.1f}s from SIGINT to exit inside the burst"
    out = subprocess.run(cmd, env={**os.environ, "OMP_NUM_THREADS": "1"}, timeout=600, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-3000:]
    final = _final(out.stdout)
    if updates is None:
        updates = _uninterrupted_updates(tmp_path, cfg)
    assert final[metrics.UPDATES] == updates and final[metrics.AGENT_STEPS] == 150
    _every_step_once(cfg, run_dir, 150)
    return latency


def test_sigint_inside_the_pretraining_burst_stops_fast_and_the_resume_owes_the_rest(tmp_path):
    """TD-MPC: SIGINT a moment into its pre-training burst: the run exits within seconds with a
    checkpoint that owes the rest of the burst; the resumed run makes exactly the updates of an
    uninterrupted one (hand-counted) and stores every agent step once."""
    check_burst_stop_and_resume(tmp_path, "tdmpc", "pre-training burst")


@pytest.mark.slow
@pytest.mark.parametrize("algo", sorted(BURSTS))
def test_sigint_inside_each_backends_burst(tmp_path, algo):
    phase = "pre-training burst" if BURSTS[algo][0].get("pretrain_updates") else "updates"
    check_burst_stop_and_resume(tmp_path, algo, phase)


@pytest.mark.slow
@pytest.mark.parametrize("phase", ["collect", "eval"])
def test_sigint_inside_collection_or_evaluation_resumes_with_every_step_once(tmp_path, phase):
    """A stop inside a collection chunk keeps the steps collected so far (the rest of the chunk
    is collected on resume); a stop inside an evaluation abandons it (no eval row) and the
    resumed run evaluates at that step."""
    cfg = make_cfg("tdmpc", steps=900, eval_every=600, eval_episodes=10, checkpoint_every=1000,
                   env_options={"length": 100},
                   algo_overrides={"collect_steps": 300, "seed_steps": 50, "pretrain_updates": 5})
    latency, err, cmd = stop_in_phase(tmp_path, cfg, phase, delay=(0.05, 0.2))
    assert latency < STOP_LATENCY_S
    run_dir = tmp_path / "run"
    state = checkpoint.load(run_dir)
    if phase == "collect":
        assert 0 < state["cursor"]["left"] < state["cursor"]["size"], state["cursor"]
    else:
        assert state["cursor"]["eval"] and state["step"] == 600
    out = subprocess.run(cmd, env={**os.environ, "OMP_NUM_THREADS": "1"}, timeout=600, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-3000:]
    _every_step_once(cfg, run_dir, 900)
    import csv
    with open(run_dir / "metrics.csv", newline="") as f:
        evals = [int(r["step"]) for r in csv.DictReader(f) if r.get(metrics.EVAL_RETURN)]
    assert evals == [600, 900]


# ------------------------------------------------------------------------ the harness

BENCH = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks")
TINY_TDMPC = ["algo=tdmpc", "env=spike", "smooth=none", "device=cpu", "threads=1", "eval_episodes=1",
              "algo.preset=tiny", "+env.options.length=50", *(f"algo.{k}={v}" for k, v in SMALL["tdmpc"].items()
                                                             if k != "pretrain_updates"),
              "algo.pretrain_updates=60", "plot=false"]


def test_starts_log_says_stopped_by_sigint_and_the_start_line_names_the_run_dir(tmp_path):
    """benchmarks/run.py stopped inside its pre-training burst (seen in its plain progress lines:
    stderr is not a terminal): one line, exit 130, a checkpoint, 'stopped by SIGINT' in starts.log."""
    run_dir = tmp_path / "run"
    cmd = [sys.executable, os.path.join(BENCH, "run.py"), *TINY_TDMPC, "progress=true", "steps=150",
           "eval_every=10000", f"hydra.run.dir={run_dir}"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "DREAMSMOOTH_PROGRESS_INTERVAL": "0.2"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen = []
    try:
        for line in proc.stderr:
            seen.append(line)
            if "pre-training burst" in line:
                break
        time.sleep(0.5)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
        latency = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and latency < STOP_LATENCY_S, "".join(seen)[-3000:] + err[-3000:]
    assert f"run dir: {run_dir}" in out
    burst = [x for x in seen if "pre-training burst" in x][-1]
    assert re.match(r"\d+/150 steps \(\d+%\) \| pre-training burst \d+/60", burst), burst
    assert [x for x in err.splitlines() if x.strip()][-1].startswith("interrupted: SIGINT: stopped at agent step")
    last = (run_dir / "starts.log").read_text().splitlines()[-1]
    assert " stopped by SIGINT after " in last and "failed" not in last, last
    assert checkpoint.load(run_dir)["schedules"]["ratio"]["owed"] > 0  # stopped inside the burst


@pytest.mark.slow
def test_sigint_on_a_sweep_stops_every_job_with_its_checkpoint(tmp_path):
    """Ctrl-C on a 2-job joblib sweep (SIGINT to the parent and its workers, as a terminal
    sends it): both jobs stop with a checkpoint and 'stopped by SIGINT' in their starts.log, the
    parent waits for them and exits 130, and nothing leaks."""
    sweep = tmp_path / "sweep"
    cmd = [sys.executable, os.path.join(BENCH, "run.py"), "-m", *TINY_TDMPC, "progress=true", "steps=3000",
           "eval_every=10000", "seed=0,1", f"hydra.sweep.dir={sweep}", "hydra.sweep.subdir=job${hydra.job.num}",
           "hydra.launcher.n_jobs=2"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "DREAMSMOOTH_PROGRESS_INTERVAL": "0.5"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    lines = []
    try:
        for line in proc.stderr:  # each job's plain progress lines, prefixed with its run dir's name
            lines.append(line)
            if all(any(x.startswith(f"[job{n}] ") and "collect" in x for x in lines) for n in (0, 1)):
                break
        time.sleep(1.0)
        t0 = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)  # the terminal's Ctrl-C: the whole foreground group
        _, rest = proc.communicate(timeout=120)
        latency = time.monotonic() - t0
        err = "".join(lines) + rest
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err[-3000:]
    starts = sorted(sweep.rglob("starts.log"))
    assert len(starts) == 2, err[-3000:]
    for log in starts:
        assert " stopped by SIGINT after " in log.read_text().splitlines()[-1]
        assert checkpoint.saved_step(log.parent) is not None
    assert "leaked" not in err and "Traceback" not in err, err[-3000:]
    assert "2 stopped" in err and latency < 2 * STOP_LATENCY_S, (latency, err[-3000:])
    print(f"sweep: SIGINT to exit {latency:.1f} s")
