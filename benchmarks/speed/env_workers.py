"""Collection speed with the envs in this process (``env.workers=0``) against worker processes.

For each env and each env count (1, 2, 4 by default): random-action collection through the
training loop's :class:`~dreamsmooth.backends.common.collect.EnvStepper` (resets and stored
entries included; ``--chunk`` lockstep steps per ``collect`` call, as the loop's chunks), once with the envs in this process and once with one env per worker process
(``env.workers`` = the env count, torchrl ``ParallelEnv``; :mod:`dreamsmooth.backends.common.env_pool`).
The two are measured in turn, ``--repeats`` times each (in-process, workers, in-process, workers,
...), so a change in the machine's load hits both; each measurement steps for ``--seconds`` of
wall time after a warm-up (and at least ``--min-steps`` lockstep steps); the median is reported.
Worker start-up (the forkserver's imports, the envs' construction) is measured apart; each row
says how many llvmpipe render threads each worker had (``env_pool.worker_render_threads``, or
``LP_NUM_THREADS`` where set).

    python benchmarks/speed/env_workers.py                      # the default set, about 7 minutes idle
    python benchmarks/speed/env_workers.py --envs dmc-cartpole-swingup-pixel --counts 1 2 --seconds 3
    python benchmarks/speed/env_workers.py --json env_workers.json

``--overlap``: instead, the overlap of collection and updates (``env.overlap``, the training
loop's: the chunk's updates run while the workers step), per collection chunk of a real agent
(``--algo``, ``--preset``, ``--num-envs`` envs in as many workers): the chunk's wall time without
overlap (its steps, then its updates) and with it, in turn, and the envs alone; the time saved,
as a share of the env time and of the update time, is what the overlap hid. With overlap the
updates' own time is measured too: the rest of the chunk is the collection left exposed, and the
updates' time against the one without overlap says what the envs' workers took from them::

    python benchmarks/speed/env_workers.py --overlap --envs hand-pixel robodesk-pixel --chunks 3 --json overlap.json

``--eval-env``: the evaluation env (``env.eval_worker``): greedy steps per second of an untrained
agent with the eval env in this process against one in a worker process of its own.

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


def random_stepper(pool, obs_keys):
    """The training loop's :class:`EnvStepper` on ``pool`` for random-action collection, unsmoothed."""
    from dreamsmooth import RewardSmoother
    from dreamsmooth.backends.common.collect import EnvStepper

    return EnvStepper(pool, RandomActions(), obs_keys, RewardSmoother(kernel="none"))


def _time_collect(stepper, n_envs: int, seconds: float, min_steps: int, chunk: int = 16) -> tuple[float, int]:
    """Agent steps per second of ``stepper.collect``, up to ``chunk`` lockstep steps per call (as
    the training loop collects: each step's entries are stored while the next one steps), until
    ``seconds`` and ``min_steps`` are reached."""
    steps, start, enough = 0, time.perf_counter(), False

    def stop() -> bool:  # the stepper asks after each lockstep step
        nonlocal steps, enough
        steps += 1
        enough = time.perf_counter() - start >= seconds and steps >= min_steps
        return enough

    while not enough:
        stepper.collect(chunk, random_policy=True, should_stop=stop)
    elapsed = time.perf_counter() - start
    return steps * n_envs / elapsed, steps * n_envs


def env_layout(name: str, options: dict) -> tuple[list[str], int]:
    """The stored observation keys of env ``name`` and its action repeat (from one env, closed)."""
    from dreamsmooth.backends.common.loop import make_env

    probe = make_env(name, options, 0)
    keys = [k for k in ("pixels", "observation") if k in probe.observation_spec.keys()]
    repeat = int(getattr(probe, "action_repeat", 1) or 1)
    probe.close()
    return keys, repeat


