#!/usr/bin/env python
"""The README's main job: the same backend without and with reward smoothing, side by side.

    python benchmarks/main_job.py                        # runs/main_job/: the reward-model comparison
    python benchmarks/main_job.py --out DIR seed=3       # extra key=value overrides go to the script
    python benchmarks/main_job.py --learning             # runs/main_job_learning/: agents trained online
    python benchmarks/main_job.py --report-only --out DIR   # rewrite results.md and plots only

Default (the paper's claim, Figs. 2, 6 and 7: a reward model trained on the raw sparse reward misses
its spikes, trained on the smoothed reward it predicts them): one sweep of
``benchmarks/reward_prediction.py -m smooth=none,gaussian seed=0,1,2`` with the joblib launcher,
two jobs at once (one per core of a 2-core CPU), each with one torch thread. TD-MPC (2022) tiny's
world model is trained offline on 40 episodes of RoboDesk's scripted controller
(``envs/robodesk_scripted.py``, collected once into ``runs/rp_cache``) for 1000 updates with the
sampling and losses of online training, and measured on 20 held-out episodes with 12 single-step
+300 spikes (three tasks) after 100, 300 and 1000 updates. ``<out>/results.md``: per seed the
prediction rate of each method at the last measurement (held-out spikes at which the prediction
exceeds half the training target: the raw spike without smoothing, the smoothed one with it) and
in how many seeds the smoothed model's rate is higher, then the study's own table (rates per
source, false positives, the head's loss) and the rate against updates; plots in ``<out>/plots``
(``rate_by_updates.png`` overlays the two methods; ``reward_prediction_rates.png``, the Fig. 7 bars).

``--learning``: the same comparison with the policy in the loop, one harness sweep
(``benchmarks/run.py -m smooth=none,gaussian seed=0,1,2``): MBPO tiny with beta-NLL 0.5 for its
ensemble (``algo.model_nll_beta=0.5``; not the paper's loss: MBPO's own Gaussian NLL lets the
learned variance absorb rare rewards, so its model predicts none of them with either kernel at this
size) on DMC cartpole-balance_sparse, 8000 agent steps, evaluated every 2000 on 2 episodes; then
``benchmarks/plot.py`` (``learning_curves.png`` overlays both methods, median and min-max over
seeds) and ``<out>/results.md``: per seed the final evaluation return of each method and which is
higher, then per run the evaluation return and the sparse-reward prediction rate at every
evaluation, and the wall time.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import subprocess
import sys
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

#: the comparisons: everything but the smoothing is shared
STUDY_DEFAULTS = ("algo=tdmpc", "env=robodesk", "data=scripted", "script_version=2", "episodes=60", "heldout=20",
                  "data_cache=runs/rp_cache", "seed=0,1,2", "updates=1000", "measure_at=[100,300]")
LEARNING_DEFAULTS = ("algo=mbpo", "algo.model_nll_beta=0.5", "env=dmc-cartpole-balance_sparse", "seed=0,1,2",
                     "steps=8000", "eval_every=2000", "eval_episodes=2")
KERNELS = "none,gaussian"


def _with_defaults(defaults, overrides: list[str]) -> list[str]:
    given = {o.split("=", 1)[0].lstrip("+~") for o in overrides}
    return [d for d in defaults if d.split("=", 1)[0] not in given] + [f"smooth={KERNELS}", *overrides]


def sweep_command(out: pathlib.Path, overrides: list[str], jobs: int, learning: bool = False) -> list[str]:
    """The sweep into ``out``: ``reward_prediction.py -m`` (default) or ``run.py -m`` (``learning``),
    ``smooth=none,gaussian``; ``overrides`` keys replace the defaults'."""
    common = [f"hydra.sweep.dir={out}", "hydra.sweep.subdir=${smooth.kernel}_seed${seed}", f"hydra.launcher.n_jobs={jobs}"]
    if learning:
        return [sys.executable, str(HERE / "run.py"), "-m", *_with_defaults(LEARNING_DEFAULTS, overrides),
                "logger=csv", "progress=false", *common]
    return [sys.executable, str(HERE / "reward_prediction.py"), "-m", *_with_defaults(STUDY_DEFAULTS, overrides),
            "plot=false", *common]


