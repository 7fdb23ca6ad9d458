"""DreamerV3 backend speed on the machine it runs on: world-model updates/s and full updates/s (world model +
imagination + actor + critic) at the ``tiny`` preset and the paper's S size, vector and pixel
inputs, plus the share of wall time a training loop spends in reward smoothing (RewardSmoothing on
the replay write path), optionally with ``torch.compile`` of the RSSM step.

    python benchmarks/speed/dreamer_speed.py [--threads 1] [--reps 5] [--compile] [--sizes tiny S]
        [--archs 2023 torchrl] [--precisions preset float32 bfloat16]

Prints one line per case (medians over ``--reps`` updates after 2 warm-up updates). ``preset`` is
the preset's own precision (both presets: ``auto``, i.e. bfloat16 where the CPU has native bfloat16
matmuls, else float32). Cases of one size are timed
interleaved (one update of each in turn), so their ratios are measured side by side.
torchrl's own DreamerV3 stack is timed against ours in benchmarks/speed/dreamer_vs_torchrl.py.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import torch

from dreamsmooth import RewardSmoother
from dreamsmooth.backends.dreamer.agent import DreamerAgent
from dreamsmooth.backends.dreamer.presets import make_config


def fake_batch(cfg, obs_shapes, action_dim):
    B, T = cfg.batch_size, cfg.batch_length

    def make(shape):
        if len(shape) == 3:
            return torch.randint(0, 256, (B, T, *shape), dtype=torch.uint8)
        return torch.randn(B, T, *shape)

    is_first = torch.zeros(B, T, dtype=torch.bool)
    is_first[:, 0] = True
    return {
        "obs": {k: make(s) for k, s in obs_shapes.items()},
        "obs_first": {k: make(s) for k, s in obs_shapes.items()},
        "action": torch.rand(B, T, action_dim) * 2 - 1,
        "reward": torch.randn(B, T),
        "terminated": torch.zeros(B, T, dtype=torch.bool),
        "is_first": is_first,
    }


def time_updates(cfgs, obs_shapes, reps, discrete=False, action_dim=6):
    """Median world-model and full update seconds of each config, timed interleaved."""
    cases = [(DreamerAgent(obs_shapes, action_dim, discrete, c), fake_batch(c, obs_shapes, action_dim)) for c in cfgs]
    times = [([], []) for _ in cases]
    for i in range(reps + 2):
        for (agent, batch), (wm_times, full_times) in zip(cases, times):
            t0 = time.perf_counter()
            _, starts = agent.train_world_model(batch)
            t1 = time.perf_counter()
            agent.train_behavior(starts)
            t2 = time.perf_counter()
            if i >= 2:
                wm_times.append(t1 - t0)
                full_times.append(t2 - t0)
    return [(statistics.median(w), statistics.median(f)) for w, f in times]


def smoothing_share(cfg, reps):
    """Time RewardSmoothing's write path (rb.extend of 16-step chunks, Gaussian sigma 3) against one
    tiny full update per 16 policy steps (the tiny train ratio): the loop's smoothing share."""
    from tensordict import TensorDict

    from dreamsmooth.backends.common.agent import TrainSpec
    from dreamsmooth.backends.common.replay import make_replay

    spec = TrainSpec(capacity=100_000, batch_size=cfg.batch_size, length=cfg.batch_length, across_episodes=True,
                     obs_keys=("observation",), learning_starts=0, update_ratio=1.0)
    rb, _ = make_replay(spec, 100_000, RewardSmoother("gaussian", sigma=3.0))
    chunk = 16
    n_chunks = 200
    t0 = time.perf_counter()
    for c in range(n_chunks):
        done = torch.zeros(chunk, 1, dtype=torch.bool)
        if (c + 1) % 32 == 0:
            done[-1] = True
        td = TensorDict(
            {
                "observation": torch.randn(chunk, 5),
                "action": torch.randn(chunk, 1),
                "is_init": torch.zeros(chunk, 1, dtype=torch.bool),
                "stream_id": torch.zeros(chunk, dtype=torch.long),
                "next": {"observation": torch.randn(chunk, 5), "reward": torch.rand(chunk, 1), "done": done, "terminated": torch.zeros_like(done), "truncated": done.clone()},
            },
            [chunk],
        )
        rb.extend(td)
    per_step = (time.perf_counter() - t0) / (n_chunks * chunk)
    ((_, full),) = time_updates([cfg], {"observation": (5,)}, reps, action_dim=1)
    per_step_train = full * cfg.updates_per_policy_step
    return per_step, per_step_train, per_step / (per_step + per_step_train)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument("--sizes", nargs="+", default=["tiny", "S"])
    parser.add_argument("--inputs", nargs="+", default=["vector", "pixel"])
    parser.add_argument("--compile", action="store_true", help="also time with torch.compile of the RSSM step")
    parser.add_argument("--archs", nargs="+", default=["2023", "torchrl"])
    parser.add_argument("--precisions", nargs="+", default=["preset", "bfloat16"])
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}")
    print(f"load average {os.getloadavg()[0]:.1f}")
    for size in args.sizes:
        base = make_config("tiny") if size == "tiny" else make_config("paper", size=size)
        cfgs = []
        for arch in args.archs:
            for precision in dict.fromkeys(base.precision if p == "preset" else p for p in args.precisions):
                for compiled in [False, True] if args.compile else [False]:
                    cfgs.append(base.replace(arch=arch, precision=precision, compile=compiled))
        for inputs in args.inputs:
            shapes = {"observation": (24,)} if inputs == "vector" else {"pixels": (3, 64, 64)}
            t_start = time.perf_counter()
            for c, (wm, full) in zip(cfgs, time_updates(cfgs, shapes, args.reps)):
                print(
                    f"{size:>4} {inputs:>6} batch {c.batch_size}x{c.batch_length} arch={c.arch:7} {c.precision:8} "
                    f"compile={c.compile!s:5} world model {1 / wm:6.2f} upd/s ({wm:.3f} s)  full {1 / full:6.2f} upd/s ({full:.3f} s)",
                    flush=True,
                )
            if args.compile:
                print(f"  [{size} {inputs}: {time.perf_counter() - t_start:.0f} s incl. compilation]", flush=True)
    print(f"load average {os.getloadavg()[0]:.1f}")
    per_step, per_step_train, share = smoothing_share(make_config("tiny"), args.reps)
    print(
        f"smoothing (gaussian sigma 3, RewardSmoothing on rb.extend): {per_step * 1e6:.0f} us/step; "
        f"tiny training {per_step_train * 1e3:.1f} ms/policy step -> smoothing share {100 * share:.2f}% (excl. env and acting)"
    )


if __name__ == "__main__":
    main()
