"""Replay for TD-MPC (dreamsmooth.backends.tdmpc.replay): smoothing on write, slices."""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict

from dreamsmooth import RewardSmoother, RewardSmoothing
from dreamsmooth.backends.tdmpc.replay import (
    TRAJ_KEY, make_replay, offset_traj_ids, prepare_sample, select_for_storage)


def steps(T, traj, start=0, done_at=None, terminated_at=None):
    r = torch.arange(start, start + T, dtype=torch.float32).unsqueeze(-1) % 7
    done = torch.zeros(T, 1, dtype=torch.bool)
    term = torch.zeros(T, 1, dtype=torch.bool)
    if done_at is not None:
        done[done_at] = True
    if terminated_at is not None:
        term[terminated_at] = True
        done[terminated_at] = True
    obs = torch.arange(start, start + T + 1, dtype=torch.float32).unsqueeze(-1).expand(-1, 2)
    return TensorDict({
        "observation": obs[:-1].clone(), "action": torch.zeros(T, 1),
        "collector": {"traj_ids": torch.full((T,), traj)},
        "unused": torch.zeros(T, 5),
        "next": {"observation": obs[1:].clone(), "reward": r, "done": done, "terminated": term,
                 "truncated": done & ~term},
    }, batch_size=[T])


def test_rewards_are_smoothed_on_write_and_sampled_slices_stay_in_one_episode():
    smoother = RewardSmoother("gaussian", sigma=1.5)
    smoothing = RewardSmoothing(smoother)
    rb = make_replay(1000, horizon=3, batch_size=32, smoothing=smoothing)
    a = steps(20, traj=0, done_at=19)
    b = steps(12, traj=1, start=100, terminated_at=11)
    for chunk in (a[:7], a[7:], b):  # episodes spanning collector batches
        rb.extend(select_for_storage(chunk, "observation"))
    assert len(rb) == 32 and smoothing.pending_steps == 0
    data = rb.storage[:32]
    assert "unused" not in data.keys()
    for ep, tid in ((a, 0), (b, 1)):
        m = data[TRAJ_KEY] == tid
        raw = ep["next", "reward"].squeeze(-1).numpy().astype(np.float64)
        np.testing.assert_allclose(data["next", "reward"][m].squeeze(-1).numpy(), smoother(raw),
                                   atol=1e-5)
        torch.testing.assert_close(data["next", "reward_raw"][m], ep["next", "reward"])
    sample = prepare_sample(rb.sample(), pixels=False)
    assert sample.batch_size == (32, 3)
    ids = sample[TRAJ_KEY]
    assert (ids == ids[:, :1]).all()
    # consecutive steps of one episode: obs_{t+1} == next obs_t, H + 1 observations per slice
    torch.testing.assert_close(sample["observation"][:, 1:], sample["next", "observation"][:, :-1])
    # the reward the loss reads is the smoothed one
    stored = {float(o): float(r) for o, r in zip(data["observation"][:, 0], data["next", "reward"][:, 0])}
    for o, r in zip(sample["observation"][..., 0].reshape(-1), sample["next", "reward"].reshape(-1)):
        assert abs(stored[float(o)] - float(r)) < 1e-6
    # the terminal transition can be the last of a slice (its next observation is stored)
    assert data["next", "terminated"].any()


def test_prepare_sample_adds_flat_pixels_and_default_terminated():
    td = TensorDict({"pixels": torch.randint(0, 255, (4, 3, 3, 64, 64), dtype=torch.uint8),
                     "next": {"pixels": torch.randint(0, 255, (4, 3, 3, 64, 64), dtype=torch.uint8),
                              "reward": torch.zeros(4, 3, 1)}}, batch_size=[4, 3])
    out = prepare_sample(td, pixels=True)
    assert out["pixels_flat"].shape == (4, 3, 3 * 64 * 64)
    assert out["pixels_flat"].data_ptr() == td["pixels"].data_ptr()  # a view, no copy
    assert out["next", "terminated"].shape == (4, 3, 1) and not out["next", "terminated"].any()


def test_offset_traj_ids():
    td = steps(5, traj=3)
    offset_traj_ids(td, 10)
    assert (td[TRAJ_KEY] == 13).all()


