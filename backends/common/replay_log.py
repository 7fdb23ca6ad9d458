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
:meth:`prune`, which deletes the segments that neither this checkpoint nor any older generation
the run keeps (:func:`.checkpoint.listed_files`) lists: overwritten steps, and segments of saves
that crashed before their swap.

Integrity: each segment's size and sha256 are taken when it is written and listed both in
``log.json`` (``files``) and, through :meth:`manifest_files`, in the checkpoint's manifest, which
:func:`.checkpoint.load` verifies before trusting the checkpoint. :meth:`loads` checks the listing
itself (a damaged or inconsistent ``log.json``, a missing, truncated or wrong-length segment) and
every error names the file. Segments are read with ``torch.load(weights_only=True)``
(:mod:`.safe_load`): one holding anything but a TensorDict of tensors raises
:class:`~.checkpoint.UnsafeCheckpointError` naming it; loading runs no code.

Readers (:func:`load_run`, :meth:`ReplayLog.loads`) write and delete nothing: a reader beside a
live run never removes what that run is writing. Only the run that saves (holding its run lock,
:mod:`.run_lock`) deletes files: :meth:`ReplayLog.dumps` (its first call removes the segments no
kept checkpoint lists, e.g. those of a run killed before its first checkpoint) and :meth:`prune`.

