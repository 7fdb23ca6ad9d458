"""Collection speed with the envs in this process (``env.workers=0``) against worker processes.

For each env and each env count (1, 2, 4 by default): random-action collection through the
training loop's :class:`~dreamsmooth.backends.common.collect.EnvStepper` (resets and stored
entries included), once with the envs in this process and once with one env per worker process
(``env.workers`` = the env count, torchrl ``ParallelEnv``; :mod:`dreamsmooth.backends.common.env_pool`).
The two are measured in turn, ``--repeats`` times each (in-process, workers, in-process, workers,
...), so a change in the machine's load hits both; each measurement steps for ``--seconds`` of
wall time after a warm-up (and at least ``--min-steps`` lockstep steps); the median is reported.
Worker start-up (the forkserver's imports, the envs' construction) is measured apart.

    python benchmarks/speed/env_workers.py                      # the default set, about 7 minutes idle
    python benchmarks/speed/env_workers.py --envs dmc-cartpole-swingup-pixel --counts 1 2 --seconds 3
    python benchmarks/speed/env_workers.py --json env_workers.json

``--overlap``: instead, how much of the learner's update time an overlap of collection and
updates would hide, per collection chunk of a real agent (``--algo``, ``--preset``): the time
the envs take to step (workers) against the time of the chunk's updates (the loop's Ratio
schedule), ``hidden = min(env, updates) / updates``.

Speeds depend on the machine and on what else runs on it: state the machine, its load
(printed) and MUJOCO_GL (printed) with any number you quote.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

import torch

#: env name -> (label, options)
DEFAULT_ENVS = {
    "hand-pixel": ("hand-pixel", {}),
    "robodesk-pixel": ("robodesk-pixel", {}),
    "robodesk-pixel-fast": ("robodesk-pixel", {"fast_render": True}),
    "dmc-cartpole-swingup-pixel": ("dmc-cartpole-swingup-pixel", {}),
}


class RandomActions:
    """The stepper's agent for random-action collection (``act`` is never called)."""

    device = torch.device("cpu")

    def initial_state(self, batch):
        return None


def _stepper(pool, obs_keys):
    from dreamsmooth import RewardSmoother
    from dreamsmooth.backends.common.collect import EnvStepper

    return EnvStepper(pool, RandomActions(), obs_keys, RewardSmoother(kernel="none"))


def _time_collect(stepper, n_envs: int, seconds: float, min_steps: int) -> tuple[float, int]:
    """Agent steps per second of ``stepper.collect``, one lockstep step per call."""
    steps, start = 0, time.perf_counter()
    while True:
        stepper.collect(1, random_policy=True)
        steps += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds and steps >= min_steps:
            return steps * n_envs / elapsed, steps * n_envs


def _obs_keys(env) -> list[str]:
    return [k for k in ("pixels", "observation") if k in env.observation_spec.keys()]


def measure(label: str, name: str, options: dict, counts, seconds: float, repeats: int, min_steps: int) -> list[dict]:
    from dreamsmooth.backends.common.env_pool import make_pool
    from dreamsmooth.backends.common.loop import make_env

    rows = []
    probe = make_env(name, options, 0)
    repeat, keys = int(getattr(probe, "action_repeat", 1) or 1), _obs_keys(probe)
    probe.close()
    for n in counts:
        t0 = time.perf_counter()
        local = _stepper(make_pool(name, options, 0, n, 0, lambda e: e), keys)
        local.collect(1, random_policy=True)  # warm-up: first frames
        build_local = time.perf_counter() - t0
        t0 = time.perf_counter()
        remote = _stepper(make_pool(name, options, 0, n, n, lambda e: e), keys)
        remote.collect(1, random_policy=True)
        start_workers = time.perf_counter() - t0
        speeds = {0: [], n: []}
        for _ in range(repeats):
            for workers, stepper in ((0, local), (n, remote)):
                sps, _ = _time_collect(stepper, n, seconds, min_steps)
                speeds[workers].append(sps)
        local.envs.close()
        remote.envs.close()
        in_proc, in_workers = statistics.median(speeds[0]), statistics.median(speeds[n])
        row = {"env": label, "name": name, "options": options, "envs": n, "workers": n, "action_repeat": repeat,
               "steps_per_s_in_process": in_proc, "steps_per_s_workers": in_workers,
               "frames_per_s_in_process": in_proc * repeat, "frames_per_s_workers": in_workers * repeat,
               "speedup": in_workers / in_proc, "runs_in_process": speeds[0], "runs_workers": speeds[n],
               "build_in_process_s": build_local, "start_workers_s": start_workers}
        rows.append(row)
        print(f"{label:28s} envs={n}  in-process {in_proc * repeat:8.1f} frames/s   {n} workers "
              f"{in_workers * repeat:8.1f} frames/s   x{row['speedup']:.2f}   (worker start {start_workers:.1f} s)",
              flush=True)
    return rows


