"""The replay buffer every backend trains from: torchrl ``ReplayBuffer`` + ``SliceSampler``, with
:class:`dreamsmooth.RewardSmoothing` on the write path, each observation stored once.

Layout (written by :class:`~.collect.EnvStepper`): torchrl's step layout without the root
observations. A step entry holds ``action`` ``a_t``, ``is_init`` (``obs_t`` is a reset
observation), ``("next", obs)`` = ``obs_{t+1}``, ``("next", "reward")`` smoothed and
``("next", "reward_raw")`` raw, ``("next", "done"/"terminated"/"truncated"/"reward_source")``. Each
episode begins with a *reset entry* (``reset_entry`` True): its ``("next", obs)`` is the reset
observation, its reward 0, its action zeros (the reference's one reset step per episode). So every
observation is stored once: an episode of ``T`` steps takes ``T + 1`` entries, where torchrl's
layout (root and ``next`` in every step) holds ``2 T`` observations; the root observation of an
entry is the ``("next", obs)`` of the entry before it in its stream. torchrl's own answer
(``Collector(compact_obs=True)`` + ``NextStateReconstructor``) drops ``("next", obs)`` instead and
fills every episode's last next observation with NaN, which loses the final observation that the
last reward and TD-MPC's bootstrap need; so the layout here is our own.

Ids, written by the stepper: ``"stream_id"`` (the env), ``"stream_step"`` (that stream's entry
counter), ``"episode_id"`` (the episode, unique over the run, resumes included) and
``("collector", "traj_ids")``, the smoothing transform's episode key: the episode id for steps,
:data:`RESET_ID_OFFSET` + episode id for reset entries, each its own one-step episode with reward 0,
so the smoothed rewards of every episode are exactly those without it.

Windows (:class:`~.agent.TrainSpec`): ``length + 1`` consecutive entries are sampled and
:func:`transitions` turns them into ``length`` steps in torchrl's layout (root observations
rebuilt). ``across_episodes`` agents (DreamerV3) sample one env's stream across episode ends, as
the reference's chunked replay does (a reset entry inside a window is a step marked ``is_init``
that carries reward 0 and the reset observation, the reference's reset step); the others (TD-MPC)
sample inside one episode (``traj_key="episode_id"``: its reset entry and steps), so every window
is ``length`` real transitions. All windows have full length (``strict_length``). With several envs
the streams interleave in storage and torchrl's sampler rebuilds each from the ids
(``fragmented=True`` with ``step_key``); the single-env path keeps the plain, faster sampler. The
storage is circular: once full, the oldest entries are overwritten, and torchrl's sampler treats
the write cursor as a trajectory end, so no window joins the newest entry to the oldest.
"""

from __future__ import annotations

import pathlib
import shutil

import torch
from tensordict import TensorDictBase
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers import PrioritizedSliceSampler, SliceSampler

from dreamsmooth import RewardSmoother, RewardSmoothing

from .agent import PRIORITY_WEIGHT, TrainSpec
from .sparse_sampler import SparseOversampling, SparseOversamplingSampler
from .torchrl_private import write_cursor

TRAJ_KEY = ("collector", "traj_ids")
STREAM_KEY = "stream_id"
STEP_KEY = "stream_step"
EPISODE_KEY = "episode_id"
RESET_KEY = "reset_entry"
#: reset entries' smoothing ids: this + the episode id (never an episode id)
RESET_ID_OFFSET = 2**48
STORAGES = ("memory", "memmap")


