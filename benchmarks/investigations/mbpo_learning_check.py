"""Did a code change move MBPO ``tiny``'s learning? Greedy evaluation returns of groups of runs
(one group per code state, one run per seed), as a CSV and a figure in the style of the paper's
Fig. 7: per group a bar at the median over seeds of the last evaluation, the seeds as points,
beside the learning curves (each seed thin, the median bold).

Each run dir is one ``benchmarks/run.py`` run (its ``metrics.csv``: ``agent_steps`` and
``eval/return``; the seed is read from its ``config.yaml``)::

    python benchmarks/investigations/mbpo_learning_check.py \\
        --group "before (08042be)" runs/balance_seed*_08042be \\
        --group "after (abc1234)" runs/balance_seed*_abc1234 \\
        --csv out.csv --png out.png --threshold 600 --random 315

``--threshold``: a horizontal line (the claim checked); ``--random``: the random policy's mean
return, drawn as a dotted line. Prints per group the final returns by seed, their median and how
many reach the threshold.
"""

from __future__ import annotations

import argparse
import csv
import statistics
import sys
import textwrap
from pathlib import Path


def read_run(run_dir: Path) -> tuple[int, list[tuple[int, float]]]:
    """``(seed, [(agent_steps, eval return), ...])`` of one run dir, in step order."""
    metrics, config = run_dir / "metrics.csv", run_dir / "config.yaml"
    for f in (metrics, config):
        if not f.is_file():
            raise SystemExit(f"{run_dir}: no {f.name}; pass run dirs of benchmarks/run.py")
    seed = None
    for line in config.read_text().splitlines():
        if line.startswith("seed:"):
            seed = int(line.split(":", 1)[1])
    if seed is None:
        raise SystemExit(f"{config}: no top-level 'seed:' line")
    points = []
    with metrics.open() as f:
        for row in csv.DictReader(f):
            value = row.get("eval/return", "")
            if value not in ("", None):
                points.append((int(float(row["agent_steps"])), float(value)))
    if not points:
        raise SystemExit(f"{metrics}: no eval/return rows")
    return seed, sorted(points)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--group", nargs="+", action="append", required=True, metavar=("LABEL", "RUN_DIR"),
                    help="a label and its run dirs (repeat per group)")
    ap.add_argument("--csv", type=Path, required=True)
    ap.add_argument("--png", type=Path, default=None)
    ap.add_argument("--threshold", type=float, default=600.0)
    ap.add_argument("--random", type=float, default=None)
    a = ap.parse_args(argv)
    groups = {}
    for label, *dirs in a.group:
        if not dirs:
            ap.error(f"--group {label!r}: no run dirs")
        groups[label] = {seed: pts for seed, pts in map(read_run, map(Path, dirs))}
    with a.csv.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["group", "seed", "agent_steps", "eval_return"])
        for label, runs in groups.items():
            for seed, pts in sorted(runs.items()):
                w.writerows([label, seed, step, f"{ret:.1f}"] for step, ret in pts)
    for label, runs in groups.items():
        finals = {seed: pts[-1][1] for seed, pts in sorted(runs.items())}
        reach = sum(v >= a.threshold for v in finals.values())
        print(f"{label}: final " + ", ".join(f"seed {s} {v:.0f}" for s, v in finals.items())
              + f"; median {statistics.median(finals.values()):.0f}; >= {a.threshold:g}: {reach} of {len(finals)}")
    if a.png:
        draw(groups, a.png, a.threshold, a.random)
    return 0


def draw(groups: dict, png: Path, threshold: float, random: float | None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (curves, bars) = plt.subplots(1, 2, figsize=(11, 4), gridspec_kw={"width_ratios": [2, 1]})
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (label, runs) in enumerate(groups.items()):
        c = colours[i % len(colours)]
        by_step = [dict(pts) for pts in runs.values()]
        steps = sorted({s for returns in by_step for s in returns})
        for pts in runs.values():
            curves.plot(*zip(*pts), color=c, alpha=0.3, lw=0.8)
        med = [statistics.median(returns[s] for returns in by_step if s in returns) for s in steps]
        curves.plot(steps, med, color=c, lw=2, label=f"{label} (n={len(runs)})")
        finals = [pts[-1][1] for pts in runs.values()]
        bars.bar(i, statistics.median(finals), color=c, alpha=0.6)
        bars.scatter([i] * len(finals), finals, color="k", s=12, zorder=3)
    for ax in (curves, bars):
        ax.axhline(threshold, color="grey", ls="--", lw=1)
        if random is not None:
            ax.axhline(random, color="grey", ls=":", lw=1)
        ax.set_ylim(0, 1050)
    curves.set_xlabel("agent steps")
    curves.set_ylabel("greedy eval return")
    curves.legend(fontsize="small", loc="upper left")
    bars.set_xticks(range(len(groups)), [textwrap.fill(g, 14) for g in groups], fontsize="x-small")
    bars.set_title("last evaluation: median (bar), seeds (points)", fontsize="small")
    note = f"dashed: {threshold:g}" + (f", dotted: random policy {random:g}" if random is not None else "")
    fig.suptitle(f"MBPO tiny, dmc-cartpole-balance ({note})", fontsize="medium")
    fig.tight_layout()
    fig.savefig(png, dpi=110)


if __name__ == "__main__":
    sys.exit(main())
