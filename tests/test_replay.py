"""The common replay (dreamsmooth.backends.common.replay: torchrl ReplayBuffer + SliceSampler +
RewardSmoothing): windows are runs of consecutive steps of one env, also after the circular buffer
wraps; within-episode windows (TD-MPC) stay inside one episode; rewards in storage are the
smoothed ones (checked against scipy)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.ndimage import gaussian_filter1d
from tensordict import TensorDict

from dreamsmooth import RewardSmoother
from dreamsmooth.backends.common.agent import TrainSpec
from dreamsmooth.backends.common.replay import EPISODE_KEY, RESET_KEY, TRAJ_KEY, make_replay, transitions


def spec(batch_size: int, length: int, across_episodes: bool = True) -> TrainSpec:
    return TrainSpec(capacity=10**6, batch_size=batch_size, length=length, across_episodes=across_episodes,
                     obs_keys=("observation",), learning_starts=0, update_ratio=1.0)


def _chunk(t0: int, n: int, done_at: set[int], rewards: np.ndarray) -> TensorDict:
    """n steps with global step index t0.. as the observation; done where the index is in done_at."""
    idx = torch.arange(t0, t0 + n)
    done = torch.tensor([int(i) in done_at for i in idx]).unsqueeze(-1)
    return TensorDict(
        {
            "observation": idx.float().unsqueeze(-1),
            "action": torch.zeros(n, 1),
            "is_init": torch.zeros(n, 1, dtype=torch.bool),
            "stream_id": torch.zeros(n, dtype=torch.long),
            "collector": {"traj_ids": torch.tensor([sum(1 for d in done_at if d < int(i)) for i in idx])},
            "episode_id": torch.tensor([sum(1 for d in done_at if d < int(i)) for i in idx]),
            "reset_entry": torch.zeros(n, 1, dtype=torch.bool),
            "next": {
                "observation": (idx + 1).float().unsqueeze(-1),
                "reward": torch.as_tensor(rewards[t0 : t0 + n], dtype=torch.float32).unsqueeze(-1),
                "done": done,
                "terminated": done.clone(),
                "truncated": torch.zeros(n, 1, dtype=torch.bool),
            },
        },
        [n],
    )


@pytest.mark.parametrize("capacity", [60, 97])
def test_windows_stay_consecutive_when_the_buffer_wraps(capacity):
    torch.manual_seed(0)
    B, L, chunk = 6, 8, 7
    rb, _ = make_replay(spec(B, L), capacity, RewardSmoother("gaussian", sigma=2.0))
    total = 40 * chunk
    done_at = set(range(24, total, 25))
    rewards = np.zeros(total)
    jumps = samples = 0
    for c in range(40):
        rb.extend(_chunk(c * chunk, chunk, done_at, rewards))
        if len(rb) < L + 2:
            continue
        for _ in range(20):
            obs = rb.sample()["observation"].reshape(B, L + 1)  # L + 1 entries per window
            jumps += int(((obs[:, 1:] - obs[:, :-1]) != 1).sum())
            samples += 1
    assert len(rb) == capacity and samples > 500
    assert jumps == 0  # no window straddles the write cursor (torchrl's SliceSampler cuts it there)


def test_stored_rewards_are_smoothed_per_episode():
    B, L = 2, 8
    rb, transform = make_replay(spec(B, L), 1000, RewardSmoother("gaussian", sigma=2.0, boundary="nearest"))
    rng = np.random.default_rng(0)
    total = 90
    rewards = (rng.random(total) < 0.1) * 10.0
    done_at = {39, 89}
    for t0 in range(0, total, 9):
        rb.extend(_chunk(t0, 9, done_at, rewards))
    transform.flush(rb)
    stored = rb[: len(rb)]
    order = stored["observation"].squeeze(-1).long().argsort()
    smoothed = stored["next", "reward"].squeeze(-1)[order].numpy()
    raw = stored["next", "reward_raw"].squeeze(-1)[order].numpy()
    np.testing.assert_array_equal(raw, rewards)
    for a, b in ((0, 40), (40, 90)):  # two episodes, smoothed independently
        np.testing.assert_allclose(smoothed[a:b], gaussian_filter1d(rewards[a:b], 2.0, mode="nearest", truncate=4.0), atol=1e-5)


def test_within_episode_windows_are_real_transitions_with_rebuilt_root_observations():
    """across_episodes=False (TD-MPC): L + 1 entries of one episode per window; transitions() gives
    L steps whose root observation is the previous entry's next observation (the reset entry's at
    an episode's first step), all real transitions, rewards as stored."""
    torch.manual_seed(0)
    B, L = 32, 3
    rb, transform = make_replay(spec(B, L, across_episodes=False), 1000, RewardSmoother("gaussian", sigma=1.5))
    rewards = np.random.default_rng(0).random(60)
    done_at = {19, 31, 59}
    for a, b in ((0, 20), (20, 32), (32, 60)):  # each episode: its reset entry (obs a), then its steps
        ep = sum(1 for d in done_at if d < a)
        reset = _chunk(a, 1, {a}, np.zeros(61))  # reward 0, done
        reset["next", "observation"] = torch.tensor([[float(a)]])
        reset["reset_entry"] = torch.ones(1, 1, dtype=torch.bool)
        reset["episode_id"] = torch.tensor([ep])
        reset["collector", "traj_ids"] = torch.tensor([10_000 + ep])
        rb.extend(reset)
        for t0 in range(a, b, 7):
            rb.extend(_chunk(t0, min(7, b - t0), done_at, rewards))
    transform.flush(rb)
    data = rb[: len(rb)]
    steps = data[~data["reset_entry"].reshape(-1)]
    np.testing.assert_allclose(steps["next", "reward_raw"].squeeze(-1).numpy(), rewards, atol=1e-6)
    for _ in range(20):
        w = transitions(rb.sample(), ("observation",))
        assert w.shape == (B, L)
        assert not w[RESET_KEY].any() and (w[EPISODE_KEY] == w[EPISODE_KEY][:, :1]).all()
        torch.testing.assert_close(w["next", "observation"], w["observation"] + 1)  # obs_t = index t
        torch.testing.assert_close(w["observation"][:, 1:], w["next", "observation"][:, :-1])
