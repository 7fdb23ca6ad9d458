#!/usr/bin/env python
"""The README's main job: the same backend without and with reward smoothing, side by side.

    python benchmarks/main_job.py                        # runs/main_job/: sweep, plots, results.md
    python benchmarks/main_job.py --out DIR seed=1       # extra key=value overrides go to run.py
    python benchmarks/main_job.py --report-only --out DIR   # rewrite results.md and plots only

It runs one harness sweep (``benchmarks/run.py -m``) of ``smooth=none,gaussian`` with the joblib
launcher, two jobs at once (one per core of a 2-core CPU), each with one torch thread, defaults:
TD-MPC (2022) tiny (``algo=tdmpc``) on DMC ball_in_cup-catch (reward 1 only while the ball is in
the cup), 8000 agent steps, evaluated every 2000 on 2 episodes: the sparse task where the CPU
sweeps' final returns looked most separated (``benchmarks/results/cpu_learning_sweeps/README.md``,
which also says how much of that was episodes starting with the ball in the cup). Then it draws
the sweep with ``benchmarks/plot.py`` (one
``learning_curves.png`` overlaying both methods, the reward-prediction bars) and writes
``<out>/results.md``: for each method the evaluation return and the sparse-reward prediction rate
(``eval/rate/all``: events predicted at their step, predicted > 0.5 x the training target) at every
evaluation, and the wall time.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import subprocess
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

#: the comparison: everything but the smoothing is shared
DEFAULTS = ("algo=tdmpc", "env=dmc-ball_in_cup-catch", "seed=0", "steps=8000", "eval_every=2000",
            "eval_episodes=2")
KERNELS = "none,gaussian"


def sweep_command(out: pathlib.Path, overrides: list[str], jobs: int) -> list[str]:
    """``run.py -m smooth=none,gaussian`` into ``out`` (``override`` keys replace the defaults')."""
    given = {o.split("=", 1)[0].lstrip("+~") for o in overrides}
    base = [d for d in DEFAULTS if d.split("=", 1)[0] not in given]
    return [sys.executable, str(HERE / "run.py"), "-m", *base, f"smooth={KERNELS}", *overrides,
            "logger=csv", "progress=false", f"hydra.sweep.dir={out}", "hydra.sweep.subdir=${smooth.kernel}",
            f"hydra.launcher.n_jobs={jobs}"]


def report(out: pathlib.Path, seconds: float | None, command: list[str] | None) -> pathlib.Path:
    """Plots into ``out/plots`` and the comparison table into ``out/results.md``."""
    import run as harness  # noqa: F401  (the plot module through the harness, as run.py loads it)

    from dreamsmooth.backends.common import metrics

    plot = harness._plot_module()
    runs = plot.find_runs(out)
    if not runs:
        raise SystemExit(f"main_job: no runs under {out}")
    files = plot.make_all(out, out / "plots")
    lines = ["# Main job: reward smoothing on and off", ""]
    if command:
        lines += ["Written by `python benchmarks/main_job.py` (`--out` this directory), which ran:", "", "```bash",
                  "python " + " ".join(command[1:]).replace(str(HERE.parent) + "/", ""), "```", ""]
    if seconds is not None:
        lines += [f"Wall time of the sweep (both jobs in parallel): {seconds / 60:.1f} min.", ""]
    for r in sorted(runs, key=lambda r: r.kernel != "none"):
        ev = r.metrics[r.metrics[metrics.EVAL_RETURN].notna()] if metrics.EVAL_RETURN in r.metrics else None
        lines += [f"## {plot.method_label(r.cfg)} (smooth={r.kernel}, seed {r.seed})", "",
                  "| agent steps | env frames | eval return (raw) | prediction rate | events | false-positive rate |",
                  "|---|---|---|---|---|---|"]
        for _, row in (ev.iterrows() if ev is not None else []):
            def g(key):
                v = row.get(key)
                return "n/a" if v is None or v != v else f"{float(v):.4g}"
            lines.append(f"| {int(row['step'])} | {g(metrics.ENV_STEPS)} | {g(metrics.EVAL_RETURN)} | "
                         f"{g(metrics.EVAL_RATE_ALL)} | {g(metrics.EVAL_EVENTS_PREFIX + 'all')} | "
                         f"{g(metrics.EVAL_FALSE_POSITIVE_RATE)} |")
        wall = r.metrics[metrics.WALL_TIME].dropna() if metrics.WALL_TIME in r.metrics else []
        if len(wall):
            lines += ["", f"Run wall time {float(wall.iloc[-1]) / 60:.1f} min."]
        lines.append("")
    lines += ["Final scores (plot.py):", "", (out / "plots" / "final_scores.md").read_text(), "",
              "Plots: " + ", ".join(str(f.relative_to(out)) for f in files if f.suffix == ".png")]
    path = out / "results.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="runs/main_job", help="sweep directory (default runs/main_job)")
    parser.add_argument("--jobs", type=int, default=2, help="runs at once (default 2, one per core)")
    parser.add_argument("--report-only", action="store_true", help="only rewrite results.md and plots")
    parser.add_argument("overrides", nargs="*", help="key=value overrides for run.py (e.g. seed=1 steps=4000)")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error(f"--jobs must be >= 1, got {args.jobs}")
    out = pathlib.Path(args.out).resolve()
    seconds, command = None, None
    if not args.report_only:
        command = sweep_command(out, args.overrides, args.jobs)
        t0 = time.perf_counter()
        subprocess.run(command, check=True)
        seconds = time.perf_counter() - t0
        out.joinpath("main_job.json").write_text(json.dumps({"seconds": seconds, "command": command}) + "\n")
    elif out.joinpath("main_job.json").exists():
        saved = json.loads(out.joinpath("main_job.json").read_text())
        seconds, command = saved["seconds"], saved["command"]
    path = report(out, seconds, command)
    print(path.read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
