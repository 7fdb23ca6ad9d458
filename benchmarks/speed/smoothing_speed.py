"""How fast is reward smoothing? Prints a markdown table; all rows measured in one run.

    python benchmarks/speed/smoothing_speed.py [--episodes 1000] [--steps 1000] [--repeats 7] [--threads 1]

(a) Smoothing E episodes of T steps: RewardSmoother's batched path against scipy's own
    batched call on the same [E, T] array, a per-episode loop over
    scipy.ndimage.gaussian_filter1d (what the paper's code does, one episode at a time),
    and the per-step Python EMA loop of the paper's code.
(b) ReplayBuffer.extend of a [16, 1000] collector chunk with and without RewardSmoothing.

Each timing is the median of ``--repeats`` runs after one warm-up run.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch
from scipy.ndimage import gaussian_filter1d
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer

from dreamsmooth import RewardSmoother, RewardSmoothing


def median_times(fns: dict, repeats: int) -> dict:
    """Median wall time of each function; the functions take turns within every repeat
    (in a shuffled order), so load from other processes hits them all alike."""
    order = list(fns)
    for name in order:
        fns[name]()  # warm-up
    times = {name: [] for name in order}
    rng = np.random.default_rng(0)
    for _ in range(repeats):
        for name in rng.permutation(order):
            t0 = time.perf_counter()
            fns[name]()
            times[name].append(time.perf_counter() - t0)
    return {name: statistics.median(t) for name, t in times.items()}


def papers_ema_loop(rewards: np.ndarray, alpha: float) -> np.ndarray:
    """The per-step loop of the paper's code (embodied/core/smoothing.py), one episode at a time."""
    out = np.empty_like(rewards)
    for e in range(rewards.shape[0]):
        r = rewards[e]
        prev = r[0]
        for i in range(len(r)):
            prev = alpha * prev + (1 - alpha) * r[i]
            out[e, i] = prev
    return out


