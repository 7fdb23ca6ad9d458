"""``env.overlap``: the updates the ratio owes after a chunk run during the next chunk's lockstep
steps (backends/common/loop.py), and the evaluation env in a worker process (``env.eval_worker``).

References: the update count at each chunk boundary is computed here by hand from the update
ratio (TD-MPC2's pre-training burst, then ``floor(ratio * counted steps)``); the in-process run
(``workers=0``) is the reference for the worker runs, entry by entry; an uninterrupted run for a
stopped and resumed one.
"""

from __future__ import annotations

import math
import signal
import subprocess
import textwrap

import pytest
import torch
from omegaconf import OmegaConf

from dreamsmooth import RewardSmoother
from dreamsmooth.backends import registry
from dreamsmooth.backends.common import checkpoint, interrupt
from dreamsmooth.backends.common.config import RunConfig
from dreamsmooth.backends.common.env_pool import WorkerEnv, make_eval_env
from dreamsmooth.backends.common.evaluate import run_episode
from dreamsmooth.backends.common.loop import make_env, train
from dreamsmooth.backends.common.replay import STEP_KEY, STREAM_KEY, make_replay
from dreamsmooth.backends.common.replay_log import load_run
from runner_processes import start_run, wait_for_checkpoint
from test_env_workers import RandomActions

torch.set_num_threads(1)

ENV = {"name": "spike", "options": {"length": 50}}
CHUNK, NUM_ENVS, RATIO, BURST, SEED_STEPS = 10, 2, 0.125, 10, 100  # 20 agent steps a chunk: 2.5 updates


def _cfg(steps=300, workers=0, overlap=True, eval_worker=True, eval_every=0):
    return OmegaConf.create(dict(
        algo={"name": "tdmpc2", "preset": "tiny", "num_envs": NUM_ENVS, "latent_dim": 32, "mlp_dim": 32,
              "enc_dim": 32, "num_samples": 16, "num_elites": 4, "num_pi_trajs": 2, "iterations": 1,
              "batch_size": 16, "seed_steps": SEED_STEPS, "pretrain_updates": BURST, "update_ratio": RATIO,
              "collect_steps": CHUNK},
        env={**ENV, "workers": workers, "overlap": overlap, "eval_worker": eval_worker},
        smooth={"kernel": "gaussian", "sigma": 2.0}, seed=0, steps=steps, eval_every=eval_every, eval_episodes=1,
        checkpoint_every=100, checkpoint_minutes=5, device="cpu", logger="csv", threads=1))


def expected_updates(agent_steps: int, overlap: bool) -> int:
    """Updates run before the first act of the chunk that starts at ``agent_steps``, by hand: the
    ratio counts a chunk once it is stored and the learning has started (>= SEED_STEPS steps);
    the first counted chunk gives the burst (run at once), each later one ``RATIO`` updates per
    agent step, fractions carried; with overlap a chunk's updates run during the next chunk."""
    per_chunk = CHUNK * NUM_ENVS
    chunks = agent_steps // per_chunk  # stored before this one
    first = SEED_STEPS // per_chunk  # the chunk whose end starts the learning (1-based)
    if chunks < first:
        return 0
    ratio_chunks = chunks - first  # chunks counted by the ratio after the burst's
    if overlap:  # the last stored chunk's updates are still to run (the burst ran at once)
        ratio_chunks = max(ratio_chunks - 1, 0)
    return BURST + math.floor(RATIO * ratio_chunks * per_chunk)


class Recording:
    """The real agent, recording the loop's clock at each exploring ``act`` (agent steps, updates)
    and calling ``on_update(n)`` after its ``n``-th update."""

    def __init__(self, agent, on_update=None):
        self._agent, self._on_update = agent, on_update
        self.acts: list[tuple[int, int]] = []
        self.eval_acts: list[tuple[int, int]] = []
        self.clock, self.updates = None, 0

    def __getattr__(self, name):
        return getattr(self._agent, name)

    def bind_clock(self, clock):
        self.clock = clock
        if getattr(self._agent, "bind_clock", None) is not None:
            self._agent.bind_clock(clock)

    def act(self, obs, state, explore):
        (self.acts if explore else self.eval_acts).append((self.clock.agent_steps, self.clock.updates))
        return self._agent.act(obs, state, explore)

    def update(self, batch):
        out = self._agent.update(batch)
        self.updates += 1
        if self._on_update is not None:
            self._on_update(self.updates)
        return out