def make_replay(spec: TrainSpec, capacity: int, smoother: RewardSmoother, num_envs: int = 1,
                scratch_dir=None, oversample: SparseOversampling | None = None) -> tuple[ReplayBuffer, RewardSmoothing]:
    """The buffer (``capacity`` entries, sampling ``spec.batch_size`` windows of ``spec.length + 1``
    entries, output ``[batch_size, length + 1]``: :func:`transitions` makes the steps) and its :class:`RewardSmoothing` transform (kept for
    ``flush``/``state_dict``). ``scratch_dir``: where a ``memmap`` storage keeps its files
    (scratch: what a run keeps is in its checkpoint, so the folder is emptied first). ``oversample``:
    the sparse-reward oversampling of :mod:`.sparse_sampler` (the harness's ``replay.*`` keys)
    instead of uniform windows; a window's sparse reward counts only in its ``length`` steps."""
    if spec.storage not in STORAGES:
        raise ValueError(f"replay storage must be one of {list(STORAGES)}, got {spec.storage!r}")
    transform = RewardSmoothing(smoother, layout="flat")
    traj_key = STREAM_KEY if spec.across_episodes else EPISODE_KEY
    extra = dict(fragmented=True, step_key=STEP_KEY) if num_envs > 1 else {}
    if oversample is not None and spec.prioritized is not None:
        raise ValueError("replay.oversample_sparse cannot be combined with the agent's prioritized replay; "
                         "set replay.oversample_sparse=0 or choose an agent without prioritized replay")
    if oversample is not None:
        sampler = SparseOversamplingSampler(oversample, slice_len=int(spec.length) + 1, count_from=1,
                                            traj_key=traj_key, **extra)
    elif spec.prioritized is not None:
        sampler = _prioritized_sampler(spec, capacity, traj_key, num_envs)
    else:
        sampler = SliceSampler(slice_len=int(spec.length) + 1, traj_key=traj_key, strict_length=True,
                               output_layout="batch_time", **extra)
    if spec.storage == "memory":
        storage = LazyTensorStorage(int(capacity))
    else:
        if scratch_dir is None:
            raise ValueError("replay storage 'memmap' needs a scratch_dir")
        shutil.rmtree(scratch_dir, ignore_errors=True)
        pathlib.Path(scratch_dir).mkdir(parents=True, exist_ok=True)
        storage = LazyMemmapStorage(int(capacity), scratch_dir=str(scratch_dir), existsok=True)
    rb = ReplayBuffer(storage=storage, sampler=sampler, batch_size=int(spec.batch_size) * (int(spec.length) + 1),
                      transform=transform)
    return rb, transform


def _prioritized_sampler(spec: TrainSpec, capacity: int, traj_key, num_envs: int) -> PrioritizedSliceSampler:
    """torchrl's PER over window starts (:class:`~.agent.PrioritizedReplay`); it outputs flat
    windows, which :func:`sample_windows` reshapes."""
    if num_envs > 1:  # torchrl's PrioritizedSliceSampler has no fragmented (interleaved streams) mode
        raise ValueError(f"a prioritized replay needs num_envs=1, got num_envs={num_envs}")
    per = spec.prioritized
    return PrioritizedSliceSampler(max_capacity=int(capacity), alpha=float(per.alpha), beta=float(per.beta),
                                   eps=float(per.eps), slice_len=int(spec.length) + 1, traj_key=traj_key,
                                   strict_length=True)


def sampler_state(rb: ReplayBuffer) -> dict | None:
    """The prioritized sampler's state for a checkpoint (torchrl's ``PrioritizedSampler.state_dict``:
    the sum and min priority trees over storage slots and the running max priority), or ``None``
    for any other sampler (uniform windows carry no state)."""
    sampler = rb.sampler
    return sampler.state_dict() if isinstance(sampler, PrioritizedSliceSampler) else None


def load_sampler_state(rb: ReplayBuffer, state: dict | None) -> None:
    """Put :func:`sampler_state`'s output back, after the storage was refilled (the refill gives
    every slot the max priority; this restores the priorities the run had written). ``None``: no-op."""
    if state is None:
        return
    if not isinstance(rb.sampler, PrioritizedSliceSampler):
        raise ValueError("the checkpoint holds prioritized-replay priorities but this run's replay is not "
                         f"prioritized ({type(rb.sampler).__name__}): resume with the agent's PER setting of the run")
    rb.sampler.load_state_dict(state)


