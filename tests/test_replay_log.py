"""Incremental replay checkpoints (dreamsmooth.backends.common.replay_log): a checkpoint writes only
the steps stored since the previous one, and a restored buffer equals the buffer that was saved
(storage, write cursor, write count, and what it samples) also after the circular buffer wrapped,
after a save that crashed before its checkpoint was swapped in, and into a larger buffer; readers
(load_run) write and delete nothing, also beside a live run."""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys
import time

import numpy as np
import pytest
import torch
from scipy.ndimage import gaussian_filter1d
from tensordict import TensorDict

from dreamsmooth import RewardSmoother
from dreamsmooth.backends.common import checkpoint
from dreamsmooth.backends.common.replay_log import ReplayLog, load_run
from dreamsmooth.backends.common.agent import TrainSpec
from dreamsmooth.backends.common.replay import make_replay

ROOT = pathlib.Path(__file__).resolve().parents[1]
EPISODE = 50
SIGMA = 2.0


def _chunk(g0: int, n: int) -> TensorDict:
    """Steps with global indices g0 .. g0 + n - 1 (the index is the observation), 50-step episodes,
    a reward of 1 every 7th step."""
    g = torch.arange(g0, g0 + n)
    last = (g % EPISODE == EPISODE - 1).unsqueeze(-1)
    return TensorDict(
        {
            "observation": g.float().unsqueeze(-1),
            "pixels": (g % 256).to(torch.uint8).reshape(n, 1, 1, 1).expand(n, 3, 16, 16).clone(),
            "action": torch.zeros(n, 1),
            "is_init": (g % EPISODE == 0).unsqueeze(-1),
            "stream_id": torch.zeros(n, dtype=torch.long),
            "next": {
                "observation": (g + 1).float().unsqueeze(-1),
                "pixels": ((g + 1) % 256).to(torch.uint8).reshape(n, 1, 1, 1).expand(n, 3, 16, 16).clone(),
                "reward": (g % 7 == 0).float().unsqueeze(-1),
                "done": last,
                "terminated": torch.zeros(n, 1, dtype=torch.bool),
                "truncated": last.clone(),
            },
        },
        [n],
    )


def _buffer(capacity: int):
    spec = TrainSpec(capacity=capacity, batch_size=4, length=8, across_episodes=True, obs_keys=("observation",),
                     learning_starts=0, update_ratio=1.0)
    rb, transform = make_replay(spec, capacity, RewardSmoother("gaussian", sigma=SIGMA))
    return rb, transform


def _run(run_dir, capacity: int, chunks: int, chunk: int = 37):
    """Write `chunks` chunks, checkpoint (and prune) after each; returns buffer, log, bytes per save."""
    rb, transform = _buffer(capacity)
    log = ReplayLog(rb, run_dir / "replay_log")
    sizes = []
    for c in range(chunks):
        rb.extend(_chunk(c * chunk, chunk))
        before = sum(p.stat().st_size for p in log.directory.iterdir()) if log.directory.is_dir() else 0
        checkpoint.save(run_dir, {"step": (c + 1) * chunk, "transform": transform.state_dict()}, buffers={"replay": log})
        sizes.append(sum(p.stat().st_size for p in log.directory.iterdir()) - before)
        log.prune()
    return rb, transform, log, sizes


def _restore(run_dir, capacity: int):
    rb, transform = _buffer(capacity)
    log = ReplayLog(rb, run_dir / "replay_log")
    state = checkpoint.load(run_dir, buffers={"replay": log})
    transform.load_state_dict(state["transform"])
    return rb, transform, log, state


def _all(rb) -> TensorDict:
    return rb.storage.get(torch.arange(len(rb)))


