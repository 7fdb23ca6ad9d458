"""Env worker variants against in-process, interleaved (base: torchrl's default consolidation and
llvmpipe's default render threads): ParallelEnv arguments, LP_NUM_THREADS in
the workers, each worker pinned to one core (os.sched_setaffinity).

    python benchmarks/investigations/env_workers_variants.py hand-pixel 2 4 3 inproc,base,lp0,lp1,pin   # env envs seconds repeats variants [fast]
"""
import os, sys, time, json, functools, statistics, pathlib
import torch
torch.set_num_threads(1)
CLK = os.sysconf("SC_CLK_TCK")

def cpu_of(pid):
    f = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / CLK

def probe_worker_envs(name, options, seed_lists, env_vars=None, pin=None):
    for k, v in (env_vars or {}).items():
        os.environ[k] = v
    if pin is not None:
        os.sched_setaffinity(0, {pin})
    from dreamsmooth.backends.common.env_pool import worker_envs
    return worker_envs(name, options, seed_lists)

VARIANTS = {
    "base": ({}, {}, False),
    "noconsol": ({"consolidate": False}, {}, False),
    "lp0": ({}, {"LP_NUM_THREADS": "0"}, False),
    "lp1": ({}, {"LP_NUM_THREADS": "1"}, False),
    "pin": ({}, {}, True),
    "lp0_noconsol": ({"consolidate": False}, {"LP_NUM_THREADS": "0"}, False),
    "lp1_noconsol": ({"consolidate": False}, {"LP_NUM_THREADS": "1"}, False),
}

def main():
    name = sys.argv[1]; n = int(sys.argv[2]); seconds = float(sys.argv[3]); repeats = int(sys.argv[4])
    variants = sys.argv[5].split(",")
    opts = {"fast_render": True} if "fast" in sys.argv[6:] else {}
    from dreamsmooth.backends.common import env_pool
    from dreamsmooth.backends.common.collect import EnvStepper
    from dreamsmooth import RewardSmoother
    import torchrl.envs as TE
    class RA:
        device = torch.device("cpu")
        def initial_state(self, b): return None
    from dreamsmooth.backends.common.loop import make_env
    probe = make_env(name, opts, 0); keys = [k for k in ("pixels", "observation") if k in probe.observation_spec.keys()]
    repeat = int(getattr(probe, "action_repeat", 1) or 1); probe.close()
    OrigPE = TE.ParallelEnv
    steppers = {}
    for v in variants:
        if v == "inproc":
            pool = env_pool.make_pool(name, opts, 0, n, 0, lambda e: e)
        else:
            pool = env_pool.make_pool(name, opts, 0, n, n, lambda e: e)
        st = EnvStepper(pool, RA(), keys, RewardSmoother(kernel="none"))
        if v != "inproc":
            # _start builds partial(worker_envs, ...) -> must be a picklable function: use probe_worker_envs partials
            pe_over, env_vars, pin = VARIANTS[v]
            k = pool.per_worker
            def start(self=pool, _ev=env_vars, _pin=pin, _o=pe_over):
                import multiprocessing
                multiprocessing.get_context("forkserver").set_forkserver_preload(env_pool.PRELOAD)
                fns = [functools.partial(probe_worker_envs, self.name, self.options, self.seed_lists[w * k:(w + 1) * k],
                                         env_vars=_ev, pin=(w % os.cpu_count()) if _pin else None) for w in range(self.workers)]
                kw = dict(mp_start_method="forkserver", use_buffers=False, metadata_from_workers=True, shutdown_timeout=5.0,
                          daemon=True, num_threads=torch.get_num_threads()); kw.update(_o)
                parallel = OrigPE(self.workers, fns, **kw)
                self._parallel = parallel; parallel.BATCHED_PIPE_TIMEOUT = self.step_timeout
                self.env = self.wrap(parallel); return self.env
            pool._start = start
        st.collect(2, random_policy=True)
        steppers[v] = st
        if v != "inproc":
            p0 = st.envs.worker_processes()[0].pid
            names = sorted(pathlib.Path(f"/proc/{p0}/task/{t}/comm").read_text().strip() for t in os.listdir(f"/proc/{p0}/task"))
            print(v, "worker0 threads", names, "affinity", os.sched_getaffinity(p0), flush=True)
    TE.ParallelEnv = OrigPE
    res = {v: [] for v in variants}
    for r in range(repeats):
        for v, st in steppers.items():
            pids = [p.pid for p in st.envs.worker_processes()] if v != "inproc" else []
            c0 = time.process_time(); w0 = [cpu_of(p) for p in pids]
            steps, t0 = 0, time.perf_counter()
            while True:
                st.collect(1, random_policy=True); steps += 1
                el = time.perf_counter() - t0
                if el >= seconds and steps >= 3: break
            cl = time.process_time() - c0; cw = sum(cpu_of(p) - a for p, a in zip(pids, w0))
            res[v].append((steps * n * repeat / el, 1000 * cl / steps, 1000 * cw / steps))
    base = statistics.median(x[0] for x in res["inproc"]) if "inproc" in res else None
    print(f"{name}{'-fast' if opts else ''} envs={n}  load {os.getloadavg()[0]:.2f}")
    for v, rows in res.items():
        fps = statistics.median(x[0] for x in rows)
        print(f"  {v:14s} {fps:7.1f} frames/s  x{fps / base if base else float('nan'):.2f}  learner cpu {statistics.median(x[1] for x in rows):.2f} ms/lockstep  workers cpu {statistics.median(x[2] for x in rows):.2f}  runs {[round(x[0],1) for x in rows]}", flush=True)
    for st in steppers.values():
        st.envs.close()

if __name__ == "__main__":
    main()
