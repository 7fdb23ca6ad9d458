"""Checkpoint rotation (checkpoint.save, KEEP): only generations older than the newest KEEP intact
ones are deleted. A damaged generation never counts as one of the KEEP, so resuming past a
truncated newest generation never costs an intact one."""

from __future__ import annotations

import json

import pytest
import torch

from dreamsmooth.backends.common import checkpoint
from dreamsmooth.backends.common.checkpoint import CheckpointWarning


def _save(run_dir, step: int) -> None:
    checkpoint.save(run_dir, {"step": step, "w": torch.full((2000,), float(step))})


def _on_disk(run_dir) -> dict[int, bool]:
    """{step: intact} of every generation directory in the run dir, read directly: the step from
    its manifest, intact when its state.pt loads and holds that step's weights."""
    out = {}
    for d in sorted(run_dir.iterdir()):
        if not (d.name == "checkpoint" or d.name.startswith("checkpoint.gen")):
            continue
        step = json.loads((d / "manifest.json").read_text())["step"]
        try:
            state = torch.load(d / "state.pt", weights_only=True)
            out[step] = bool(torch.equal(state["w"], torch.full((2000,), float(step))))
        except Exception:  # noqa: BLE001 - any failure to load is damage
            out[step] = False
    return out


def test_a_truncated_newest_generation_never_counts_as_one_of_the_kept(tmp_path):
    assert checkpoint.KEEP == 3
    for step in (1, 2, 3):
        _save(tmp_path, step)
    state_file = checkpoint.checkpoint_dir(tmp_path) / checkpoint.STATE
    data = state_file.read_bytes()
    state_file.write_bytes(data[: len(data) // 2])  # the newest generation, cut by a full disk
    with pytest.warns(CheckpointWarning, match="truncated"):
        assert checkpoint.load(tmp_path)["step"] == 2  # the run resumes from step 2 ...
    _save(tmp_path, 4)  # ... and saves again: three intact generations (4, 2, 1), the damaged 3 left alone
    assert _on_disk(tmp_path) == {4: True, 3: False, 2: True, 1: True}
    _save(tmp_path, 5)  # 5, 4, 2 are the three newest intact ones: only 1 is older
    assert _on_disk(tmp_path) == {5: True, 4: True, 3: False, 2: True}
    _save(tmp_path, 6)  # 6, 5, 4: the damaged 3 and the intact 2 are older now
    assert _on_disk(tmp_path) == {6: True, 5: True, 4: True}
    assert checkpoint.load(tmp_path)["step"] == 6


def test_rotation_without_damage_keeps_the_newest_keep(tmp_path):
    for step in range(1, 6):
        _save(tmp_path, step)
        assert _on_disk(tmp_path) == {s: True for s in range(max(1, step - 2), step + 1)}
    checkpoint.save(tmp_path, {"step": 6, "w": torch.full((2000,), 6.0)}, keep=1)
    assert _on_disk(tmp_path) == {6: True}
