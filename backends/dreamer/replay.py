"""Replay for DreamerV3: torchrl ReplayBuffer + SliceSampler, rewards smoothed on write.

Every step is stored in torchrl's layout (root obs_t, ``action`` a_t, ``("next", obs)``,
``("next", "reward")``, done/terminated/truncated) plus ``is_init`` (obs_t is a reset observation)
and ``stream_id`` (the env it came from). :class:`dreamsmooth.RewardSmoothing` sits on the write
path: ``("next", "reward")`` in storage is the smoothed reward, ``("next", "reward_raw")`` the env's,
so the world model, critic and actor only ever see smoothed rewards. ``smooth=none`` takes the
same path with the identity kernel.

Sequences are 64-step (``batch_length``) windows of one env's *stream* of steps, which may cross
episode boundaries (``is_init`` resets the RSSM), as the reference's chunked replay does; episodes
shorter than a window are therefore still trained on. ``SliceSampler(traj_key="stream_id",
strict_length=True)`` draws them uniformly. The storage is a circular buffer: once full, the
oldest steps are overwritten and torchrl's sampler treats the write cursor as a trajectory end, so
no window joins the newest step to the oldest (tests/test_dreamer_replay.py).

With several envs (``num_envs > 1``) a chunk is ``[num_envs, T]``: RewardSmoothing smooths each
row as its own stream and writes the steps flat, so the streams interleave in storage;
``fragmented=True`` makes torchrl's sampler rebuild each stream from ``stream_id`` and the
per-stream step counter ``stream_step`` instead of storage adjacency (about 10 ms per sample at
100k steps here, so the single-env path keeps the plain sampler).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers import SliceSampler

from dreamsmooth import RewardSmoother, RewardSmoothing

STREAM_KEY = "stream_id"
STEP_KEY = "stream_step"
IS_INIT = "is_init"


STORAGES = ("memory", "memmap")


def make_replay(
    capacity: int,
    smoother: RewardSmoother,
    batch_size: int,
    batch_length: int,
    fragmented: bool = False,
    storage: str = "memory",
    scratch_dir=None,
) -> tuple[ReplayBuffer, RewardSmoothing]:
    """The buffer and its :class:`RewardSmoothing` transform (kept for ``flush``/``state_dict``).
    ``fragmented``: streams interleave in storage (several envs), see the module docstring.
    ``storage``: ``"memory"`` (torchrl ``LazyTensorStorage``, RAM) or ``"memmap"``
    (``LazyMemmapStorage`` in ``scratch_dir``, on disk: a 1e6-step pixel replay does not fit in RAM)."""
    if storage not in STORAGES:
        raise ValueError(f"replay_storage must be one of {list(STORAGES)}, got {storage!r}")
    if storage == "memmap" and scratch_dir is None:
        raise ValueError("replay_storage='memmap' needs a scratch_dir")
    transform = RewardSmoothing(smoother, layout="flat")
    extra = dict(fragmented=True, step_key=STEP_KEY) if fragmented else {}
    sampler = SliceSampler(slice_len=batch_length, traj_key=STREAM_KEY, strict_length=True, cache_values=False, **extra)
    rb = ReplayBuffer(
        storage=(
            LazyTensorStorage(int(capacity))
            if storage == "memory"
            else LazyMemmapStorage(int(capacity), scratch_dir=str(scratch_dir), existsok=True)
        ),
        sampler=sampler,
        batch_size=batch_size * batch_length,
        transform=transform,
    )
    return rb, transform


class ActionCodec:
    """Maps env actions <-> the model's action vectors: one-hot for discrete (OneHot or Categorical
    specs), ``[-1, 1]`` for bounded continuous ones (affinely mapped to the spec's bounds)."""

    def __init__(self, action_spec):
        from torchrl.data import Categorical, OneHot

        self.spec = action_spec
        self.onehot = isinstance(action_spec, OneHot)
        self.categorical = isinstance(action_spec, Categorical)
        self.discrete = self.onehot or self.categorical
        if self.discrete:
            self.dim = int(action_spec.space.n)
        else:
            if len(action_spec.shape) != 1:
                raise ValueError(f"continuous actions must be vectors, got shape {tuple(action_spec.shape)}")
            self.dim = int(action_spec.shape[-1])
            low = getattr(action_spec.space, "low", None)
            high = getattr(action_spec.space, "high", None)
            if low is None or not torch.isfinite(low).all() or not torch.isfinite(high).all():
                low, high = -torch.ones(self.dim), torch.ones(self.dim)
            self.low, self.high = low.float(), high.float()

    def to_env(self, action: torch.Tensor) -> torch.Tensor:
        if self.onehot:
            return action.detach().round().to(self.spec.dtype)
        if self.categorical:
            return action.argmax(-1).to(self.spec.dtype).reshape(*action.shape[:-1], *self.spec.shape)
        a = action.detach().clamp(-1, 1)
        return (self.low + (a + 1) * 0.5 * (self.high - self.low)).to(self.spec.dtype)

    def to_model(self, env_action: torch.Tensor) -> torch.Tensor:
        if self.onehot:
            return env_action.float()
        if self.categorical:
            idx = env_action.reshape(*env_action.shape[: env_action.ndim - len(self.spec.shape)]).long()
            return torch.nn.functional.one_hot(idx, self.dim).float()
        return (2 * (env_action.float() - self.low) / (self.high - self.low) - 1).clamp(-1, 1)


def to_batch(td: TensorDictBase, obs_keys: list[str], codec: ActionCodec, batch_size: int, batch_length: int) -> dict:
    """A sampled flat ``[B * L]`` TensorDict of consecutive windows -> the world model's batch dict."""
    td = td.reshape(batch_size, batch_length)
    scalar = lambda x: x.reshape(batch_size, batch_length)  # noqa: E731
    return {
        "obs": {k: td.get(("next", k)) for k in obs_keys},
        "obs_first": {k: td.get(k) for k in obs_keys},
        "action": codec.to_model(td.get("action")),
        "reward": scalar(td.get(("next", "reward"))).float(),
        "reward_raw": scalar(td.get(("next", "reward_raw"))).float(),
        "terminated": scalar(td.get(("next", "terminated"))).bool(),
        "is_first": scalar(td.get(IS_INIT)).bool(),
    }
