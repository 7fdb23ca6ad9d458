"""Before/after of the env workers' pipe and render-thread settings (benchmarks/results/env_workers/).

2 envs (or N) stepped with random actions through the training loop's EnvStepper: in the learner's
process (inproc), in N workers with the previous settings (old: TensorDicts consolidated by
torchrl, tensors' storages by value, llvmpipe's default render threads), with the new pipe and the
default render threads (pipes), and as committed (new). Interleaved repeats, median frames/s, and
the CPU time of the learner's and the workers' processes per lockstep step.

    python benchmarks/investigations/env_workers_before_after.py hand-pixel 2 4 3          # env envs seconds repeats
    python benchmarks/investigations/env_workers_before_after.py robodesk-pixel 2 4 3 fast  # fast_render
"""
import functools
import pathlib
import sys

import torch

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import env_worker_probe as probe  # noqa: E402

torch.set_num_threads(1)


def old_worker_envs(name, options, seed_lists):
    """The worker as before: llvmpipe's default render threads, storages pickled whole."""
    from multiprocessing.reduction import ForkingPickler

    from dreamsmooth.backends.common import env_pool

    env = env_pool.worker_envs(name, options, seed_lists, None)
    ForkingPickler._extra_reducers.pop(torch.Tensor, None)
    return env


def old_pipes(pool):
    """The learner's side as before: storages by value, no per-tensor reducer."""
    from multiprocessing.reduction import ForkingPickler

    from dreamsmooth.backends.common import env_pool

    def call(fn, *args, self=pool):
        saved = env_pool._tensors_by_value(True)
        ForkingPickler._extra_reducers.pop(torch.Tensor, None)
        try:
            return fn(self.env if self.env is not None else self._start(), *args)
        finally:
            env_pool._tensors_by_value(False, saved)

    pool._call = call


def main():
    name, n, seconds, repeats = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
    opts = {"fast_render": True} if "fast" in sys.argv[5:] else {}
    from dreamsmooth.backends.common import env_pool

    keys, repeat = probe.env_layout(name, opts)
    steppers = {}
    for v in ("inproc", "old", "pipes", "new"):
        pool = env_pool.make_pool(name, opts, 0, n, 0 if v == "inproc" else n, lambda e: e)
        if v == "old":
            probe.start_with(pool, old_worker_envs)
            old_pipes(pool)
        elif v == "pipes":  # the new pipes, llvmpipe's default render threads in the workers
            probe.start_with(pool, functools.partial(env_pool.worker_envs, render_threads=None), consolidate=False)
        st = probe.random_stepper(pool, keys)
        st.collect(2, random_policy=True)
        if v != "inproc":
            print(v, "worker render threads", probe.render_threads(st.envs.worker_processes()[0].pid), flush=True)
        steppers[v] = st
    res = probe.interleaved_rates(steppers, n, repeat, seconds, repeats)
    probe.print_rates(f"{name}{' fast_render' if opts else ''} envs={n} workers={n}", res)
    for st in steppers.values():
        st.envs.close()


if __name__ == "__main__":
    main()