def _train(cfg, run_dir, on_update=None):
    made = []

    def build(run, env, device):
        made.append(Recording(registry.build_agent("tdmpc2", run, env, device), on_update))
        return made[0]

    try:
        final = train(cfg, run_dir, build)
    finally:
        interrupt.clear()
    return final, made[0]


def _stored(cfg, run_dir):
    agent = registry.build_agent("tdmpc2", cfg, make_env(ENV["name"], ENV["options"], 0), "cpu")
    rb, _ = make_replay(agent.spec, checkpoint.load(run_dir)["capacity"], RewardSmoother(**cfg.smooth), NUM_ENVS)
    state, _ = load_run(run_dir, rb)
    return rb[: len(rb)], state


def _boundaries(acts):
    """(agent steps, updates) at the first act of each chunk."""
    return [(s, u) for s, u in acts if s % (CHUNK * NUM_ENVS) == 0]


# ---------------------------------------------------------------------------- the setting
def test_overlap_and_eval_worker_settings_are_checked():
    env = RunConfig.from_config({"env": {"name": "spike"}}).env
    assert env.overlap is False and env.eval_worker is True
    assert RunConfig.from_config({"env": {"name": "spike", "overlap": True}}).env.overlap is True
    for key in ("overlap", "eval_worker"):
        for bad in (1, "yes", "true", 0.0):
            with pytest.raises(ValueError, match=rf"env\.{key}: expected true or false"):
                RunConfig.from_config({"env": {"name": "spike", key: bad}})
    with pytest.raises(ValueError, match=r"env: unknown keys \['overlapp'\]; allowed: .*overlap, eval_worker"):
        RunConfig.from_config({"env": {"name": "spike", "overlapp": True}})


# ---------------------------------------------------------------------------- the ratio, exactly
@pytest.mark.parametrize("overlap", [False, True])
def test_updates_per_stored_step_match_the_ratio_at_every_chunk_boundary(tmp_path, overlap):
    """At the first act of each chunk, the updates run so far are the ratio's for the chunks
    stored before it (with overlap: before the one before it); within a chunk they only grow
    (with overlap: one by one, while its steps are made); the run ends with the same count."""
    final, agent = _train(_cfg(overlap=overlap), tmp_path / "run")
    got = _boundaries(agent.acts)
    assert [s for s, _ in got] == list(range(SEED_STEPS, 300, CHUNK * NUM_ENVS))
    assert got == [(s, expected_updates(s, overlap)) for s, _ in got]
    counts = [u for _, u in agent.acts]
    assert counts == sorted(counts)
    if overlap:  # updates ran inside chunks: some act sees more updates than its chunk's first act
        first = dict(got)
        assert any(u > first[s - s % (CHUNK * NUM_ENVS)] for s, u in agent.acts)
    total = BURST + math.floor(RATIO * (300 - SEED_STEPS))  # the chunks after the burst's, the last one's too
    assert final["updates"] == agent.updates == total
    assert final["agent_steps"] == 300


def test_an_evaluation_sees_the_update_count_it_sees_without_overlap(tmp_path):
    """Evaluations at 100, 200 and 300 agent steps: with overlap the updates owed are run first, so
    the agent evaluated has had the ratio's updates for every stored step (as without overlap)."""
    _, agent = _train(_cfg(eval_every=100), tmp_path / "run")
    seen = sorted(set(agent.eval_acts))
    assert [s for s, _ in seen] == [100, 200, 300]
    assert seen == [(s, BURST + math.floor(RATIO * (s - SEED_STEPS))) for s, _ in seen]


@pytest.mark.slow  # two runs with workers (forkserver start, eval worker), about 40 s on an idle 2-core CPU
def test_overlap_stores_the_same_steps_with_workers_as_in_process(tmp_path):
    """env.overlap with the envs in this process and in 2 workers (the eval env in a worker of its
    own): every stored entry, every act's update count and the evaluation are equal."""
    ref, ref_agent = _train(_cfg(workers=0, eval_every=100), tmp_path / "a")
    got, got_agent = _train(_cfg(workers=2, eval_worker=True, eval_every=100), tmp_path / "b")
    assert got_agent.acts == ref_agent.acts and got["updates"] == ref["updates"]
    a, _ = _stored(_cfg(), tmp_path / "a")
    b, _ = _stored(_cfg(), tmp_path / "b")
    assert set(a.keys(True, True)) == set(b.keys(True, True)) and len(a) == len(b)
    for key in a.keys(True, True):
        assert torch.equal(a.get(key), b.get(key)), key
    for key in ("eval/return", "eval/return_predicted", "eval/length"):
        assert got[key] == ref[key], key


