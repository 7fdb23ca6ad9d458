"""Steps per second of the dreamsmooth.envs environments, random actions.

For each environment: the state variant, the pixel variant with default
rendering, and the pixel variant with ``fast_render=True`` (shadows,
reflections and MSAA off), where they exist. Each measurement steps the
torchrl env (``rand_action`` + ``step_and_maybe_reset``, so resets are
included) for ``--seconds`` of wall time after one warm-up step, and reports
agent steps/s and environment frames/s (agent steps x action repeat).

    python benchmarks/speed/env_speed.py                       # default set, ~2 minutes
    python benchmarks/speed/env_speed.py --envs hand dmc-walker-walk --seconds 5
    python benchmarks/speed/env_speed.py --modes state --json speeds.json

Speeds depend on the machine and on what else runs on it; state the machine
and MUJOCO_GL (printed) with any number you quote.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import torch

from dreamsmooth import envs

# name of the state variant -> (pixel variant or None, action repeat)
DEFAULT_ENVS = {
    "hand": ("hand-pixel", 1),
    "dmc-cartpole-swingup": ("dmc-cartpole-swingup-pixel", 2),
    "dmc-walker-walk": ("dmc-walker-walk-pixel", 2),
    "dmc-cheetah-run": ("dmc-cheetah-run-pixel", 2),
    "metaworld-pick-place": ("metaworld-pick-place-pixel", 1),
    "robodesk": ("robodesk-pixel", 8),
    "crafter": (None, 1),
    "atari-pong": (None, 4),
}
PIXEL_ONLY = ("crafter", "atari-")
MODES = ("state", "pixels", "pixels-fast")


def variants(name: str):
    """(state name or None, pixel name or None, action repeat) for a name."""
    if name in DEFAULT_ENVS:
        pix, repeat = DEFAULT_ENVS[name]
        if name.startswith(PIXEL_ONLY):
            return None, name, repeat
        return name, pix, repeat
    fam = envs.family(name)
    repeat = {"dmc": 2, "robodesk": 8, "atari": 4}.get(fam, 1)
    if name.startswith(PIXEL_ONLY):
        return None, name, repeat
    if name.endswith("-pixel"):
        return name[: -len("-pixel")], name, repeat
    if fam == "earthmoving":
        return None, None, repeat
    return name, f"{name}-pixel", repeat


def measure(name: str, seconds: float, **options) -> dict:
    t0 = time.perf_counter()
    env = envs.make(name, seed=0, **options)
    td = env.reset()
    build = time.perf_counter() - t0
    td = env.rand_action(td)
    _, td = env.step_and_maybe_reset(td)  # warm-up (first frame allocates GL buffers)
    steps, resets = 0, 0
    start = time.perf_counter()
    while True:
        td = env.rand_action(td)
        out, td = env.step_and_maybe_reset(td)
        steps += 1
        resets += int(out["next", "done"].any())
        elapsed = time.perf_counter() - start
        if elapsed >= seconds and steps >= 3:
            break
    env.close()
    return {"steps": steps, "seconds": elapsed, "steps_per_s": steps / elapsed,
            "episodes_ended": resets, "build_s": build}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--envs", nargs="+", default=list(DEFAULT_ENVS),
                   help="env names (state or pixel variant; both variants are measured)")
    p.add_argument("--modes", nargs="+", default=list(MODES), choices=MODES)
    p.add_argument("--seconds", type=float, default=4.0, help="wall time per measurement")
    p.add_argument("--json", help="also write the results to this file")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)

    print(f"# dreamsmooth.envs speed, random actions; MUJOCO_GL={os.environ.get('MUJOCO_GL')}, "
          f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"python {sys.version.split()[0]}, torch threads {args.threads}")
    header = f"{'env':32s} {'mode':12s} {'steps/s':>9s} {'frames/s':>9s} {'steps':>6s} {'build s':>7s}"
    print(header)
    print("-" * len(header))
    results = []
    for name in args.envs:
        state, pixel, repeat = variants(name)
        plan = []
        if "state" in args.modes and state:
            plan.append((state, "state", {}))
        if "pixels" in args.modes and pixel:
            plan.append((pixel, "pixels", {}))
        if "pixels-fast" in args.modes and pixel and not pixel.startswith(PIXEL_ONLY):
            plan.append((pixel, "pixels-fast", {"fast_render": True}))
        for env_name, mode, opts in plan:
            try:
                r = measure(env_name, args.seconds, **opts)
            except Exception as err:  # report and go on: one missing package should not stop the table
                print(f"{env_name:32s} {mode:12s} failed: {type(err).__name__}: {err}")
                results.append({"env": env_name, "mode": mode, "error": f"{type(err).__name__}: {err}"})
                continue
            r.update(env=env_name, mode=mode, action_repeat=repeat,
                     frames_per_s=r["steps_per_s"] * repeat)
            results.append(r)
            print(f"{env_name:32s} {mode:12s} {r['steps_per_s']:9.1f} {r['frames_per_s']:9.1f} "
                  f"{r['steps']:6d} {r['build_s']:7.2f}", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"mujoco_gl": os.environ.get("MUJOCO_GL"), "results": results}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