def overlap(args) -> dict:
    """Per chunk of a real agent with ``--num-envs`` envs in as many workers: the envs' step time
    (random actions, no policy) against the chunk's updates (``Ratio(update_ratio)``)."""
    from omegaconf import OmegaConf

    from dreamsmooth import RewardSmoother
    from dreamsmooth.backends import registry
    from dreamsmooth.backends.common import guards
    from dreamsmooth.backends.common.env_pool import make_pool
    from dreamsmooth.backends.common.loop import make_env
    from dreamsmooth.backends.common.replay import make_replay, replay_update
    from dreamsmooth.backends.common.schedules import Ratio

    label = args.envs[0]
    name, options = DEFAULT_ENVS.get(label, (label, {}))
    cfg = OmegaConf.create({"algo": {"name": args.algo, "preset": args.preset, "num_envs": args.num_envs},
                            "env": {"name": name, "options": options}, "seed": 0, "device": "cpu", "threads": 1})
    first = make_env(name, options, 0)
    agent = registry.build_agent(args.algo, cfg, first, "cpu")
    spec, n = agent.spec, args.num_envs
    wrap = getattr(agent, "wrap_env", lambda e: e)
    pool = make_pool(name, options, 0, n, n, wrap, first_env=first)
    from dreamsmooth.backends.common.collect import EnvStepper

    smoother = RewardSmoother(kernel="none")
    stepper = EnvStepper(pool, agent, spec.obs_keys, smoother)
    chunk = int(spec.collect_steps)
    fill = max(spec.length + 2 + 8, 2 * chunk) * n
    rb, _ = make_replay(spec, 4 * fill + 64 * chunk * n, smoother, n)
    guard = guards.UpdateGuard(agent, None)
    ratio = Ratio(spec.update_ratio)
    while len(rb) < fill:
        for part in stepper.collect(chunk, random_policy=True)[0]:
            rb.extend(part)
    rows = []
    for c in range(args.chunks):
        t0 = time.perf_counter()
        parts, _ = stepper.collect(chunk, random_policy=False)  # the policy acts, the envs step
        t_collect = time.perf_counter() - t0
        for part in parts:
            rb.extend(part)
        k = ratio(chunk * n)
        t0 = time.perf_counter()
        for _ in range(k):
            replay_update(rb, spec, guard, agent, torch.device("cpu"), 10_000 + c)
        t_update = time.perf_counter() - t0
        # the envs alone, the same number of lockstep steps with random actions (what workers would overlap)
        t0 = time.perf_counter()
        stepper.collect(chunk, random_policy=True)
        t_env = time.perf_counter() - t0
        rows.append({"collect_s": t_collect, "env_s": t_env, "updates": k, "update_s": t_update})
        print(f"chunk {c}: collect {t_collect:.2f} s (envs alone {t_env:.2f} s), {k} updates {t_update:.2f} s", flush=True)
    pool.close()
    env_s = sum(r["env_s"] for r in rows)
    upd_s = sum(r["update_s"] for r in rows)
    col_s = sum(r["collect_s"] for r in rows)
    hidden = sum(min(r["env_s"], r["update_s"]) for r in rows)
    out = {"env": label, "algo": args.algo, "preset": args.preset, "num_envs": n, "workers": n, "chunk": chunk,
           "update_ratio": float(spec.update_ratio), "chunks": rows, "env_s": env_s, "collect_s": col_s,
           "update_s": upd_s, "hidden_s": hidden,
           "hidden_fraction_of_updates": hidden / upd_s if upd_s else 0.0,
           "wall_saved_fraction": hidden / (col_s + upd_s) if col_s + upd_s else 0.0}
    print(f"{label} {args.algo}/{args.preset} {n} envs: envs step {env_s:.1f} s, updates {upd_s:.1f} s per "
          f"{args.chunks} chunks; an overlap would hide {hidden:.1f} s = {100 * out['hidden_fraction_of_updates']:.0f}% "
          f"of the update time ({100 * out['wall_saved_fraction']:.0f}% of the chunk's wall time)", flush=True)
    return out


def machine() -> dict:
    from dreamsmooth.envs import gl_backend

    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    return {"python": sys.version.split()[0], "platform": platform.platform(), "cpus": os.cpu_count(),
            "load_average_1_5_15": load, "MUJOCO_GL": gl_backend(), "torch": torch.__version__,
            "date": time.strftime("%Y-%m-%d %H:%M:%S %Z")}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--envs", nargs="+", default=list(DEFAULT_ENVS),
                   help=f"labels of {sorted(DEFAULT_ENVS)} or any dreamsmooth.envs name")
    p.add_argument("--counts", nargs="+", type=int, default=[1, 2, 4], help="env counts (workers = env count)")
    p.add_argument("--seconds", type=float, default=4.0, help="wall seconds per measurement")
    p.add_argument("--repeats", type=int, default=2, help="measurements per setting, interleaved")
    p.add_argument("--min-steps", type=int, default=3, help="lockstep steps per measurement at least")
    p.add_argument("--json", help="write the rows and the machine here")
    p.add_argument("--overlap", action="store_true", help="measure the overlap of env steps and updates instead")
    p.add_argument("--algo", default="dreamer")
    p.add_argument("--preset", default="tiny")
    p.add_argument("--num-envs", type=int, default=2)
    p.add_argument("--chunks", type=int, default=4)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    info = machine()
    print(f"machine: {info}", flush=True)
    if args.overlap:
        result = {"machine": info, "overlap": overlap(args)}
    else:
        rows = []
        for label in args.envs:
            name, options = DEFAULT_ENVS.get(label, (label, {}))
            rows += measure(label, name, options, args.counts, args.seconds, args.repeats, args.min_steps)
        info["load_average_after"] = os.getloadavg() if hasattr(os, "getloadavg") else None
        result = {"machine": info, "rows": rows}
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=1)
    return 0


if __name__ == "__main__":  # the env workers' processes import this script again
    sys.exit(main())
