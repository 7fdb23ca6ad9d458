"""Every registered backend on the one training loop (dreamsmooth.backends.common.loop).

Parametrised over :func:`dreamsmooth.backends.registry.names` and each backend's ``ACTIONS`` /
``OBSERVATIONS``: registering a backend runs all of these for it. The env is the registry's
``spike`` task (a sparse reward at each target hit; ``spike-pixel`` for images).
"""

from __future__ import annotations

import csv
import signal
import subprocess
import sys
import textwrap
import time
import warnings

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from dreamsmooth import RewardSmoother
from dreamsmooth.backends import registry
from dreamsmooth.backends.common import checkpoint, metrics
from dreamsmooth.backends.common.loop import make_env
from dreamsmooth.backends.common.replay import (EPISODE_KEY, RESET_KEY, STEP_KEY, STREAM_KEY, TRAJ_KEY, make_replay,
                                                stored_steps, transitions)
from dreamsmooth.backends.common.replay_log import load_run
from dreamsmooth.backends.common.schedules import Every, Ratio

from smoothing_reference import kernel_taps, return_preserving
from runner_processes import start_run, wait_for_checkpoint

torch.set_num_threads(1)

#: test-sized settings per backend (a backend without an entry runs its tiny preset)
SMALL = {
    "dreamer": dict(batch_size=4, batch_length=16, prefill=100, collect_chunk=25, train_ratio=3.2),
    "tdmpc": dict(latent_dim=32, mlp_dim=32, enc_dim=32, num_channels=8, num_samples=16, num_elites=4,
                  num_pi_trajs=2, iterations=1, batch_size=16, seed_steps=100, pretrain_updates=10,
                  update_ratio=0.1, collect_steps=10),
    "tdmpc2": dict(latent_dim=32, mlp_dim=32, enc_dim=32, num_channels=8, num_samples=16, num_elites=4,
                  num_pi_trajs=2, iterations=1, batch_size=16, seed_steps=100, pretrain_updates=10,
                  update_ratio=0.1, collect_steps=10),
    "mbpo": dict(ensemble_size=3, num_elites=2, model_hidden=16, max_model_epochs=3, model_batch_size=32,
                 max_holdout=200, model_train_every=50, rollout_batch_size=16, sac_hidden=16, batch_size=16,
                 update_ratio=0.5, learning_starts=100, collect_steps=10),
}
#: what a backend needs with several envs: TD-MPC's prioritized replay is single-env (torchrl's
#: PrioritizedSliceSampler cannot sample interleaved streams), so its multi-env runs sample uniformly
MULTI_ENV = {"tdmpc": dict(per=False)}
GAUSS = {"kernel": "gaussian", "sigma": 2.0}


def make_cfg(algo, steps=200, smooth=None, env="spike", env_options=None, algo_overrides=None, **top):
    algo_overrides = dict(algo_overrides or {})
    if int(algo_overrides.get("num_envs", 1)) > 1:
        algo_overrides = {**MULTI_ENV.get(algo, {}), **algo_overrides}
    cfg = dict(algo={"name": algo, "preset": "tiny", **SMALL.get(algo, {}), **algo_overrides},
               env=dict(name=env, options={"length": 50, **(env_options or {})}),
               smooth=smooth or {"kernel": "none"}, seed=0, steps=steps, eval_every=100, eval_episodes=1,
               checkpoint_every=100, device="cpu", logger="csv", threads=1)
    cfg.update(top)
    return OmegaConf.create(cfg)


