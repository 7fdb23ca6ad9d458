#!/usr/bin/env python
"""Bytes per stored step of a pixel replay: torchrl's layout (root and ``next`` observation in every
step) against ours (each observation once: ``("next", obs)`` per step plus one reset entry per
episode, :mod:`dreamsmooth.backends.common.replay`).

    python benchmarks/speed/replay_memory.py --steps 4000 --episode 500

Both buffers are filled from the same env (``spike-pixel``, 3 x 64 x 64 uint8 frames, random
actions, ``--episode`` steps per episode) with Gaussian smoothing on write: torchrl's layout from
``env.rollout`` chunks as a torchrl ``Collector`` stores them, ours from the training loop's
:class:`~dreamsmooth.backends.common.collect.EnvStepper`. Bytes are those of the storage's tensors
(``LazyTensorStorage``), divided by the env steps stored; the last column projects a 1e6-step
replay (the DreamerV3 paper size).
"""

from __future__ import annotations

import argparse

import torch
from torchrl.data import LazyTensorStorage, ReplayBuffer

from dreamsmooth import RewardSmoother, RewardSmoothing
from dreamsmooth.backends.common.agent import TrainSpec
from dreamsmooth.backends.common.collect import EnvStepper
from dreamsmooth.backends.common.replay import RESET_KEY, TRAJ_KEY, make_replay
from dreamsmooth.envs import make


def storage_bytes(rb) -> int:
    data = rb.storage._storage  # the allocated tensors
    return sum(t.numel() * t.element_size() for t in data.values(True, True) if isinstance(t, torch.Tensor))


class _RandomAgent:
    device = torch.device("cpu")

    def initial_state(self, n):
        return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--episode", type=int, default=500)
    args = ap.parse_args()
    torch.manual_seed(0)
    smoother = RewardSmoother("gaussian", sigma=3.0)

    # torchrl's layout: rollout chunks (root + next observation), traj ids as the collector writes them
    env = make("spike-pixel", length=args.episode, seed=0)
    rb_old = ReplayBuffer(storage=LazyTensorStorage(args.steps), transform=RewardSmoothing(smoother))
    done, traj = 0, 0
    while done < args.steps:
        td = env.rollout(min(args.episode, args.steps - done), break_when_any_done=True)
        td.set(TRAJ_KEY, torch.full(td.shape, traj, dtype=torch.long))
        rb_old.extend(td)
        done, traj = done + td.numel(), traj + 1
    rb_old.transform[0].flush(rb_old)
    old_steps = len(rb_old)

    # ours: the training loop's stepper (random actions) into the common replay
    spec = TrainSpec(capacity=2 * args.steps, batch_size=1, length=16, across_episodes=True, obs_keys=("pixels",),
                     learning_starts=args.steps, update_ratio=0.0)
    rb_new, transform = make_replay(spec, 2 * args.steps, smoother)
    stepper = EnvStepper([make("spike-pixel", length=args.episode, seed=0)], _RandomAgent(), ("pixels",), smoother)
    for _ in range(args.steps // 100):
        chunks, _ = stepper.collect(100, random_policy=True)
        for c in chunks:
            rb_new.extend(c)
    transform.flush(rb_new)
    entries = rb_new[: len(rb_new)]
    new_steps = int((~entries.get(RESET_KEY).reshape(-1)).sum())
    # our storage is allocated for 2 x steps entries: count the bytes of the entries in use
    per_entry = storage_bytes(rb_new) / rb_new.storage.max_size
    new_bytes = per_entry * len(rb_new)

    old_per_step = storage_bytes(rb_old) / old_steps
    new_per_step = new_bytes / new_steps
    print(f"spike-pixel, 3x64x64 uint8, {args.episode}-step episodes, {args.steps} env steps each, Gaussian smoothing")
    print("| layout | entries | env steps | bytes per env step | 1e6 steps |")
    print("|---|---:|---:|---:|---:|")
    print(f"| torchrl (root + next obs per step) | {old_steps} | {old_steps} | {old_per_step:.0f} | "
          f"{old_per_step * 1e6 / 1e9:.1f} GB |")
    print(f"| ours (next obs + one reset entry per episode) | {len(rb_new)} | {new_steps} | {new_per_step:.0f} | "
          f"{new_per_step * 1e6 / 1e9:.1f} GB |")
    print(f"ratio: {old_per_step / new_per_step:.2f}x fewer bytes per step")


if __name__ == "__main__":
    main()
