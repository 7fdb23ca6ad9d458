"""Shared pieces of the env-worker investigations (``env_workers_*.py`` here): random-action
collection through the training loop's :class:`EnvStepper` (``random_stepper`` and ``env_layout``
of ``benchmarks/speed/env_workers.py``), a worker pool built with other
``ParallelEnv`` arguments or another worker function, interleaved timing with the CPU time of
the learner's and the workers' processes, and the printed table."""

from __future__ import annotations

import functools
import os
import pathlib
import statistics
import time

import sys

import torch

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "speed"))
from env_workers import env_layout, random_stepper  # noqa: E402,F401 - this module's API too

CLK = os.sysconf("SC_CLK_TCK")


def process_cpu(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (``/proc/<pid>/stat``)."""
    fields = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK


def start_with(pool, worker_fn, **parallel_kwargs) -> None:
    """Make ``pool`` (a :class:`WorkerEnvs`) start its ParallelEnv with ``worker_fn(name, options,
    seed_lists)`` per worker and the project's ParallelEnv arguments updated by ``parallel_kwargs``."""
    import multiprocessing

    from torchrl.envs import ParallelEnv

    from dreamsmooth.backends.common import env_pool

    def start(self=pool):
        multiprocessing.get_context("forkserver").set_forkserver_preload(env_pool.PRELOAD)
        k = self.per_worker
        fns = [functools.partial(worker_fn, self.name, self.options, self.seed_lists[w * k:(w + 1) * k])
               for w in range(self.workers)]
        kwargs = dict(mp_start_method="forkserver", use_buffers=False, metadata_from_workers=True,
                      shutdown_timeout=5.0, daemon=True, num_threads=torch.get_num_threads())
        kwargs.update(parallel_kwargs)
        self._parallel = ParallelEnv(self.workers, fns, **kwargs)
        self._parallel.BATCHED_PIPE_TIMEOUT = self.step_timeout
        self.env = self.wrap(self._parallel)
        return self.env

    pool._start = start


def interleaved_rates(steppers: dict, num_envs: int, repeat: int, seconds: float, repeats: int) -> dict:
    """Each stepper collects single lockstep steps for ``seconds`` (at least 3), in turn,
    ``repeats`` times; per stepper a list of (frames/s, learner CPU ms, workers' CPU ms per step)."""
    res = {v: [] for v in steppers}
    for _ in range(repeats):
        for v, st in steppers.items():
            pids = [p.pid for p in st.envs.worker_processes()] if hasattr(st.envs, "worker_processes") else []
            c0, w0 = time.process_time(), [process_cpu(p) for p in pids]
            steps, t0 = 0, time.perf_counter()
            while True:
                st.collect(1, random_policy=True)
                steps += 1
                elapsed = time.perf_counter() - t0
                if elapsed >= seconds and steps >= 3:
                    break
            learner = time.process_time() - c0
            workers = sum(process_cpu(p) - a for p, a in zip(pids, w0))
            res[v].append((steps * num_envs * repeat / elapsed, 1000 * learner / steps, 1000 * workers / steps))
    return res


def print_rates(title: str, res: dict, base: str = "inproc") -> None:
    """The medians of :func:`interleaved_rates`, each against ``base``'s frames/s."""
    ref = statistics.median(x[0] for x in res[base]) if base in res else float("nan")
    print(f"{title}  load {os.getloadavg()[0]:.2f}")
    for v, rows in res.items():
        fps = statistics.median(x[0] for x in rows)
        print(f"  {v:14s} {fps:7.1f} frames/s  x{fps / ref:.2f}  learner cpu "
              f"{statistics.median(x[1] for x in rows):.2f} ms/lockstep  workers cpu "
              f"{statistics.median(x[2] for x in rows):.2f} ms/lockstep  runs {[round(x[0], 1) for x in rows]}",
              flush=True)


def render_threads(pid: int) -> int:
    """llvmpipe render threads of process ``pid``."""
    tasks = pathlib.Path(f"/proc/{pid}/task")
    return sum((t / "comm").read_text().startswith("llvmpipe") for t in tasks.iterdir())