def sample_windows(rb: ReplayBuffer, spec: TrainSpec) -> tuple[TensorDictBase, torch.Tensor | None]:
    """One sample of ``[batch_size, length + 1]`` entries and, with a prioritized replay, the storage
    index of each window's first entry ``[batch_size]`` (for :func:`write_priorities`; else
    ``None``). Prioritized windows carry ``"priority_weight"`` ``[batch_size, length + 1]``: the
    importance weight of their window, divided by the largest of the batch."""
    if spec.prioritized is None:
        return rb.sample(), None
    window, info = rb.sample(return_info=True)
    b, n = int(spec.batch_size), int(spec.length) + 1
    window = window.reshape(b, n)
    index = info["index"]
    index = index[0] if isinstance(index, tuple) else index  # a 1-d storage: a tuple of one index tensor
    starts = torch.as_tensor(index).reshape(b, n)[:, 0]
    weight = torch.as_tensor(info["priority_weight"], dtype=torch.float32).reshape(b, n)
    window.set(PRIORITY_WEIGHT, (weight / weight.max()).to(window.device))
    return window, starts


def write_priorities(rb: ReplayBuffer, starts: torch.Tensor, priorities: torch.Tensor) -> None:
    """New priorities ``[batch_size]`` (>= 0) of the windows that began at storage index ``starts``."""
    p = torch.as_tensor(priorities).detach().reshape(-1).to("cpu", torch.float32)
    if p.shape != starts.shape:
        raise ValueError(f"priorities must have one value per window, shape {tuple(starts.shape)}; got {tuple(p.shape)}")
    if not bool(torch.isfinite(p).all()) or bool((p < 0).any()):
        raise ValueError("priorities must be finite and >= 0")
    rb.update_priority(starts, p)


def replay_update(rb: ReplayBuffer, spec: TrainSpec, guard, agent, device: torch.device, step: int) -> dict:
    """One update as the loop makes it: windows from :func:`sample_windows`, their
    :func:`transitions` on ``device`` (pinned first on CUDA), ``guard.update(batch, step)`` (an
    :class:`~.guards.UpdateGuard`), then, with a prioritized replay, the agent's new priorities
    written back (:func:`write_priorities`). Returns the update's metrics."""
    window, starts = sample_windows(rb, spec)
    batch = transitions(window, spec.obs_keys)
    if device.type == "cuda":
        batch = batch.pin_memory()
    out = guard.update(batch.to(device, non_blocking=True), step)
    if starts is not None:
        write_priorities(rb, starts, agent.priorities())
    return out


def transitions(window: TensorDictBase, obs_keys) -> TensorDictBase:
    """``[B, L + 1]`` consecutive entries -> ``[B, L]`` steps in torchrl's layout: entries
    ``1..L`` with their root observations rebuilt from the entry before (``obs_t`` = the previous
    entry's ``("next", obs)``). A reset entry's root observation is its own reset observation and
    it is marked ``is_init``."""
    out = window[:, 1:]
    reset = out.get(RESET_KEY).reshape(*out.shape)
    for k in obs_keys:
        nxt = window.get(("next", k))
        mask = reset.reshape(*reset.shape, *([1] * (nxt.ndim - 2)))
        out.set(k, torch.where(mask, nxt[:, 1:], nxt[:, :-1]))
    out.set("is_init", out.get("is_init") | reset.reshape(out.get("is_init").shape))
    return out


def stored_transitions(rb, obs_keys) -> TensorDictBase:
    """Every stored step of a single-stream replay as the ``[N, 1]`` transitions ``update`` receives
    (root observations rebuilt from the entry before; reset entries dropped), in storage order."""
    stored = rb.storage.get(torch.arange(len(rb)))
    idx = torch.nonzero(~stored.get(RESET_KEY).reshape(-1)).reshape(-1)
    windows = torch.stack([stored[idx - 1], stored[idx]], 1)  # [N, 2]: the entry before and the step
    return transitions(windows, obs_keys)