def rows_of(run_dir):
    with open(run_dir / "metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


def stored(cfg, run_dir):
    """The run's checkpointed replay (through the backend's own spec) and checkpoint state."""
    env = make_env(cfg.env.name, cfg.env.options, 0)
    agent = registry.build_agent(cfg.algo.name, cfg, env, "cpu")
    capacity = checkpoint.load(run_dir)["capacity"]
    rb, transform = make_replay(agent.spec, capacity, RewardSmoother(**cfg.smooth), agent.spec.num_envs)
    state, _ = load_run(run_dir, rb)
    transform.load_state_dict(state["transform"])
    return rb[: len(rb)], transform, state


def check_episodes_smoothed(data, smooth):
    """Every finished episode in storage holds exactly the smoothed rewards (hand-written reference)
    and its raw ones, its steps consecutive after its reset entry, ``is_init`` on its first step;
    returns the number of finished episodes checked."""
    resets = data[data.get(RESET_KEY).reshape(-1)]
    assert bool((resets.get(("next", "reward_raw")) == 0).all()) and bool(resets.get(("next", "done")).all())
    assert len(resets) == 0 or float(resets.get(("next", "reward")).abs().max()) < 1e-6
    reset_step = dict(zip(resets.get(EPISODE_KEY).tolist(), resets.get(STEP_KEY).tolist()))
    data = stored_steps(data)
    kind = smooth["kernel"]
    taps = kernel_taps(kind, **{k: v for k, v in smooth.items() if k != "kernel"})
    traj = data.get(TRAJ_KEY).reshape(-1)
    done = data.get(("next", "done")).reshape(-1)
    r = data.get(("next", "reward")).reshape(-1).double().numpy()
    raw = data.get(("next", "reward_raw")).reshape(-1).double().numpy()
    steps = data.get(STEP_KEY).reshape(-1)
    checked = 0
    for tid in traj.unique().tolist():
        idx = (traj == tid).nonzero().reshape(-1)
        idx = idx[steps[idx].argsort()]
        assert torch.all(steps[idx].diff() == 1), "an episode's steps are not consecutive"
        first = data.get("is_init").reshape(-1)[idx]
        assert bool(first[0]) and not bool(first[1:].any())
        assert reset_step.get(tid, int(steps[idx[0]]) - 1) == int(steps[idx[0]]) - 1  # its reset entry just before
        if not bool(done[idx[-1]]):
            continue  # the open episode (its tail is still pending in the transform)
        np.testing.assert_allclose(r[idx.numpy()], return_preserving(raw[idx.numpy()], taps, 1.0), atol=1e-5)
        checked += 1
    return checked


def cases():
    out = []
    for name in registry.names():
        mod = registry.module(name)
        for obs in mod.OBSERVATIONS:
            for actions in mod.ACTIONS:
                for smooth in (None, GAUSS):
                    kern = "gaussian" if smooth else "none"
                    out.append(pytest.param(name, obs, actions, smooth, id=f"{name}-{obs}-{actions}-{kern}"))
    return out


@pytest.mark.parametrize("algo,obs,actions,smooth", cases())
def test_train_loop(tmp_path, algo, obs, actions, smooth):
    env = "spike-pixel" if obs == "pixels" else "spike"
    cfg = make_cfg(algo, steps=200, smooth=smooth, env=env, env_options={"actions": actions})
    out = registry.train_fn(algo)(cfg, tmp_path)
    assert out[metrics.AGENT_STEPS] == 200 and out[metrics.ENV_STEPS] == 200  # spike: action repeat 1
    assert out[metrics.UPDATES] >= 1 and np.isfinite(out[metrics.EVAL_RETURN])
    rows = rows_of(tmp_path)
    columns = set(rows[0])
    assert set(metrics.REQUIRED) <= columns, set(metrics.REQUIRED) - columns
    assert sum(1 for r in rows if r.get(metrics.TRAIN_RETURN)) == 4  # 200 steps / 50-step episodes
    assert metrics.EVAL_EVENTS_PREFIX + "all" in columns  # the Fig. 6 diagnostics (rates where events occurred)
    assert any(k.startswith(metrics.TRAIN_PREFIX) and k not in (metrics.TRAIN_RETURN, metrics.TRAIN_LENGTH,
               metrics.TRAIN_RETURN_SMOOTHED) for k in columns)  # the agent's update metrics
    for name in metrics.SHARED_UPDATE_METRICS:  # train/reward_loss ...: one name in every backend
        logged = [float(r[metrics.TRAIN_PREFIX + name]) for r in rows if r.get(metrics.TRAIN_PREFIX + name)]
        assert logged and np.isfinite(logged).all(), (name, logged)
    evals = [r for r in rows if r.get(metrics.EVAL_RETURN)]
    assert [int(r["step"]) for r in evals] == [100, 200]
    # reward diagnostics of each evaluation episode: one value per step
    curves = sorted((tmp_path / "curves").glob("*.npz"))
    assert len(curves) == 2
    c = np.load(curves[-1])
    assert c["raw"].shape == c["smoothed"].shape == c["predicted"].shape == c["source"].shape == (50,)
    assert np.isfinite(c["predicted"]).all()
    np.testing.assert_allclose(c["smoothed"], RewardSmoother(**(smooth or {"kernel": "none"}))(c["raw"]), atol=1e-5)
    np.testing.assert_array_equal(c["source"] > 0, c["raw"] > 0)  # spike: source 1 = the hit
    # the replay: every step once, the smoothed rewards of every finished episode, raw ones kept
    data, transform, state = stored(cfg, tmp_path)
    assert len(stored_steps(data)) + transform.pending_steps == 200
    assert check_episodes_smoothed(data, smooth or {"kernel": "none"}) >= 3
    assert int(data.get(RESET_KEY).sum()) == 4  # one reset entry per episode
    assert obs not in data.keys()  # each observation once: no root observations in storage
    assert state["smoother"]["name"] == (smooth or {"kernel": "none"})["kernel"]


RUNNER = textwrap.dedent(
    """
    import sys
    from omegaconf import OmegaConf
    from dreamsmooth.backends import registry
    if __name__ == "__main__":  # env.workers: the workers' processes import this script again
        cfg = OmegaConf.load(sys.argv[1])
        try:
            registry.train_fn(cfg.algo.name)(cfg, sys.argv[2])
        except KeyboardInterrupt as e:
            print("interrupted:", e, file=sys.stderr)
            sys.exit(130)
    """
)


def _start(tmp_path, cfg):
    return start_run(tmp_path, cfg, RUNNER)


def _wait_for_checkpoint(proc, run_dir, at_least, timeout=240):
    return wait_for_checkpoint(proc, run_dir, at_least, timeout)


def _kill_after_checkpoint(proc, run_dir, at_least):
    """SIGKILL the run ``proc`` once ``run_dir`` holds a checkpoint of step >= ``at_least``; returns
    that step."""
    try:
        killed = _wait_for_checkpoint(proc, run_dir, at_least)
        assert killed is not None, "the run did not reach its checkpoint in time"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    return killed


@pytest.mark.parametrize("algo", registry.names())
@pytest.mark.parametrize("num_envs,workers", [(1, 0), (2, 0), pytest.param(2, 2, marks=pytest.mark.slow)])
def test_resume_after_sigkill(tmp_path, algo, num_envs, workers):
    """SIGKILL after a checkpoint, start again: it resumes from that checkpoint; stored steps kept,
    each stream's step ids once, none lost; metric rows after the checkpoint dropped. ``workers``:
    env.workers, the envs in worker processes (env_pool.py)."""
    cfg = make_cfg(algo, steps=600, smooth=GAUSS, algo_overrides={"num_envs": num_envs}, eval_every=300)
    cfg.env.workers = workers
    cmd, env, proc = _start(tmp_path, cfg)
    run_dir = tmp_path / "run"
    _kill_after_checkpoint(proc, run_dir, 200)
    before, tr_before, st_before = stored(cfg, run_dir)
    assert st_before["step"] < 600 and len(stored_steps(before)) + tr_before.pending_steps == st_before["step"]
    out = subprocess.run(cmd, env=env, timeout=400, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-3000:]
    assert f"resuming {run_dir} from agent step {st_before['step']}" in out.stdout
    after, tr_after, st_after = stored(cfg, run_dir)
    assert st_after["step"] == 600 and len(stored_steps(after)) + tr_after.pending_steps == 600
    for sid in range(num_envs):
        ids = after.get(STEP_KEY)[after.get(STREAM_KEY) == sid]
        assert ids.numel() > 0 and ids.unique().numel() == ids.numel()
    assert torch.equal(after[: len(before)].get(("next", "reward_raw")), before.get(("next", "reward_raw")))
    assert check_episodes_smoothed(after, GAUSS) >= 5
    # the envs were reseeded on resume: no episode starts as an earlier one did (a fresh env with
    # the run's seed would replay episode 0's reset)
    starts = after.get(("next", "observation"))[after.get(RESET_KEY).reshape(-1)]
    assert len(starts) >= 6 and torch.unique(starts, dim=0).shape[0] == len(starts)
    upd = [float(r[metrics.UPDATES]) for r in rows_of(run_dir) if r.get(metrics.UPDATES)]
    assert upd == sorted(upd)


@pytest.mark.parametrize("algo", registry.names())
def test_sigint_checkpoints_then_the_run_resumes(tmp_path, algo):
    """Ctrl-C (SIGINT): the loop writes a checkpoint at the next step and stops with one message;
    the same command then finishes the run from there."""
    cfg = make_cfg(algo, steps=100_000, checkpoint_every=100, eval_every=0)
    cmd, env, proc = _start(tmp_path, cfg)
    run_dir = tmp_path / "run"
    try:
        assert _wait_for_checkpoint(proc, run_dir, 100) is not None
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-3000:]
    assert "SIGINT: stopped at agent step" in err and "Traceback" not in err
    step = checkpoint.saved_step(run_dir)
    chunk = SMALL.get(algo, {}).get("collect_chunk", SMALL.get(algo, {}).get("collect_steps", 1))
    cursor = checkpoint.load(run_dir)["cursor"]  # a stop inside a chunk: the rest of it is collected on resume
    assert step is not None and (step + cursor["left"]) % chunk == 0 and cursor["size"] in (0, chunk)
    cfg.steps = step + 50
    OmegaConf.save(cfg, tmp_path / "cfg.yaml")
    out = subprocess.run(cmd, env=env, timeout=300, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-3000:]
    assert checkpoint.saved_step(run_dir) == step + 50


