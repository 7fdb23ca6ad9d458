"""Our DreamerV3 beside the reference (danijar/dreamerv3 1.5.0) at a matched config: learning curves
and training diagnostics against environment frames, from the files both runs write.

    python benchmarks/reference_dreamerv3/dreamer_vs_reference.py \
        --ours benchmarks/results/dreamer_vs_reference/ours/balance/seed* \
        --reference benchmarks/results/dreamer_vs_reference/reference/balance/seed* \
        --out benchmarks/results/dreamer_vs_reference/balance --at 4000 8000 16000 24000 40000

Ours: a harness run dir (``metrics.csv``; ``step`` counts agent steps, frames = steps x action
repeat). Reference: a ``benchmarks/reference_dreamerv3/run_reference.py`` output dir (``eval.csv``, and
``metrics.jsonl`` whose ``step`` is env frames, or ``diagnostics.csv``: its diagnostic columns
against ``env_frames``). Both evaluations are the greedy policy (the
actor's mode: our ``eval/return``, the reference's ``eval_return_greedy``).

Writes ``curves.png`` (eval return), ``diagnostics.png`` (the quantities of one row per panel
below) and ``summary.md`` (the diagnostics at a few frame counts, per run).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path

#: panel -> (our metrics.csv column, how to read it from one reference metrics.jsonl row)
DIAGNOSTICS: dict[str, tuple[str, callable]] = {
    "actor entropy (nats)": ("train/actor/entropy", lambda r: r.get("train/policy_entropy_mean")),
    "imagined |action| max": ("train/actor/action_mag", lambda r: r.get("train/action_mag")),
    "imagined action std": ("train/actor/action_std", lambda r: r.get("train/action_std")),
    "imagined lambda-return mean": ("train/actor/return_mean", lambda r: r.get("train/extr_return_raw_mean")),
    # the reference logs raw and normalised returns; normed = (raw - low) / scale, so std ratio = scale
    "return normalisation scale": (
        "train/actor/return_scale",
        lambda r: _ratio(r.get("train/extr_return_raw_std"), r.get("train/extr_return_normed_std")),
    ),
    "critic value mean": ("train/critic/value_mean", lambda r: r.get("train/extr_critic_mean")),
    "reward loss": ("train/reward_loss", lambda r: r.get("train/reward_loss_mean")),
    "posterior entropy": ("train/wm/post_entropy", lambda r: r.get("train/post_ent_mean")),
}

#: our metrics.csv columns under the names that older runs (the ones stored in results/) used
FORMER_NAMES = {"train/reward_loss": ("train/wm/reward_loss",)}


def _ratio(a, b):
    if a is None or b is None or b == 0:
        return None
    return a / b


def _float(x):
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return None if math.isnan(v) else v


def read_ours(run: Path, repeat: int) -> dict[str, list[tuple[float, float]]]:
    """Series name -> [(env frames, value)] from a harness run's metrics.csv."""
    path = run / "metrics.csv"
    if not path.is_file():
        raise FileNotFoundError(f"--ours {run}: no metrics.csv (a benchmarks/run.py run dir is needed)")
    out: dict[str, list] = {"eval": []}
    for row in csv.DictReader(path.open()):
        frames = _float(row.get("env_steps")) or _float(row["step"]) * repeat
        if (v := _float(row.get("eval/return"))) is not None:
            out["eval"].append((frames, v))
        for name, (col, _) in DIAGNOSTICS.items():
            # older runs wrote some names without the "train/" prefix or under their former name
            cols = (col, col.removeprefix("train/"), *FORMER_NAMES.get(col, ()))
            if (v := next((x for x in map(_float, map(row.get, cols)) if x is not None), None)) is not None:
                out.setdefault(name, []).append((frames, v))
    return out


