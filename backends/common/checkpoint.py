"""Checkpoints of a run: verified, atomic, several generations.

Layout in ``run_dir``:

- ``checkpoint/``: the newest generation: ``state.pt`` (``torch.save`` of the state),
  ``meta.json`` (its step), ``buffer_<name>/`` (replay-buffer dumps) and ``manifest.json``;
- ``checkpoint.gen<NNNNNN>/``: older generations (same content), ``KEEP`` generations in all;
- ``checkpoint.tmp/`` (a save in progress), ``checkpoint.deleting.*`` (a generation being removed):
  never read.

``manifest.json`` is written last in a generation and lists its generation number, its step and
the size and sha256 of every file of the checkpoint, including the files it references outside
its directory (the replay-log segments of :class:`~.replay_log.ReplayLog`, in ``external``, by
path relative to the run dir). :func:`load` verifies every one of them before trusting a
generation; a generation that fails (a truncated or missing file, a wrong checksum, a damaged or
missing manifest) is skipped with a :class:`CheckpointWarning` naming the damaged file, and the
newest intact generation is loaded. If none is intact, :class:`CheckpointError` names the damaged
files and says what to do. Every error of loading a file names the file.

:func:`save` writes the complete new generation into ``checkpoint.tmp/`` (fsynced), then renames
``checkpoint`` to ``checkpoint.gen<its number>`` and ``checkpoint.tmp`` to ``checkpoint``, then
removes the generations older than the ``keep`` newest intact ones (intact: a readable manifest
and every listed file of its listed size; a damaged generation never counts as one of them, so
resuming past a damaged newest generation never costs an intact one). A crash at any point
leaves every earlier generation whole. Segments listed by any kept generation
are never pruned (:func:`listed_files`).

Checks of :func:`exists` / :func:`saved_step` are cheap (the manifest parses, every listed file has
its size): a run's newest checkpoint can be polled while it runs. :func:`load` reads every listed
file once for its checksum (about 1-2 GB/s) before loading it.

Checkpoints written before manifests existed (``checkpoint/`` and ``checkpoint.old/`` without
``manifest.json``, and without the format marker that ``meta.json`` now carries) are still loaded,
unverified and with a warning, when no generation in the run dir has a manifest.

Loading never runs code: ``state.pt`` is read with ``torch.load(weights_only=True)`` and the
allow-list of :mod:`.safe_load`; a file holding any other type (a checksum does not say who wrote
it) raises :class:`UnsafeCheckpointError` naming the file and the type, and no older generation
is loaded in its place. The state must therefore hold only tensors, containers, numbers, strings,
NumPy arrays of plain dtypes and the types of :data:`.safe_load.SAFE_GLOBALS` (``state_dict()``
outputs, :func:`rng_state`).

Convention: ``state["step"]`` is the env step the checkpoint was taken at (the harness reads it
to resume the progress bar; pass it to ``RunLogger(..., resume=True, resume_step=...)``).
Put :func:`rng_state` in the state and call :func:`restore_rng` after loading.
"""

from __future__ import annotations

import hashlib
import json
import os
import pathlib
import random
import re
import shutil
import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import torch

from . import safe_load

CHECKPOINT = "checkpoint"
STATE = "state.pt"
META = "meta.json"
MANIFEST = "manifest.json"
FORMAT = "dreamsmooth-checkpoint/1"
#: generations kept by default (the newest and two before it)
KEEP = 3
_GEN = re.compile(r"^checkpoint\.gen(\d+)$")
_LEGACY_OLD = CHECKPOINT + ".old"  # the previous version's swap leftover


class CheckpointError(RuntimeError):
    """No usable checkpoint: the message names the damaged file(s) and what to do."""


class UnsafeCheckpointError(CheckpointError):
    """A checkpoint file holds a type that no checkpoint of this project holds (loading it could
    run code): refused, and no older generation is loaded in its place."""


class CheckpointWarning(UserWarning):
    """A damaged checkpoint generation was skipped for an older intact one."""


def checkpoint_dir(run_dir) -> pathlib.Path:
    """Where the newest generation normally is (``run_dir/checkpoint``)."""
    return pathlib.Path(run_dir) / CHECKPOINT


def _buffer_dir(ckpt: pathlib.Path, name: str) -> pathlib.Path:
    if not name or "/" in name or name.startswith("."):
        raise ValueError(f"buffer name {name!r} must be a plain file name")
    return ckpt / f"buffer_{name}"


def digest(path, fsync: bool = False) -> dict:
    """``{"size": bytes, "sha256": hex}`` of a file (and ``fsync`` it, when asked)."""
    h, size = hashlib.sha256(), 0
    with open(path, "rb") as f:
        while chunk := f.read(1 << 22):
            h.update(chunk)
            size += len(chunk)
        if fsync:
            os.fsync(f.fileno())
    return {"size": size, "sha256": h.hexdigest()}