@pytest.mark.parametrize("algo", registry.names())
def test_resume_with_another_smoothing_is_refused(tmp_path, algo):
    registry.train_fn(algo)(make_cfg(algo, steps=100, smooth=GAUSS), tmp_path)
    with pytest.raises(ValueError, match="mix two smoothings"):
        registry.train_fn(algo)(make_cfg(algo, steps=150, smooth={"kernel": "ema", "alpha": 0.33}), tmp_path)


@pytest.mark.parametrize("algo", registry.names())
def test_device_setting_reaches_every_module_and_batch(tmp_path, algo, monkeypatch):
    """On the CPU: the agent is built on the resolved device, every parameter and buffer of it is
    there, and every batch the loop hands to ``update`` and every observation to ``act`` is too."""
    seen = []
    build = registry.module(algo).build_agent

    def spy_build(cfg, env, device):
        agent = build(cfg, env, device)
        for name in ("update", "act", "predict_rewards"):
            original = getattr(agent, name)

            def wrapped(data, *a, _original=original, _name=name, **k):
                seen.append((_name, {t.device for t in data.values(True, True) if isinstance(t, torch.Tensor)}))
                return _original(data, *a, **k)

            setattr(agent, name, wrapped)
        seen.append(("agent", agent.device))
        spy_build.agent = agent
        return agent

    from dreamsmooth.backends.common import loop

    loop.train(make_cfg(algo, steps=150, device="auto"), tmp_path, spy_build)
    agent = spy_build.agent
    assert agent.device == torch.device("cuda" if torch.cuda.is_available() else "cpu")
    modules = [m for m in vars(agent).values() if isinstance(m, torch.nn.Module)]
    modules += [m for v in vars(agent).values() if hasattr(v, "modules") and callable(getattr(v, "modules"))
                and isinstance(v.modules(), dict) for m in v.modules().values()]
    assert modules
    for m in modules:
        for t in [*m.parameters(), *m.buffers()]:
            assert t.device.type == agent.device.type
    kinds = {name for name, _ in seen}
    assert {"update", "act", "predict_rewards"} <= kinds
    for name, devices in seen:
        if name != "agent":
            assert {d.type for d in devices} == {agent.device.type}, (name, devices)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