def measure(label: str, name: str, options: dict, counts, seconds: float, repeats: int, min_steps: int,
            chunk: int = 16) -> list[dict]:
    from dreamsmooth.backends.common.env_pool import RENDER_THREADS_VAR, make_pool, worker_render_threads

    rows = []
    keys, repeat = env_layout(name, options)
    for n in counts:
        t0 = time.perf_counter()
        local = random_stepper(make_pool(name, options, 0, n, 0, lambda e: e), keys)
        local.collect(1, random_policy=True)  # warm-up: first frames
        build_local = time.perf_counter() - t0
        t0 = time.perf_counter()
        remote = random_stepper(make_pool(name, options, 0, n, n, lambda e: e), keys)
        remote.collect(1, random_policy=True)
        start_workers = time.perf_counter() - t0
        speeds = {0: [], n: []}
        for _ in range(repeats):
            for workers, stepper in ((0, local), (n, remote)):
                sps, _ = _time_collect(stepper, n, seconds, min_steps, chunk)
                speeds[workers].append(sps)
        local.envs.close()
        remote.envs.close()
        in_proc, in_workers = statistics.median(speeds[0]), statistics.median(speeds[n])
        row = {"env": label, "name": name, "options": options, "envs": n, "workers": n, "action_repeat": repeat,
               "chunk": chunk,
               "steps_per_s_in_process": in_proc, "steps_per_s_workers": in_workers,
               "frames_per_s_in_process": in_proc * repeat, "frames_per_s_workers": in_workers * repeat,
               "speedup": in_workers / in_proc, "runs_in_process": speeds[0], "runs_workers": speeds[n],
               "build_in_process_s": build_local, "start_workers_s": start_workers,
               "worker_render_threads": int(os.environ.get(RENDER_THREADS_VAR, worker_render_threads(n)))}
        rows.append(row)
        print(f"{label:28s} envs={n}  in-process {in_proc * repeat:8.1f} frames/s   {n} workers "
              f"{in_workers * repeat:8.1f} frames/s   x{row['speedup']:.2f}   (worker start {start_workers:.1f} s, "
              f"{row['worker_render_threads']} render threads each)",
              flush=True)
    return rows