def read_reference(run: Path) -> dict[str, list[tuple[float, float]]]:
    """Series name -> [(env frames, value)] from a run_reference.py output dir."""
    if not (run / "eval.csv").is_file():
        raise FileNotFoundError(f"--reference {run}: no eval.csv (a run_reference.py output dir is needed)")
    out: dict[str, list] = {"eval": []}
    for row in csv.DictReader((run / "eval.csv").open()):
        out["eval"].append((float(row["env_frames"]), float(row["eval_return_greedy"])))
    if (run / "diagnostics.csv").is_file():  # the diagnostic columns of metrics.jsonl, as stored in results/
        for row in csv.DictReader((run / "diagnostics.csv").open()):
            for name in DIAGNOSTICS:
                if (v := _float(row.get(name))) is not None:
                    out.setdefault(name, []).append((float(row["env_frames"]), v))
    elif (run / "metrics.jsonl").is_file():
        for line in (run / "metrics.jsonl").open():
            r = json.loads(line)
            for name, (_, get) in DIAGNOSTICS.items():
                if (v := _float(get(r))) is not None:
                    out.setdefault(name, []).append((float(r["step"]), v))
    return out


def value_near(series: list[tuple[float, float]], frames: float, window: float) -> float | None:
    """Mean of the values logged within +-window frames of ``frames`` (None if none)."""
    vals = [v for f, v in series if abs(f - frames) <= window]
    return sum(vals) / len(vals) if vals else None


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ours", nargs="+", type=Path, required=True, help="harness run dirs")
    ap.add_argument("--reference", nargs="+", type=Path, required=True, help="run_reference.py output dirs")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--repeat", type=int, default=2, help="action repeat of our runs (frames per agent step)")
    ap.add_argument("--at", type=float, nargs="+", default=[4000, 10000, 20000, 40000], help="env frames for summary.md")
    args = ap.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [("ours", p, read_ours(p, args.repeat)) for p in args.ours]
    runs += [("reference", p, read_reference(p)) for p in args.reference]
    colors = {"ours": "tab:blue", "reference": "tab:orange"}
    args.out.mkdir(parents=True, exist_ok=True)

    fig, ax = plt.subplots(figsize=(6, 4))
    for who, path, s in runs:
        if s["eval"]:
            f, v = zip(*sorted(s["eval"]))
            ax.plot(f, v, color=colors[who], alpha=0.8, marker="o", ms=3, label=f"{who} {path.name}")
    ax.set_xlabel("environment frames")
    ax.set_ylabel("greedy eval return")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out / "curves.png", dpi=120)

    names = list(DIAGNOSTICS)
    cols = 4
    fig, axes = plt.subplots(math.ceil(len(names) / cols), cols, figsize=(4 * cols, 3 * math.ceil(len(names) / cols)))
    for ax, name in zip(axes.flat, names):
        for who, path, s in runs:
            if s.get(name):
                f, v = zip(*sorted(s[name]))
                ax.plot(f, v, color=colors[who], alpha=0.7, lw=1)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("env frames", fontsize=8)
        ax.grid(alpha=0.3)
    axes.flat[0].plot([], [], color=colors["ours"], label="ours")
    axes.flat[0].plot([], [], color=colors["reference"], label="reference")
    axes.flat[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(args.out / "diagnostics.png", dpi=110)

    lines = ["# Ours vs reference DreamerV3: diagnostics near a few frame counts", ""]
    lines.append("Runs: " + ", ".join(f"{who} `{p}`" for who, p, _ in runs))
    lines.append("")
    for at in args.at:
        lines += [f"## {at:.0f} env frames (values logged within +-10% of it, averaged)", ""]
        lines.append("| run | eval | " + " | ".join(names) + " |")
        lines.append("|---" * (len(names) + 2) + "|")
        for who, p, s in runs:
            cells = [value_near(s.get(n, []), at, 0.1 * at) for n in ["eval", *names]]
            lines.append(f"| {who} {p.name} | " + " | ".join("" if c is None else f"{c:.3g}" for c in cells) + " |")
        lines.append("")
    (args.out / "summary.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