def final_return(run) -> float | None:
    """The run's last evaluation return (raw reward), or None before its first evaluation."""
    from dreamsmooth.backends.common import metrics

    if metrics.EVAL_RETURN not in run.metrics:
        return None
    values = run.metrics[metrics.EVAL_RETURN].dropna()
    return float(values.iloc[-1]) if len(values) else None


def per_seed_table(finals: dict, what: str) -> list[str]:
    """Markdown lines: ``finals[(seed, kernel)]`` (None or NaN: missing) per seed, the higher kernel, and
    the count of seeds in which each smoothed kernel is above ``none`` (strictly); ``what`` names the value."""
    finals = {key: (None if v is None or v != v else v) for key, v in finals.items()}
    kernels = sorted({k for _, k in finals}, key=lambda k: (k != "none", k))
    seeds = sorted({s for s, _ in finals})
    lines = [f"## {what[0].upper() + what[1:]} per seed", "",
             "| seed | " + " | ".join(kernels) + " | higher |", "|---" * (len(kernels) + 2) + "|"]
    for seed in seeds:
        row = {k: finals.get((seed, k)) for k in kernels}
        done = {k: v for k, v in row.items() if v is not None}
        best = max(done.values()) if done else None
        higher = "n/a" if len(done) < len(kernels) else (
            "equal" if list(done.values()).count(best) > 1 else max(done, key=done.get))
        lines.append(f"| {seed} | " + " | ".join("n/a" if row[k] is None else f"{row[k]:.4g}" for k in kernels)
                     + f" | {higher} |")
    lines.append("")
    for k in kernels:
        if k == "none":
            continue
        pairs = [(finals.get((s, k)), finals.get((s, "none"))) for s in seeds]
        pairs = [(a, b) for a, b in pairs if a is not None and b is not None]
        if pairs:
            above = sum(a > b for a, b in pairs)
            lines.append(f"smooth={k}: {what} above smooth=none in {above} of {len(pairs)} seeds.")
    return lines + [""]


def _header(command, seconds) -> list[str]:
    lines = []
    if command:
        lines += ["Written by `python benchmarks/main_job.py` (`--out` this directory), which ran:", "", "```bash",
                  "python " + " ".join(command[1:]).replace(str(HERE.parent) + "/", ""), "```", ""]
    if seconds is not None:
        jobs = next((c.split("=", 1)[1] for c in command or [] if c.startswith("hydra.launcher.n_jobs=")), "?")
        lines += [f"Wall time of the sweep ({jobs} job(s) at a time): {seconds / 60:.1f} min.", ""]
    return lines


def episodes_source(command: list[str]) -> str:
    """Where the study sweep ``command`` takes its episodes from, in words."""
    given = {c.split("=", 1)[0]: c.split("=", 1)[1] for c in command if "=" in c}
    data, cache = given.get("data", "random"), given.get("data_cache", "null")
    if data not in ("random", "scripted"):
        return f"the episodes come from the replay of {data}"
    if cache in ("null", "None", ""):
        return "each run collects its episodes (data_cache=null)"
    return (f"the episodes are collected once into {cache} (one run collects them, the others wait for it "
            "and read them; a later main job reads them)")


def time_breakdown(run_dirs) -> list[str]:
    """Markdown lines: where the study runs' time went (their ``summary.json``): collecting the
    episodes (the run that collected them; the others read them from the cache, waiting for it
    first if they started during the collection), then training and measuring, per run."""
    summaries = [json.loads((pathlib.Path(d) / "summary.json").read_text()) for d in run_dirs]
    summaries = [s for s in summaries if "episodes_from" in s]  # runs of older versions record neither
    if not summaries:
        return []
    def phases(key):
        collected = [s[key]["data"] for s in summaries if s["episodes_from"] == "collected"]
        fit = sorted(s[key]["total"] - s[key]["data"] for s in summaries)
        return collected, fit

    collected, fit = phases("seconds")
    waited = max(s["seconds"].get("waiting_for_data", 0.0) for s in summaries)
    lines = [(f"Collecting the episodes: {sum(collected) / 60:.1f} min in {len(collected)} run(s) "
              f"of {len(summaries)}, the others read them from the cache"
              + (f" (waiting up to {waited / 60:.1f} min for the collection)." if waited > 0 else ".")
              if collected else f"Episodes: read from the cache by all {len(summaries)} runs."),
             f"Training and measuring: {fit[0]:.0f}-{fit[-1]:.0f} s per run (median {np.median(fit):.0f} s)."]
    if all("cpu_seconds" in s for s in summaries):  # what the wall times are on an idle machine
        collected, fit = phases("cpu_seconds")
        lines.append("CPU time of the runs' processes: "
                     + (f"collecting {sum(collected) / 60:.1f} min, " if collected else "")
                     + f"training and measuring {fit[0]:.0f}-{fit[-1]:.0f} s per run (median {np.median(fit):.0f} s).")
    return lines + [""]


