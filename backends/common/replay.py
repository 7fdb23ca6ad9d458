"""The replay buffer every backend trains from: torchrl ``ReplayBuffer`` + ``SliceSampler``, with
:class:`dreamsmooth.RewardSmoothing` on the write path.

Every step is stored in torchrl's layout (root observations ``obs_t`` and ``is_init``, ``action``
``a_t``, ``("next", obs)``, ``("next", "reward")`` smoothed and ``("next", "reward_raw")`` raw,
``("next", "done"/"terminated"/"truncated"/"reward_source")``) plus three ids the loop writes:

- ``("collector", "traj_ids")``: the episode, unique over the whole run (resumes included);
- ``"stream_id"``: the env it came from; ``"stream_step"``: that env's step counter.

Windows (:class:`~.agent.TrainSpec`): ``across_episodes`` agents (DreamerV3) sample ``length``
consecutive steps of one env's stream, crossing episode ends (``is_init`` marks them), as the
reference's chunked replay does; the others (TD-MPC) sample inside one episode
(``traj_key=("collector", "traj_ids")``). All windows have full length (``strict_length``).
With several envs the streams interleave in storage and torchrl's sampler rebuilds each from the
ids (``fragmented=True`` with ``step_key``); the single-env path keeps the plain, faster sampler.
The storage is circular: once full, the oldest steps are overwritten, and torchrl's sampler treats
the write cursor as a trajectory end, so no window joins the newest step to the oldest.
"""

from __future__ import annotations

import pathlib
import shutil

from torchrl.data import LazyMemmapStorage, LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers import SliceSampler

from dreamsmooth import RewardSmoother, RewardSmoothing

from .agent import TrainSpec

TRAJ_KEY = ("collector", "traj_ids")
STREAM_KEY = "stream_id"
STEP_KEY = "stream_step"
STORAGES = ("memory", "memmap")


def make_replay(spec: TrainSpec, capacity: int, smoother: RewardSmoother, num_envs: int = 1,
                scratch_dir=None) -> tuple[ReplayBuffer, RewardSmoothing]:
    """The buffer (``capacity`` steps, sampling ``spec.batch_size`` windows of ``spec.length``,
    output ``[batch_size, length]``) and its :class:`RewardSmoothing` transform (kept for
    ``flush``/``state_dict``). ``scratch_dir``: where a ``memmap`` storage keeps its files
    (scratch: what a run keeps is in its checkpoint, so the folder is emptied first)."""
    if spec.storage not in STORAGES:
        raise ValueError(f"replay storage must be one of {list(STORAGES)}, got {spec.storage!r}")
    transform = RewardSmoothing(smoother, layout="flat")
    traj_key = STREAM_KEY if spec.across_episodes else TRAJ_KEY
    extra = dict(fragmented=True, step_key=STEP_KEY) if num_envs > 1 else {}
    sampler = SliceSampler(slice_len=int(spec.length), traj_key=traj_key, strict_length=True,
                           output_layout="batch_time", **extra)
    if spec.storage == "memory":
        storage = LazyTensorStorage(int(capacity))
    else:
        if scratch_dir is None:
            raise ValueError("replay storage 'memmap' needs a scratch_dir")
        shutil.rmtree(scratch_dir, ignore_errors=True)
        pathlib.Path(scratch_dir).mkdir(parents=True, exist_ok=True)
        storage = LazyMemmapStorage(int(capacity), scratch_dir=str(scratch_dir), existsok=True)
    rb = ReplayBuffer(storage=storage, sampler=sampler, batch_size=int(spec.batch_size) * int(spec.length),
                      transform=transform)
    return rb, transform
