"""RewardSmoothing: a torchrl replay-buffer transform that smooths rewards on write."""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs.transforms import Transform

from .smoother import RewardSmoother


@dataclass
class _OpenEpisode:
    """What a stream keeps between chunks: O(kernel radius) steps, never a whole episode.

    ``rewards``/``first`` hold the context steps (already written; only their rewards are
    kept, for the kernel's past radius) followed by the pending steps (not yet written,
    waiting for ``future_radius`` later steps); ``rows`` are the pending steps' rows in the
    transform's store; ``env`` is the batch row the stream came in (for ``layout="rows"``).
    """

    rewards: np.ndarray
    first: np.ndarray
    n_context: int
    rows: np.ndarray
    env: int = 0


def _take(sources: tuple[TensorDictBase, ...], index: np.ndarray) -> TensorDictBase:
    """Rows ``index`` of the sources stacked end to end, i.e. ``torch.cat(sources)[index]``,
    without building that concatenation. ``index`` is mostly runs of consecutive rows (each
    env's steps of a chunk), so each leaf is copied as ``torch.cat`` of slices: plain
    memory copies, several times faster than fancy indexing of a TensorDict."""
    index = np.asarray(index, dtype=np.int64)
    sizes = np.cumsum([0] + [td.shape[0] for td in sources])
    if len(index) == 0:
        return sources[0][:0]
    # maximal runs of consecutive rows within one source: (source, start, stop)
    which = np.searchsorted(sizes, index, side="right") - 1
    breaks = np.flatnonzero((np.diff(index) != 1) | (np.diff(which) != 0)) + 1
    starts = np.concatenate(([0], breaks))
    stops = np.concatenate((breaks, [len(index)]))
    runs = [(int(which[a]), int(index[a] - sizes[which[a]]), int(index[b - 1] - sizes[which[a]]) + 1) for a, b in zip(starts, stops)]
    first = sources[runs[0][0]]
    keys = list(first.keys(include_nested=True, leaves_only=True))
    if len(runs) > max(64, len(index) // 16) or not all(isinstance(first.get(k), torch.Tensor) for k in keys):
        return torch.cat(list(sources), 0)[torch.from_numpy(index)]  # scattered rows or non-tensor leaves
    used = sorted({j for j, _, _ in runs})
    leaves = {j: [sources[j].get(k) for k in keys] for j in used}
    out = first.empty(batch_size=[len(index)])
    for i, k in enumerate(keys):
        pieces = [leaves[j][i][a:b] for j, a, b in runs]
        out.set(k, pieces[0].clone() if len(pieces) == 1 else torch.cat(pieces, 0))
    return out


def _called_by_add(depth: int = 8) -> bool:
    """Whether this write comes from torchrl's ``ReplayBuffer.add``, which unsqueezes one step to
    ``[1]`` before the transforms and stores what they return as a single item (so the several
    steps an episode end releases would corrupt the storage)."""
    frame = sys._getframe(1)
    for _ in range(depth):
        if frame is None:
            return False
        if frame.f_code.co_name == "add" and frame.f_globals.get("__name__", "").startswith("torchrl.data.replay_buffers"):
            return True
        frame = frame.f_back
    return False


def _run_starts(key: np.ndarray, row: np.ndarray) -> np.ndarray:
    """Indices where a new run of one stream (same key, same env row) begins."""
    change = np.empty(len(key), dtype=bool)
    change[0] = True
    np.not_equal(key[1:], key[:-1], out=change[1:])
    change[1:] |= row[1:] != row[:-1]
    return np.flatnonzero(change)


@dataclass
class _Sequence:
    """One extend call's steps as a flat sequence: R rewards, FIRST/LAST episode starts and
    ends, BRK open cuts, SRC source row of each position (-1 for context), ROW env row;
    ``run_*`` delimit each stream's run."""

    R: np.ndarray
    FIRST: np.ndarray
    LAST: np.ndarray
    BRK: np.ndarray
    SRC: np.ndarray
    ROW: np.ndarray
    run_start: np.ndarray
    run_end: np.ndarray
    run_keys: np.ndarray
    consumed: tuple = ()  # keys of the open episodes this chunk continues (removed on commit)


def _per_step(flat: TensorDictBase, key) -> np.ndarray | None:
    """``flat[key]`` as one value per step ``[N]``, or ``None`` if absent or not one per step."""
    if key not in flat.keys(include_nested=True):
        return None
    v = flat.get(key)
    if not isinstance(v, torch.Tensor) or v.numel() != flat.numel():
        return None
    return v.reshape(-1).cpu().numpy()


class RewardSmoothing(Transform):
    """Smooth ``("next", "reward")`` per episode as data is written to a replay buffer.

    ``ReplayBuffer(storage=..., transform=RewardSmoothing(RewardSmoother("gaussian")))``
    (or ``rb.append_transform(RewardSmoothing(...))``) is all a user writes. On
    ``rb.extend(data)`` (the inverse path) the transform

    - reads ``("next", "reward")`` (shape ``[*B, T]`` or ``[*B, T, 1]``, floating point) and
      the episode ends from ``("next", "done")`` (or ``terminated | truncated`` if ``done`` is
      absent), which must be bool, as torchrl writes them and as :class:`RewardSmoother`
      takes ``done`` (0/1 or float flags are refused: pass ``done.bool()``);
    - writes the smoothed reward in place and keeps the original under
      ``("next", "reward_raw")``;
    - returns the data unchanged on sample.

    Streaming: ``data`` is a chunk from a collector, ``[N]`` or ``[B, T]`` (B envs, one per
    row), and episodes span chunks. A step is written once its smoothed reward is
    final: when ``smoother.future_radius`` later steps of its episode have arrived or its
    episode has ended. Each open episode keeps at most ``past_radius`` rewards (one value
    for EMA) and ``future_radius`` pending steps, so memory and delay are O(kernel
    radius). Streams are told apart by ``("collector", "traj_ids")`` when present (an
    integer dtype; float ids are refused; any
    chunk layout works, including a ``[B, T]`` batch flattened with ``reshape(-1)``),
    otherwise by batch row: a flat ``[T]`` chunk without trajectory ids must be ONE env's
    consecutive steps, and row b of a ``[B, T]`` batch is env b in every chunk (the number
    of rows may change only after ``flush``). Several envs' steps flattened without ids
    would be smoothed as one stream across env boundaries; where the data shows this
    (a per-step ``done`` with several entries, a change in the number of rows, or, with
    torchrl's ``InitTracker``/``StepCounter``, ``"is_init"`` set or ``"step_count"``
    jumping without an episode end before it) extend raises ``ValueError``. Whatever the
    chunking, the stored rewards equal ``smoother`` applied offline per episode.

    Write with ``rb.extend``, not ``rb.add`` (refused with ``ValueError``): one step in can
    release several (when an episode ends), which ``add`` would store as one broken item.

    Output layout, which must match the storage (the transform cannot see it):

    - ``layout="auto"`` (default), for the usual ``ndim=1`` storage: ``[N]`` input (e.g. a
      collector batch flattened with ``reshape(-1)``) gives flat ``[n]``; ``[B, T]`` input
      is refused (``ValueError``), since ``[B, n]`` rows in an ``ndim=1`` storage become B
      items of shape ``[n]`` and break the next write.
    - ``layout="flat"``, for an ``ndim=1`` storage: any input gives flat ``[n]``; each row of
      ``[B, T]`` input is its own stream, so the envs' steps interleave in storage.
    - ``layout="rows"``, for ``LazyTensorStorage(N, ndim=2)`` fed ``[B, T]`` batches (fixed
      B): gives ``[B, n]``, the same number of steps per env; an env that has more steps
      ready than the others holds the surplus back (at most ``future_radius`` steps) until
      they catch up. ``[T]`` input is refused (use ``chunk.unsqueeze(0)``).

    Nothing ready gives ``None`` (``extend`` then writes nothing). Use a sampler that finds
    trajectories by ``traj_key`` or ``end_key`` (e.g. ``SliceSampler(traj_key=("collector",
    "traj_ids"))``). Data that already holds ``raw_reward_key`` (smoothed already, e.g. what
    ``flush()`` returned) is refused: it would be smoothed twice.

    ``flush(rb)`` writes the pending steps into ``rb`` exactly once, treating open episode
    ends as truncated, in the layout's shape (flat ``[n]``, or ``[B, n]`` for
    ``layout="rows"``); it clears them only after ``rb.extend`` succeeded, so if writing
    fails they are still pending. ``flush()`` returns them without writing. With
    ``future_radius == 0`` (EMA, ``uniform_past``) nothing is ever pending, so an
    episode cut by ``flush`` keeps the values written so far (its end-of-episode
    boundary mass is not added). The pending steps are part of ``state_dict()``, so a
    checkpoint resumes without losing or repeating steps.

    Rewards are read detached (a buffer stores data, not graphs), in any floating dtype
    (bfloat16 included); a smoothed reward that the reward's dtype cannot hold (float16
    overflow at an episode boundary) raises ``ValueError`` before anything is written.
    An ``extend`` this transform refuses (``ValueError``/``KeyError``) changes nothing.

    Args:
        smoother: the :class:`RewardSmoother` to apply.
        reward_key, done_key, terminated_key, truncated_key: torchrl's keys.
        raw_reward_key: where the unsmoothed reward is kept.
        traj_key: the collector's trajectory id key, used when present.
        layout: ``"auto"``, ``"flat"`` or ``"rows"`` (see above).
    """

    LAYOUTS = ("auto", "flat", "rows")
    # torchrl's InitTracker and StepCounter keys: where present, they show whether a stream
    # without trajectory ids is really one env's consecutive steps.
    init_key = "is_init"
    step_count_key = "step_count"

    def __init__(
        self,
        smoother: RewardSmoother,
        *,
        reward_key=("next", "reward"),
        done_key=("next", "done"),
        terminated_key=("next", "terminated"),
        truncated_key=("next", "truncated"),
        raw_reward_key=("next", "reward_raw"),
        traj_key=("collector", "traj_ids"),
        layout: str = "auto",
    ):
        if not isinstance(smoother, RewardSmoother):
            raise ValueError(f"smoother must be a RewardSmoother, got {type(smoother).__name__}")
        if layout not in self.LAYOUTS:
            raise ValueError(f"layout must be one of {', '.join(map(repr, self.LAYOUTS))}, got {layout!r}")
        super().__init__(in_keys=[], out_keys=[], in_keys_inv=[reward_key], out_keys_inv=[reward_key, raw_reward_key])
        self.smoother = smoother
        self.reward_key = reward_key
        self.done_key = done_key
        self.terminated_key = terminated_key
        self.truncated_key = truncated_key
        self.raw_reward_key = raw_reward_key
        self.traj_key = traj_key
        self._open: dict[int, _OpenEpisode] = {}
        self._by_traj: bool | None = None
        self.layout = layout
        # Every step held back lives in one TensorDict (few TensorDict operations per extend):
        # pending steps of open episodes, and final steps held back to keep [B, n] output.
        self._store: TensorDictBase | None = None
        self._store_raw = np.zeros(0)
        self._store_smoothed = np.zeros(0)  # smoothed reward of held-back final steps (NaN if pending)
        self._held: dict[int, np.ndarray] = {}  # env row -> held-back final steps' store rows
        self._n_rows: int | None = None  # batch rows per chunk, fixed until flush (row-keyed streams, "rows")
        self._passthrough = False

    # ------------------------------------------------------------------ env use is an error
    def _env_error(self, *args, **kwargs):
        raise RuntimeError(
            "RewardSmoothing is a replay-buffer transform: smoothing needs future rewards, "
            "which an environment step does not have. Use it as "
            "ReplayBuffer(..., transform=RewardSmoothing(smoother)), not in a TransformedEnv."
        )

    _step = _env_error
    _reset = _env_error
    _call = _env_error

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Sampling path: data is returned unchanged (it was smoothed on write)."""
        return tensordict

    @property
    def pending_steps(self) -> int:
        """Number of steps held back, waiting for future rewards."""
        return 0 if self._store is None else self._store.numel()

    # ------------------------------------------------------------------ write path
    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase | None:
        """Validate and smooth one chunk, then commit: nothing changes if this raises."""
        if self._passthrough:
            return tensordict
        rows, T = self._check_batch(tensordict)
        if rows * T == 0:
            return None
        flat = tensordict.reshape(-1)
        row = np.repeat(np.arange(rows), T)
        rewards, done = self._read_rewards(flat), self._read_done(flat)
        by_traj, key = self._stream_keys(flat, row)
        if self.layout == "rows" or not by_traj:
            self._check_rows(rows, tensordict.batch_size)
        if not by_traj:
            self._check_one_env_per_stream(flat, key, done)
        flat, key, rewards, done, row, _ = self._group_streams(flat, key, rewards, done, row, tensordict.batch_dims)
        rectangular = self.layout == "rows"
        N = len(key)
        seq = self._sequence(key, rewards, done, row, N)

        Y = self.smoother.smooth_segments(seq.R, seq.FIRST.copy(), seq.LAST, seq.BRK)
        final, closed = self._final(seq)

        # Source rows: this chunk's steps, then the store; smoothed and raw reward per source row.
        M = 0 if self._store is None else self._store.numel()
        smoothed = np.concatenate((np.full(N, np.nan), self._store_smoothed))
        out_pos = np.flatnonzero(final & (seq.SRC >= 0))
        smoothed[seq.SRC[out_pos]] = Y[out_pos]
        raw = np.concatenate((rewards, self._store_raw)) if M else rewards
        source = (flat,) if not M else (flat, self._store)

        if rectangular:
            emit, held, ready = self._equalise(seq.SRC[out_pos], seq.ROW[out_pos], rows, N)
        else:  # held-back steps (from a checkpoint of another layout) go out first
            emit = np.concatenate([N + v for v in self._held.values()] + [seq.SRC[out_pos]]).astype(np.int64)
            held, ready = np.zeros(0, dtype=np.int64), {}
        out = None
        if len(emit) == N and M == 0 and np.array_equal(emit, np.arange(N)):
            out = flat.clone(recurse=False)  # everything is final (e.g. EMA): no copy of the data
            reward = out.get(self.reward_key)
            out.set(self.raw_reward_key, reward.clone())
            out.set(self.reward_key, self._as_reward(smoothed, reward))
        elif len(emit):
            out = self._write_rewards(_take(source, emit), smoothed[emit], raw[emit])

        # commit
        self._by_traj = by_traj
        if self.layout == "rows" or not by_traj:
            self._n_rows = rows
        for k in seq.consumed:
            del self._open[k]
        keep_pending = self._remember_open_episodes(seq, Y, final, closed, N)
        self._restore_store(source, smoothed, raw, keep_pending, held, ready)
        if out is not None and rectangular:
            out = out.reshape(rows, len(emit) // rows)
        return out

    def _check_batch(self, td: TensorDictBase) -> tuple[int, int]:
        """``(rows, steps per row)`` of a chunk whose batch shape suits the layout."""
        if td.batch_dims == 0:
            raise ValueError(
                "RewardSmoothing needs data with a time dimension ([T] or [B, T]); a single step "
                "has none. Do not use rb.add(step): a step's smoothed reward is only final later, "
                "and add() writes exactly one item. Use rb.extend(step.unsqueeze(0)) or collector batches."
            )
        if td.batch_dims == 1 and td.batch_size[0] == 1 and _called_by_add():
            raise ValueError(
                "RewardSmoothing got a step from rb.add(step). Do not use rb.add: a step's smoothed reward is only "
                "final later, an episode end releases several steps at once, and add() stores what it gets as one "
                "item. Use rb.extend(step.unsqueeze(0)) or collector batches. Nothing was written"
            )
        if td.batch_dims > 2:
            raise ValueError(f"RewardSmoothing expects data of batch shape [T] or [B, T]; got {tuple(td.batch_size)}")
        if self.raw_reward_key in td.keys(include_nested=True):
            raise ValueError(
                f"the data already holds {self.raw_reward_key}: it was smoothed already (e.g. the steps "
                f"flush() returned), and smoothing it again would overwrite the raw reward with the smoothed "
                f"one. Write pending steps with flush(rb), which stores them exactly once"
            )
        shape = tuple(td.batch_size)
        if td.batch_dims == 2 and self.layout == "auto":
            raise ValueError(
                f"RewardSmoothing(layout='auto') writes flat [n] steps, for an ndim=1 storage, and got a [B, T] "
                f"batch {shape}: as [B, n] rows it would be stored as {shape[0]} items of shape [n]. Either flatten "
                f"it, rb.extend(batch.reshape(-1)), keeping the trajectory ids under {self.traj_key} (torchrl "
                f"collectors add them) so that the envs' streams stay apart; or use an ndim=2 storage, "
                f"LazyTensorStorage(N, ndim=2), with RewardSmoothing(..., layout='rows'); or pass layout='flat' "
                f"to smooth each row as its own stream and write the steps flat"
            )
        if td.batch_dims == 1 and self.layout == "rows":
            raise ValueError(
                f"RewardSmoothing(layout='rows') writes [B, n] rows for an ndim=2 storage and needs [B, T] "
                f"batches, got {shape}; for one env pass chunk.unsqueeze(0)"
            )
        return (shape[0], shape[1]) if td.batch_dims == 2 else (1, shape[0])

    def _check_rows(self, rows: int, batch_size) -> None:
        """Row-keyed streams (and ``layout="rows"``) need the same number of rows in every chunk."""
        if self._n_rows is None or rows == self._n_rows:
            return
        if self.layout == "rows":
            why = f"layout='rows' writes [B, n] rows into an ndim=2 storage, whose B is fixed"
        else:
            why = (f"without {self.traj_key}, streams are told apart by batch row (a [T] chunk is one env, row b "
                   f"of [B, T] is env b), so a chunk with another number of rows mixes the envs' streams")
        raise ValueError(
            f"RewardSmoothing got a batch of shape {tuple(batch_size)} ({rows} env row(s)) after batches with "
            f"{self._n_rows}: {why}. Keep the batch layout, give the steps trajectory ids under {self.traj_key}, "
            f"or call flush(rb) before changing it"
        )

    def _check_one_env_per_stream(self, flat: TensorDictBase, key: np.ndarray, done: np.ndarray) -> None:
        """Without trajectory ids each stream (a ``[T]`` chunk, a row of ``[B, T]``) must be one env's
        consecutive steps. Where torchrl's InitTracker (``is_init``: an episode's first step) or
        StepCounter (``step_count``) show an episode starting, or the count jumping, although the step
        before did not end one, the data holds several envs (or lost steps): refuse it."""
        init = _per_step(flat, self.init_key)
        count = _per_step(flat, self.step_count_key)
        if init is None and count is None:
            return
        follows = np.zeros(len(key), dtype=bool)  # step t continues step t-1's episode in its stream
        follows[1:] = (key[1:] == key[:-1]) & ~done[:-1]
        bad = np.zeros(len(key), dtype=bool)
        what = ""
        if init is not None:
            init = init.astype(bool)
            bad = follows & init
            starts = _run_starts(key, key)  # a stream's first step here continues its open episode, if any
            cont = starts[np.array([int(k) in self._open for k in key[starts]], dtype=bool)]
            bad[cont] |= init[cont]
            what = f"{self.init_key!r} is True (an episode starts)"
        if count is not None and not bad.any():
            bad[1:] = follows[1:] & (count[1:] != count[:-1] + 1)
            what = f"{self.step_count_key!r} does not follow on from the step before"
        if bad.any():
            t = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"at step {t} of this chunk {what}, but the step before it in the same stream did not end an "
                f"episode ({self.done_key} False). Without {self.traj_key}, RewardSmoothing takes a [T] chunk "
                f"(or each row of a [B, T] batch) as one env's consecutive steps, so this looks like several "
                f"envs' steps flattened together, which would be smoothed as one stream across the env boundary. "
                f"Keep the trajectory ids under {self.traj_key} (torchrl collectors add them), or pass [B, T] "
                f"batches, one env per row (layout='rows' or 'flat'); if an env was reset on purpose, mark the "
                f"step before as done or call flush(rb) first"
            )

    def _stream_keys(self, flat: TensorDictBase, row: np.ndarray) -> tuple[bool, np.ndarray]:
        """Whether streams are keyed by trajectory id, and which stream each step belongs to: its
        trajectory id if the data has one, else its env row."""
        by_traj = self.traj_key in flat.keys(include_nested=True)
        if self._by_traj is not None and by_traj != self._by_traj:
            raise ValueError(
                f"RewardSmoothing saw data {'with' if by_traj else 'without'} {self.traj_key} after data "
                f"{'with' if self._by_traj else 'without'} it; streams must be identified the same way throughout"
            )
        if not by_traj:
            return False, row.astype(np.int64)
        ids = flat.get(self.traj_key)
        if ids.shape not in (flat.batch_size, flat.batch_size + (1,)):
            raise ValueError(f"{self.traj_key} must have shape [N] or [N, 1] per step, got {tuple(ids.shape)}")
        if ids.dtype == torch.bool or ids.is_floating_point() or ids.is_complex():
            raise ValueError(
                f"{self.traj_key} must be integer trajectory ids (an integer dtype, as torchrl collectors write "
                f"int64), got dtype {ids.dtype}: float ids would be truncated and NaN ids have no stream"
            )
        return True, ids.reshape(-1).cpu().numpy().astype(np.int64)

    def _group_streams(self, flat, key, rewards, done, row, batch_dims: int):
        """Make each stream's steps one contiguous run (they are, for collector batches);
        a flat batch that interleaves streams is stably sorted by stream. Returns the
        (possibly reordered) arrays and whether they were reordered."""
        starts = _run_starts(key, row)
        if len(np.unique(key[starts])) == len(starts):
            return flat, key, rewards, done, row, False
        if batch_dims == 2:
            raise ValueError(f"{self.traj_key} must not repeat across envs of a [B, T] batch")
        order = np.argsort(key, kind="stable")  # each trajectory's steps together, in time order
        return flat[torch.from_numpy(order)], key[order], rewards[order], done[order], row[order], True

    def _sequence(self, key, rewards, done, row, N) -> "_Sequence":
        """The chunk as one flat sequence to smooth: every run of a continuing stream is
        preceded by its open episode's context and pending steps (read, not yet removed)."""
        run_start = _run_starts(key, row)
        run_end = np.concatenate((run_start[1:] - 1, [len(key) - 1]))
        run_keys = key[run_start]
        # Steps after an episode end, and the first step of a stream with no open episode, start episodes.
        first = np.concatenate(([False], done[:-1]))
        has_state = np.array([int(k) in self._open for k in run_keys], dtype=bool)
        first[run_start] = ~has_state
        brk = np.zeros_like(done)
        brk[run_end] = ~done[run_end]  # an open run end: cut without an episode end
        src = np.arange(N)
        consumed = tuple(int(k) for k in run_keys[has_state])
        ins_at, ins_rew, ins_first, ins_src = [], [], [], []
        for k, s in zip(consumed, run_start[has_state]):
            ep = self._open[k]
            ins_at.append(np.full(len(ep.rewards), s))
            ins_rew.append(ep.rewards)
            ins_first.append(ep.first)
            ins_src.append(np.concatenate((np.full(ep.n_context, -1), N + ep.rows)))  # -1: context, already written
        if not ins_at:
            return _Sequence(rewards, first, done, brk, src, row, run_start, run_end, run_keys)
        at = np.concatenate(ins_at)
        return _Sequence(
            R=np.insert(rewards, at, np.concatenate(ins_rew)),
            FIRST=np.insert(first, at, np.concatenate(ins_first)),
            LAST=np.insert(done, at, False),
            BRK=np.insert(brk, at, False),
            SRC=np.insert(src, at, np.concatenate(ins_src)),
            ROW=np.insert(row, at, row[at]),
            # a run's own prefix opens it; the prefixes of earlier runs shift it right
            run_start=run_start + np.searchsorted(at, run_start, side="left"),
            run_end=run_end + np.searchsorted(at, run_start, side="right"),
            run_keys=run_keys,
            consumed=consumed,
        )

    def _final(self, seq: "_Sequence") -> tuple[np.ndarray, np.ndarray]:
        """A step is final when its episode ends within the data (``closed``) or
        ``future_radius`` later steps of its run follow it."""
        n = len(seq.R)
        end_of = np.repeat(seq.run_end, seq.run_end - seq.run_start + 1)
        idx = np.where(seq.LAST, np.arange(n), n)
        closed = np.minimum.accumulate(idx[::-1])[::-1] <= end_of
        return closed | (end_of - np.arange(n) >= self.smoother.future_radius), closed

    def _equalise(self, out_src: np.ndarray, out_row: np.ndarray, rows: int, N: int):
        """Release the same number of steps per env, holding back the surplus (at most
        ``future_radius`` steps per env) until the other envs catch up.

        Returns the source rows to emit (env-major), those to hold back, and the held-back
        rows per env (source rows; the new ``_ready``)."""
        none = np.zeros(0, dtype=np.int64)
        per_row = [np.concatenate((N + self._held.get(b, none), out_src[out_row == b])) for b in range(rows)]
        n = min(len(p) for p in per_row)
        emit = np.concatenate([p[:n] for p in per_row]).astype(np.int64)
        held_rows = [p[n:] for p in per_row]
        ready = {b: h for b, h in enumerate(held_rows) if len(h)}
        return emit, np.concatenate(held_rows).astype(np.int64), ready

    def _restore_store(self, source, smoothed, raw, keep_pending: np.ndarray, held: np.ndarray, ready: dict) -> None:
        """Gather every step that stays held back into one new store, renumbering rows
        (``ready``: env row -> source rows of its held-back final steps)."""
        keep = np.concatenate((keep_pending, held)).astype(np.int64)
        new_row = np.full(len(smoothed), -1)
        new_row[keep] = np.arange(len(keep))
        for ep in self._open.values():
            ep.rows = new_row[ep.rows]
        self._held = {b: new_row[v] for b, v in ready.items()}
        if len(keep):
            self._store = _take(source, keep)
            self._store_smoothed = smoothed[keep]
            self._store_raw = raw[keep]
        else:
            self._store, self._store_smoothed, self._store_raw = None, np.zeros(0), np.zeros(0)

    def _remember_open_episodes(self, seq: "_Sequence", Y, final, closed, N) -> np.ndarray:
        """Record each still-open episode's context and pending steps; returns the source rows
        of all pending steps (including open episodes of streams absent from this chunk).
        Afterwards ``ep.rows`` hold source rows, renumbered by :meth:`_restore_store`."""
        R, FIRST, SRC = seq.R, seq.FIRST, seq.SRC
        k_past = self.smoother.past_radius
        ema = self.smoother.kernel.is_recursive
        keep = []
        for ep in self._open.values():  # streams that did not step this time
            ep.rows = N + ep.rows
            keep.append(ep.rows)
        for k, s, e in zip(seq.run_keys, seq.run_start, seq.run_end):
            if closed[e]:
                continue  # the stream's last episode ended: nothing to carry
            firsts = np.flatnonzero(FIRST[s : e + 1])
            ep0 = s + (firsts[-1] if len(firsts) else 0)
            n_pend = int((~final[ep0 : e + 1]).sum())
            written_end = e + 1 - n_pend  # first pending position
            if ema:
                # the recurrence state y carries the whole past: y / (1 - alpha) as a pseudo-reward
                ctx_r = np.array([Y[written_end - 1] / (1.0 - self.smoother.kernel.alpha)]) if written_end > ep0 else np.zeros(0)
                ctx_f = np.zeros(len(ctx_r), dtype=bool)
            else:
                c0 = max(ep0, written_end - int(k_past))
                ctx_r, ctx_f = R[c0:written_end], FIRST[c0:written_end]
            pend_src = SRC[written_end : e + 1]
            keep.append(pend_src)
            self._open[int(k)] = _OpenEpisode(
                rewards=np.concatenate([ctx_r, R[written_end : e + 1]]),
                first=np.concatenate([ctx_f, FIRST[written_end : e + 1]]),
                n_context=len(ctx_r),
                rows=pend_src,
                env=int(seq.ROW[e]),
            )
        return np.concatenate(keep).astype(np.int64) if keep else np.zeros(0, dtype=np.int64)

    # ------------------------------------------------------------------ flush
    def flush(self, rb=None) -> TensorDictBase | None:
        """Write every pending step exactly once, treating each open episode as truncated at
        its last step; the pending steps are cleared only once they are written.

        Args:
            rb: the replay buffer to write into (torchrl gives a transform no link to its
                buffer); if ``None`` the steps are only returned (and no longer pending).

        Returns:
            The flushed steps, flat ``[n]`` (``[B, n]`` for ``layout="rows"``: each env's
            steps in time order), or ``None`` if nothing was pending.

        Raises:
            ValueError: ``rb``'s storage does not match the layout (``ndim=2`` needs
                ``layout="rows"``), or a smoothed reward overflows its dtype. Whatever
                ``rb.extend`` raises propagates; in every case the steps stay pending.
        """
        if self._store is None:
            self._open.clear()  # nothing pending (EMA, uniform_past): the open episodes are simply cut
            self._held, self._n_rows = {}, None
            return None
        self._check_storage(rb)
        smoothed = self._store_smoothed.copy()
        eps = [e for e in self._open.values() if len(e.rows)]
        if eps:
            R = np.concatenate([e.rewards for e in eps])
            FIRST = np.concatenate([e.first for e in eps])
            LAST = np.zeros(len(R), dtype=bool)
            LAST[np.cumsum([len(e.rewards) for e in eps]) - 1] = True
            pend = np.concatenate([np.arange(len(e.rewards)) >= e.n_context for e in eps])
            Y = self.smoother.smooth_segments(R, FIRST, LAST, np.zeros_like(LAST))
            smoothed[np.concatenate([e.rows for e in eps])] = Y[pend]
        none = np.zeros(0, dtype=np.int64)
        if self.layout == "rows":  # per env: its held-back final steps, then its pending ones
            B = self._n_rows or 1 + max([e.env for e in eps] + list(self._held))
            per_env = [np.concatenate([self._held.get(b, none)] + [e.rows for e in eps if e.env == b]) for b in range(B)]
            if len({len(p) for p in per_env}) != 1:
                raise ValueError(
                    f"flush() cannot write [B, n] rows: the envs hold {[len(p) for p in per_env]} steps (a batch of "
                    f"another shape was written); nothing was flushed"
                )
            order = np.concatenate(per_env).astype(np.int64)
        else:
            order = np.concatenate([*self._held.values(), *[e.rows for e in eps], none]).astype(np.int64)
        out = self._write_rewards(_take((self._store,), order), smoothed[order], self._store_raw[order])
        if self.layout == "rows":
            out = out.reshape(B, len(order) // B)
        if rb is not None:
            self._passthrough = True
            try:
                rb.extend(out)
            finally:
                self._passthrough = False
        self._open.clear()
        self._held, self._n_rows = {}, None
        self._store, self._store_smoothed, self._store_raw = None, np.zeros(0), np.zeros(0)
        return out

    def _check_storage(self, rb) -> None:
        """``rb`` is a buffer (or ``None``) whose storage takes what the layout writes: ``[B, n]``
        (ndim 2) or ``[n]`` (ndim 1)."""
        if rb is not None and not callable(getattr(rb, "extend", None)):
            raise ValueError(
                f"flush(rb): rb must be the replay buffer to write into (with an extend method) or None, got "
                f"{type(rb).__name__}. Nothing was flushed"
            )
        ndim = getattr(getattr(rb, "storage", None), "ndim", None)
        want = 2 if self.layout == "rows" else 1
        if ndim is not None and ndim != want:
            raise ValueError(
                f"flush(rb): the buffer's storage has ndim={ndim}, but RewardSmoothing(layout={self.layout!r}) "
                f"writes {'[B, n] rows (ndim=2)' if want == 2 else 'flat [n] steps (ndim=1)'}; use layout='rows' "
                f"with an ndim=2 storage and 'auto' or 'flat' with an ndim=1 storage. Nothing was flushed"
            )

    # ------------------------------------------------------------------ keys
    def _read_rewards(self, flat: TensorDictBase) -> np.ndarray:
        if self.reward_key not in flat.keys(include_nested=True):
            raise KeyError(f"RewardSmoothing needs the reward under {self.reward_key}; the data has none")
        r = flat.get(self.reward_key)
        if r.shape not in (flat.batch_size, flat.batch_size + (1,)):
            raise ValueError(f"{self.reward_key} must have shape [N] or [N, 1] per step, got {tuple(r.shape)}")
        if not r.is_floating_point():
            raise ValueError(f"{self.reward_key} must be floating point, got {r.dtype}")
        r = r.detach().reshape(-1).to(device="cpu", dtype=torch.float64).numpy()  # any float dtype (bfloat16 too)
        if not np.all(np.isfinite(r)):
            raise ValueError(f"{self.reward_key} must be finite; found NaN or inf")
        return r

    def _read_done(self, flat: TensorDictBase) -> np.ndarray:
        keys = flat.keys(include_nested=True)
        present = [k for k in (self.done_key, self.terminated_key, self.truncated_key) if k in keys]
        if not present:
            raise KeyError(
                f"RewardSmoothing needs episode ends under {self.done_key} (or {self.terminated_key} / {self.truncated_key})"
            )
        for k in present:
            value = flat.get(k)
            if not isinstance(value, torch.Tensor) or value.dtype != torch.bool:
                raise ValueError(
                    f"{k} must be a bool tensor (True at an episode's last step), as torchrl writes it and as "
                    f"RewardSmoother's done takes it; got {getattr(value, 'dtype', type(value).__name__)}. "
                    f"Convert it with done.bool() if 0/1 is what you mean"
                )
            shape = tuple(value.shape)
            if shape not in (tuple(flat.batch_size), tuple(flat.batch_size) + (1,)):
                raise ValueError(
                    f"{k} must have shape [N] or [N, 1] per step (one env per step), got {shape}: several entries "
                    f"per step usually mean several envs (or agents) in one row, whose streams would be mixed; "
                    f"pass [B, T] batches with one env per row, or flatten with trajectory ids under {self.traj_key}"
                )
        if self.done_key in keys:
            return flat.get(self.done_key).reshape(-1).cpu().numpy().copy()
        d = np.zeros(flat.numel(), dtype=bool)
        for k in present:
            d |= flat.get(k).reshape(-1).cpu().numpy()
        return d

    def _as_reward(self, smoothed: np.ndarray, reward: torch.Tensor) -> torch.Tensor:
        """``smoothed`` in ``reward``'s dtype, device and shape; refuses values the dtype cannot hold."""
        out = torch.from_numpy(smoothed).to(dtype=reward.dtype)
        if not bool(torch.isfinite(out).all()):
            peak = float(np.max(np.abs(smoothed)))
            raise ValueError(
                f"smoothed {self.reward_key} overflow {reward.dtype}: a smoothed value reaches {peak:.6g} (the kernel "
                f"mass clipped onto an episode's first or last step can exceed the largest reward); store the reward "
                f"as float32 or float64, or rescale it. Nothing was written"
            )
        return out.to(device=reward.device).reshape(reward.shape)

    def _write_rewards(self, out: TensorDictBase, smoothed: np.ndarray, raw: np.ndarray) -> TensorDictBase:
        """``out`` is a fresh gather: its reward tensor becomes the raw copy, then the smoothed one is set."""
        reward = out.get(self.reward_key)
        new = self._as_reward(smoothed, reward)
        out.set(self.raw_reward_key, reward)
        out.set(self.reward_key, new)
        return out

    # ------------------------------------------------------------------ checkpoints
    def get_extra_state(self) -> dict:
        """Held-back steps and open episodes, as plain tensors (loadable with ``weights_only=True``)."""
        store = self._store
        return {
            "by_traj": self._by_traj,
            "n_rows": self._n_rows,
            "store": None if store is None else {"batch_size": list(store.batch_size), "data": store.to_dict()},
            "store_smoothed": torch.from_numpy(self._store_smoothed.copy()),
            "store_raw": torch.from_numpy(np.asarray(self._store_raw, dtype=np.float64).copy()),
            "ready": {b: torch.from_numpy(v.copy()) for b, v in self._held.items()},
            "open": {
                k: {"rewards": torch.from_numpy(e.rewards.copy()), "first": torch.from_numpy(e.first.copy()),
                    "n_context": e.n_context, "rows": torch.from_numpy(np.asarray(e.rows, dtype=np.int64).copy()),
                    "env": e.env}
                for k, e in self._open.items()
            },
        }

    def set_extra_state(self, state: dict) -> None:
        self._by_traj = state["by_traj"]
        self._n_rows = state.get("n_rows")  # absent in checkpoints written before it existed
        st = state["store"]
        self._store = None if st is None else TensorDict(st["data"], batch_size=st["batch_size"])
        self._store_smoothed = state["store_smoothed"].numpy().copy()
        self._store_raw = state["store_raw"].numpy().copy()
        self._held = {int(b): v.numpy().copy() for b, v in state["ready"].items()}
        self._open = {
            int(k): _OpenEpisode(v["rewards"].numpy().astype(np.float64), v["first"].numpy().astype(bool),
                                 int(v["n_context"]), v["rows"].numpy().astype(np.int64),
                                 int(v.get("env", 0 if self._by_traj else k)))
            for k, v in state["open"].items()
        }

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.smoother!r}, pending_steps={self.pending_steps})"