def stored_steps(data: TensorDictBase) -> TensorDictBase:
    """The step entries of stored data (reset entries dropped)."""
    return data[~data.get(RESET_KEY).reshape(data.shape)]


def stored_entries(rb: ReplayBuffer) -> TensorDictBase:
    """Every entry the replay holds, oldest first (a full circular storage starts at its write
    cursor), as stored."""
    n, capacity = len(rb), int(rb.storage.max_size)
    idx = torch.arange(n)
    if n >= capacity:
        idx = (idx + write_cursor(rb)) % capacity  # torchrl's round-robin writer: the next slot to overwrite
    return rb.storage.get(idx)


def written_entries(rb: ReplayBuffer, index) -> TensorDictBase | None:
    """The entries ``rb.extend`` just wrote, read back from the storage at the ``index`` it
    returned (``None`` if it wrote nothing, e.g. the smoothing transform held every step back)."""
    index = torch.as_tensor(index).reshape(-1)
    if index.numel() == 0:
        return None
    return rb.storage.get(index)


class TransitionTracker:
    """Turns the entries the replay writes, in write order, into the transitions ``update``
    receives (the agent's ``observe`` hook): ``[N]`` steps with their root observations rebuilt
    from the entry before them in their stream, reset entries dropped.

    Each stream's entries are written in its own order (``stream_step`` + 1 each), so the entry
    before a step is the stream's last entry written before it; the tracker keeps that entry's
    ``("next", obs)`` per stream. A step whose stream has no such entry (the oldest stored step of
    a replay that wrapped around, its predecessor overwritten) is dropped. An entry that does not
    follow its stream's last one raises ``RuntimeError``: written out of order, the root
    observation would be another step's.
    """

    def __init__(self, obs_keys):
        self.obs_keys = tuple(obs_keys)
        self._last: dict[int, tuple[int, dict[str, torch.Tensor]]] = {}  # stream -> (stream_step, next obs)

    def __call__(self, entries: TensorDictBase | None) -> TensorDictBase | None:
        """The transitions of ``entries`` ``[m]`` (write order); ``None`` if there are none."""
        if entries is None or entries.numel() == 0:
            return None
        entries = entries.reshape(-1)
        streams = entries.get(STREAM_KEY).reshape(-1).long()
        steps = entries.get(STEP_KEY).reshape(-1).long()
        reset = entries.get(RESET_KEY).reshape(-1).bool()
        nxt = {k: entries.get(("next", k)) for k in self.obs_keys}
        root = {k: v.clone() for k, v in nxt.items()}  # reset entries: their own (reset) observation
        known = reset.clone()
        for s in torch.unique(streams).tolist():
            pos = torch.nonzero(streams == s).reshape(-1)
            st = steps[pos]
            prev = self._last.get(s)
            if bool((st.diff() != 1).any()) or (prev is not None and int(st[0]) != prev[0] + 1):
                raise RuntimeError(f"replay stream {s}: entries written out of order (stream steps "
                                   f"{[prev[0]] if prev else []} then {st.tolist()[:8]}...); cannot rebuild "
                                   "their root observations")
            step_pos, step_rows = pos[1:], ~reset[pos[1:]]
            for k in self.obs_keys:
                root[k][step_pos[step_rows]] = nxt[k][pos[:-1]][step_rows]
                if prev is not None and not bool(reset[pos[0]]):
                    root[k][pos[0]] = prev[1][k]
            known[step_pos] = True
            if prev is not None:
                known[pos[0]] = True
            last = int(pos[-1])
            self._last[s] = (int(st[-1]), {k: nxt[k][last].clone() for k in self.obs_keys})
        keep = known & ~reset
        if not bool(keep.any()):
            return None
        out = entries[keep]
        for k in self.obs_keys:
            out.set(k, root[k][keep])
        return out