@pytest.mark.parametrize("capacity,chunks", [(500, 10), (120, 10)], ids=["not-wrapped", "wrapped-3x"])
def test_restored_buffer_equals_the_saved_one(tmp_path, capacity, chunks):
    rb, _, _, _ = _run(tmp_path, capacity, chunks)
    rb2, _, _, state = _restore(tmp_path, capacity)
    assert state["step"] == chunks * 37
    assert len(rb2) == len(rb) and len(rb) == min(capacity, rb._writer._write_count)
    assert (_all(rb2) == _all(rb)).all()
    assert rb2._writer._cursor == rb._writer._cursor and rb2._writer._write_count == rb._writer._write_count
    torch.manual_seed(3)
    s1 = rb.sample()
    torch.manual_seed(3)
    s2 = rb2.sample()
    assert (s1 == s2).all()
    # the stored rewards are the smoothed ones, not smoothed a second time on restore: scipy's
    # filter per episode (reflect mode at the episode's ends is not the smoother's boundary rule,
    # so compare the interior, more than 4 sigma from either end)
    stored = _all(rb2)
    g = stored["observation"].reshape(-1).long()
    r = stored["next", "reward"].reshape(-1)
    for ep in sorted(set((g // EPISODE).tolist()))[1:-1]:
        idx = torch.nonzero(g // EPISODE == ep).reshape(-1)
        if len(idx) < EPISODE:
            continue
        raw = ((torch.arange(ep * EPISODE, (ep + 1) * EPISODE) % 7) == 0).double().numpy()
        ref = gaussian_filter1d(raw, SIGMA, mode="constant", truncate=4.0)
        order = torch.argsort(g[idx])
        np.testing.assert_allclose(r[idx][order].numpy()[10:-10], ref[10:-10], atol=1e-5)


def test_a_checkpoint_writes_only_the_new_steps(tmp_path):
    capacity, chunks = 400, 8
    rb, _, log, sizes = _run(tmp_path, capacity, chunks)
    # every save after the first writes about one chunk (37 steps), not the whole buffer
    per_step = sizes[-1] / 37
    assert all(abs(s - 37 * per_step) < 0.2 * 37 * per_step for s in sizes[1:])
    assert sizes[-1] < 0.2 * per_step * len(rb)
    # torchrl's own dump of the same buffer grows with the buffer
    dump = tmp_path / "dump"
    rb.dumps(str(dump))
    full = sum(p.stat().st_size for p in dump.rglob("*") if p.is_file())
    assert full > 4 * sizes[-1]


def test_prune_keeps_only_what_the_kept_checkpoints_still_hold(tmp_path):
    """After 12 saves (the buffer wrapped 3x) the segments on disk are exactly those listed by the
    kept checkpoint generations (the newest and the older ones kept for a fallback); each holds
    steps its generation's buffer still held."""
    capacity = 120
    rb, _, log, _ = _run(tmp_path, capacity, 12)
    gens = checkpoint.generations(tmp_path)
    assert len(gens) == checkpoint.KEEP
    listed = set()
    for g in gens:
        listing = json.loads((g.path / "buffer_replay" / "log.json").read_text())
        segs = [tuple(x) for x in listing["segments"]]
        assert all(end > listing["written"] - capacity for _, end in segs)  # none fully overwritten
        assert segs[0][0] <= listing["written"] - capacity  # but the oldest held step is kept
        listed |= set(segs)
    kept = sorted(p.name for p in log.directory.iterdir())
    assert {tuple(int(x) for x in n[4:-3].split("_")) for n in kept} == listed
    written = rb._writer._write_count
    assert min(end for _, end in listed) > written - capacity - 3 * 37  # nothing older than the kept ones


def test_a_save_that_crashed_before_its_swap_is_ignored(tmp_path):
    """The segment of a save that died after writing it but before its checkpoint was swapped in
    is not restored (the old checkpoint does not list it); loading leaves it alone (a reader of a
    live run must not delete what the next checkpoint will list) and the resumed run's next
    save + prune deletes it."""
    capacity = 300
    rb, transform, log, _ = _run(tmp_path, capacity, 4)
    saved = _all(rb).clone()
    rb.extend(_chunk(4 * 37, 37))
    rb.extend(_chunk(5 * 37, 37))
    log.dumps(tmp_path / "checkpoint.tmp" / "buffer_replay")  # crash: no swap
    orphan = sorted(log.directory.iterdir())[-1]
    half_written = log.directory / "seg_000000000000222_000000000000259.pt.tmp"
    half_written.write_bytes(b"\0" * 100)
    rb2, transform2, log2, state = _restore(tmp_path, capacity)
    assert state["step"] == 4 * 37
    assert (_all(rb2) == saved).all()
    assert orphan.exists() and half_written.exists()  # loading deletes nothing
    # the run goes on from there: the next save writes those steps again, once, and prunes
    rb2.extend(_chunk(4 * 37, 37))
    checkpoint.save(tmp_path, {"step": 5 * 37, "transform": transform2.state_dict()}, buffers={"replay": log2})
    log2.prune()
    assert not orphan.exists() and not half_written.exists()
    listed = {f"seg_{a:015d}_{b:015d}.pt" for a, b in log2._segments}
    assert {p.name for p in log2.directory.iterdir()} == listed
    rb3, _, _, _ = _restore(tmp_path, capacity)
    g = _all(rb3)["observation"].reshape(-1)
    assert torch.equal(g, torch.arange(len(g)).float())  # every step once, in order


def test_restore_into_a_larger_buffer(tmp_path):
    """A run extended to more steps gets a larger buffer: the saved steps go to its first slots in
    write order, also when the smaller buffer had wrapped."""
    rb, _, _, _ = _run(tmp_path, 120, 6)
    rb2, _, log2, _ = _restore(tmp_path, 1000)
    assert len(rb2) == len(rb) == 120
    g = _all(rb2)["observation"].reshape(-1)
    written = rb._writer._write_count
    assert torch.equal(g, torch.arange(written - 120, written).float())
    rb2.extend(_chunk(6 * 37, 37))  # and saving/restoring it again keeps the order
    checkpoint.save(tmp_path, {"step": 7 * 37, "transform": {}}, buffers={"replay": log2})
    rb3, _ = _buffer(1000)
    checkpoint.load(tmp_path, buffers={"replay": ReplayLog(rb3, tmp_path / "replay_log")})
    assert (_all(rb3) == _all(rb2)).all()
    with pytest.raises(ValueError, match="capacity >= 1000"):
        rb4, _ = _buffer(100)
        checkpoint.load(tmp_path, buffers={"replay": ReplayLog(rb4, tmp_path / "replay_log")})


# ---------------------------------------------------------------------------- readers are read-only
def _tree(directory):
    """{relative path: (size, mtime_ns)} of every file and folder under ``directory``."""
    return {p.relative_to(directory).as_posix(): (p.stat().st_size if p.is_file() else -1, p.stat().st_mtime_ns)
            for p in sorted(directory.rglob("*"))}


def test_load_run_without_a_checkpoint_writes_and_deletes_nothing(tmp_path):
    """A run killed before its first checkpoint leaves segments in replay_log/: a reader (load_run)
    leaves them, and everything else, as it found them; the run that saves there removes them with
    its first checkpoint (before writing its own segment) and lists only its own."""
    rb, _, log, _ = _run(tmp_path / "killed", 200, 2)  # segments of a run ...
    run_dir = tmp_path / "run"
    (run_dir / "replay_log").mkdir(parents=True)
    for seg in (tmp_path / "killed" / "replay_log").iterdir():  # ... whose checkpoints are gone
        (run_dir / "replay_log" / seg.name).write_bytes(seg.read_bytes())
    (run_dir / "replay_log" / "seg_000000000000074_000000000000111.pt.tmp").write_bytes(b"\0" * 10)
    orphans = sorted(p.name for p in (run_dir / "replay_log").iterdir())
    before = _tree(run_dir)
    rb2, _ = _buffer(200)
    state, log2 = load_run(run_dir, rb2)
    assert state is None and len(rb2) == 0
    assert _tree(run_dir) == before
    empty = tmp_path / "empty"
    empty.mkdir()
    assert load_run(empty, _buffer(200)[0])[0] is None and list(empty.iterdir()) == []  # not even a folder
    # the writer: its first save removes the orphans, then writes and lists its own segment
    rb2.extend(_chunk(0, 30))
    checkpoint.save(run_dir, {"step": 30}, buffers={"replay": log2})
    on_disk = sorted(p.name for p in (run_dir / "replay_log").iterdir())
    stored = len(rb2)  # the steps the smoothing transform has written (it holds back the last few)
    assert 0 < stored <= 30
    assert on_disk == [f"seg_{0:015d}_{stored:015d}.pt"] and on_disk[0] not in orphans
    rb3, _ = _buffer(200)
    assert load_run(run_dir, rb3)[0]["step"] == 30
    assert torch.equal(_all(rb3)["observation"].reshape(-1), torch.arange(stored).float())


def _live_run_cmd(run_dir):
    small = {"latent_dim": 32, "mlp_dim": 32, "enc_dim": 32, "num_channels": 8, "num_samples": 16, "num_elites": 4,
             "num_pi_trajs": 2, "iterations": 1, "batch_size": 16, "seed_steps": 100, "pretrain_updates": 10,
             "update_ratio": 0.1, "collect_steps": 10}
    return [sys.executable, str(ROOT / "benchmarks" / "run.py"), "algo=tdmpc2", "env=spike", "+env.options.length=50",
            "steps=600", "eval_every=600", "checkpoint_every=200", "progress=false", "threads=1", "device=cpu",
            *[f"algo.{k}={v}" for k, v in small.items()], f"hydra.run.dir={run_dir}"]


@pytest.mark.slow
def test_a_polling_reader_beside_a_live_run_never_breaks_it(tmp_path):
    """A reader calling load_run over and over on a run dir while benchmarks/run.py trains into it
    (from before its first checkpoint to its end): the run finishes (rc 0) with all its steps, and
    the reader saw its checkpoints."""
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    run_dir = tmp_path / "run"
    err = open(tmp_path / "err.txt", "w")
    proc = subprocess.Popen(_live_run_cmd(run_dir), env={**os.environ, "OMP_NUM_THREADS": "1"},
                            stdout=subprocess.DEVNULL, stderr=err)
    polls_before_first, steps_seen, changing = 0, set(), 0
    deadline = time.time() + 600
    try:
        while proc.poll() is None and time.time() < deadline:
            try:
                state, _ = load_run(run_dir, ReplayBuffer(storage=LazyTensorStorage(5000)))
            except checkpoint.CheckpointError:  # a save rotated the generation being read: read again
                changing += 1
                continue
            if state is None:
                polls_before_first += 1
            else:
                steps_seen.add(int(state["step"]))
                time.sleep(0.05)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=60)
        err.close()
    assert proc.returncode == 0, (tmp_path / "err.txt").read_text()[-3000:]
    assert polls_before_first > 0 and steps_seen, (polls_before_first, steps_seen)
    rb = ReplayBuffer(storage=LazyTensorStorage(5000))
    state, _ = load_run(run_dir, rb)
    assert state["step"] == 600