@pytest.mark.parametrize("algo", registry.names())
def test_cuda_run(tmp_path, algo):
    out = registry.train_fn(algo)(make_cfg(algo, steps=150, device="cuda", smooth=GAUSS), tmp_path)
    assert out[metrics.UPDATES] >= 1 and np.isfinite(out[metrics.EVAL_RETURN])


@pytest.mark.skipif(torch.cuda.is_available(), reason="CUDA is available here")
@pytest.mark.parametrize("algo", registry.names())
def test_cuda_without_cuda_fails_at_once(tmp_path, algo):
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=r"device: 'cuda' requested but CUDA is not available"):
        registry.train_fn(algo)(make_cfg(algo, device="cuda"), tmp_path)
    assert time.perf_counter() - t0 < 5 and not (tmp_path / "metrics.csv").exists()


@pytest.mark.parametrize("algo", registry.names())
def test_shared_algo_keys_are_accepted_and_a_budget_without_updates_warns(tmp_path, algo):
    cfg = make_cfg(algo, steps=20, eval_every=0,
                   algo_overrides={"label": "X", "smoothed_label": "{label}+{kernel}", "entry": "x:y",
                                   "observations": ["observation"]})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = registry.train_fn(algo)(cfg, tmp_path)
    assert out[metrics.UPDATES] == 0
    assert any("without a single update" in str(w.message) for w in caught)