def study_report(out: pathlib.Path, seconds: float | None, command: list[str] | None) -> pathlib.Path:
    """``reward_prediction.summarize`` into ``out`` (its table and plots), with the per-seed
    comparison of the rate over all sources at the run's last update count first."""
    import reward_prediction

    summary = reward_prediction.summarize(out)
    run_dirs = reward_prediction.find_run_dirs(out)
    rows = reward_prediction.rows_by_run(run_dirs)
    finals = {(int(r["seed"]), str(r["smooth"])): float(r["rate"]) for r in rows if r["source"] == "all"}
    if not finals:
        raise SystemExit(f"main_job: no study runs under {out}")
    updates = sorted({int(r["updates"]) for r in rows})
    lines = ["# Main job: the reward model with reward smoothing off and on", "", *_header(command, seconds),
             *time_breakdown(run_dirs),
             f"Held-out sparse-reward events predicted at their step (prediction > 0.5 x training target), "
             f"all sources, after {', '.join(map(str, updates))} updates:", "",
             *per_seed_table(finals, "prediction rate"),
             summary.read_text().split("\n", 1)[1].replace(f"{out}/", "").replace(str(out), "this directory")]
    summary.write_text("\n".join(lines) + "\n")
    return summary


def learning_report(out: pathlib.Path, seconds: float | None, command: list[str] | None) -> pathlib.Path:
    """``--learning``: plots into ``out/plots`` and the comparison table into ``out/results.md``."""
    import run as harness  # noqa: F401  (the plot module through the harness, as run.py loads it)

    from dreamsmooth.backends.common import metrics

    plot = harness._plot_module()
    runs = plot.find_runs(out)
    if not runs:
        raise SystemExit(f"main_job: no runs under {out}")
    files = plot.make_all(out, out / "plots")
    lines = ["# Main job (--learning): reward smoothing off and on, agents trained online", "", *_header(command, seconds),
             *per_seed_table({(r.seed, r.kernel): final_return(r) for r in runs}, "final evaluation return")]
    for r in sorted(runs, key=lambda r: (r.kernel != "none", r.kernel, r.seed)):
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
    parser.add_argument("--learning", action="store_true",
                        help="train agents online (run.py) instead of the reward-model study (reward_prediction.py)")
    parser.add_argument("--out", default=None, help="sweep directory (default runs/main_job, --learning: runs/main_job_learning)")
    parser.add_argument("--jobs", type=int, default=2, help="runs at once (default 2, one per core)")
    parser.add_argument("--report-only", action="store_true", help="only rewrite results.md and plots")
    parser.add_argument("overrides", nargs="*", help="key=value overrides for the script (e.g. seed=1 updates=300)")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error(f"--jobs must be >= 1, got {args.jobs}")
    out = pathlib.Path(args.out or ("runs/main_job_learning" if args.learning else "runs/main_job")).resolve()
    seconds, command = None, None
    if not args.report_only:
        command = sweep_command(out, args.overrides, args.jobs, learning=args.learning)
        if not args.learning:
            print(f"main_job: the reward-model sweep into {out}, {args.jobs} run(s) at a time; "
                  + episodes_source(command), flush=True)
        t0 = time.perf_counter()
        subprocess.run(command, check=True)
        seconds = time.perf_counter() - t0
        out.joinpath("main_job.json").write_text(json.dumps({"seconds": seconds, "command": command}) + "\n")
    elif out.joinpath("main_job.json").exists():
        saved = json.loads(out.joinpath("main_job.json").read_text())
        seconds, command = saved["seconds"], saved["command"]
    path = (learning_report if args.learning else study_report)(out, seconds, command)
    print(path.read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
