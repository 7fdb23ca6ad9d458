"""Median predicted / target reward at the held-out event steps, per study run and over seeds.

    python benchmarks/investigations/event_ratio.py RUN_DIR_OR_SWEEP_DIR [...]

Reads each run's ``heldout_rewards.npz`` (written by ``benchmarks/reward_prediction.py``: per held-out
episode ``target_i``, ``predicted_i``, ``source_i``, arrays ``[T]``; target is the raw reward for
``smooth=none`` and the smoothed one otherwise) and prints, per run, the median over event steps
(``source > 0``) of predicted / target (also after each ``measure_at`` count, from the run's
``heldout_rewards_updates<n>.npz``), then per (algo, env, smooth, updates) the median and
[min, max] over runs; where a run's events come from several reward sources, also per source. This is how far below the rate's 0.5 threshold an unconverged head is; the
rate itself is in ``rates.csv``.
"""

from __future__ import annotations

import pathlib
import sys

import numpy as np


def run_ratio(npz_path: pathlib.Path, source: int | None = None) -> float:
    """Median over the run's event steps of predicted / target (NaN when it has no events);
    ``source``: only the events of that reward source (its 1-based id), else all."""
    data = np.load(npz_path)
    ratios = []
    for key in data.files:
        if not key.startswith("target_"):
            continue
        i = key.split("_", 1)[1]
        target, predicted, src = data[f"target_{i}"], data[f"predicted_{i}"], data[f"source_{i}"]
        event = ((src > 0) if source is None else (src == source)) & (np.abs(target) > 0)
        ratios.extend((predicted[event] / target[event]).tolist())
    return float(np.median(ratios)) if ratios else float("nan")


def run_sources(npz_path: pathlib.Path) -> list[int]:
    """The reward-source ids (1-based) that have events in the run's held-out episodes."""
    data = np.load(npz_path)
    return sorted({int(v) for k in data.files if k.startswith("source_") for v in data[k] if v > 0})


def _source_names(rp, env: str, sources: list[int]) -> dict[int, str]:
    """Source id -> the env's name for it (``envs.reward_sources``), or ``source_<id>``."""
    try:
        from dreamsmooth import envs

        names = envs.reward_sources(env)
    except Exception:  # env package missing here: ids only
        names = []
    return {s: names[s] if s < len(names) else f"source_{s}" for s in sources}  # names[0] is "none"


def _study_module():
    """``benchmarks/reward_prediction.py`` (its run discovery and settings grouping are reused)."""
    import importlib.util

    path = pathlib.Path(__file__).resolve().parents[1] / "reward_prediction.py"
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
        # the final predictions, and those after each ``measure_at`` count where the run has them
        files = [(int(r["updates"]), d / "heldout_rewards.npz")]
        files += sorted((int(f.stem.rsplit("updates", 1)[1]), f) for f in d.glob("heldout_rewards_updates*.npz"))
        for updates, npz in files:
            sources = run_sources(npz)
            names = _source_names(rp, r["env"], sources)
            for source in [None, *sources] if len(sources) > 1 else [None]:
                ratio = run_ratio(npz, source)
                name = "all" if source is None else names[source]
                key = (r["algo"], r["env"], r["smooth"], updates, r.get("settings", ""), name)
                groups.setdefault(key, []).append((int(r["seed"]), ratio))
                print(f"{npz} [{name}]: {ratio:.3f}")
    print("\n| algo | env | smooth | updates | settings | source | runs | predicted / target at events, median [min, max] | per seed |")
    print("|---|---|---|---|---|---|---|---|---|")
    for (algo, env, smooth, updates, settings, name), runs in sorted(groups.items()):
        vals = np.array([r for _, r in runs])
        per_seed = ", ".join(f"{s}: {r:.2f}" for s, r in sorted(runs))
        print(f"| {algo} | {env} | {smooth} | {updates} | {settings} | {name} | {len(runs)} | {np.median(vals):.2f} "
              f"[{vals.min():.2f}, {vals.max():.2f}] | {per_seed} |")


if __name__ == "__main__":
    main(sys.argv[1:])