def test_every_and_ratio_schedules_hand_computed():
    e = Every(100)
    assert [e(s) for s in (0, 99, 100, 150, 350, 399, 400)] == [False, False, True, False, True, False, True]
    assert not any(Every(0)(s) for s in (0, 1, 10**6))
    resumed = Every(100)
    resumed.load_state_dict(e.state_dict())
    assert [resumed(s) for s in (450, 500)] == [False, True]
    r = Ratio(0.25)
    assert [r(8), r(3), r(3), r(2)] == [2, 0, 1, 1]  # 2.0; 0.75; 1.5 -> 1 (0.5 left); 0.5 + 0.5 -> 1
    r2 = Ratio(0.25, burst=7)
    assert [r2(8), r2(8)] == [7, 2]  # the burst replaces the first call's 2
    r3 = Ratio(0.25)
    r3.load_state_dict({"debt": 0.75, "started": True})
    assert r3(1) == 1
    with pytest.raises(ValueError, match="ratio"):
        Ratio(-1)


@pytest.mark.parametrize("algo", registry.names())
def test_several_envs_then_a_longer_budget_extends_the_run(tmp_path, algo):
    """num_envs=3 with terminations: every env is its own stream, smoothed per episode, sampled
    windows never mix streams or skip steps (and stay inside one episode where the agent says so);
    raising ``steps`` resumes into a larger buffer with the stored steps in their slots; a run
    with a different num_envs is refused; a finished run started again does nothing."""
    cfg = make_cfg(algo, steps=150, smooth=GAUSS, env_options={"length": 40, "terminate": "wall"},
                   algo_overrides={"num_envs": 3}, eval_every=0)
    out = registry.train_fn(algo)(cfg, tmp_path)
    assert out[metrics.AGENT_STEPS] == 150 and out[metrics.UPDATES] >= 1
    old, _, _ = stored(cfg, tmp_path)
    cfg.steps = 300
    out = registry.train_fn(algo)(cfg, tmp_path)
    assert out[metrics.AGENT_STEPS] == 300
    again = registry.train_fn(algo)(cfg, tmp_path)
    assert again[metrics.UPDATES] == out[metrics.UPDATES]
    assert again[metrics.EVAL_RETURN] == out[metrics.EVAL_RETURN]  # the saved evaluation, not a new one
    with open(tmp_path / "metrics.csv") as f:
        eval_steps = [int(float(r["step"])) for r in csv.DictReader(f) if r.get(metrics.EVAL_RETURN)]
    assert eval_steps == [150, 300]  # one evaluation at each end of a budget
    data, transform, state = stored(cfg, tmp_path)
    assert state["capacity"] >= 300 and len(stored_steps(data)) + transform.pending_steps == 300
    torch.testing.assert_close(data[: len(old)].get(("next", "reward")), old.get(("next", "reward")))
    for i in range(3):
        steps = data.get(STEP_KEY)[data.get(STREAM_KEY) == i].sort().values
        assert torch.equal(steps, torch.arange(len(steps))) and len(steps) >= 90
    assert check_episodes_smoothed(data, GAUSS) >= 3
    # the windows the agent is trained on
    env = make_env(cfg.env.name, cfg.env.options, 0)
    spec = registry.build_agent(algo, cfg, env, "cpu").spec
    rb, tr = make_replay(spec, state["capacity"], RewardSmoother(**cfg.smooth), spec.num_envs)
    load_run(tmp_path, rb)
    for _ in range(10):
        w = transitions(rb.sample(), spec.obs_keys)
        assert w.shape == (spec.batch_size, spec.length)
        sid, step, episode = w.get(STREAM_KEY), w.get(STEP_KEY), w.get(EPISODE_KEY)
        assert bool((sid == sid[:, :1]).all()) and bool((step.diff(dim=1) == 1).all())
        same = episode[:, 1:] == episode[:, :-1]  # root obs of step t+1 = next obs of step t in an episode
        torch.testing.assert_close(w.get("observation")[:, 1:][same], w.get(("next", "observation"))[:, :-1][same])
        if not spec.across_episodes:
            assert bool(same.all()) and not bool(w.get(RESET_KEY).any())  # length real transitions
    cfg.algo.num_envs, cfg.steps = 2, 400
    with pytest.raises(ValueError, match="num_envs"):
        registry.train_fn(algo)(cfg, tmp_path)


