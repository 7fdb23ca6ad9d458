"""Incremental replay-buffer checkpoints: each checkpoint writes only the steps stored since the last.

torchrl's ``ReplayBuffer.dumps`` writes the whole storage at every checkpoint: for the paper's
1e6-step pixel replay that is about 25 GB per checkpoint, and as much again on disk while the
atomic swap of :mod:`.checkpoint` holds the old and the new copy. A round-robin replay buffer is
append-only in write order, so its content is fixed by the sequence of writes: :class:`ReplayLog`
keeps that sequence as *segments*, files ``<dir>/seg_<first>_<end>.pt`` holding the steps with
global write numbers ``first .. end - 1`` (a TensorDict of ``end - first`` steps, exactly as
stored, i.e. after the buffer's write transforms such as reward smoothing).

Use it through :mod:`.checkpoint` as the buffer object: ``checkpoint.save(run_dir, state,
buffers={"replay": log})`` calls :meth:`dumps`, which appends one segment with the steps written
since the previous call and writes the list of segments the checkpoint needs (``log.json``) into
the checkpoint itself, so the list is swapped in atomically with the rest of the checkpoint.
``checkpoint.load(run_dir, buffers={"replay": log})`` calls :meth:`loads`, which writes the listed
segments back into the buffer (storage slots, write cursor and write count as they were, so a
resumed run samples from the same storage) and ignores segments the checkpoint does not list
(written by a save that crashed before its swap). After each successful save the run calls
:meth:`prune`, which deletes the segments whose steps have all been overwritten in the buffer and
the unlisted ones.

OUR OWN CODE: torchrl 0.15 has no incremental dump of a buffer (its checkpointers write whole
storages). Writes go through ``rb._extend`` (torchrl's write path without the write transforms:
the steps are already transformed) with the writer's ``_cursor`` / ``_write_count`` set first.
"""

from __future__ import annotations

import json
import os
import pathlib
import re
import shutil

import torch

from . import checkpoint

LIST_FILE = "log.json"
_SEGMENT = re.compile(r"^seg_(\d+)_(\d+)\.pt$")


def _segment_name(first: int, end: int) -> str:
    return f"seg_{first:015d}_{end:015d}.pt"


