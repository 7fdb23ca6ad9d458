"""``env.workers``: the training envs in worker processes (backends/common/env_pool.py).

The reference for "the worker count changes nothing" is the in-process run (``workers=0``): the
same seeds must store the same replay entries, entry by entry, with 2 workers (one env each) and
with 2 workers holding 2 envs each. The envs are ``spike`` episodes that end at the first target
hit, so episodes end at different steps in different envs (partial resets).
"""

from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys
import textwrap
import time

import pytest
import torch
from omegaconf import OmegaConf

from dreamsmooth import RewardSmoother
from dreamsmooth.backends.common import checkpoint
from dreamsmooth.backends.common.actions import unit_action_env
from dreamsmooth.backends.common.collect import EnvStepper
from dreamsmooth.backends.common.config import RunConfig
from dreamsmooth.backends.common.env_pool import (EnvWorkerError, InProcessEnvs, WorkerEnvs, make_pool,
                                                  resolve_workers)
from dreamsmooth.backends.common.replay import RESET_KEY, STEP_KEY, STREAM_KEY
from runner_processes import start_run, wait_for_checkpoint

torch.set_num_threads(1)

SPIKE = {"length": 12, "terminate": "target"}


class RandomActions:
    """The stepper's agent for random-action collection (``act`` is never called)."""

    device = torch.device("cpu")

    def initial_state(self, batch):
        return None


def _wrap(env):
    return unit_action_env(env, True)


def _collect(pool, chunks, n, reseed_at=None):
    torch.manual_seed(123)
    stepper = EnvStepper(pool, RandomActions(), ["observation"], RewardSmoother(kernel="gaussian", sigma=2.0))
    out, finished = [[] for _ in range(len(pool))], []
    for c in range(chunks):
        if c == reseed_at:  # what a resume does: reseed every env, new episodes
            for i in range(len(pool)):
                pool.set_seed(i, 1000 + i)
            stepper.tds = [None] * len(pool)
        entries, done = stepper.collect(n, random_policy=True)
        for e in entries:
            out[int(e.get(STREAM_KEY)[0])].append(e)
        finished += done
    pool.close()
    return [torch.cat(e) for e in out], finished


# ---------------------------------------------------------------------------- the setting
def test_env_workers_setting_is_checked():
    assert RunConfig.from_config({"env": {"name": "spike"}}).env.workers == 0
    assert RunConfig.from_config({"env": {"name": "spike", "workers": "auto"}}).env.workers == "auto"
    for bad in (-1, 1.5, "two", True):
        with pytest.raises(ValueError, match=r"env\.workers: expected an integer >= 0 or 'auto'"):
            RunConfig.from_config({"env": {"name": "spike", "workers": bad}})
    assert resolve_workers(0, 4) == 0 and resolve_workers(2, 4) == 2 and resolve_workers(4, 4) == 4
    with pytest.raises(ValueError, match=r"env\.workers=3 does not divide algo\.num_envs=4.*allowed: 0, auto, 1, 2, 4"):
        resolve_workers(3, 4)
    assert resolve_workers("auto", 4, cores=5) == 4  # a core per env's worker and one for the learner
    assert resolve_workers("auto", 4, cores=4) == 0 and resolve_workers("auto", 2, cores=2) == 0


def test_worker_count_zero_is_the_in_process_list():
    pool = make_pool("spike", SPIKE, 0, 2, 0, _wrap)
    assert isinstance(pool, InProcessEnvs) and len(pool.envs) == 2 and pool.workers == 0
    pool.close()


# ---------------------------------------------------------------------------- the same steps
@pytest.mark.parametrize("num_envs,workers", [(2, 2), (4, 2)])
def test_workers_store_the_same_steps_as_in_process_envs(num_envs, workers):
    """Same seeds, same random-action draws: every stored entry (observations, actions, rewards,
    dones, stream ids, episode ids, reset entries) is equal with and without workers, also after
    every env was reseeded (a resume)."""
    ref, ref_done = _collect(make_pool("spike", SPIKE, 7, num_envs, 0, _wrap), 3, 15, reseed_at=2)
    pool = make_pool("spike", SPIKE, 7, num_envs, workers, _wrap)
    assert isinstance(pool, WorkerEnvs) and pool.per_worker == num_envs // workers
    got, got_done = _collect(pool, 3, 15, reseed_at=2)
    assert got_done == ref_done
    for stream, (a, b) in enumerate(zip(ref, got)):
        assert set(a.keys(True, True)) == set(b.keys(True, True))
        for key in a.keys(True, True):
            assert torch.equal(a.get(key), b.get(key)), (stream, key)
        assert torch.equal(a.get(STEP_KEY), torch.arange(len(a)))
    # partial resets: the envs' episodes ended at different steps
    resets = [tuple(torch.nonzero(s.get(RESET_KEY).reshape(-1)).reshape(-1).tolist()) for s in ref]
    assert len(set(resets)) > 1 and all(len(r) >= 3 for r in resets)


