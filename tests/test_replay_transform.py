"""RewardSmoothing: streaming through a torchrl ReplayBuffer equals offline smoothing."""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer

from dreamsmooth import RewardSmoother, RewardSmoothing
from smoothing_reference import split_episodes

KERNELS = [("gaussian", {"sigma": 3.0}), ("uniform", {"delta": 9}), ("uniform_past", {"delta": 5}),
           ("uniform_future", {"delta": 5}), ("ema", {"alpha": 0.33}), ("none", {})]


def make_stream(B: int, T: int, p_done: float, seed: int):
    """B envs x T steps of sparse + dense rewards with random episode ends; the last
    step of every env ends an episode so that nothing is left open."""
    rng = np.random.default_rng(seed)
    r = rng.normal(size=(B, T)) * 0.1
    r[rng.random((B, T)) < 0.05] += 300.0
    done = rng.random((B, T)) < p_done
    done[:, -1] = True
    traj = np.cumsum(np.concatenate([np.zeros((B, 1), bool), done[:, :-1]], 1), 1) + 1000 * np.arange(B)[:, None]
    return r, done, traj


def chunk(r, done, traj, ids, sl, with_traj: bool) -> TensorDict:
    B, n = r[:, sl].shape
    td = TensorDict({"step_id": torch.tensor(ids[:, sl]),
                     "next": {"reward": torch.tensor(r[:, sl, None], dtype=torch.float64),
                              "done": torch.tensor(done[:, sl, None])}}, batch_size=[B, n])
    if with_traj:
        td["collector", "traj_ids"] = torch.tensor(traj[:, sl])
    return td


def offline(s: RewardSmoother, r, done):
    out = np.empty_like(r)
    for b in range(r.shape[0]):
        for a, z in split_episodes(done[b]):
            out[b, a:z] = s(r[b, a:z])
    return out


def stored_by_id(rb, extra=None):
    data = rb[:] if len(rb) else None
    parts = [d for d in (data, extra) if d is not None]
    ids = np.concatenate([p["step_id"].reshape(-1).numpy() for p in parts])
    rew = np.concatenate([p["next", "reward"].reshape(-1).numpy() for p in parts])
    raw = np.concatenate([p["next", "reward_raw"].reshape(-1).numpy() for p in parts])
    return ids, rew, raw


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(which=st.sampled_from(KERNELS), boundary=st.sampled_from(["return_preserving", "nearest"]),
       layout=st.sampled_from(["rows_ndim2", "flat_traj", "time_major_traj", "single_env", "ragged_envs"]),
       B=st.integers(1, 4), T=st.integers(1, 150), p_done=st.sampled_from([0.0, 0.02, 0.2]),
       seed=st.integers(0, 2**31 - 1), max_chunk=st.integers(1, 40))