def test_prioritized_replay_priorities_survive_a_resume(tmp_path, monkeypatch):
    """TD-MPC's PER: the checkpoint holds the priorities the updates wrote, and a resumed run samples
    from them, not from the max priority that refilling the storage gives every slot."""
    from dreamsmooth.backends.common import loop

    build = lambda cfg, env, device: registry.build_agent("tdmpc", cfg, env, device)  # noqa: E731
    loop.train(make_cfg("tdmpc", steps=300, checkpoint_every=300), tmp_path, build)
    saved = checkpoint.load(tmp_path)["sampler"]
    assert saved is not None
    n = 300  # stored slots (reset entries included) are more; the first 300 are written by then
    leaves = np.array([saved["_sum_tree"][i] for i in range(n)])
    assert len(np.unique(leaves.round(9))) > 10, "the updates wrote no priorities"

    restored = {}
    original = loop.load_sampler_state

    def spy(rb, state):
        restored["before"] = np.array([rb.sampler._sum_tree[i] for i in range(n)])
        original(rb, state)
        restored["after"] = np.array([rb.sampler._sum_tree[i] for i in range(n)])
        restored["min"] = np.array([rb.sampler._min_tree[i] for i in range(n)])

    monkeypatch.setattr(loop, "load_sampler_state", spy)
    loop.train(make_cfg("tdmpc", steps=320, checkpoint_every=300), tmp_path, build)
    assert len(np.unique(restored["before"])) == 1  # the refill alone: one (max) priority everywhere
    np.testing.assert_array_equal(restored["after"], leaves)
    np.testing.assert_array_equal(restored["min"], np.array([saved["_min_tree"][i] for i in range(n)]))


def test_a_prioritized_checkpoint_refuses_a_uniform_replay():
    from dreamsmooth.backends.common.agent import TrainSpec
    from dreamsmooth.backends.common.replay import load_sampler_state, sampler_state

    spec = TrainSpec(capacity=100, batch_size=2, length=3, across_episodes=True, obs_keys=("observation",),
                     learning_starts=0, update_ratio=1.0)
    rb, _ = make_replay(spec, 100, RewardSmoother("none"))
    assert sampler_state(rb) is None
    load_sampler_state(rb, None)  # nothing saved: nothing to do
    with pytest.raises(ValueError, match="not prioritized"):
        load_sampler_state(rb, {"_sum_tree": None})