def collector_chunk(n_envs: int, T: int, obs_dim: int, seed: int = 0) -> TensorDict:
    """A [n_envs, T] batch shaped like a torchrl collector's output for a state-based task."""
    g = torch.Generator().manual_seed(seed)
    done = torch.rand(n_envs, T, 1, generator=g) < 1 / 250
    traj = torch.cumsum(torch.cat([torch.zeros(n_envs, 1, 1, dtype=torch.long), done[:, :-1].long()], 1), 1)
    traj = (traj + 10_000 * torch.arange(n_envs).view(-1, 1, 1)).squeeze(-1)
    return TensorDict({
        "observation": torch.randn(n_envs, T, obs_dim, generator=g),
        "action": torch.randn(n_envs, T, 6, generator=g),
        "collector": {"traj_ids": traj},
        "next": {"observation": torch.randn(n_envs, T, obs_dim, generator=g),
                 "reward": torch.randn(n_envs, T, 1, generator=g),
                 "done": done, "terminated": torch.zeros_like(done), "truncated": done.clone()},
    }, batch_size=[n_envs, T])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--chunks", type=int, default=20, help="extend calls per timing in (b)")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads (default 1: on a shared 2-core machine a second busy core stalls every "
                         "multi-threaded torch op by milliseconds, which swamps what is measured)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    E, T, n = args.episodes, args.steps, args.repeats
    rng = np.random.default_rng(0)
    R = rng.normal(size=(E, T))
    R[rng.random((E, T)) < 0.01] += 300.0
    done = np.zeros((E, T), bool)
    done[:, -1] = True

    rows = []
    gauss_rp, gauss_nearest = RewardSmoother("gaussian", sigma=3.0), RewardSmoother("gaussian", sigma=3.0, boundary="nearest")
    ema, ema_rp = RewardSmoother("ema", alpha=0.33, boundary="nearest"), RewardSmoother("ema", alpha=0.33)
    flat_r, flat_done = R.reshape(1, -1), done.reshape(1, -1)
    t = median_times({
        "scipy_batch": lambda: gaussian_filter1d(R, 3.0, axis=1, mode="nearest"),
        "scipy_loop": lambda: [gaussian_filter1d(r, 3.0, mode="nearest") for r in R],
        "ours_rp": lambda: gauss_rp(R),
        "ours_nearest": lambda: gauss_nearest(R),
        "ours_stream": lambda: gauss_rp(flat_r, done=flat_done),
        "ema": lambda: ema(R),
        "ema_stream": lambda: ema_rp(flat_r, done=flat_done),
    }, n)
    t_scipy_batch, t_scipy_loop, t_ours_rp, t_ours_nearest, t_ours_stream, t_ema, t_ema_stream = (
        t[k] for k in ("scipy_batch", "scipy_loop", "ours_rp", "ours_nearest", "ours_stream", "ema", "ema_stream"))
    t_ema_loop = median_times({"loop": lambda: papers_ema_loop(R, 0.33)}, max(1, n // 3))["loop"]
    ref = papers_ema_loop(R, 0.33)
    assert np.allclose(ema(R), ref), "EMA disagrees with the paper's loop"

    rows.append(("gaussian sigma=3: scipy gaussian_filter1d, batched [E, T] call", t_scipy_batch, "1.00 (reference)"))
    rows.append(("gaussian sigma=3: scipy, per-episode loop", t_scipy_loop, f"{t_scipy_batch / t_scipy_loop:.2f}"))
    rows.append(("gaussian sigma=3: RewardSmoother, boundary=nearest, [E, T]", t_ours_nearest, f"{t_scipy_batch / t_ours_nearest:.2f}"))
    rows.append(("gaussian sigma=3: RewardSmoother, return-preserving, [E, T]", t_ours_rp, f"{t_scipy_batch / t_ours_rp:.2f}"))
    rows.append(("gaussian sigma=3: RewardSmoother, one flat stream + done mask", t_ours_stream, f"{t_scipy_batch / t_ours_stream:.2f}"))
    rows.append(("ema alpha=0.33: the paper's per-step Python loop", t_ema_loop, "1.00 (reference)"))
    rows.append(("ema alpha=0.33: RewardSmoother, boundary=nearest, [E, T]", t_ema, f"{t_ema_loop / t_ema:.0f}"))
    rows.append(("ema alpha=0.33: RewardSmoother, return-preserving, flat stream + done", t_ema_stream, f"{t_ema_loop / t_ema_stream:.0f}"))

    # (b) extend with and without the transform, fresh buffers per timing
    ext_rows = []
    for data_label, obs_dim in [("state-sized steps (17-dim observation)", 17), ("pixel-sized steps (3x64x64 uint8 observation)", None)]:
        if obs_dim is None:
            chunks = [collector_chunk(16, 1000, 1, seed=i) for i in range(max(2, args.chunks // 5))]
            for c in chunks:
                c["pixels"] = torch.randint(0, 255, (16, 1000, 3, 64, 64), dtype=torch.uint8)
        else:
            chunks = [collector_chunk(16, 1000, obs_dim, seed=i) for i in range(args.chunks)]
        cap = 16_000 * len(chunks) + 1
        makers = {
            "no transform": lambda: ReplayBuffer(storage=LazyTensorStorage(cap)),
            "RewardSmoothing(gaussian sigma=3)": lambda: ReplayBuffer(
                storage=LazyTensorStorage(cap), transform=RewardSmoothing(RewardSmoother("gaussian", sigma=3.0))),
            "RewardSmoothing(ema alpha=0.33)": lambda: ReplayBuffer(
                storage=LazyTensorStorage(cap), transform=RewardSmoothing(RewardSmoother("ema", alpha=0.33))),
        }

        def run(make, chunks=chunks):
            rb = make()
            for c in chunks:
                rb.extend(c.reshape(-1))

        te = median_times({k: (lambda m=m: run(m)) for k, m in makers.items()}, n)
        ext_rows.append((data_label, [(k, te[k] / len(chunks)) for k in makers]))
        del chunks

    print(f"## (a) smoothing {E} episodes x {T} steps (median of {n}, after warm-up)\n")
    print("| method | time (ms) | speed vs reference (x) |\n|---|---:|---:|")
    for name, t, ratio in rows:
        print(f"| {name} | {t * 1e3:.1f} | {ratio} |")
    for data_label, results in ext_rows:
        base = results[0][1]
        print(f"\n## (b) ReplayBuffer.extend of a [16, 1000] chunk, flattened, {data_label} (median of {n})\n")
        print("| buffer | time per extend (ms) | overhead vs no transform |\n|---|---:|---:|")
        for name, t in results:
            print(f"| {name} | {t * 1e3:.2f} | {100 * (t / base - 1):+.1f}% |")
    print(f"\ntorch threads: {torch.get_num_threads()}")


if __name__ == "__main__":
    main()