OUR OWN CODE: torchrl 0.15 has no incremental dump of a buffer (its checkpointers write whole
storages). Writes go through :func:`.torchrl_private.extend_untransformed` (torchrl's write path
without the write transforms: the steps are already transformed) after
:func:`.torchrl_private.set_write_position` has set the writer's slot and count.
"""

from __future__ import annotations

import json
import os
import pathlib
import re

import torch

from . import checkpoint, safe_load, torchrl_private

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
            ``run_dir / "replay_log"``); created by the first :meth:`dumps` (loading writes nothing).
    """

    def __init__(self, rb, directory):
        self.rb = rb
        self.directory = pathlib.Path(directory)
        self._cleaned = False  # whether dumps() has removed the segments no checkpoint lists
        self._segments: list[tuple[int, int]] = []  # (first, end) in write order, as on disk
        self._files: dict[tuple[int, int], dict] = {}  # segment -> {"size", "sha256"}
        self._listed: list[tuple[int, int]] = []  # the segments the last dumps() listed
        self._run_dir: pathlib.Path | None = None  # where the checkpoints listing segments live
        # global write number g sits in storage slot (g - offset) % capacity: 0 unless the buffer
        # was refilled into a different capacity (a run extended to more steps)
        self.offset = 0

    @property
    def capacity(self) -> int:
        return int(self.rb.storage.max_size)

    @property
    def written(self) -> int:
        """Steps ever written to the buffer (torchrl's write count)."""
        return int(self.rb.write_count)

    def _path(self, first: int, end: int) -> pathlib.Path:
        return self.directory / _segment_name(first, end)

    def _on_disk(self) -> list[tuple[int, int]]:
        found = []
        if not self.directory.is_dir():
            return found
        for p in self.directory.iterdir():
            m = _SEGMENT.match(p.name)
            if m:
                found.append((int(m.group(1)), int(m.group(2))))
        return sorted(found)

    # ------------------------------------------------------------------ save
    def dumps(self, path) -> None:
        """Append the steps written since the previous call as a segment (fsynced), then write
        the list of the segments holding the buffer's current content to ``path/log.json``.
        (Called by :func:`.checkpoint.save` with a path inside the new checkpoint.) The first call
        also removes the files no kept checkpoint lists (a run killed before its first checkpoint
        leaves its segments behind): only the run that saves calls it, under its run lock."""
        path = pathlib.Path(path)
        # path is <run_dir>/checkpoint.tmp/buffer_<name>: the checkpoints that list segments
        run_dir = path.resolve().parent.parent
        self.directory.mkdir(parents=True, exist_ok=True)
        if not self._cleaned:
            self._remove_unlisted(run_dir)
            self._cleaned = True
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
            meta = checkpoint.digest(tmp)
            # a file of that name can only be a segment of an abandoned branch (a save that crashed
            # before its swap, or a newer generation found damaged): this one replaces it
            os.replace(tmp, self._path(first, written))
            _fsync_dir(self.directory)
            self._segments.append((first, written))
            self._files[(first, written)] = meta
        held = len(self.rb)
        needed = [s for s in self._segments if s[1] > written - held]
        for seg in needed:  # segments listed by a checkpoint written before checksums existed
            if seg not in self._files:
                self._files[seg] = checkpoint.digest(self._path(*seg))
        path.mkdir(parents=True, exist_ok=True)
        listing = {
            "written": written, "held": held, "capacity": capacity, "offset": self.offset,
            "segments": [list(s) for s in needed],
            "files": {_segment_name(*s): self._files[s] for s in needed},
        }
        with open(path / LIST_FILE, "w") as f:
            f.write(json.dumps(listing))
            f.flush()
            os.fsync(f.fileno())
        self._listed = needed
        self._run_dir = run_dir

    def _remove_unlisted(self, run_dir: pathlib.Path) -> None:
        """Delete the segment files (and half-written ``.tmp`` ones) that neither this log holds nor
        any checkpoint generation of ``run_dir`` lists."""
        kept = checkpoint.listed_files(run_dir)
        for s in self._on_disk():
            if s not in self._segments and self._path(*s).resolve() not in kept:
                self._path(*s).unlink(missing_ok=True)
        for tmp in self.directory.glob("seg_*.pt.tmp"):
            tmp.unlink(missing_ok=True)

    def manifest_files(self) -> dict[pathlib.Path, dict]:
        """The segments the last :meth:`dumps` listed, with their size and sha256 (for the
        checkpoint's manifest)."""
        return {self._path(*s): self._files[s] for s in self._listed}

    def prune(self) -> list[str]:
        """Delete segments whose steps have all been overwritten in the buffer, and files no
        checkpoint lists (segments of a save that crashed before its swap, half-written ones),
        except those an older kept checkpoint generation still lists (:func:`.checkpoint.listed_files`
        of the run dir the last :meth:`dumps` saved into, else of this directory's parent).
        Only the run that saves calls it, after the checkpoint that made them unnecessary has been
        saved (so a reader loading a live run's buffer never deletes the segment a save is about
        to list). Returns the deleted file names."""
        oldest_held = self.written - len(self.rb)
        gone = [s for s in self._segments if s[1] <= oldest_held]
        self._segments = [s for s in self._segments if s not in gone]
        kept = checkpoint.listed_files(self._run_dir or self.directory.parent)
        deleted = []
        for s in gone + [s for s in self._on_disk() if s not in self._segments and s not in gone]:
            if self._path(*s).resolve() in kept:
                continue
            self._path(*s).unlink(missing_ok=True)
            self._files.pop(s, None)
            deleted.append(_segment_name(*s))
        for tmp in self.directory.glob("seg_*.pt.tmp"):
            tmp.unlink(missing_ok=True)
            deleted.append(tmp.name)
        return deleted

    # ------------------------------------------------------------------ load
    def reset(self) -> None:
        """Empty the buffer and forget the listing (after a failed :meth:`loads`, so that an older
        checkpoint can be loaded into it)."""
        self.rb.empty()
        self._segments, self._files, self._listed, self.offset = [], {}, [], 0

    def loads(self, path) -> None:
        """Refill the (empty) buffer from the segments listed in ``path/log.json``: the steps the
        checkpoint's buffer held, at the storage slots, write cursor and write count they had. Into
        a buffer of a larger capacity (a run extended to more steps) they go to slots 0, 1, ...
        in write order. Segments not listed are ignored (and left for :meth:`prune`).
        Raises :class:`~.checkpoint.CheckpointError` naming the file for a damaged or inconsistent
        ``log.json`` or segment (the buffer is then left empty)."""
        path = pathlib.Path(path)
        if not (path / LIST_FILE).exists():
            # a whole-buffer dump of torchrl (checkpoints written before this log existed): load
            # it as it is; the next save writes the buffer's content as the log's first segment
            if not path.is_dir() or not any(path.iterdir()):
                raise checkpoint.CheckpointError(f"{path} holds neither a replay log listing ({LIST_FILE}) nor a "
                                                 "torchrl buffer dump")
            try:
                safe_load.refuse_pickled_files(path, "replay buffer dump")  # torchrl would unpickle them
            except safe_load.UnsafeFileError as e:
                raise checkpoint.UnsafeCheckpointError(str(e)) from None
            self.rb.loads(str(path))
            self._segments = []
            return
        if len(self.rb):
            raise ValueError("ReplayLog.loads needs an empty buffer")
        try:
            self._loads(path)
        except BaseException:
            self.reset()
            raise

    def _listing(self, file: pathlib.Path) -> dict:
        def bad(why: str) -> checkpoint.CheckpointError:
            return checkpoint.CheckpointError(
                f"replay log listing {file} is damaged: {why}; it cannot be trusted to put the stored steps in "
                "their slots: load an older checkpoint generation, or start over in a new run dir")

        try:
            listing = json.loads(file.read_text())
        except (OSError, UnicodeDecodeError, ValueError) as e:
            raise bad(f"not readable as JSON ({e})") from None
        if not isinstance(listing, dict):
            raise bad("not a JSON object")
        try:
            out = {k: int(listing[k]) for k in ("written", "held", "capacity")}
            out["offset"] = int(listing.get("offset", 0))
            out["segments"] = [(int(a), int(b)) for a, b in listing["segments"]]
        except (KeyError, TypeError, ValueError) as e:
            raise bad(f"missing or malformed entry ({type(e).__name__}: {e})") from None
        files = listing.get("files", {})
        if not isinstance(files, dict):
            raise bad("'files' is not an object")
        written, held, capacity = out["written"], out["held"], out["capacity"]
        if not (0 <= held <= written and 0 < capacity and held <= capacity and 0 <= out["offset"]):
            raise bad(f"written={written}, held={held}, capacity={capacity}, offset={out['offset']} are inconsistent")
        segs = out["segments"]
        if any(a >= b for a, b in segs) or any(b0 != a1 for (_, b0), (a1, _) in zip(segs, segs[1:])):
            raise bad(f"its segments {segs} are not consecutive")
        if held and (not segs or segs[0][0] > written - held or segs[-1][1] != written):
            raise bad(f"its segments {segs[:1]}..{segs[-1:]} do not cover the held steps "
                      f"{written - held}..{written - 1}")
        out["files"] = files
        return out

    def _loads(self, path: pathlib.Path) -> None:
        listing = self._listing(path / LIST_FILE)
        written, saved_capacity = listing["written"], listing["capacity"]
        segments, files = listing["segments"], listing["files"]
        capacity = self.capacity
        held = listing["held"]
        if held > capacity:
            step = checkpoint.Generation(path.parent, 0).step  # the agent step the run reached (its meta.json)
            raise ValueError(
                f"the checkpoint's buffer held {held} steps; a buffer of capacity {capacity} cannot "
                f"take them: the run reached agent step {step}, more than this run's budget makes room for; "
                f"resume it with steps>={step} (the replay's capacity grows with steps; a capacity >= {saved_capacity} "
                "takes them), or use a new run dir"
            )
        # files not listed (from a save that did not complete) are left for prune(): this may be a
        # reader of a live run, whose next checkpoint is about to list them
        start = written - held
        self.offset = listing["offset"] if capacity == saved_capacity else start
        expected = start
        torchrl_private.set_write_position(self.rb, (start - self.offset) % capacity, start)
        known = {}
        for first, end in segments:
            file = self._path(first, end)
            meta = files.get(file.name)
            if isinstance(meta, dict) and isinstance(meta.get("size"), int) and isinstance(meta.get("sha256"), str):
                known[(first, end)] = {"size": meta["size"], "sha256": meta["sha256"]}
            if end <= start:
                continue
            what = f"replay log segment {file} (listed by {path / LIST_FILE})"
            try:
                size = file.stat().st_size
            except FileNotFoundError:
                raise checkpoint.CheckpointError(
                    f"{what} is missing: steps {first}..{end - 1} of the replay are lost; restore the file, "
                    "load an older checkpoint generation, or start over in a new run dir") from None
            if (first, end) in known and size != known[(first, end)]["size"]:
                raise checkpoint.CheckpointError(
                    f"{what} has {size} bytes, not {known[(first, end)]['size']}: it is truncated or was "
                    "overwritten; restore the file, or start over in a new run dir")
            try:
                data = safe_load.load(file, what="replay log segment")
            except safe_load.UnsafeFileError as e:
                raise checkpoint.UnsafeCheckpointError(f"{e} (listed by {path / LIST_FILE})") from None
            except Exception as e:  # noqa: BLE001 - torch names neither the file nor the cause
                raise checkpoint.CheckpointError(
                    f"{what} cannot be loaded ({type(e).__name__}: {e}): it is truncated or corrupted; restore "
                    "the file, or start over in a new run dir") from e
            if getattr(data, "batch_size", None) is None or len(data) != end - first:
                raise checkpoint.CheckpointError(
                    f"{what} holds {len(data) if hasattr(data, '__len__') else '?'} steps, its name says "
                    f"{end - first}: it was overwritten by another run; start over in a new run dir")
            lo = max(first, expected) - first
            torchrl_private.extend_untransformed(self.rb, data[lo:])
            expected = end
        if expected != written:
            raise checkpoint.CheckpointError(
                f"replay log {path / LIST_FILE} ends at step {expected}, the checkpoint at {written}")
        self._segments = segments
        self._files = known
        self._listed = [s for s in segments if s[1] > start]


def load_run(run_dir, rb, map_location="cpu") -> tuple[dict | None, ReplayLog]:
    """A run's checkpoint state (``None`` if it has none) with ``rb`` refilled from its replay log,
    and the :class:`ReplayLog` to save through (``run_dir/replay_log``). The checkpoint is read
    once. Read-only: nothing in ``run_dir`` is written or deleted, so it is safe beside the live
    run that writes it (segments a run killed before its first checkpoint left behind are removed
    by the first :meth:`ReplayLog.dumps` of the run that saves there)."""
    run_dir = pathlib.Path(run_dir)
    log = ReplayLog(rb, run_dir / "replay_log")
    state = checkpoint.load(run_dir, buffers={"replay": log}, map_location=map_location)
    return state, log
