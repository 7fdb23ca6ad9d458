"""Before/after of the env workers' pipe and render-thread settings (benchmarks/results/env_workers/).

2 envs (or N) stepped with random actions through the training loop's EnvStepper: in the learner's
process (inproc), in N workers with the previous settings (old: TensorDicts consolidated by
torchrl, tensors' storages by value, llvmpipe's default render threads), with the new pipe and the
default render threads (pipes), and as committed (new). Interleaved repeats, median frames/s, and
the CPU time of the learner's and the workers' processes per lockstep step.

    python benchmarks/investigations/env_workers_before_after.py hand-pixel 2 4 3          # env envs seconds repeats
    python benchmarks/investigations/env_workers_before_after.py robodesk-pixel 2 4 3 fast  # fast_render
"""
import os, sys, time, functools, statistics, pathlib
import torch
torch.set_num_threads(1)
CLK = os.sysconf("SC_CLK_TCK")

def cpu_of(pid):
    f = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / CLK

def old_worker_envs(name, options, seed_lists):
    from multiprocessing.reduction import ForkingPickler
    from dreamsmooth.backends.common import env_pool
    env = env_pool.worker_envs(name, options, seed_lists, None)  # LP default
    ForkingPickler._extra_reducers.pop(torch.Tensor, None)  # storage-level by value, as before
    return env

def main():
    name = sys.argv[1]; n = int(sys.argv[2]); seconds = float(sys.argv[3]); repeats = int(sys.argv[4])
    opts = {"fast_render": True} if "fast" in sys.argv[5:] else {}
    from multiprocessing.reduction import ForkingPickler
    from dreamsmooth.backends.common import env_pool
    from dreamsmooth.backends.common.collect import EnvStepper
    from dreamsmooth import RewardSmoother
    from torchrl.envs import ParallelEnv
    class RA:
        device = torch.device("cpu")
        def initial_state(self, b): return None
    from dreamsmooth.backends.common.loop import make_env
    probe = make_env(name, opts, 0); keys = [k for k in ("pixels", "observation") if k in probe.observation_spec.keys()]
    repeat = int(getattr(probe, "action_repeat", 1) or 1); probe.close()
    steppers = {}
    for v in ("inproc", "old", "pipes", "new"):
        pool = env_pool.make_pool(name, opts, 0, n, 0 if v == "inproc" else n, lambda e: e)
        if v == "old":
            def start(self=pool):
                import multiprocessing
                multiprocessing.get_context("forkserver").set_forkserver_preload(env_pool.PRELOAD)
                k = self.per_worker
                fns = [functools.partial(old_worker_envs, self.name, self.options, self.seed_lists[w * k:(w + 1) * k]) for w in range(self.workers)]
                parallel = ParallelEnv(self.workers, fns, mp_start_method="forkserver", use_buffers=False, metadata_from_workers=True,
                                       shutdown_timeout=5.0, daemon=True, num_threads=torch.get_num_threads())
                self._parallel = parallel; parallel.BATCHED_PIPE_TIMEOUT = self.step_timeout
                self.env = self.wrap(parallel); return self.env
            pool._start = start
            orig_call = pool._call
            def call(fn, *args, self=pool):
                saved = env_pool._tensors_by_value(True)
                ForkingPickler._extra_reducers.pop(torch.Tensor, None)
                try:
                    env = self.env if self.env is not None else self._start()
                    return fn(env, *args)
                finally:
                    env_pool._tensors_by_value(False, saved)
            pool._call = call
        if v == "pipes":  # the new pipes, llvmpipe's default render threads in the workers
            def start2(self=pool):
                import multiprocessing
                multiprocessing.get_context("forkserver").set_forkserver_preload(env_pool.PRELOAD)
                k = self.per_worker
                fns = [functools.partial(env_pool.worker_envs, self.name, self.options, self.seed_lists[w * k:(w + 1) * k], None) for w in range(self.workers)]
                parallel = ParallelEnv(self.workers, fns, mp_start_method="forkserver", use_buffers=False, consolidate=False,
                                       metadata_from_workers=True, shutdown_timeout=5.0, daemon=True, num_threads=torch.get_num_threads())
                self._parallel = parallel; parallel.BATCHED_PIPE_TIMEOUT = self.step_timeout
                self.env = self.wrap(parallel); return self.env
            pool._start = start2
        st = EnvStepper(pool, RA(), keys, RewardSmoother(kernel="none"))
        st.collect(2, random_policy=True)
        if v != "inproc":
            p0 = st.envs.worker_processes()[0].pid
            print(v, "worker render threads", sum(pathlib.Path(f"/proc/{p0}/task/{t}/comm").read_text().startswith("llvmpipe") for t in os.listdir(f"/proc/{p0}/task")), flush=True)
        steppers[v] = st
    res = {v: [] for v in steppers}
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
    base = statistics.median(x[0] for x in res["inproc"])
    print(f"{name}{' fast_render' if opts else ''} envs={n} workers={n}  load {os.getloadavg()[0]:.2f}")
    for v, rows in res.items():
        fps = statistics.median(x[0] for x in rows)
        print(f"  {v:7s} {fps:7.1f} frames/s  x{fps / base:.2f}  learner cpu {statistics.median(x[1] for x in rows):.2f} ms/lockstep  workers cpu {statistics.median(x[2] for x in rows):.2f} ms/lockstep  runs {[round(x[0],1) for x in rows]}", flush=True)
    for st in steppers.values():
        st.envs.close()

if __name__ == "__main__":
    main()