@pytest.mark.parametrize("workers", [0, 2])
def test_the_stored_layout_is_the_hand_computed_one(workers):
    """2 envs, 4-step episodes, chunks of 3 and 7 lockstep steps (each step's entries are stored
    while the next one steps): per stream a reset entry, then its episode's 4 steps, and so on,
    the stream's ids continuing across chunks, episode ids in reset order over the envs, and the
    finished episodes when their last step was received."""
    from dreamsmooth.backends.common.agent import IS_INIT
    from dreamsmooth.backends.common.replay import EPISODE_KEY, RESET_ID_OFFSET, TRAJ_KEY

    pool = make_pool("spike", {"length": 4}, 7, 2, workers, _wrap)
    stepper = EnvStepper(pool, RandomActions(), ["observation"], RewardSmoother(kernel="none"))
    parts = [stepper.collect(n, random_policy=True) for n in (3, 7)]
    pool.close()
    assert [len(done) for _, done in parts] == [0, 4]
    assert [ep["length"] for ep in parts[1][1]] == [4, 4, 4, 4]
    reset = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0]
    t_over_length = [0, .25, .5, .75, 1, 0, .25, .5, .75, 1, 0, .25, .5]
    for i in range(2):
        data = torch.cat([entries[i] for entries, _ in parts])
        episode = [i] * 5 + [2 + i] * 5 + [4 + i] * 3
        assert data.get(STREAM_KEY).tolist() == [i] * 13
        assert data.get(STEP_KEY).tolist() == list(range(13))
        assert data.get(RESET_KEY).reshape(-1).tolist() == [bool(r) for r in reset]
        assert data.get(EPISODE_KEY).tolist() == episode
        assert data.get(TRAJ_KEY).tolist() == [e + RESET_ID_OFFSET * r for e, r in zip(episode, reset)]
        assert data.get(IS_INIT).reshape(-1).tolist() == [bool(r) for r in [0] + reset[:-1]]
        assert data.get(("next", "observation"))[:, 3].tolist() == t_over_length
        assert data.get(("next", "done")).reshape(-1).tolist() == [r or t == 1 for r, t in zip(reset, t_over_length)]


# ---------------------------------------------------------------------------- a worker dies
def test_a_killed_worker_ends_the_step_with_an_error_naming_env_and_worker():
    pool = make_pool("spike", SPIKE, 0, 2, 2, _wrap)
    tds = pool.reset([0, 1])
    procs = pool.worker_processes()
    assert len(procs) == 2 and all(p.is_alive() for p in procs)
    pids = [p.pid for p in procs]
    os.kill(pids[1], signal.SIGKILL)
    for i, td in enumerate(tds):
        td.set("action", pool.rand_action(i, td))
    t0 = time.monotonic()
    with pytest.raises(EnvWorkerError, match=r"env worker 1 \(pid \d+\) of 'spike' stopped \(killed by SIGKILL\) "
                                             r"while stepping env 1; .*checkpoint is intact"):
        pool.step(tds)
    assert time.monotonic() - t0 < 30
    assert not any(_running(p) for p in pids)  # the other worker is stopped too
    pool.close()


# ---------------------------------------------------------------------------- whole runs
RUNNER = textwrap.dedent(
    """
    import sys
    from omegaconf import OmegaConf
    from dreamsmooth.backends import registry

    if __name__ == "__main__":  # the env workers' processes import this script again
        cfg = OmegaConf.load(sys.argv[1])
        registry.train_fn(cfg.algo.name)(cfg, sys.argv[2])
    """
)