# ---------------------------------------------------------------- the agent contract
from dreamsmooth.backends.common import agent as agent_protocol  # noqa: E402
from dreamsmooth.backends.common import loop as common_loop  # noqa: E402


def _incomplete_agent(real, missing: str):
    """An agent with every required method of ``real`` but ``missing``."""
    ns = type("IncompleteAgent", (), {})()
    ns.spec, ns.device = real.spec, real.device
    for m in agent_protocol.REQUIRED_METHODS:
        if m != missing:
            setattr(ns, m, getattr(real, m))
    return ns


@pytest.mark.parametrize("missing", agent_protocol.REQUIRED_METHODS)
def test_an_incomplete_agent_fails_at_build_naming_the_method_and_the_backend(tmp_path, monkeypatch, missing):
    cfg = make_cfg("mbpo", steps=100)
    real = registry.build_agent("mbpo", cfg, make_env("spike", {"length": 50}, 0), "cpu")
    incomplete = _incomplete_agent(real, missing)
    with pytest.raises(TypeError, match=rf"backend 'mbpo': its agent IncompleteAgent lacks the required method\(s\) {missing} "):
        common_loop.train(cfg, tmp_path / "run", lambda cfg, env, device: incomplete)
    assert not (tmp_path / "run" / "metrics.csv").exists() and checkpoint.saved_step(tmp_path / "run") is None
    # the registry checks what a backend's build_agent returns too
    monkeypatch.setattr(registry.module("mbpo"), "build_agent", lambda cfg, env, device: incomplete)
    with pytest.raises(TypeError, match=rf"backend 'mbpo'.* lacks the required method\(s\) {missing} "):
        registry.build_agent("mbpo", cfg, make_env("spike", {"length": 50}, 0), "cpu")


def test_the_contract_checks_attributes_hooks_and_prioritized_replay():
    cfg = make_cfg("tdmpc")
    real = registry.build_agent("tdmpc", cfg, make_env("spike", {"length": 50}, 0), "cpu")
    assert real.spec.prioritized is not None
    ok = _incomplete_agent(real, missing="")
    ok.priorities = real.priorities
    agent_protocol.check_agent(ok, "tdmpc")
    no_priorities = _incomplete_agent(real, missing="")
    with pytest.raises(TypeError, match="backend 'tdmpc'.*lacks the method priorities"):
        agent_protocol.check_agent(no_priorities, "tdmpc")
    ok.observe = "not a method"
    with pytest.raises(TypeError, match="hook 'observe' that is not callable"):
        agent_protocol.check_agent(ok, "tdmpc")
    bad_spec = _incomplete_agent(real, missing="")
    bad_spec.spec = {"batch_size": 4}
    with pytest.raises(TypeError, match="'spec' attribute that is a TrainSpec, got dict"):
        agent_protocol.check_agent(bad_spec, "tdmpc")


@pytest.mark.parametrize("algo", registry.names())
def test_every_backends_agent_meets_the_contract(algo):
    cfg = make_cfg(algo, env="spike-pixel" if "pixels" in registry.module(algo).OBSERVATIONS
                   and "observation" not in registry.module(algo).OBSERVATIONS else "spike")
    agent = registry.module(algo).build_agent(cfg, make_env(cfg.env.name, cfg.env.options, 0), "cpu")
    agent_protocol.check_agent(agent, algo)  # no TypeError
    for hook in agent_protocol.OPTIONAL_HOOKS:
        if hook != "demo_source" and hasattr(agent, hook):
            assert callable(getattr(agent, hook)), hook
    if hasattr(agent, "bind_clock"):
        clock = agent_protocol.LoopClock(agent_steps=7, updates=3)
        agent.bind_clock(clock)
        with pytest.raises(AttributeError):
            clock.agent_steps = 0  # read-only for the agent


