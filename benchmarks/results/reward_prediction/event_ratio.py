"""Median predicted / target reward at the held-out event steps, per study run and over seeds.

    python benchmarks/results/reward_prediction/event_ratio.py RUN_DIR_OR_SWEEP_DIR [...]

Reads each run's ``heldout_rewards.npz`` (written by ``benchmarks/reward_prediction.py``: per held-out
episode ``target_i``, ``predicted_i``, ``source_i``, arrays ``[T]``; target is the raw reward for
``smooth=none`` and the smoothed one otherwise) and prints, per run, the median over event steps
(``source > 0``) of predicted / target, then per (algo, env, smooth, updates) the median and
[min, max] over runs. This is how far below the rate's 0.5 threshold an unconverged head is; the
rate itself is in ``rates.csv``.
"""

from __future__ import annotations

import pathlib
import sys

import numpy as np


def run_ratio(npz_path: pathlib.Path) -> float:
    """Median over the run's event steps of predicted / target (NaN when it has no events)."""
    data = np.load(npz_path)
    ratios = []
    for key in data.files:
        if not key.startswith("target_"):
            continue
        i = key.split("_", 1)[1]
        target, predicted, source = data[f"target_{i}"], data[f"predicted_{i}"], data[f"source_{i}"]
        event = (source > 0) & (np.abs(target) > 0)
        ratios.extend((predicted[event] / target[event]).tolist())
    return float(np.median(ratios)) if ratios else float("nan")


def _study_module():
    """``benchmarks/reward_prediction.py`` (its run discovery and settings grouping are reused)."""
    import importlib.util

    path = pathlib.Path(__file__).resolve().parents[2] / "reward_prediction.py"
    spec = importlib.util.spec_from_file_location("reward_prediction", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("reward_prediction", module)
    spec.loader.exec_module(module)
    return module


def main(paths: list[str]) -> None:
    if not paths:
        raise SystemExit(__doc__)
    rp = _study_module()
    dirs = [d for root in paths for d in rp.find_run_dirs(root) if (d / "heldout_rewards.npz").exists()]
    # One "all" row per run, in the order of dirs; its settings column separates configurations
    # (e.g. algo.model_nll_beta, smooth.boundary) exactly as the study's summary does.
    all_rows = [r for r in rp.rows_by_run(dirs) if r["source"] == rp.ALL]
    groups: dict[tuple, list[tuple[int, float]]] = {}
    for d, r in zip(dirs, all_rows, strict=True):
        ratio = run_ratio(d / "heldout_rewards.npz")
        key = (r["algo"], r["env"], r["smooth"], int(r["updates"]), r.get("settings", ""))
        groups.setdefault(key, []).append((int(r["seed"]), ratio))
        print(f"{d}: {ratio:.3f}")
    print("\n| algo | env | smooth | updates | settings | runs | predicted / target at events, median [min, max] | per seed |")
    print("|---|---|---|---|---|---|---|---|")
    for (algo, env, smooth, updates, settings), runs in sorted(groups.items()):
        vals = np.array([r for _, r in runs])
        per_seed = ", ".join(f"{s}: {r:.2f}" for s, r in sorted(runs))
        print(f"| {algo} | {env} | {smooth} | {updates} | {settings} | {len(runs)} | {np.median(vals):.2f} "
              f"[{vals.min():.2f}, {vals.max():.2f}] | {per_seed} |")


if __name__ == "__main__":
    main(sys.argv[1:])