def _fsync_dir(path: pathlib.Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class ReplayLog:
    """The write history of ``rb`` (a torchrl ``ReplayBuffer`` with the default round-robin writer
    and a tensor storage) in ``directory``, for incremental checkpoints (see the module docstring).

    Args:
        rb: the buffer; its capacity is ``rb.storage.max_size`` steps.
        directory: where the segments live, outside the checkpoint directory (e.g.
            ``run_dir / "replay_log"``); created if missing.
    """

    def __init__(self, rb, directory):
        self.rb = rb
        self.directory = pathlib.Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self._segments: list[tuple[int, int]] = []  # (first, end) in write order, as on disk
        # global write number g sits in storage slot (g - offset) % capacity: 0 unless the buffer
        # was refilled into a different capacity (a run extended to more steps)
        self.offset = 0

    @property
    def capacity(self) -> int:
        return int(self.rb.storage.max_size)

    @property
    def written(self) -> int:
        """Steps ever written to the buffer (torchrl's write count)."""
        return int(self.rb._writer._write_count)

    def _path(self, first: int, end: int) -> pathlib.Path:
        return self.directory / _segment_name(first, end)

    def _on_disk(self) -> list[tuple[int, int]]:
        found = []
        for p in self.directory.iterdir():
            m = _SEGMENT.match(p.name)
            if m:
                found.append((int(m.group(1)), int(m.group(2))))
        return sorted(found)

    # ------------------------------------------------------------------ save
    def dumps(self, path) -> None:
        """Append the steps written since the previous call as a segment (fsynced), then write
        the list of the segments holding the buffer's current content to ``path/log.json``.
        (Called by :func:`.checkpoint.save` with a path inside the new checkpoint.)"""
        written, capacity = self.written, self.capacity
        last = self._segments[-1][1] if self._segments else 0
        if written < last:
            raise RuntimeError(f"the buffer holds {written} writes but the log already has {last}")
        first = max(last, written - capacity)  # older steps were overwritten before this save
        if written > first:
            index = (torch.arange(first, written) - self.offset) % capacity
            data = self.rb.storage.get(index)
            tmp = self.directory / (_segment_name(first, written) + ".tmp")
            with open(tmp, "wb") as f:
                torch.save(data, f)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self._path(first, written))
            _fsync_dir(self.directory)
            self._segments.append((first, written))
        held = len(self.rb)
        needed = [s for s in self._segments if s[1] > written - held]
        path = pathlib.Path(path)
        path.mkdir(parents=True, exist_ok=True)
        listing = {
            "written": written, "held": held, "capacity": capacity, "offset": self.offset,
            "segments": [list(s) for s in needed],
        }
        (path / LIST_FILE).write_text(json.dumps(listing))

    def prune(self) -> list[str]:
        """Delete segments whose steps have all been overwritten in the buffer, and files no
        checkpoint lists (segments of a save that crashed before its swap, half-written ones).
        Only the run that saves calls it, after the checkpoint that made them unnecessary has been
        saved (so a reader loading a live run's buffer never deletes the segment a save is about
        to list). Returns the deleted file names."""
        oldest_held = self.written - len(self.rb)
        gone = [s for s in self._segments if s[1] <= oldest_held]
        self._segments = [s for s in self._segments if s not in gone]
        deleted = []
        for s in gone + [s for s in self._on_disk() if s not in self._segments and s not in gone]:
            self._path(*s).unlink(missing_ok=True)
            deleted.append(_segment_name(*s))
        for tmp in self.directory.glob("seg_*.pt.tmp"):
            tmp.unlink(missing_ok=True)
            deleted.append(tmp.name)
        return deleted

    # ------------------------------------------------------------------ load
    def loads(self, path) -> None:
        """Refill the (empty) buffer from the segments listed in ``path/log.json``: the steps the
        checkpoint's buffer held, at the storage slots, write cursor and write count they had. Into
        a buffer of a larger capacity (a run extended to more steps) they go to slots 0, 1, ...
        in write order. Segments not listed are ignored (and left for :meth:`prune`)."""
        if not (pathlib.Path(path) / LIST_FILE).exists():
            # a whole-buffer dump of torchrl (checkpoints written before this log existed): load
            # it as it is; the next save writes the buffer's content as the log's first segment
            if not any(pathlib.Path(path).iterdir()):
                raise FileNotFoundError(f"{path} holds neither a replay log listing nor a torchrl buffer dump")
            self.rb.loads(str(path))
            self._segments = []
            return
        listing = json.loads((pathlib.Path(path) / LIST_FILE).read_text())
        written, saved_capacity = int(listing["written"]), int(listing["capacity"])
        segments = [tuple(int(v) for v in s) for s in listing["segments"]]
        if len(self.rb):
            raise RuntimeError("ReplayLog.loads needs an empty buffer")
        capacity = self.capacity
        held = int(listing["held"])
        if held > capacity:
            raise ValueError(
                f"the checkpoint's buffer held {held} steps; a buffer of capacity {capacity} cannot "
                f"take them (use a capacity >= {saved_capacity})"
            )
        # files not listed (from a save that did not complete) are left for prune(): this may be a
        # reader of a live run, whose next checkpoint is about to list them
        start = written - held
        self.offset = int(listing.get("offset", 0)) if capacity == saved_capacity else start
        expected = start
        writer = self.rb._writer
        writer._cursor = (start - self.offset) % capacity
        writer._write_count = start
        for first, end in segments:
            if end <= start:
                continue
            if first > expected:
                raise RuntimeError(f"replay log in {self.directory} misses steps {expected}..{first - 1}")
            file = self._path(first, end)
            if not file.exists():
                raise FileNotFoundError(f"replay log segment {file} listed by the checkpoint is missing")
            data = torch.load(file, weights_only=False)
            lo = max(first, expected) - first
            self.rb._extend(data[lo:])
            expected = end
        if expected != written:
            raise RuntimeError(f"replay log in {self.directory} ends at step {expected}, the checkpoint at {written}")
        self._segments = segments


def load_run(run_dir, rb, map_location="cpu") -> tuple[dict | None, ReplayLog]:
    """A run's checkpoint state (``None`` if it has none) with ``rb`` refilled from its replay log,
    and the :class:`ReplayLog` to save through (``run_dir/replay_log``). The checkpoint is read
    once. Without a checkpoint, segments an earlier run left in that folder are removed."""
    run_dir = pathlib.Path(run_dir)
    log = ReplayLog(rb, run_dir / "replay_log")
    state = checkpoint.load(run_dir, buffers={"replay": log}, map_location=map_location)
    if state is None:
        shutil.rmtree(log.directory, ignore_errors=True)
        log = ReplayLog(rb, run_dir / "replay_log")
    return state, log