def test_the_clock_counts_what_the_loop_did_and_is_right_after_a_resume(tmp_path):
    """Every exploring act sees the agent steps taken before it (consecutive, inside chunks too),
    every update the updates before it; a resumed run's clock continues from its checkpoint."""
    seen = {"act": [], "update": []}

    def build(cfg, env, device):
        agent = registry.build_agent("mbpo", cfg, env, device)
        base = type(agent)

        class Recording(base):
            def act(self, obs, state, explore):
                if explore:
                    seen["act"].append((self.clock.agent_steps, self.clock.env_steps))
                return super().act(obs, state, explore)

            def update(self, batch):
                seen["update"].append((self.clock.agent_steps, self.clock.updates))
                return super().update(batch)

        agent.__class__ = Recording
        return agent

    cfg = make_cfg("mbpo", steps=150, eval_every=0, checkpoint_every=150)  # learning_starts 100, chunks of 10
    out = common_loop.train(cfg, tmp_path, build)
    acts = [a for a, _ in seen["act"]]
    assert acts == list(range(100, 150)) and all(e == a for a, e in seen["act"])  # spike: action repeat 1
    updates = [u for _, u in seen["update"]]
    assert updates == list(range(len(updates))) and len(updates) == out["updates"]
    assert all(a % 10 == 0 and a >= 100 for a, _ in seen["update"])  # updates follow each chunk
    n = len(updates)
    seen["act"].clear(), seen["update"].clear()
    cfg.steps = 200
    out = common_loop.train(cfg, tmp_path, build)  # resumes from its checkpoint at 150
    assert [a for a, _ in seen["act"]] == list(range(150, 200))
    assert [u for _, u in seen["update"]] == list(range(n, int(out["updates"]))) and n > 0
    assert seen["update"][0][0] == 160


# ---------------------------------------------------------------- PER across a kill
DETERMINISTIC_SPIKE = {"length": 50, "start": [0.0, 0.5]}  # every reset the same: a resumed run collects as before


def _record_windows(monkeypatch):
    """Each update's sample: the replay's size then (it grows with every chunk), the storage index
    of each window's first entry and the windows' observations."""
    from dreamsmooth.backends.common import replay

    log = []
    original = replay.sample_windows

    def recording(rb, spec):
        window, starts = original(rb, spec)
        log.append((len(rb), starts.tolist(), window.get(("next", "observation")).clone()))
        return window, starts

    monkeypatch.setattr(replay, "sample_windows", recording)
    return log


@pytest.mark.slow
def test_prioritized_windows_after_sigkill_and_resume_equal_those_of_an_uninterrupted_run(tmp_path, monkeypatch):
    """TD-MPC's PER: a run SIGKILLed after its checkpoint and resumed samples, update for update,
    the windows a run without the kill samples (same storage slots, same steps); resumed without
    the checkpointed priorities, it does not."""
    import shutil

    cfg = make_cfg("tdmpc", steps=400, env_options=DETERMINISTIC_SPIKE, eval_every=0, checkpoint_minutes=1e6)
    cmd, env, proc = _start(tmp_path, cfg)
    run_dir = tmp_path / "run"
    _kill_after_checkpoint(proc, run_dir, 200)
    resumed_from = checkpoint.saved_step(run_dir)
    assert 200 <= resumed_from < 400
    shutil.copytree(run_dir, tmp_path / "control")
    log = _record_windows(monkeypatch)
    registry.train_fn("tdmpc")(cfg, tmp_path / "clean")  # the run without the kill
    clean = list(log)
    log.clear()
    registry.train_fn("tdmpc")(cfg, run_dir)
    resumed = list(log)
    clean = [w for w in clean if w[0] >= resumed[0][0]]  # the updates after the checkpoint
    assert len(clean) == len(resumed) >= 10
    for (s1, i1, o1), (s2, i2, o2) in zip(clean, resumed):
        assert s1 == s2 and i1 == i2
        assert torch.equal(o1, o2)
    # the control: the same resume with the priorities left out samples other windows
    log.clear()
    monkeypatch.setattr(common_loop, "load_sampler_state", lambda rb, state: None)
    registry.train_fn("tdmpc")(cfg, tmp_path / "control")
    assert len(log) == len(clean) and any(a[1] != b[1] for a, b in zip(clean, log))
