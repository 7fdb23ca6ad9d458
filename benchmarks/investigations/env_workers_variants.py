"""Env worker variants against in-process, interleaved (base: torchrl's default consolidation and
llvmpipe's default render threads): ParallelEnv arguments, LP_NUM_THREADS in the workers, each
worker pinned to one core (os.sched_setaffinity).

    python benchmarks/investigations/env_workers_variants.py hand-pixel 2 4 3 inproc,base,lp0,lp1,pin   # env envs seconds repeats variants [fast]
"""
import functools
import os
import pathlib
import sys

import torch

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import env_worker_probe as probe  # noqa: E402

torch.set_num_threads(1)

VARIANTS = {  # name -> (ParallelEnv arguments, environment of the workers, pin each worker to a core)
    "base": ({}, {}, False),
    "noconsol": ({"consolidate": False}, {}, False),
    "lp0": ({}, {"LP_NUM_THREADS": "0"}, False),
    "lp1": ({}, {"LP_NUM_THREADS": "1"}, False),
    "pin": ({}, {}, True),
    "lp0_noconsol": ({"consolidate": False}, {"LP_NUM_THREADS": "0"}, False),
    "lp1_noconsol": ({"consolidate": False}, {"LP_NUM_THREADS": "1"}, False),
}


def variant_worker_envs(name, options, seed_lists, env_vars=None, pin=False):
    """A worker with ``env_vars`` set (before its GL context) and, with ``pin``, on the core its
    first env's seed picks; llvmpipe's default render threads unless ``env_vars`` says otherwise."""
    os.environ.update(env_vars or {})
    if pin:
        os.sched_setaffinity(0, {int(seed_lists[0][0]) % os.cpu_count()})
    from dreamsmooth.backends.common.env_pool import worker_envs

    return worker_envs(name, options, seed_lists, None)


def main():
    name, n, seconds, repeats = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
    variants = sys.argv[5].split(",")
    opts = {"fast_render": True} if "fast" in sys.argv[6:] else {}
    from dreamsmooth.backends.common import env_pool

    keys, repeat = probe.env_layout(name, opts)
    steppers = {}
    for v in variants:
        pool = env_pool.make_pool(name, opts, 0, n, 0 if v == "inproc" else n, lambda e: e)
        if v != "inproc":
            parallel_kwargs, env_vars, pin = VARIANTS[v]
            probe.start_with(pool, functools.partial(variant_worker_envs, env_vars=env_vars, pin=pin),
                             **parallel_kwargs)
        st = probe.random_stepper(pool, keys)
        st.collect(2, random_policy=True)
        steppers[v] = st
        if v != "inproc":
            p0 = st.envs.worker_processes()[0].pid
            names = sorted((t / "comm").read_text().strip() for t in pathlib.Path(f"/proc/{p0}/task").iterdir())
            print(v, "worker0 threads", names, "affinity", os.sched_getaffinity(p0), flush=True)
    res = probe.interleaved_rates(steppers, n, repeat, seconds, repeats)
    probe.print_rates(f"{name}{'-fast' if opts else ''} envs={n}", res)
    for st in steppers.values():
        st.envs.close()


if __name__ == "__main__":
    main()