def fsync_dir(path: pathlib.Path) -> None:
    """fsync a folder so that a rename into it survives a crash (best effort: errors are ignored)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


# ---------------------------------------------------------------------------- generations
@dataclass
class Generation:
    """One checkpoint directory of a run as found on disk."""

    path: pathlib.Path
    number: int  # from the manifest; 0 if it has none or it is unreadable
    manifest: dict | None = None
    problem: str | None = None  # why it cannot be trusted, if known without reading the files
    legacy: bool = False  # written before manifests existed (no manifest.json)

    @property
    def step(self):
        if self.manifest is not None:
            return self.manifest.get("step")
        meta = self.path / META
        try:
            return json.loads(meta.read_text()).get("step")
        except (OSError, ValueError, AttributeError):
            return None


def _read_manifest(ckpt: pathlib.Path) -> tuple[dict | None, str | None]:
    path = ckpt / MANIFEST
    try:
        text = path.read_text()
    except FileNotFoundError:
        return None, None
    except (OSError, UnicodeDecodeError) as e:
        return None, f"{path} cannot be read ({e})"
    try:
        m = json.loads(text)
    except ValueError as e:
        return None, f"{path} is not valid JSON ({e})"
    ok = (isinstance(m, dict) and m.get("format") == FORMAT and isinstance(m.get("generation"), int)
          and isinstance(m.get("files"), dict) and isinstance(m.get("external", {}), dict)
          and all(isinstance(v, dict) and isinstance(v.get("size"), int) and isinstance(v.get("sha256"), str)
                  for v in [*m["files"].values(), *m.get("external", {}).values()]))
    if not ok:
        return None, f"{path} is not a checkpoint manifest (format {FORMAT})"
    return m, None


def _meta_format(ckpt: pathlib.Path):
    try:
        meta = json.loads((ckpt / META).read_text())
    except (OSError, ValueError):
        return None
    return meta.get("format") if isinstance(meta, dict) else None


def generations(run_dir) -> list[Generation]:
    """The run's checkpoint generations, newest first (by manifest generation number; legacy
    ``checkpoint`` before ``checkpoint.old``)."""
    run_dir = pathlib.Path(run_dir)
    try:
        names = [p.name for p in run_dir.iterdir()]
    except FileNotFoundError:
        return []
    found = []
    for name in names:
        if name not in (CHECKPOINT, _LEGACY_OLD) and not _GEN.match(name):
            continue
        path = run_dir / name
        if not path.is_dir():
            continue
        manifest, problem = _read_manifest(path)
        if manifest is not None:
            found.append(Generation(path, int(manifest["generation"]), manifest))
        elif problem is not None:
            found.append(Generation(path, 0, None, problem))
        elif path.exists():
            found.append(Generation(path, 0, None, None, legacy=True))
    any_manifest = any(g.manifest is not None for g in found)
    for g in found:
        if g.legacy:
            if any_manifest or _meta_format(g.path) is not None:  # it had one: it lost its manifest
                g.problem, g.legacy = f"{g.path / MANIFEST} is missing", False
            elif not (g.path / STATE).is_file():
                g.problem = f"{g.path / STATE} is missing"
    order = {CHECKPOINT: 2, _LEGACY_OLD: 0}

    def newest_first(g: Generation):
        if g.manifest is None and not g.legacy:  # number unknown: `checkpoint` is the newest by name
            return (float("inf") if g.path.name == CHECKPOINT else -1.0, order.get(g.path.name, 1))
        return (float(g.number), order.get(g.path.name, 1))

    found.sort(key=newest_first, reverse=True)
    return found


def _still_there(g: Generation) -> bool:
    """Whether ``g.path`` still holds that generation (a concurrent save renames directories)."""
    if not g.path.is_dir():
        return False
    if g.manifest is None:
        return True
    manifest, _ = _read_manifest(g.path)
    return manifest is not None and manifest.get("generation") == g.number


def _verify(run_dir: pathlib.Path, g: Generation, full: bool) -> str | None:
    """Why ``g`` cannot be trusted (the damaged file first), or ``None``. ``full`` compares sha256
    checksums too, otherwise only sizes."""
    if g.problem is not None:
        return g.problem
    if g.legacy:
        return None
    listed = [(g.path / rel, meta) for rel, meta in g.manifest["files"].items()]
    listed += [(run_dir / rel, meta) for rel, meta in g.manifest.get("external", {}).items()]
    for path, meta in listed:
        try:
            size = path.stat().st_size
        except FileNotFoundError:
            return f"{path} is missing"
        if size != meta["size"]:
            return (f"{path} has {size} bytes, its manifest {g.path / MANIFEST} says {meta['size']} "
                    "(truncated or overwritten)")
    if full:
        for path, meta in listed:
            try:
                got = digest(path)["sha256"]
            except FileNotFoundError:
                return f"{path} is missing"
            if got != meta["sha256"]:
                return f"{path} does not match the sha256 in {g.path / MANIFEST} (corrupted or overwritten)"
    return None


def listed_files(run_dir) -> set[pathlib.Path]:
    """Every file outside the checkpoint directories that a kept generation lists (resolved
    paths): what replay-log pruning must leave alone."""
    run_dir = pathlib.Path(run_dir)
    out = set()
    for g in generations(run_dir):
        if g.manifest is not None:
            out.update((run_dir / rel).resolve() for rel in g.manifest.get("external", {}))
    return out


# ---------------------------------------------------------------------------- save
def save(run_dir, state: dict, buffers: Mapping | None = None, keep: int = KEEP) -> pathlib.Path:
    """Save ``state`` (anything ``torch.save`` takes) and ``buffers`` (name -> object with
    ``dumps(path)``: a torchrl ReplayBuffer, or a :class:`~.replay_log.ReplayLog`, which writes
    only the steps stored since its previous save and lists its segments through
    ``manifest_files()``) as the run's newest checkpoint generation; keeps ``keep`` generations."""
    if keep < 1:
        raise ValueError(f"keep must be >= 1, got {keep}")
    run_dir = pathlib.Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    for leftover in run_dir.glob(CHECKPOINT + ".deleting.*"):
        shutil.rmtree(leftover, ignore_errors=True)
    final = checkpoint_dir(run_dir)
    tmp = run_dir / (CHECKPOINT + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    external: dict[str, dict] = {}
    for name, buffer in (buffers or {}).items():
        buffer.dumps(str(_buffer_dir(tmp, name)))
        for path, meta in (getattr(buffer, "manifest_files", dict)() or {}).items():
            external[pathlib.Path(os.path.relpath(pathlib.Path(path).resolve(), run_dir.resolve())).as_posix()] = {
                "size": int(meta["size"]), "sha256": str(meta["sha256"])}
    with open(tmp / STATE, "wb") as f:
        torch.save(state, f)
        f.flush()
        os.fsync(f.fileno())
    step = state.get("step") if isinstance(state, dict) else None
    step = None if step is None else int(step)
    (tmp / META).write_text(json.dumps({"step": step, "format": FORMAT}))  # FORMAT: it must have a manifest
    files = {}
    for path in sorted(p for p in tmp.rglob("*") if p.is_file()):
        files[path.relative_to(tmp).as_posix()] = digest(path, fsync=True)
    for d in [tmp, *(p for p in tmp.rglob("*") if p.is_dir())]:
        fsync_dir(d)
    existing = generations(run_dir)
    number = 1 + max((g.number for g in existing), default=0)
    manifest = {"format": FORMAT, "generation": number, "step": step, "written_at": time.time(),
                "files": files, "external": external}
    with open(tmp / MANIFEST, "w") as f:
        f.write(json.dumps(manifest, indent=1))
        f.flush()
        os.fsync(f.fileno())
    fsync_dir(tmp)
    # swap in: the current newest keeps its content under its generation's name
    if final.exists():
        current = next((g for g in existing if g.path == final), None)
        aside = run_dir / f"{CHECKPOINT}.gen{(current.number if current else 0):06d}"
        if aside.exists():  # only a generation 0 (unreadable / legacy) can collide
            _remove(aside)
        os.replace(final, aside)
    os.replace(tmp, final)
    fsync_dir(run_dir)
    _rotate(run_dir, keep)
    fsync_dir(run_dir)
    return final


def _rotate(run_dir: pathlib.Path, keep: int) -> None:
    """Delete the generations older than the ``keep`` newest intact ones (the one just written
    among them). A damaged generation (:func:`_verify`'s size check) never counts as one of
    the ``keep``; one newer than the oldest of them is left in place (its files may still be
    restored from a backup) until enough intact generations are newer."""
    intact = 0
    for g in generations(run_dir):  # newest first
        if intact >= keep:
            _remove(g.path)
        elif _verify(run_dir, g, full=False) is None:
            intact += 1


def _remove(path: pathlib.Path) -> None:
    """Rename then delete, so that a crash never leaves half a generation under a generation's name."""
    trash = path.with_name(f"{CHECKPOINT}.deleting.{path.name}.{os.getpid()}.{time.monotonic_ns()}")
    try:
        os.replace(path, trash)
    except FileNotFoundError:
        return
    shutil.rmtree(trash, ignore_errors=True)


# ---------------------------------------------------------------------------- load
def _newest_sized(run_dir) -> Generation | None:
    """The newest generation that passes the cheap (size) check."""
    run_dir = pathlib.Path(run_dir)
    for attempt in range(3):
        for g in generations(run_dir):
            if _verify(run_dir, g, full=False) is None:
                return g
            if not _still_there(g):  # renamed by a concurrent save: look again
                break
        else:
            return None
        time.sleep(0.05)
    return None


def exists(run_dir) -> bool:
    """Whether ``run_dir`` holds a checkpoint that passes the cheap (size) check."""
    return _newest_sized(run_dir) is not None


def saved_step(run_dir):
    """``state["step"]`` of the run's newest checkpoint that passes the cheap (size) check, read
    without loading it (``None`` if there is none or it has no step)."""
    g = _newest_sized(run_dir)
    return None if g is None else g.step


def _reset(buffer) -> bool:
    for name in ("reset", "empty"):
        fn = getattr(buffer, name, None)
        if callable(fn):
            fn()
            return True
    return False


def _advice(run_dir: pathlib.Path) -> str:
    # every way out keeps the run's files: moving only the checkpoints aside would restart the run
    # from step 0 over its metrics.csv
    return (f"restore the damaged file(s) from a backup, or start over without losing this run's files: use a "
            f"new run dir, or (benchmarks/run.py) pass resume=restart, which moves everything in {run_dir} "
            f"into {run_dir}/archive/<time>/ and starts a new run there")


def load(run_dir, buffers: Mapping | None = None, map_location="cpu") -> dict | None:
    """Load the run's newest intact checkpoint generation (``None`` if the run has none); fills
    ``buffers`` (name -> object with ``loads(path)``) from its dumps. Damaged generations are
    skipped with a :class:`CheckpointWarning`; :class:`CheckpointError` if no generation is intact."""
    run_dir = pathlib.Path(run_dir)
    for attempt in range(3):
        gens = generations(run_dir)
        if not gens:
            return None
        damaged: list[str] = []
        moved = False
        for g in gens:
            problem = _verify(run_dir, g, full=True)
            if problem is None:
                try:
                    state = _load_generation(g, buffers, map_location)
                except UnsafeCheckpointError:
                    raise
                except CheckpointError as e:
                    if not _still_there(g):
                        moved = True
                        break
                    if not all(_reset(b) for b in (buffers or {}).values()):
                        raise
                    problem = str(e)
                else:
                    for d in damaged:
                        warnings.warn(f"checkpoint damaged: {d}; resuming from the older intact generation "
                                      f"{g.path} (agent step {g.step}) instead", CheckpointWarning, stacklevel=2)
                    if g.legacy:
                        warnings.warn(f"checkpoint {g.path} has no {MANIFEST} (written before checkpoints were "
                                      "verified): loaded unverified", CheckpointWarning, stacklevel=2)
                    return state
            if not _still_there(g):  # a concurrent save renamed it while we read: look again
                moved = True
                break
            damaged.append(problem)
        if not moved:
            raise CheckpointError(f"no intact checkpoint in {run_dir}: " + "; ".join(damaged) + ". "
                                  + _advice(run_dir))
        time.sleep(0.2)
    raise CheckpointError(f"the checkpoints of {run_dir} kept changing while being read (is a run saving into it?)")


def _load_generation(g: Generation, buffers: Mapping | None, map_location) -> dict:
    path = g.path / STATE
    try:
        state = safe_load.load(path, map_location=map_location, what="checkpoint state")
    except FileNotFoundError:
        raise CheckpointError(f"{path} is missing") from None
    except safe_load.UnsafeFileError as e:
        raise UnsafeCheckpointError(str(e)) from None
    except Exception as e:  # noqa: BLE001 - torch names neither the file nor the cause
        raise CheckpointError(f"{path} cannot be loaded ({type(e).__name__}: {e}); it is truncated or "
                              "corrupted") from e
    for name, buffer in (buffers or {}).items():
        bdir = _buffer_dir(g.path, name)
        if not bdir.exists():
            raise CheckpointError(f"checkpoint {g.path} has no buffer {name!r} ({bdir} is missing)")
        try:
            safe_load.refuse_pickled_files(bdir, "replay buffer dump")  # what torchrl would unpickle
        except safe_load.UnsafeFileError as e:
            raise UnsafeCheckpointError(str(e)) from None
        try:
            buffer.loads(str(bdir))
        except (CheckpointError, ValueError):  # damage (named), or a buffer that does not fit
            raise
        except Exception as e:  # noqa: BLE001 - name the directory for errors that do not
            if str(bdir) in str(e) or str(g.path) in str(e):
                raise CheckpointError(str(e)) from e
            raise CheckpointError(f"{bdir} cannot be loaded ({type(e).__name__}: {e})") from e
    return state


# ---------------------------------------------------------------------------- RNG
def rng_state() -> dict:
    """The state of Python's, NumPy's and torch's (CPU and CUDA) global generators."""
    state = {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def restore_rng(state: dict) -> None:
    """Restore generators from :func:`rng_state`."""
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
