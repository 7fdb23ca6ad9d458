"""Checkpoints of a run: ``run_dir/checkpoint/`` holding ``state.pt`` and replay-buffer dumps.

:func:`save` writes the complete new checkpoint into ``run_dir/checkpoint.tmp/`` first and only
then swaps it in (``checkpoint`` -> ``checkpoint.old``, ``checkpoint.tmp`` -> ``checkpoint``,
remove ``checkpoint.old``), so a crash at any point leaves a whole checkpoint: :func:`load`
falls back to ``checkpoint.old`` when the swap was interrupted between the two renames.

Convention: ``state["step"]`` is the env step the checkpoint was taken at (the harness reads it
to resume the progress bar; pass it to ``RunLogger(..., resume=True, resume_step=...)``).
Put :func:`rng_state` in the state and call :func:`restore_rng` after loading.
"""

from __future__ import annotations

import json
import os
import pathlib
import random
import shutil
import time
from collections.abc import Mapping

import numpy as np
import torch

CHECKPOINT = "checkpoint"
STATE = "state.pt"
META = "meta.json"


def checkpoint_dir(run_dir) -> pathlib.Path:
    return pathlib.Path(run_dir) / CHECKPOINT


def _buffer_dir(ckpt: pathlib.Path, name: str) -> pathlib.Path:
    if not name or "/" in name or name.startswith("."):
        raise ValueError(f"buffer name {name!r} must be a plain file name")
    return ckpt / f"buffer_{name}"


def save(run_dir, state: dict, buffers: Mapping | None = None) -> pathlib.Path:
    """Save ``state`` (anything ``torch.save`` takes) and ``buffers`` (name -> object with
    ``dumps(path)``: a torchrl ReplayBuffer, or a :class:`~.replay_log.ReplayLog`, which writes
    only the steps stored since its previous save) atomically as the run's checkpoint."""
    run_dir = pathlib.Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    final = checkpoint_dir(run_dir)
    tmp = run_dir / (CHECKPOINT + ".tmp")
    old = run_dir / (CHECKPOINT + ".old")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    for name, buffer in (buffers or {}).items():
        buffer.dumps(str(_buffer_dir(tmp, name)))
    with open(tmp / STATE, "wb") as f:
        torch.save(state, f)
        f.flush()
        os.fsync(f.fileno())
    step = state.get("step") if isinstance(state, dict) else None
    (tmp / META).write_text(json.dumps({"step": None if step is None else int(step)}))
    if final.exists():
        if old.exists():
            shutil.rmtree(old)
        os.replace(final, old)
    os.replace(tmp, final)
    if old.exists():
        shutil.rmtree(old)
    return final


def _complete(ckpt: pathlib.Path) -> bool:
    return (ckpt / STATE).is_file()


def exists(run_dir) -> bool:
    """Whether ``run_dir`` holds a loadable checkpoint."""
    run_dir = pathlib.Path(run_dir)
    return _complete(checkpoint_dir(run_dir)) or _complete(run_dir / (CHECKPOINT + ".old"))


def load(run_dir, buffers: Mapping | None = None, map_location="cpu") -> dict | None:
    """Load the run's checkpoint (``None`` if there is none); fills ``buffers`` (name -> object
    with ``loads(path)``) from their dumps."""
    run_dir = pathlib.Path(run_dir)
    for attempt in range(3):
        # a save() in another process may swap the directories while we read: retry
        ckpt = checkpoint_dir(run_dir)
        if not _complete(ckpt):
            ckpt = run_dir / (CHECKPOINT + ".old")
            if not _complete(ckpt):
                return None
        try:
            state = torch.load(ckpt / STATE, map_location=map_location, weights_only=False)
            for name, buffer in (buffers or {}).items():
                path = _buffer_dir(ckpt, name)
                if not path.exists():
                    raise FileNotFoundError(f"checkpoint {ckpt} has no buffer {name!r}")
                buffer.loads(str(path))
            return state
        except FileNotFoundError:
            if attempt == 2:
                raise
            time.sleep(0.2)
    return None


def saved_step(run_dir) -> int | None:
    """``state["step"]`` of the run's checkpoint, read without loading it (``None`` if there is
    no checkpoint or it has no step)."""
    run_dir = pathlib.Path(run_dir)
    for ckpt in (checkpoint_dir(run_dir), run_dir / (CHECKPOINT + ".old")):
        if _complete(ckpt):
            meta = ckpt / META
            return json.loads(meta.read_text()).get("step") if meta.exists() else None
    return None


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