# ---------------------------------------------------------------------------- stop and resume
def test_a_stop_during_overlapped_updates_resumes_with_every_step_once_and_the_same_updates(tmp_path):
    """A stop request in the middle of a chunk's overlapped updates: the checkpoint is written,
    the resumed run makes the rest; every stream's step ids once, the update count of the run
    that was not stopped."""
    run_dir = tmp_path / "run"
    stop_at = BURST + 3  # inside the chunk after the first ratio-counted chunks

    def stop(n):
        if n == stop_at:
            interrupt.request(signal.SIGINT)

    with pytest.raises(interrupt.Interrupted):
        _train(_cfg(), run_dir, on_update=stop)
    state = checkpoint.load(run_dir)
    assert 0 < state["cursor"]["left"] < CHUNK and state["counters"]["updates"] == stop_at
    final, agent = _train(_cfg(), run_dir)
    total = BURST + math.floor(RATIO * (300 - SEED_STEPS))
    assert final["updates"] == total and final["agent_steps"] == 300
    data, _ = _stored(_cfg(), run_dir)
    for sid in range(NUM_ENVS):
        ids = data.get(STEP_KEY)[data.get(STREAM_KEY) == sid]
        assert torch.equal(ids, torch.arange(len(ids)))
    # after the resume the boundaries are the ratio's again
    got = _boundaries(agent.acts)
    assert got and got == [(s, expected_updates(s, True)) for s, _ in got]


RUNNER = textwrap.dedent(
    """
    import sys
    from omegaconf import OmegaConf
    from dreamsmooth.backends import registry

    if __name__ == "__main__":  # the env workers' processes import this script again
        cfg = OmegaConf.load(sys.argv[1])
        final = registry.train_fn(cfg.algo.name)(cfg, sys.argv[2])
        print("updates", int(final["updates"]), "agent_steps", int(final["agent_steps"]))
    """
)


@pytest.mark.slow  # a run killed and resumed in a child process with 2 workers, about a minute idle
def test_overlap_with_two_workers_resumes_after_sigkill_with_every_step_once(tmp_path):
    cfg = _cfg(steps=600, workers=2)
    run_dir = tmp_path / "run"
    cmd, env, proc = start_run(tmp_path, cfg, RUNNER, stdout=True)
    try:
        killed = wait_for_checkpoint(proc, run_dir, 200, timeout=300)
        assert killed is not None, proc.stderr.read()[-3000:] if proc.poll() is not None else "no checkpoint"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    before, st_before = _stored(cfg, run_dir)
    assert st_before["step"] < 600 and st_before["schedules"]["ratio"]["owed"] > 0  # killed with updates owed
    out = subprocess.run(cmd, env=env, timeout=400, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-3000:]
    assert f"resuming {run_dir} from agent step {st_before['step']}" in out.stdout
    total = BURST + math.floor(RATIO * (600 - SEED_STEPS))
    assert f"updates {total} agent_steps 600" in out.stdout
    after, _ = _stored(cfg, run_dir)
    for sid in range(NUM_ENVS):
        ids = after.get(STEP_KEY)[after.get(STREAM_KEY) == sid]
        assert torch.equal(ids, torch.arange(len(ids)))
    assert torch.equal(after[: len(before)].get(("next", "reward_raw")), before.get(("next", "reward_raw")))