def _run_cfg(steps, **env):
    return OmegaConf.create(dict(
        algo={"name": "tdmpc2", "preset": "tiny", "num_envs": 2, "latent_dim": 32, "mlp_dim": 32, "enc_dim": 32,
              "num_samples": 16, "num_elites": 4, "num_pi_trajs": 2, "iterations": 1, "batch_size": 16,
              "seed_steps": 100, "pretrain_updates": 10, "update_ratio": 0.1, "collect_steps": 10},
        env={"name": "spike", "options": {"length": 50}, "workers": 2, **env}, smooth={"kernel": "gaussian", "sigma": 2.0},
        seed=0, steps=steps, eval_every=0, eval_episodes=1, checkpoint_every=100, checkpoint_minutes=5,
        device="cpu", logger="csv", threads=1))


def _start(tmp_path, cfg):
    return start_run(tmp_path, cfg, RUNNER, stdout=True)


def _wait_for_checkpoint(proc, run_dir, at_least, timeout=300):
    return wait_for_checkpoint(proc, run_dir, at_least, timeout)


def _env_workers_of(pid: int) -> list[int]:
    """The env worker processes under ``pid``: the children of its forkserver."""
    def children(p):
        try:
            return [int(c) for c in pathlib.Path(f"/proc/{p}/task/{p}/children").read_text().split()]
        except OSError:
            return []
    out = []
    for server in children(pid):
        cmd = pathlib.Path(f"/proc/{server}/cmdline").read_bytes()
        if b"forkserver" in cmd:
            out += children(server)
    return out


def _running(pid: int) -> bool:
    try:
        state = pathlib.Path(f"/proc/{pid}/status").read_text().split("State:")[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


def _stored(run_dir):
    from dreamsmooth.backends import registry
    from dreamsmooth.backends.common.loop import make_env
    from dreamsmooth.backends.common.replay import make_replay
    from dreamsmooth.backends.common.replay_log import load_run

    cfg = _run_cfg(1)
    agent = registry.build_agent("tdmpc2", cfg, make_env("spike", {"length": 50}, 0), "cpu")
    rb, _ = make_replay(agent.spec, checkpoint.load(run_dir)["capacity"], RewardSmoother(**cfg.smooth), 2)
    state, _ = load_run(run_dir, rb)
    return rb[: len(rb)], state


@pytest.mark.slow  # two training runs of a few hundred steps, about a minute on an idle 2-core CPU
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_run_with_two_workers_resumes_after_sigkill_and_stops_cleanly_when_a_worker_dies(tmp_path):
    """``env.workers=2 algo.num_envs=2``: SIGKILL of the run after a checkpoint, then the same run
    again resumes it (every stream's step ids once); then SIGKILL of one env worker ends the
    resumed run with an error naming the env and the worker, and its newest checkpoint loads."""
    run_dir = tmp_path / "run"
    cmd, env, proc = _start(tmp_path, _run_cfg(1000))
    try:
        killed = _wait_for_checkpoint(proc, run_dir, 200)
        assert killed is not None, proc.stderr.read()[-3000:] if proc.poll() is not None else "no checkpoint"
        orphans = _env_workers_of(proc.pid)
        assert len(orphans) == 2, orphans
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    deadline = time.time() + 20  # the workers see their pipe close and exit
    while time.time() < deadline and any(_running(p) for p in orphans):
        time.sleep(0.2)
    assert not any(_running(p) for p in orphans)
    before, st_before = _stored(run_dir)
    # the same command again: resumes; then one of its env workers is killed
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        resumed_ckpt = _wait_for_checkpoint(proc, run_dir, st_before["step"] + 100)
        assert resumed_ckpt is not None, proc.stderr.read()[-3000:] if proc.poll() is not None else "no checkpoint"
        workers = _env_workers_of(proc.pid)
        assert len(workers) == 2, workers
        os.kill(workers[1], signal.SIGKILL)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert f"resuming {run_dir} from agent step {st_before['step']}" in out
    assert proc.returncode != 0
    assert "EnvWorkerError: env worker" in err and "of 'spike' stopped (killed by SIGKILL)" in err, err[-3000:]
    after, st_after = _stored(run_dir)  # the newest checkpoint loads
    assert st_after["step"] >= resumed_ckpt > st_before["step"]
    for sid in range(2):
        ids = after.get(STEP_KEY)[after.get(STREAM_KEY) == sid]
        assert ids.numel() > 0 and ids.unique().numel() == ids.numel()
    assert torch.equal(after[: len(before)].get(("next", "reward_raw")), before.get(("next", "reward_raw")))
