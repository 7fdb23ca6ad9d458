"""Replay for TD-MPC: torchrl ReplayBuffer + SliceSampler, RewardSmoothing on the write path.

Each sample is ``batch_size`` sub-trajectories of ``horizon`` transitions, i.e. ``horizon + 1``
observations (``obs_0..obs_H`` = the slice's ``observation`` plus the last step's
``("next", "observation")``), the layout torchrl's ``TdMpc2Loss`` reads (the reference stores
observations and samples ``horizon + 1`` of them; same data). Slices never cross a trajectory
(``traj_key=("collector", "traj_ids")``, offset after a resume so ids stay unique) and are of
full length (``strict_length=True``), as in the reference's buffer.

Rewards: :class:`dreamsmooth.RewardSmoothing` rewrites ``("next", "reward")`` to the smoothed
reward before storage and keeps the env's under ``("next", "reward_raw")``; the loss reads only
``("next", "reward")``, so the reward head and the TD targets see smoothed rewards only.
Terminations: ``("next", "terminated")`` is stored per step and the TD target of a terminal
transition does not bootstrap; truncated episode ends (time limits) keep their real next
observation and do bootstrap.

Deviation from the reference: no prioritised replay (TD-MPC 2022 used PER; TD-MPC2 uses
uniform sampling, as here).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import SliceSampler

from dreamsmooth import RewardSmoothing

from .model import PIXELS_FLAT_KEY

TRAJ_KEY = ("collector", "traj_ids")

# Only what the learner and the diagnostics read is stored.
_KEEP = ["action", TRAJ_KEY, ("next", "reward"), ("next", "terminated"), ("next", "done"),
         ("next", "truncated"), ("next", "reward_source")]


def make_replay(capacity: int, horizon: int, batch_size: int,
                smoothing: RewardSmoothing | None) -> ReplayBuffer:
    """Replay of ``capacity`` steps sampling ``batch_size`` slices of ``horizon`` transitions;
    ``smoothing`` (a :class:`RewardSmoothing`) is the write-path transform."""
    sampler = SliceSampler(slice_len=horizon, traj_key=TRAJ_KEY, strict_length=True,
                           output_layout="batch_time")
    return ReplayBuffer(storage=LazyTensorStorage(capacity), sampler=sampler,
                        transform=smoothing, batch_size=batch_size * horizon)


def select_for_storage(batch: TensorDictBase, obs_key: str) -> TensorDictBase:
    """Flat ``[N]`` steps with the keys the learner needs (``obs_key`` = observation/pixels)."""
    keys = [obs_key, ("next", obs_key)] + _KEEP
    present = set(batch.keys(include_nested=True))
    flat = batch.reshape(-1) if batch.batch_dims != 1 else batch
    return flat.select(*[k for k in keys if k in present])


def offset_traj_ids(batch: TensorDictBase, offset: int) -> TensorDictBase:
    if offset:
        batch.set(TRAJ_KEY, batch.get(TRAJ_KEY) + offset)
    return batch


def prepare_sample(sample: TensorDictBase, pixels: bool) -> TensorDictBase:
    """Give pixel samples the flat ``"pixels_flat"`` view the torchrl loss reads (no copy)."""
    if pixels:
        for prefix in ((), ("next",)):
            pix = sample.get((*prefix, "pixels"))
            sample.set((*prefix, PIXELS_FLAT_KEY), pix.reshape(*pix.shape[:-3], -1))
    terminated = sample.get(("next", "terminated"), None)
    if terminated is None:
        r = sample.get(("next", "reward"))
        sample.set(("next", "terminated"), torch.zeros(r.shape, dtype=torch.bool))
    return sample
