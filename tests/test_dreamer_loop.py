"""Full DreamerV3 train loops (every observation kind x action kind, with and without smoothing) and
resume after a real SIGKILL."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from dreamsmooth import RewardSmoother
from dreamsmooth.backends.common import checkpoint
from dreamsmooth.backends.common.replay_log import ReplayLog
from dreamsmooth.backends.dreamer import train
from dreamsmooth.backends.dreamer.loop import model_config
from dreamsmooth.backends.dreamer.replay import make_replay

TOY = "py:dreamsmooth.backends.dreamer.toy_env:make"
SMALL = dict(batch_size=4, batch_length=16, prefill=100, collect_chunk=25, train_ratio=3.2, threads=1)


def _cfg(env_name, options, smooth, steps, **algo):
    return OmegaConf.create(
        dict(
            algo={"name": "dreamer", "entry": "dreamsmooth.backends.dreamer:train", "preset": "tiny", **SMALL, **algo},
            env=dict(name=env_name, options=options),
            smooth=smooth,
            seed=0,
            steps=steps,
            eval_every=0,
            eval_episodes=1,
            checkpoint_every=100,
            device="cpu",
            logger="csv",
        )
    )


def _load_buffer(run_dir, cfg):
    dcfg = model_config(cfg)  # what train() resolves from the same config
    capacity = min(dcfg.replay_size, cfg.steps + dcfg.num_envs - 1)
    rb, transform = make_replay(capacity, RewardSmoother(**cfg.smooth), dcfg.batch_size, dcfg.batch_length, fragmented=dcfg.num_envs > 1)
    state = checkpoint.load(run_dir, buffers={"replay": ReplayLog(rb, run_dir / "replay_log")})
    transform.load_state_dict(state["transform"])
    return state, rb, transform


CASES = [
    ("vector", "continuous", {"kernel": "gaussian", "sigma": 3.0}),
    ("vector", "discrete", {"kernel": "none"}),
    ("pixel", "continuous", {"kernel": "none"}),
    ("pixel", "discrete", {"kernel": "uniform", "delta": 5}),
    ("dict", "continuous", {"kernel": "ema", "alpha": 0.33}),
    ("dict", "discrete", {"kernel": "gaussian", "sigma": 3.0}),
]


@pytest.mark.parametrize("obs,actions,smooth", CASES, ids=[f"{o}-{a}-{s['kernel']}" for o, a, s in CASES])
def test_train_loop_runs(tmp_path, obs, actions, smooth):
    torch.set_num_threads(1)
    cfg = _cfg(TOY, {"obs": obs, "actions": actions, "length": 50}, smooth, steps=200)
    out = train(cfg, tmp_path)
    assert out["env_steps"] == 200
    assert out["updates"] >= 4
    assert np.isfinite(out["eval/return"])
    # logs: train returns per episode, update metrics, eval
    import csv

    rows = list(csv.DictReader(open(tmp_path / "metrics.csv")))
    assert sum(1 for r in rows if r.get("train/return_raw")) == 4  # 200 steps / 50-step episodes
    assert any(r.get("wm/reward_loss") for r in rows)
    if smooth["kernel"] != "none":
        assert any(r.get("train/return_smoothed") for r in rows)
    # reward curves of the eval episode: raw, smoothed, predicted, source, one value per step
    curves = sorted((tmp_path / "curves").glob("*.npz"))
    assert curves
    data = np.load(curves[-1])
    assert data["raw"].shape == data["smoothed"].shape == data["predicted"].shape == (50,)
    assert np.isfinite(data["predicted"]).all()
    assert np.allclose(data["smoothed"], RewardSmoother(**smooth)(data["raw"]))
    # the buffer holds smoothed rewards, the raw ones kept aside; no step lost
    state, rb, transform = _load_buffer(tmp_path, cfg)
    assert len(rb) + transform.pending_steps == 200
    stoch, deter = state["carry"]  # carry_state: the last batch's final posterior, for a resume
    assert stoch.shape[0] == deter.shape[0] == SMALL["batch_size"] and not deter.requires_grad
    stored = rb[: len(rb)]
    r, raw = stored["next", "reward"].reshape(-1), stored["next", "reward_raw"].reshape(-1)
    if smooth["kernel"] == "none":
        assert torch.equal(r, raw)
    elif raw.abs().sum() > 0:
        assert not torch.allclose(r, raw)
    assert set(stored["is_init"].reshape(-1).nonzero().reshape(-1).tolist()) >= {0, 50, 100}


RUNNER = textwrap.dedent(
    """
    import sys, torch
    from omegaconf import OmegaConf
    from dreamsmooth.backends.dreamer import train
    cfg = OmegaConf.load(sys.argv[1])
    train(cfg, sys.argv[2])
    """
)


@pytest.mark.parametrize("num_envs,storage", [(1, "memory"), (2, "memmap")])
def test_resume_after_sigkill(tmp_path, num_envs, storage):
    """Kill a run with SIGKILL after its second checkpoint, start it again on the same directory:
    it resumes from the last checkpoint, stored steps are kept, none lost or duplicated (also with
    two env streams and the replay in memmap files)."""
    run_dir = tmp_path / "run"
    cfg = _cfg("Pendulum-v1", {}, {"kernel": "gaussian", "sigma": 3.0}, steps=700, num_envs=num_envs, replay_storage=storage)
    cfg_path = tmp_path / "cfg.yaml"
    OmegaConf.save(cfg, cfg_path)
    script = tmp_path / "runner.py"
    script.write_text(RUNNER)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, str(script), str(cfg_path), str(run_dir)], env=env)
    try:
        deadline = time.time() + 240
        killed_at = None
        while time.time() < deadline and proc.poll() is None:
            state = None
            if (run_dir / "checkpoint" / "state.pt").exists():
                try:
                    state = torch.load(run_dir / "checkpoint" / "state.pt", weights_only=False)
                except Exception:  # being replaced right now
                    state = None
            if state is not None and state["step"] >= 300:
                os.kill(proc.pid, signal.SIGKILL)
                killed_at = state["step"]
                break
            time.sleep(0.2)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert killed_at is not None, "the run did not reach its checkpoint in time"
    assert proc.returncode == -signal.SIGKILL
    before, rb_before, tr_before = _load_buffer(run_dir, cfg)
    step0 = before["step"]
    assert step0 < 700
    assert len(rb_before) + tr_before.pending_steps == step0
    stored_before = rb_before[: len(rb_before)]["next", "reward_raw"].clone()

    out = subprocess.run([sys.executable, str(script), str(cfg_path), str(run_dir)], env=env, timeout=300)
    assert out.returncode == 0
    after, rb_after, tr_after = _load_buffer(run_dir, cfg)
    assert after["step"] == 700 and after["counters"]["env_steps"] == 700
    assert len(rb_after) + tr_after.pending_steps == 700  # nothing lost, nothing twice
    stored = rb_after[: len(rb_after)]
    for sid in range(num_envs):  # and within each env's stream every step id once
        ids = stored["stream_step"][stored["stream_id"] == sid]
        assert ids.numel() > 0 and ids.unique().numel() == ids.numel()
    assert torch.equal(rb_after[: len(rb_before)]["next", "reward_raw"], stored_before)
    assert after["counters"]["updates"] > before["counters"]["updates"]
    import csv

    rows = list(csv.DictReader(open(run_dir / "metrics.csv")))
    upd = [float(r["updates"]) for r in rows if r.get("updates")]
    assert upd == sorted(upd)  # rows logged after the checkpoint were dropped, not repeated


def test_paper_preset_runs(tmp_path):
    """The paper preset (S size, 32 x 32 latents, 255-bin heads) through the whole loop, with a
    batch small enough for a test."""
    torch.set_num_threads(1)
    cfg = _cfg(
        TOY,
        {"obs": "vector", "actions": "discrete", "length": 30},
        {"kernel": "gaussian", "sigma": 3.0},
        steps=90,
        preset="paper",
        size="S",
        batch_size=2,
        batch_length=8,
        prefill=40,
        collect_chunk=10,
        train_ratio=1.6,
    )
    out = train(cfg, tmp_path)
    assert out["env_steps"] == 90 and out["updates"] >= 3
    state = torch.load(tmp_path / "checkpoint" / "state.pt", weights_only=False)
    assert state["dreamer_config"]["deter"] == 512 and state["dreamer_config"]["classes"] == 32
    assert state["dreamer_config"]["horizon"] == 333.0


def test_several_envs_give_one_consecutive_smoothed_stream_each(tmp_path):
    """num_envs=3: every env is its own replay stream (interleaved in storage, rebuilt by torchrl's
    fragmented SliceSampler from stream_id/stream_step), smoothed per episode as offline, windows
    never mix streams or skip steps; extending the run keeps the step ids unique."""
    torch.set_num_threads(1)
    smooth = {"kernel": "gaussian", "sigma": 2.0}
    opts = {"obs": "vector", "actions": "continuous", "length": 40}
    cfg = _cfg(TOY, opts, smooth, steps=150, num_envs=3, collect_chunk=10, prefill=60)
    out = train(cfg, tmp_path)
    assert out["env_steps"] == 150 and out["updates"] >= 3
    cfg.steps = 300  # extend: resumes from the checkpoint, refills a larger buffer from the replay log
    out = train(cfg, tmp_path)
    assert out["env_steps"] == 300
    dcfg = model_config(cfg)  # what train() resolves from the same config
    rb, transform = make_replay(302, RewardSmoother(**smooth), dcfg.batch_size, dcfg.batch_length, fragmented=True)
    state = checkpoint.load(tmp_path, buffers={"replay": ReplayLog(rb, tmp_path / "replay_log")})
    transform.load_state_dict(state["transform"])
    transform.flush(rb)
    stored = rb[: len(rb)]
    assert len(rb) == 300
    smoother = RewardSmoother(**smooth)
    for i in range(3):
        mine = stored[stored["stream_id"] == i]
        order = mine["stream_step"].argsort()
        steps = mine["stream_step"][order]
        assert torch.equal(steps, torch.arange(100))  # each env's 100 steps once, in order
        raw = mine["next", "reward_raw"].reshape(-1)[order].double().numpy()
        smoothed = mine["next", "reward"].reshape(-1)[order].double().numpy()
        first = mine["is_init"].reshape(-1)[order].numpy()
        # episodes: 40-step toy episodes, the run resumed (a new episode) at step 50 of each env
        starts = np.flatnonzero(first).tolist() + [100]
        assert starts[0] == 0 and 50 in starts
        for a, b in zip(starts[:-1], starts[1:]):
            np.testing.assert_allclose(smoothed[a:b], smoother(raw[a:b]), atol=1e-5)
    for _ in range(20):
        window = rb.sample().reshape(dcfg.batch_size, dcfg.batch_length)
        sid, step = window["stream_id"], window["stream_step"]
        assert bool((sid == sid[:, :1]).all()) and bool((step[:, 1:] - step[:, :-1] == 1).all())
    with pytest.raises(ValueError, match="num_envs"):
        cfg.algo.num_envs = 2
        cfg.steps = 400
        train(cfg, tmp_path)


def test_memmap_replay_runs_and_resumes_from_its_checkpoint(tmp_path):
    """replay_storage=memmap: the buffer lives in run_dir/replay_memmap (torchrl LazyMemmapStorage);
    a run extended from 120 to 240 steps restores it from the checkpoint, no step lost or doubled."""
    torch.set_num_threads(1)
    smooth = {"kernel": "gaussian", "sigma": 2.0}
    cfg = _cfg(TOY, {"obs": "vector", "actions": "discrete", "length": 40}, smooth, steps=120, replay_storage="memmap")
    train(cfg, tmp_path)
    assert any((tmp_path / "replay_memmap").rglob("*.memmap"))
    cfg.steps = 240
    out = train(cfg, tmp_path)
    assert out["env_steps"] == 240
    dcfg = model_config(cfg)  # what train() resolves from the same config
    rb, transform = make_replay(240, RewardSmoother(**smooth), dcfg.batch_size, dcfg.batch_length, storage="memmap", scratch_dir=tmp_path / "check")
    state = checkpoint.load(tmp_path, buffers={"replay": ReplayLog(rb, tmp_path / "replay_log")})
    transform.load_state_dict(state["transform"])
    assert len(rb) + transform.pending_steps == 240
    assert torch.equal(rb[: len(rb)]["stream_step"].sort().values, torch.arange(len(rb)))
    with pytest.raises(ValueError, match="replay_storage must be one of"):
        make_replay(10, RewardSmoother("none"), 2, 4, storage="disk")
