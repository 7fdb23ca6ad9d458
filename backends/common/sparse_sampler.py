"""Oversampling of sparse rewards: the DreamSmooth paper's replay ablation (Fig. 10) for any backend.

The reference (vint-1/dreamsmooth, ``embodied/replay/selectors.py`` ``PrioritizeSparseReward``, read
not copied) keeps, next to the list of all replay sequences, the list of sequences in which some step
has ``|reward| >= thresh``; each sample draws from that list with probability ``p`` (if it is not
empty) and uniformly from all sequences otherwise. Its sequences are every window of ``batch_length``
consecutive steps of one env (stride 1), so "uniformly" is uniform over windows. The paper's runs
used ``p = 0.5`` (the config default is 0.1) and ``thresh = 50`` (500 for Earthmoving, whose goal
reward is larger). A sampled sequence therefore contains a sparse reward with probability
``p + (1 - p) q`` where ``q`` is the fraction of all windows that contain one (~``p`` when sparse
rewards are rare).

Which reward: the reference's smoothing wrapper (``embodied/core/smoothing.py``) sits *outside* the
replay and hands it steps whose ``reward`` is already smoothed (the raw one moved to
``reward_raw``), so the threshold is applied to the **smoothed** reward. With Gaussian sigma 3 a
300 reward peaks at ~40 after smoothing, below 50: combined with smoothing, the reference's setting
finds no sparse window and samples uniformly. The paper's Fig. 10 runs oversampling *without*
smoothing, where the two are the same. ``reward="raw"`` thresholds the raw reward instead.

:class:`SparseOversamplingSampler` is torchrl's :class:`SliceSampler` (same trajectory boundaries,
same interleaved-stream index for several envs, same output) with the window choice replaced by
the mixture above. It reads the stored reward column on each sample (a view, no copy of
observations), which is O(stored entries), as the parent's boundary search is.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import torch
from torchrl.data.replay_buffers import SliceSampler

from .torchrl_private import finalize_slice_index, fragmented_runs, sampler_generator, slice_batch_shape

#: which stored reward the threshold applies to: the smoothed one (the reference) or the raw one
REWARD_KEYS = {"smoothed": ("next", "reward"), "raw": ("next", "reward_raw")}
#: the config keys (``replay.<key>``) that :func:`from_config` reads
CONFIG_KEYS = ("oversample_sparse", "sparse_threshold", "sparse_reward")


@dataclass(frozen=True)
class SparseOversampling:
    """``fraction`` (the reference's ``replay_priority_p``, in [0, 1)): probability that a window is
    drawn from the windows holding a step with ``|reward| >= threshold`` (``replay_priority_thresh``,
    in reward units, > 0); ``reward``: ``"smoothed"`` (the reference) or ``"raw"``."""

    fraction: float
    threshold: float = 50.0
    reward: str = "smoothed"

    def __post_init__(self):
        if isinstance(self.fraction, bool) or not 0.0 <= float(self.fraction) < 1.0:
            raise ValueError(f"replay.oversample_sparse must be a probability in [0, 1), got {self.fraction!r}")
        if isinstance(self.threshold, bool) or not float(self.threshold) > 0.0:
            raise ValueError(f"replay.sparse_threshold must be a reward magnitude > 0, got {self.threshold!r}")
        if self.reward not in REWARD_KEYS:
            raise ValueError(f"replay.sparse_reward must be one of {list(REWARD_KEYS)}, got {self.reward!r}")

    @property
    def reward_key(self) -> tuple[str, str]:
        return REWARD_KEYS[self.reward]


def from_config(replay: Mapping | None) -> SparseOversampling | None:
    """The harness's ``replay`` config group -> a :class:`SparseOversampling`, or ``None`` when
    ``replay.oversample_sparse`` is 0 / null / absent (plain uniform windows). Unknown keys are
    refused, naming the allowed ones."""
    if not replay:
        return None
    replay = dict(replay)
    unknown = sorted(set(replay) - set(CONFIG_KEYS))
    if unknown:
        raise ValueError(f"replay: unknown keys {unknown}; allowed: {', '.join(CONFIG_KEYS)}")
    fraction = replay.get("oversample_sparse")
    if fraction is None or (not isinstance(fraction, bool) and fraction == 0):
        return None
    if isinstance(fraction, bool) or not isinstance(fraction, (int, float)):
        raise ValueError(f"replay.oversample_sparse must be a probability in [0, 1), got {fraction!r}")
    threshold = replay.get("sparse_threshold")
    return SparseOversampling(fraction=float(fraction), threshold=50.0 if threshold is None else threshold,
                              reward=str(replay.get("sparse_reward") or "smoothed"))


class SparseOversamplingSampler(SliceSampler):
    """:class:`SliceSampler` (``strict_length``, ``batch_time`` output) whose windows are drawn as the
    reference's ``PrioritizeSparseReward``: with probability ``option.fraction`` uniformly among
    the valid windows that hold a sparse reward, otherwise uniformly among all valid windows.

    ``count_from``: entries ``count_from..slice_len-1`` of a window are its training steps (the
    replay's windows are ``length + 1`` entries whose first one only supplies the root observation,
    so the replay passes 1); only their rewards make a window sparse. Other keyword arguments are
    SliceSampler's (``traj_key``, ``fragmented``/``step_key`` for interleaved streams).

    ``last_sparse_fraction`` after a sample: the fraction of its windows that hold a sparse reward
    (the loop can log it); ``last_natural_fraction``: the fraction of all valid windows that do.
    """

    def __init__(self, option: SparseOversampling, *, slice_len: int, count_from: int = 0, **kwargs):
        if not 0 <= int(count_from) < int(slice_len):
            raise ValueError(f"count_from must be in [0, slice_len={slice_len}), got {count_from}")
        super().__init__(slice_len=int(slice_len), strict_length=True, output_layout="batch_time", **kwargs)
        self.option = option
        self.count_from = int(count_from)
        self.last_sparse_fraction = float("nan")
        self.last_natural_fraction = float("nan")

    # ------------------------------------------------------------------ trajectories as packed runs
    # torchrl's ``SliceSampler.sample`` (kept: it applies the batch-size multiplier and warns on short
    # batches; torchrl refuses fragmented subclasses that override it) finds the trajectories and
    # calls ``_sample_fragmented`` (interleaved streams) or ``_sample_slices`` (contiguous ones): both
    # are replaced here by the same window choice on "packed runs".

    def _sample_fragmented(self, storage, batch_size: int):
        seq_length, num_slices = slice_batch_shape(self, batch_size)
        slots, offsets, lengths = fragmented_runs(self, storage)
        return self._sample_packed(storage, slots, offsets, lengths, seq_length, num_slices)

    def _sample_slices(self, lengths, start_idx, stop_idx, seq_length, num_slices, storage_length, traj_idx=None, *,
                       storage):
        if traj_idx is not None:
            raise NotImplementedError("SparseOversamplingSampler chooses its windows itself (no traj_idx)")
        lengths = lengths.long()
        offsets = torch.cumsum(lengths, 0) - lengths
        within = torch.arange(int(lengths.sum()), device=lengths.device) - torch.repeat_interleave(offsets, lengths)
        slots = (torch.repeat_interleave(start_idx[:, 0].long(), lengths) + within) % int(storage_length)
        return self._sample_packed(storage, slots, offsets, lengths, int(seq_length), int(num_slices))

    def window_starts(self, storage, slots, offsets, lengths, seq_length: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Packed runs ``(slots [N], offsets [R], lengths [R])`` (storage slots in trajectory order; run
        ``r`` is ``slots[offsets[r] : offsets[r] + lengths[r]]``) -> every valid window's packed start
        ``[W]`` and whether that window holds a sparse reward ``[W]`` (bool)."""
        counts = (lengths - seq_length + 1).clamp_min(0)
        total = int(counts.sum())
        if total == 0:
            raise RuntimeError(f"no trajectory in the replay holds a window of {seq_length} entries "
                               f"(longest: {int(lengths.max()) if lengths.numel() else 0})")
        starts = torch.repeat_interleave(offsets, counts) + torch.arange(total, device=offsets.device) \
            - torch.repeat_interleave(torch.cumsum(counts, 0) - counts, counts)
        reward = storage[:][self.option.reward_key].reshape(storage.shape[0], -1)[:, 0]
        spike = (reward[slots.to(reward.device)].abs() >= float(self.option.threshold)).to(torch.long).cpu()
        cum = torch.cat([torch.zeros(1, dtype=torch.long), torch.cumsum(spike, 0)])
        s = starts.cpu()
        sparse = (cum[s + seq_length] - cum[s + self.count_from]) > 0
        return starts, sparse.to(starts.device)

    def _sample_packed(self, storage, slots, offsets, lengths, seq_length: int, num_slices: int):
        starts, sparse = self.window_starts(storage, slots, offsets, lengths, seq_length)
        device = starts.device
        pick = torch.randint(starts.numel(), (num_slices,), generator=sampler_generator(self)).to(device)
        chosen, hit = starts[pick], sparse[pick]
        sparse_starts = starts[sparse]
        if sparse_starts.numel():  # the reference falls back to uniform while no sparse window exists
            prioritized = (torch.rand(num_slices, generator=sampler_generator(self)) < float(self.option.fraction)).to(device)
            pick_sparse = torch.randint(sparse_starts.numel(), (num_slices,), generator=sampler_generator(self)).to(device)
            chosen = torch.where(prioritized, sparse_starts[pick_sparse], chosen)
            hit = hit | prioritized
        self.last_sparse_fraction = float(hit.double().mean())
        self.last_natural_fraction = float(sparse.double().mean())
        packed = chosen.unsqueeze(1) + torch.arange(seq_length, device=device)
        index = slots[packed].reshape(-1, 1)
        return finalize_slice_index(self, index=index, num_slices=num_slices, seq_length=seq_length,
                                    target_seq_length=None, mask_flat=None, storage=storage)

    def __repr__(self) -> str:
        o = self.option
        return (f"{type(self).__name__}(fraction={o.fraction}, threshold={o.threshold}, reward={o.reward!r}, "
                f"slice_len={self.slice_len}, traj_key={self.traj_key!r}, fragmented={self.fragmented})")
