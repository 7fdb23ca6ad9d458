"""CPU time per lockstep step by process and thread (main thread, llvmpipe render threads), in the
learner's process and in env workers, from /proc/<pid>/task/*/stat (Linux).

    python benchmarks/investigations/env_workers_cpu_by_thread.py hand-pixel 1 150 0,1   # env envs steps worker-counts [fast]
    LP_NUM_THREADS=0 python benchmarks/investigations/env_workers_cpu_by_thread.py dmc-cartpole-swingup-pixel 1 150 0

PROBE_PE='{"consolidate": false}' overrides ParallelEnv keyword arguments.
"""
import os, sys, time, pathlib
import torch

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import env_worker_probe as probe  # noqa: E402

torch.set_num_threads(1)
CLK = os.sysconf("SC_CLK_TCK")

def threads_cpu(pid):
    out = {}
    for t in os.listdir(f"/proc/{pid}/task"):
        try:
            s = pathlib.Path(f"/proc/{pid}/task/{t}/stat").read_text()
        except OSError:
            continue
        comm = s[s.index("(") + 1:s.rindex(")")]
        f = s.rsplit(")", 1)[1].split()
        out[(int(t), comm)] = (int(f[11]) + int(f[12])) / CLK
    return out

def split(pid, before, after):
    main = other = 0.0; names = {}
    for k, v in after.items():
        d = v - before.get(k, 0.0)
        if k[0] == pid: main += d
        else:
            other += d; names[k[1]] = names.get(k[1], 0) + d
    return main, other, names

def main():
    name = sys.argv[1]; n = int(sys.argv[2]); steps = int(sys.argv[3]); modes = [int(m) for m in sys.argv[4].split(",")]
    opts = {"fast_render": True} if "fast" in sys.argv[5:] else {}
    from dreamsmooth.backends.common.env_pool import make_pool
    keys, _ = probe.env_layout(name, opts)
    me = os.getpid()
    import json, torchrl.envs as TE
    over = json.loads(os.environ.get("PROBE_PE", "{}"))
    if over:
        Orig = TE.ParallelEnv
        def PE(*a, **k):
            k.update(over); return Orig(*a, **k)
        TE.ParallelEnv = PE
        print("ParallelEnv overrides", over)
    for workers in modes:
        pool = make_pool(name, opts, 0, n, workers, lambda e: e)
        st = probe.random_stepper(pool, keys)
        st.collect(3, random_policy=True)
        pids = [p.pid for p in pool.worker_processes()] if workers else []
        b = {p: threads_cpu(p) for p in [me] + pids}
        t0 = time.perf_counter(); st.collect(steps, random_policy=True); wall = time.perf_counter() - t0
        a = {p: threads_cpu(p) for p in [me] + pids}
        res = {p: split(p, b[p], a[p]) for p in [me] + pids}
        f = lambda x: round(1000 * x / steps, 2)
        lm, lo, ln = res[me]
        line = f"{name}{'-fast' if opts else ''} envs={n} workers={workers} LP={os.environ.get('LP_NUM_THREADS')}: wall {f(wall)} ms/lockstep | learner main {f(lm)} other {f(lo)} {({k: f(v) for k, v in ln.items() if v})}"
        for p in pids:
            wm, wo, wn = res[p]
            line += f" | worker main {f(wm)} other {f(wo)} {({k: f(v) for k, v in wn.items() if v})}"
        print(line, flush=True)
        pool.close()

if __name__ == "__main__":
    main()