def test_streaming_any_chunking_equals_offline_and_loses_nothing(which, boundary, layout, B, T, p_done, seed, max_chunk):
    kind, p = which
    if layout == "single_env":
        B = 1
    s = RewardSmoother(kind, boundary=boundary, gamma=0.99 if boundary == "return_preserving" else 1.0, **p)
    r, done, traj = make_stream(B, T, p_done, seed)
    ids = np.arange(B * T).reshape(B, T)
    transform = RewardSmoothing(s, layout="rows" if layout == "rows_ndim2" else "auto")  # [B, T] rows need layout="rows"
    rb = ReplayBuffer(storage=LazyTensorStorage(B * T + 10, ndim=2 if layout == "rows_ndim2" else 1), transform=transform)
    rng = np.random.default_rng(seed + 1)
    if layout == "ragged_envs":  # each chunk: a random subset of envs, each with its own number of steps
        cursor = np.zeros(B, dtype=int)
        while (cursor < T).any():
            parts = []
            for b in np.flatnonzero((rng.random(B) < 0.6) & (cursor < T)):
                n = int(rng.integers(1, max_chunk + 1))
                td = chunk(r[b : b + 1], done[b : b + 1], traj[b : b + 1], ids[b : b + 1], slice(cursor[b], cursor[b] + n), True)
                parts.append(td[0])
                cursor[b] += n
            if parts:
                rb.extend(torch.cat(parts, 0))
            assert transform.pending_steps <= s.future_radius * B
        t0 = T
    else:
        t0 = 0
    while t0 < T:
        n = int(rng.integers(1, max_chunk + 1))
        td = chunk(r, done, traj, ids, slice(t0, t0 + n), with_traj=layout in ("flat_traj", "time_major_traj"))
        t0 += n
        if layout == "flat_traj":
            td = td.reshape(-1)
        elif layout == "time_major_traj":
            td = td.transpose(0, 1).reshape(-1)
        elif layout == "single_env":
            td = td[0]
        rb.extend(td)
        # bounded delay: at most future_radius pending steps per env, plus as many held back
        assert transform.pending_steps <= 2 * s.future_radius * B
    assert transform.pending_steps == 0  # every episode ended
    assert transform.flush(rb) is None
    got_ids, got, raw = stored_by_id(rb)
    assert np.array_equal(np.sort(got_ids), np.arange(B * T)), "a step was lost or duplicated"
    ref = offline(s, r, done).reshape(-1)
    np.testing.assert_allclose(got, ref[got_ids], rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(raw, r.reshape(-1)[got_ids])


@pytest.mark.parametrize("kind, p", [("ema", {"alpha": 0.33}), ("uniform_past", {"delta": 9})])
def test_past_looking_kernels_have_no_delay(kind, p):
    r, done, traj = make_stream(2, 50, 0.0, 0)
    done[:, -1] = False
    rb = ReplayBuffer(storage=LazyTensorStorage(200, ndim=2), transform=RewardSmoothing(RewardSmoother(kind, **p), layout="rows"))
    rb.extend(chunk(r, done, traj, np.arange(100).reshape(2, 50), slice(0, 50), False))
    assert len(rb) == 100


def test_flush_treats_open_ends_as_truncated():
    s = RewardSmoother("gaussian", sigma=2.0)
    r, done, traj = make_stream(3, 60, 0.05, 3)
    done[:, -1] = False  # episodes left open at the end of the stream
    transform = RewardSmoothing(s)
    rb = ReplayBuffer(storage=LazyTensorStorage(400), transform=transform)
    ids = np.arange(180).reshape(3, 60)
    for t0 in range(0, 60, 7):
        rb.extend(chunk(r, done, traj, ids, slice(t0, t0 + 7), True).reshape(-1))
    assert transform.pending_steps > 0
    flushed = transform.flush(rb)
    assert flushed is not None and transform.pending_steps == 0
    got_ids, got, _ = stored_by_id(rb)
    assert np.array_equal(np.sort(got_ids), np.arange(180))
    ref = s(r[..., None], done=done[..., None])[..., 0].reshape(-1)  # the row end is an episode end
    np.testing.assert_allclose(got, ref[got_ids], atol=1e-9)


def test_state_dict_resumes_without_losing_or_repeating_steps():
    s = RewardSmoother("uniform", delta=9)
    r, done, traj = make_stream(2, 80, 0.03, 5)
    ids = np.arange(160).reshape(2, 80)
    first = RewardSmoothing(s, layout="rows")
    rb = ReplayBuffer(storage=LazyTensorStorage(400, ndim=2), transform=first)
    for t0 in range(0, 40, 6):
        rb.extend(chunk(r, done, traj, ids, slice(t0, min(t0 + 6, 40)), False))
    assert first.pending_steps > 0
    # ReplayBuffer.state_dict() holds the storage and the transforms' state (our pending steps)
    buf = io.BytesIO()
    torch.save(rb.state_dict(), buf)
    buf.seek(0)
    second = RewardSmoothing(s, layout="rows")
    rb2 = ReplayBuffer(storage=LazyTensorStorage(400, ndim=2), transform=second)
    rb2.load_state_dict(torch.load(buf, weights_only=True))  # plain tensors only
    assert second.pending_steps == first.pending_steps > 0
    for t0 in range(40, 80, 6):
        rb2.extend(chunk(r, done, traj, ids, slice(t0, min(t0 + 6, 80)), False))
    got_ids, got, _ = stored_by_id(rb2)
    assert np.array_equal(np.sort(got_ids), np.arange(160))
    np.testing.assert_allclose(got, offline(s, r, done).reshape(-1)[got_ids], atol=1e-9)


def test_sampling_returns_stored_data_unchanged():
    s = RewardSmoother("gaussian")
    r, done, traj = make_stream(1, 100, 0.0, 7)
    rb = ReplayBuffer(storage=LazyTensorStorage(200), transform=RewardSmoothing(s), batch_size=32)
    rb.extend(chunk(r, done, traj, np.arange(100)[None], slice(0, 100), False)[0])
    sample = rb.sample()
    ref = s(r[0])
    np.testing.assert_allclose(sample["next", "reward"].reshape(-1).numpy(), ref[sample["step_id"].numpy()])


def test_append_transform_works_too():
    rb = ReplayBuffer(storage=LazyTensorStorage(100))
    rb.append_transform(RewardSmoothing(RewardSmoother("ema")))
    r, done, traj = make_stream(1, 20, 0.0, 0)
    rb.extend(chunk(r, done, traj, np.arange(20)[None], slice(0, 20), False)[0])
    assert "reward_raw" in rb[:]["next"].keys()


def test_used_on_an_environment_it_raises():
    from torchrl.envs import GymEnv, TransformedEnv

    env = TransformedEnv(GymEnv("Pendulum-v1"), RewardSmoothing(RewardSmoother("gaussian")))
    with pytest.raises(RuntimeError, match="replay-buffer transform"):
        env.rollout(3)


def test_bad_data_raises():
    t = RewardSmoothing(RewardSmoother("gaussian"))
    rb = ReplayBuffer(storage=LazyTensorStorage(10), transform=t)
    one = TensorDict({"next": {"reward": torch.zeros(1), "done": torch.zeros(1, dtype=torch.bool)}}, [])
    with pytest.raises(ValueError, match="rb.add"):
        t.inv(one)  # a single step with no time dimension
    with pytest.raises(KeyError, match="episode ends"):
        rb.extend(TensorDict({"next": {"reward": torch.zeros(4, 1)}}, [4]))
    with pytest.raises(KeyError, match="reward"):
        rb.extend(TensorDict({"next": {"done": torch.zeros(4, 1, dtype=torch.bool)}}, [4]))
    nan = TensorDict({"next": {"reward": torch.tensor([[0.0], [float("nan")]]), "done": torch.zeros(2, 1, dtype=torch.bool)}}, [2])
    with pytest.raises(ValueError, match="finite"):
        rb.extend(nan)
    with pytest.raises(ValueError, match="RewardSmoother"):
        RewardSmoothing("gaussian")


@pytest.mark.parametrize("n_envs", [1, 2])
def test_real_collector_on_cartpole_matches_offline_smoothing(n_envs):
    """A torchrl Collector (SyncDataCollector before 0.15) on CartPole with a StepCounter: episodes end by termination
    (the pole falls) and by truncation (30 steps); the buffer holds the offline result."""
    from torchrl.collectors import Collector
    from torchrl.envs import GymEnv, SerialEnv, StepCounter, TransformedEnv

    def make_env():
        return TransformedEnv(GymEnv("CartPole-v1"), StepCounter(max_steps=30))

    env = make_env() if n_envs == 1 else SerialEnv(n_envs, make_env)
    env.set_seed(0)
    s = RewardSmoother("gaussian", sigma=2.0, gamma=0.99)
    transform = RewardSmoothing(s)
    rb = ReplayBuffer(storage=LazyTensorStorage(5000), transform=transform)
    collector = Collector(env, None, frames_per_batch=26 * n_envs, total_frames=26 * n_envs * 12)
    raw_batches = []
    for batch in collector:
        raw_batches.append(batch.reshape(-1).clone())
        rb.extend(batch.reshape(-1))
    collector.shutdown()
    transform.flush(rb)
    stored = rb[:]
    raw = torch.cat(raw_batches)
    assert len(stored) == len(raw), "steps lost or duplicated"
    terminated = raw["next", "terminated"].reshape(-1).numpy()
    truncated = raw["next", "truncated"].reshape(-1).numpy()
    assert terminated.any() and truncated.any()
    # offline reference per trajectory: raw rewards in step order
    key = raw["collector", "traj_ids"].numpy()
    count = raw["step_count"].reshape(-1).numpy()
    skey, scount = stored["collector", "traj_ids"].numpy(), stored["step_count"].reshape(-1).numpy()
    for k in np.unique(key):
        sel = key == k
        order = np.argsort(count[sel])
        ref = s(raw["next", "reward"].reshape(-1).numpy()[sel][order].astype(np.float64))
        ssel = skey == k
        got = stored["next", "reward"].reshape(-1).numpy()[ssel][np.argsort(scount[ssel])]
        np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-5)


def test_its_own_state_shadows_nothing_torchrl_s_transform_defines():
    """An attribute that RewardSmoothing sets under a name torchrl's Transform already uses
    (a method or a property) would replace torchrl's for every caller, e.g. the readiness check
    a Ray-hosted transform answers."""
    from torchrl.envs.transforms import Transform

    t = RewardSmoothing(RewardSmoother("gaussian", sigma=1.0))
    rb = ReplayBuffer(storage=LazyTensorStorage(50), transform=t)
    rb.extend(TensorDict({"next": {"reward": torch.ones(20, 1), "done": torch.zeros(20, 1, dtype=torch.bool)}}, batch_size=[20]))
    ours = set(vars(t)) - set(vars(Transform()))
    assert not ours & set(dir(Transform)), sorted(ours & set(dir(Transform)))