# ---------------------------------------------------------------------------- the eval env in a worker
def test_the_eval_env_in_a_worker_gives_the_episodes_of_the_in_process_one():
    """Same seed, same agent, same torch RNG: the greedy episodes of the in-process eval env and of
    the one in a worker process are equal entry by entry (two episodes: the reset after an end too)."""
    cfg = _cfg()
    run = RunConfig.from_config(cfg)
    agent = registry.build_agent("tdmpc2", run, make_env(ENV["name"], ENV["options"], 0), "cpu")
    wrap = agent.wrap_env
    local = make_eval_env(ENV["name"], ENV["options"], 10_000, 0, NUM_ENVS, wrap)
    remote = make_eval_env(ENV["name"], ENV["options"], 10_000, 2, NUM_ENVS, wrap)
    assert isinstance(remote, WorkerEnv) and not isinstance(local, WorkerEnv)
    assert remote.dreamsmooth_name == local.dreamsmooth_name == "spike"
    assert isinstance(make_eval_env(ENV["name"], ENV["options"], 10_000, 2, NUM_ENVS, wrap, rendered=True),
                      type(local))  # a render_rgb() video: drawn in this process
    try:
        episodes = {}
        for name, env in (("local", local), ("remote", remote)):
            torch.manual_seed(5)
            episodes[name] = [run_episode(env, agent, agent.spec.obs_keys, 100) for _ in range(2)]
        assert len(remote.worker_processes()) == 1
        for a, b in zip(episodes["local"], episodes["remote"]):
            assert set(a.keys(True, True)) == set(b.keys(True, True)) and len(a) == len(b)
            for key in a.keys(True, True):
                assert torch.equal(a.get(key), b.get(key)), key
    finally:
        local.close()
        remote.close()


# ---------------------------------------------------------------------------- work while the envs step
def test_work_while_the_envs_step_changes_no_entry_its_error_comes_after_the_step_and_a_dead_worker_fails():
    """Work run while the envs step (the stepper's ``between``, ``step(meanwhile=...)``) changes no
    stored entry, in-process or in workers; an error it raises comes after the step was received
    (the next steps are those of a pool without the error); a worker killed during it ends the run
    (at that step, or the next where its answer was sent first) with the error naming the env and
    the worker."""
    from dreamsmooth.backends.common.actions import unit_action_env
    from dreamsmooth.backends.common.collect import EnvStepper
    from dreamsmooth.backends.common.env_pool import EnvWorkerError, make_pool

    calls = []

    def collect(workers, between):
        torch.manual_seed(3)
        pool = make_pool("spike", {"length": 12, "terminate": "target"}, 7, 2, workers,
                         lambda e: unit_action_env(e, True))
        stepper = EnvStepper(pool, RandomActions(), ["observation"], RewardSmoother(kernel="gaussian", sigma=2.0))
        out = [stepper.collect(15, random_policy=True, between=between)[0] for _ in range(2)]
        return pool, [torch.cat([c[i] for c in out]) for i in range(2)]

    def steps(pool, fail_at=None):  # 3 steps with fixed actions; the step fail_at's work raises
        tds, got = pool.reset([0, 1]), []
        for t in range(3):
            for i, td in enumerate(tds):
                td.set("action", torch.full_like(pool.rand_action(i, td), 0.25 * (t + i) - 0.5))

            def work(t=t):
                if t == fail_at:
                    raise ValueError("work failed")
            try:
                tds = pool.step(tds, meanwhile=work)
            except ValueError:
                assert t == fail_at
                tds = [td for td in tds]  # received: each td has its "next"
            got.append(torch.stack([td.get(("next", "observation")) for td in tds]))
            tds = [td.get("next").clone() for td in tds]
        return torch.stack(got)

    ref_pool, ref = collect(0, None)
    ref_steps = steps(ref_pool)
    ref_pool.close()
    for workers in (0, 2):
        pool, got = collect(workers, lambda left: calls.append((workers, left)) or torch.ones(64, 64) @ torch.ones(64, 64))
        for a, b in zip(ref, got):
            for key in a.keys(True, True):
                assert torch.equal(a.get(key), b.get(key)), (workers, key)
        assert torch.equal(steps(pool, fail_at=1), ref_steps), workers
        if workers:
            import os

            tds = pool.reset([0, 1])
            for i, td in enumerate(tds):
                td.set("action", pool.rand_action(i, td))
            pid = pool.worker_processes()[1].pid
            with pytest.raises(EnvWorkerError, match=r"env worker 1 \(pid \d+\) of 'spike' stopped"):
                pool.step(tds, meanwhile=lambda: os.kill(pid, signal.SIGKILL))
                pool.step(tds)  # where the worker had sent its answer before it was killed
        pool.close()
    # between(steps left) at every lockstep step: 15, 14, ..., 1 per collect call
    assert [left for w, left in calls if w == 0] == list(range(15, 0, -1)) * 2
    assert [left for w, left in calls if w == 2] == list(range(15, 0, -1)) * 2
