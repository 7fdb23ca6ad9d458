"""Replay checkpoints: torchrl's whole-buffer dump against the incremental ReplayLog, side by side.

    python benchmarks/speed/checkpoint_speed.py [--steps 20000] [--every 5000] [--capacity 20000] [--size 64]

A DreamerV3 replay (``backends.common.replay.make_replay`` with DreamerV3's windows, Gaussian smoothing on write) is filled
with pixel steps (uint8 [3, size, size] observations at the root and in ``next``, as the backend
stores them); after every ``--every`` steps both ways checkpoint it through
``backends.common.checkpoint.save`` (atomic swap, fsync) into their own run directory, one after the
other, and the seconds and bytes each checkpoint writes are printed. Then both are restored into
fresh buffers (timed) and compared step for step.
"""

from __future__ import annotations

import argparse
import pathlib
import shutil
import tempfile
import time

import torch
from tensordict import TensorDict

from dreamsmooth import RewardSmoother
from dreamsmooth.backends.common import checkpoint
from dreamsmooth.backends.common.replay_log import ReplayLog
from dreamsmooth.backends.common.agent import TrainSpec
from dreamsmooth.backends.common.replay import make_replay as _make_replay


def make_replay(capacity, smoother, batch_size, length):
    """DreamerV3's replay: windows of ``length`` steps of one stream, across episode ends."""
    spec = TrainSpec(capacity=capacity, batch_size=batch_size, length=length, across_episodes=True,
                     obs_keys=("pixels",), learning_starts=0, update_ratio=1.0)
    return _make_replay(spec, capacity, smoother)


def chunk(g0: int, n: int, size: int) -> TensorDict:
    g = torch.arange(g0, g0 + n)
    last = (g % 500 == 499).unsqueeze(-1)
    img = torch.randint(0, 256, (n, 3, size, size), dtype=torch.uint8)
    return TensorDict(
        {
            "pixels": img,
            "action": torch.rand(n, 6),
            "is_init": (g % 500 == 0).unsqueeze(-1),
            "stream_id": torch.zeros(n, dtype=torch.long),
            "next": {
                "pixels": img.roll(1, 0),
                "reward": (torch.rand(n, 1) < 0.01).float(),
                "done": last,
                "terminated": torch.zeros(n, 1, dtype=torch.bool),
                "truncated": last.clone(),
            },
        },
        [n],
    )


def du(path: pathlib.Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--every", type=int, default=5000)
    ap.add_argument("--capacity", type=int, default=20000)
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--dir", default=None, help="scratch folder (default: a temporary one)")
    args = ap.parse_args()
    torch.manual_seed(0)
    root = pathlib.Path(args.dir or tempfile.mkdtemp(prefix="ckpt_speed_"))
    whole_dir, log_dir = root / "whole", root / "log"
    rb, transform = make_replay(args.capacity, RewardSmoother("gaussian", sigma=3.0), 16, 64)
    log = ReplayLog(rb, log_dir / "replay_log")
    print(f"replay: capacity {args.capacity}, pixels uint8 [3, {args.size}, {args.size}] at root and next, "
          f"checkpoint every {args.every} steps, scratch {root}")
    print("| step | stored | torchrl dump s | torchrl dump MB written | ReplayLog s | ReplayLog MB written |")
    print("|---:|---:|---:|---:|---:|---:|")
    g = 0
    tot = {"whole_s": 0.0, "whole_b": 0, "log_s": 0.0, "log_b": 0}
    while g < args.steps:
        n = min(args.every, args.steps - g)
        for c in range(0, n, 500):
            rb.extend(chunk(g + c, min(500, n - c), args.size))
        g += n
        state = {"step": g, "transform": transform.state_dict()}
        t = time.perf_counter()
        checkpoint.save(whole_dir, state, buffers={"replay": rb})
        whole_s = time.perf_counter() - t
        whole_b = du(whole_dir / "checkpoint")  # the whole new checkpoint is written each time
        before = du(log_dir) if log_dir.exists() else 0
        t = time.perf_counter()
        checkpoint.save(log_dir, state, buffers={"replay": log})
        log.prune()
        log_s = time.perf_counter() - t
        log_b = max(du(log_dir) - before, 0) + du(log_dir / "checkpoint" / "buffer_replay")
        for k, v in (("whole_s", whole_s), ("whole_b", whole_b), ("log_s", log_s), ("log_b", log_b)):
            tot[k] += v
        print(f"| {g} | {len(rb)} | {whole_s:.2f} | {whole_b / 1e6:.0f} | {log_s:.2f} | {log_b / 1e6:.0f} |")
    print(f"| total | | {tot['whole_s']:.2f} | {tot['whole_b'] / 1e6:.0f} | {tot['log_s']:.2f} | {tot['log_b'] / 1e6:.0f} |")
    print(f"time ratio torchrl dump / ReplayLog: {tot['whole_s'] / tot['log_s']:.2f}x; "
          f"bytes ratio {tot['whole_b'] / max(tot['log_b'], 1):.2f}x")

    rb_a, _ = make_replay(args.capacity, RewardSmoother("gaussian", sigma=3.0), 16, 64)
    t = time.perf_counter()
    checkpoint.load(whole_dir, buffers={"replay": rb_a})
    load_whole = time.perf_counter() - t
    rb_b, _ = make_replay(args.capacity, RewardSmoother("gaussian", sigma=3.0), 16, 64)
    t = time.perf_counter()
    checkpoint.load(log_dir, buffers={"replay": ReplayLog(rb_b, log_dir / "replay_log")})
    load_log = time.perf_counter() - t
    idx = torch.arange(len(rb))
    same = bool((rb_a.storage.get(idx) == rb.storage.get(idx)).all()) and bool((rb_b.storage.get(idx) == rb.storage.get(idx)).all())
    print(f"restore: torchrl dump {load_whole:.2f} s, ReplayLog {load_log:.2f} s; both equal the live buffer: {same}")
    if args.dir is None:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