def _overlap_env(label: str, args) -> dict:
    """One env: chunks of a real agent with ``--num-envs`` envs in as many workers, collected and
    updated without overlap and with it (``env.overlap``), in turn; and the envs alone."""
    import yaml
    from omegaconf import OmegaConf

    from dreamsmooth import RewardSmoother
    from dreamsmooth.backends import registry
    from dreamsmooth.backends.common import guards
    from dreamsmooth.backends.common.collect import EnvStepper
    from dreamsmooth.backends.common.env_pool import make_pool
    from dreamsmooth.backends.common.loop import make_env
    from dreamsmooth.backends.common.replay import make_replay, replay_update
    from dreamsmooth.backends.common.schedules import Ratio

    name, options = DEFAULT_ENVS.get(label, (label, {}))
    algo = {"name": args.algo, "preset": args.preset, "num_envs": args.num_envs}
    for item in args.algo_set:  # key=value, the value read as YAML (8, 0.5, true, ...)
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise SystemExit(f"--algo-set: expected key=value, got {item!r}")
        algo[key] = yaml.safe_load(value)
    cfg = OmegaConf.create({"algo": algo, "env": {"name": name, "options": options}, "seed": 0, "device": "cpu",
                            "threads": 1})
    first = make_env(name, options, 0)
    agent = registry.build_agent(args.algo, cfg, first, "cpu")
    spec, n = agent.spec, args.num_envs
    pool = make_pool(name, options, 0, n, n, getattr(agent, "wrap_env", lambda e: e), first_env=first)
    smoother = RewardSmoother(kernel="none")
    stepper = EnvStepper(pool, agent, spec.obs_keys, smoother)
    chunk = int(spec.collect_steps)
    fill = max(spec.length + 2 + 8, 2 * chunk) * n
    rb, _ = make_replay(spec, 4 * fill + (3 * args.chunks + 4) * chunk * n, smoother, n)
    guard = guards.UpdateGuard(agent, None)
    ratio = Ratio(spec.update_ratio)

    def update() -> None:
        replay_update(rb, spec, guard, agent, torch.device("cpu"), 10_000)

    def store(parts) -> None:
        for part in parts:
            rb.extend(part)

    while len(rb) < fill:
        store(stepper.collect(chunk, random_policy=True)[0])
    store(stepper.collect(chunk, random_policy=False)[0])  # warm-up: the policy's first act, first updates
    for _ in range(2):
        update()
    rows = []
    for c in range(args.chunks):
        k = ratio(chunk * n)  # the same updates in both modes
        # without overlap (the loop's env.overlap=false): the chunk's steps, then its updates
        t0 = time.perf_counter()
        parts, _ = stepper.collect(chunk, random_policy=False)
        t_collect = time.perf_counter() - t0
        for _ in range(k):
            update()
        t_off = time.perf_counter() - t0
        store(parts)
        # with overlap (env.overlap=true): the updates run during the chunk's steps, the loop's
        # share per lockstep step (ceil(owed / steps left)), the envs stepping in their workers
        owed, t_updates = [k], [0.0]

        def during_step(steps_left: int) -> None:
            t = time.perf_counter()
            for _ in range(-(-owed[0] // steps_left)):
                update()
                owed[0] -= 1
            t_updates[0] += time.perf_counter() - t

        t0 = time.perf_counter()
        parts, _ = stepper.collect(chunk, random_policy=False, between=during_step)
        t_on = time.perf_counter() - t0
        assert owed[0] == 0
        store(parts)
        # the envs alone: the same lockstep steps with random actions (no policy, no updates)
        t0 = time.perf_counter()
        store(stepper.collect(chunk, random_policy=True)[0])
        t_env = time.perf_counter() - t0
        rows.append({"updates": k, "off_collect_s": t_collect, "off_update_s": t_off - t_collect, "off_s": t_off,
                     "on_s": t_on, "on_update_s": t_updates[0], "on_exposed_s": t_on - t_updates[0], "env_s": t_env})
        print(f"{label} chunk {c}: {k} updates; no overlap {t_off:6.2f} s (collect {t_collect:.2f} + updates "
              f"{t_off - t_collect:.2f}); overlap {t_on:6.2f} s (updates {t_updates[0]:.2f} + the rest "
              f"{t_on - t_updates[0]:.2f}); envs alone {t_env:.2f} s", flush=True)
    pool.close()
    tot = {key: sum(r[key] for r in rows)
           for key in ("off_s", "on_s", "off_collect_s", "off_update_s", "on_update_s", "on_exposed_s", "env_s")}
    saved = tot["off_s"] - tot["on_s"]
    out = {"env": label, "name": name, "options": options, "algo": args.algo, "preset": args.preset,
           "algo_set": list(args.algo_set), "num_envs": n,
           "workers": n, "chunk": chunk, "update_ratio": float(spec.update_ratio), "chunks": rows, **tot,
           "saved_s": saved, "speedup": tot["off_s"] / tot["on_s"] if tot["on_s"] else 0.0,
           "hidden_fraction_of_env_time": saved / tot["env_s"] if tot["env_s"] else 0.0,
           "hidden_fraction_of_update_time": saved / tot["off_update_s"] if tot["off_update_s"] else 0.0,
           "bound_s": sum(min(r["env_s"], r["off_update_s"]) for r in rows)}
    print(f"{label} {args.algo}/{args.preset} {n} envs in {n} workers, {args.chunks} chunks: no overlap "
          f"{tot['off_s']:.1f} s (envs alone {tot['env_s']:.1f} s, updates {tot['off_update_s']:.1f} s), overlap "
          f"{tot['on_s']:.1f} s: {saved:.1f} s saved (x{out['speedup']:.3f}) = "
          f"{100 * out['hidden_fraction_of_env_time']:.0f}% of the env time, "
          f"{100 * out['hidden_fraction_of_update_time']:.0f}% of the update time; the collection outside the "
          f"updates {tot['off_collect_s']:.1f} -> {tot['on_exposed_s']:.1f} s, the updates {tot['off_update_s']:.1f} -> "
          f"{tot['on_update_s']:.1f} s while the envs step", flush=True)
    return out


def eval_env_speed(args) -> list[dict]:
    """``--eval-env``: for each of ``--envs``, greedy evaluation steps per second of a real agent
    (``--algo``, ``--preset``; untrained) with the eval env in this process and in a worker process
    of its own (``env.eval_worker``), ``--repeats`` times each in turn, ``--eval-steps`` steps each
    (episodes cut there; the first episode of each env is a warm-up)."""
    from omegaconf import OmegaConf

    from dreamsmooth.backends import registry
    from dreamsmooth.backends.common.env_pool import make_eval_env
    from dreamsmooth.backends.common.evaluate import run_episode
    from dreamsmooth.backends.common.loop import make_env

    rows = []
    for label in args.envs:
        name, options = DEFAULT_ENVS.get(label, (label, {}))
        cfg = OmegaConf.create({"algo": {"name": args.algo, "preset": args.preset}, "env": {"name": name, "options": options},
                                "seed": 0, "device": "cpu", "threads": 1})
        agent = registry.build_agent(args.algo, cfg, make_env(name, options, 0), "cpu")
        wrap = getattr(agent, "wrap_env", lambda e: e)
        envs = {"in_process": make_eval_env(name, options, 10_000, 0, 1, wrap),
                "worker": make_eval_env(name, options, 10_000, 1, 1, wrap)}
        for env in envs.values():
            run_episode(env, agent, agent.spec.obs_keys, 2)
        speeds = {k: [] for k in envs}
        for _ in range(args.repeats):
            for key, env in envs.items():
                t0, steps = time.perf_counter(), 0
                while steps < args.eval_steps:
                    steps += len(run_episode(env, agent, agent.spec.obs_keys, args.eval_steps - steps))
                speeds[key].append(steps / (time.perf_counter() - t0))
        for env in envs.values():
            env.close()
        local, remote = statistics.median(speeds["in_process"]), statistics.median(speeds["worker"])
        rows.append({"env": label, "name": name, "options": options, "algo": args.algo, "preset": args.preset,
                     "eval_steps_per_s_in_process": local, "eval_steps_per_s_worker": remote,
                     "speedup": remote / local, "runs": speeds})
        print(f"{label:28s} eval {args.algo}/{args.preset}: in-process {local:6.2f} steps/s, in a worker "
              f"{remote:6.2f} steps/s  x{remote / local:.2f}", flush=True)
    return rows


def overlap(args) -> list[dict]:
    """``--overlap``: for each of ``--envs``, the wall time of ``--chunks`` collection chunks of a
    real agent (``--algo``, ``--preset``, ``--num-envs`` envs in as many workers) with their updates
    (the loop's Ratio schedule), without overlap and with it, chunk by chunk in turn (so that a
    change of the machine's load hits both); and the envs alone (random actions). ``saved`` is
    the difference; its share of the env time and of the update time is what the overlap hid."""
    return [_overlap_env(label, args) for label in args.envs]


def machine() -> dict:
    from dreamsmooth.envs import gl_backend

    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    return {"python": sys.version.split()[0], "platform": platform.platform(), "cpus": os.cpu_count(),
            "load_average_1_5_15": load, "MUJOCO_GL": gl_backend(), "LP_NUM_THREADS": os.environ.get("LP_NUM_THREADS"),
            "usable_cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
            "torch": torch.__version__,
            "date": time.strftime("%Y-%m-%d %H:%M:%S %Z")}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--envs", nargs="+", default=list(DEFAULT_ENVS),
                   help=f"labels of {sorted(DEFAULT_ENVS)} or any dreamsmooth.envs name")
    p.add_argument("--counts", nargs="+", type=int, default=[1, 2, 4], help="env counts (workers = env count)")
    p.add_argument("--seconds", type=float, default=4.0, help="wall seconds per measurement")
    p.add_argument("--repeats", type=int, default=2, help="measurements per setting, interleaved")
    p.add_argument("--min-steps", type=int, default=3, help="lockstep steps per measurement at least")
    p.add_argument("--chunk", type=int, default=16, help="lockstep steps per collect call (the loop's chunk)")
    p.add_argument("--json", help="write the rows and the machine here")
    p.add_argument("--overlap", action="store_true", help="measure the overlap of env steps and updates instead")
    p.add_argument("--algo", default="dreamer")
    p.add_argument("--preset", default="tiny")
    p.add_argument("--num-envs", type=int, default=2)
    p.add_argument("--chunks", type=int, default=4)
    p.add_argument("--eval-env", action="store_true",
                   help="measure the eval env in this process against one in a worker process instead")
    p.add_argument("--eval-steps", type=int, default=60, help="--eval-env: greedy steps per measurement")
    p.add_argument("--algo-set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="--overlap: algo settings over the preset's (e.g. train_ratio=32)")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    info = machine()
    print(f"machine: {info}", flush=True)
    if args.eval_env:
        result = {"machine": info, "eval_env": eval_env_speed(args)}
        info["load_average_after"] = os.getloadavg() if hasattr(os, "getloadavg") else None
    elif args.overlap:
        result = {"machine": info, "overlap": overlap(args)}
        info["load_average_after"] = os.getloadavg() if hasattr(os, "getloadavg") else None
    else:
        rows = []
        for label in args.envs:
            name, options = DEFAULT_ENVS.get(label, (label, {}))
            rows += measure(label, name, options, args.counts, args.seconds, args.repeats, args.min_steps, args.chunk)
        info["load_average_after"] = os.getloadavg() if hasattr(os, "getloadavg") else None
        result = {"machine": info, "rows": rows}
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=1)
    return 0


if __name__ == "__main__":  # the env workers' processes import this script again
    sys.exit(main())
