"""How long does a run take to stop after Ctrl-C (SIGINT), in each phase of the loop?

Starts small real runs (the ``spike`` task, each backend's test-sized settings), waits until the run
enters a phase (collection, the pre-training burst, MBPO's model fit, evaluation, a checkpoint
write), sends SIGINT a random moment later and times the signal to the process's exit. Every stop
must write its checkpoint and exit with status 130; the table gives the latencies and the step of
the checkpoint. Optionally also a command of the harness (``--harness ARGS``, e.g. the hand-pixel
TD-MPC run), stopped ``--harness-delay`` seconds into its pre-training burst.

    python benchmarks/investigations/interrupt_latency.py [--repeats 2] [--out benchmarks/results/interrupt_latency]
    python benchmarks/investigations/interrupt_latency.py --only none --harness "algo=tdmpc env=hand-pixel smooth=gaussian steps=2000 algo.seed_steps=200 algo.pretrain_updates=500"
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import random
import shlex
import signal
import subprocess
import sys
import tempfile
import textwrap
import time

from omegaconf import OmegaConf

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))
from test_backends import make_cfg  # noqa: E402  (the tests' test-sized settings per backend)

RUNNER = textwrap.dedent(
    """
    import sys
    from omegaconf import OmegaConf
    from dreamsmooth.backends import registry
    from dreamsmooth.backends.common import progress

    last = [None, None]
    def show(step, m):
        st = progress.status()
        if st.phase != last[0]:
            last[0] = st.phase
            print(f"PHASE {st.phase}", flush=True)
        if st.detail != last[1]:
            last[1] = st.detail
            if st.detail:
                print(f"DETAIL {st.detail}", flush=True)
    progress.set_reporter(show)
    cfg = OmegaConf.load(sys.argv[1])
    try:
        registry.train_fn(cfg.algo.name)(cfg, sys.argv[2])
        print("FINISHED", flush=True)
    except KeyboardInterrupt as e:  # exit as benchmarks/run.py does: exit handlers, no teardown
        import atexit, os
        print("interrupted:", e, file=sys.stderr, flush=True)
        atexit._run_exitfuncs()
        os._exit(130)
    """
)

#: phase -> (backend, cfg overrides, the line that marks the phase, random delay range in s)
CASES = {
    "collect": ("tdmpc", dict(steps=2000, env_options={"length": 200},
                              algo_overrides={"collect_steps": 200, "seed_steps": 50, "pretrain_updates": 5}),
                "PHASE collect", (0.5, 2.0)),
    "burst": ("tdmpc", dict(steps=300, algo_overrides={"pretrain_updates": 400}), "PHASE pre-training burst", (0.5, 3.0)),
    "burst-tdmpc2": ("tdmpc2", dict(steps=300, algo_overrides={"pretrain_updates": 400}), "PHASE pre-training burst",
                     (0.5, 3.0)),
    "updates-dreamer": ("dreamer", dict(steps=300, algo_overrides={"prefill": 100, "collect_chunk": 100,
                                                                    "train_ratio": 64.0}), "PHASE updates", (0.5, 3.0)),
    "model-fit-mbpo": ("mbpo", dict(steps=2000, algo_overrides={"learning_starts": 1500, "max_model_epochs": None,
                                                                "model_hidden": 200, "max_holdout": 1000}),
                       "PHASE updates", (0.3, 1.0)),
    "eval": ("tdmpc", dict(steps=400, eval_every=150, eval_episodes=20, env_options={"length": 200},
                           algo_overrides={"seed_steps": 50, "pretrain_updates": 5}), "PHASE eval", (0.5, 2.0)),
    "checkpoint": ("dreamer", dict(steps=2000, env="spike-pixel", checkpoint_every=600,
                                   algo_overrides={"prefill": 100, "collect_chunk": 100}),
                   "PHASE checkpoint", (0.0, 0.0)),
}


def stop_once(workdir: pathlib.Path, algo: str, overrides: dict, marker: str, delay) -> dict:
    cfg = make_cfg(algo, **{"eval_every": 100_000, "checkpoint_every": 100_000, **overrides})
    cfg_path, script = workdir / "cfg.yaml", workdir / "runner.py"
    OmegaConf.save(cfg, cfg_path)
    script.write_text(RUNNER)
    cmd = [sys.executable, str(script), str(cfg_path), str(workdir / "run")]
    proc = subprocess.Popen(cmd, env={**os.environ, "OMP_NUM_THREADS": "1"}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        for line in proc.stdout:
            if line.strip() == marker:
                break
        wait = random.uniform(*delay)
        time.sleep(wait)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        err, line_s = [], None
        for line in proc.stderr:  # the one line comes once the checkpoint is written
            err.append(line)
            if line_s is None and line.startswith("interrupted:"):
                line_s = time.monotonic() - t0
        proc.wait(timeout=600)
        latency = time.monotonic() - t0
        out = proc.stdout.read()
        err = "".join(err)
    finally:
        if proc.poll() is None:
            proc.kill()
    stopped = proc.returncode == 130 and "SIGINT: stopped at agent step" in err
    step = err.split("stopped at agent step ")[1].split(",")[0] if stopped else None
    return {"algo": algo, "delay_s": round(wait, 2), "checkpointed_s": None if line_s is None else round(line_s, 2),
            "latency_s": round(latency, 2), "returncode": proc.returncode,
            "checkpointed": stopped, "step": step, "finished_first": "FINISHED" in out}


def stop_harness(args: str, delay: float, workdir: pathlib.Path) -> dict:
    """``benchmarks/run.py ARGS``: SIGINT ``delay`` s after its pre-training burst starts (seen in
    its progress lines)."""
    run_dir = workdir / "harness"
    cmd = [sys.executable, str(ROOT / "benchmarks" / "run.py"), *shlex.split(args), f"hydra.run.dir={run_dir}", "plot=false"]
    env = {**os.environ, "DREAMSMOOTH_PROGRESS_INTERVAL": "1"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines = []
    try:
        for line in proc.stderr:  # plain progress lines (stderr is not a terminal)
            lines.append(line)
            if "pre-training burst" in line:
                break
        t_burst = time.monotonic()
        time.sleep(delay)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=600)
        latency = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    starts = (run_dir / "starts.log").read_text().splitlines()[-1] if (run_dir / "starts.log").exists() else ""
    return {"command": "python benchmarks/run.py " + args, "in_burst_s": round(t0 - t_burst, 1),
            "latency_s": round(latency, 2), "returncode": proc.returncode, "last_line": err.strip().splitlines()[-1],
            "starts_log": starts, "progress_lines": [x.rstrip() for x in lines[-3:]]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--only", nargs="*", default=None, help=f"phases: {', '.join(CASES)} (none: only --harness)")
    ap.add_argument("--harness", default=None, help="benchmarks/run.py arguments to stop inside the burst")
    ap.add_argument("--harness-delay", type=float, default=20.0)
    ap.add_argument("--out", default=None, help="write results.json there")
    args = ap.parse_args()
    names = list(CASES) if args.only is None else [n for n in args.only if n != "none"]
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            algo, overrides, marker, delay = CASES[name]
            for r in range(args.repeats):
                work = pathlib.Path(tmp) / f"{name}-{r}"
                work.mkdir()
                res = stop_once(work, algo, overrides, marker, delay)
                results.setdefault(name, []).append(res)
                print(f"{name:16s} {res}", flush=True)
        if args.harness:
            res = stop_harness(args.harness, args.harness_delay, pathlib.Path(tmp))
            results["harness"] = res
            print(json.dumps(res, indent=2), flush=True)
    print("\n| phase | backend | stops | signal to the one line (checkpoint written), s | signal to exit, s | all checkpointed |\n"
          "|---|---|---|---|---|---|")
    for name, rows in results.items():
        if name == "harness":
            continue
        lines = ", ".join(f"{r['checkpointed_s']}" for r in rows)
        exits = ", ".join(f"{r['latency_s']}" for r in rows)
        print(f"| {name} | {rows[0]['algo']} | {len(rows)} | {lines} | {exits} | {all(r['checkpointed'] for r in rows)} |")
    if args.out:
        out = pathlib.Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
