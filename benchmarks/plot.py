#!/usr/bin/env python
"""Draw the paper's figures from the runs under a directory (a sweep, or one run).

    python benchmarks/plot.py multirun/2026-01-01_12-00-00          # writes <dir>/plots/
    python benchmarks/plot.py runs/ --out figures/

A run is any directory holding ``config.yaml`` (written by ``benchmarks/run.py``) and
``metrics.csv`` (written by ``RunLogger``). Written, as PNG and PDF:

- ``learning_curves``: per env, the evaluation score (``eval/score`` when the backend logs the
  env's task metric, else the raw return ``eval/return``) against env steps, one line per
  configuration with its number of seeds n: the median over seeds with min-max shading where
  n > 1 (the paper's Fig. 8);
- ``reward_curves_<env>``: raw, smoothed (the training target) and predicted reward over one
  evaluation episode (the latest saved one, lowest seed), sparse events marked on the curve, or as
  ticks along the x-axis where they are dense; events the model missed (predicted <= 0.5 x
  target, the rule of ``dreamsmooth.backends.common.diagnostics``) shaded red and counted in the
  legend (the paper's Figs. 2 and 6: Fig. 2 is a baseline run, Fig. 6 a smoothed one);
- ``subtask_curves_<env>``: where the runs log the env's per-subtask metrics (``eval/<subtask>``:
  goals, tasks, achievements; success rate in %), one panel per subtask, lines as in the learning
  curves;
- ``reward_prediction_rates``: per env and sparse reward source, the fraction of events the
  model predicts (predicted > 0.5 x target, see ``dreamsmooth.backends.common.diagnostics``)
  at the latest saved evaluation, median over seeds with min-max bars (Fig. 6);

and ``final_scores.md``: the final score per env and method, median and range over seeds.
Methods are named as in the paper: the baseline by the algorithm (DreamerV3, TD-MPC, ...),
smoothed DreamerV3 as DreamSmooth-<Kernel>, other algorithms as "<algo> + DreamSmooth-<Kernel>";
a smoothing parameter that differs from ``conf/smooth/<kernel>.yaml`` is added, e.g.
"DreamSmooth-Gaussian (sigma=5)". An algo config may set ``label`` / ``smoothed_label``
(a format string with ``{label}`` and ``{kernel}``) to name itself. Runs that share a name but
differ in any other config key (except the seed and :data:`NOT_SETTINGS`) are separate lines,
the keys added to the name: "DreamerV3 [algo.preset=paper]"; an algo key that differs from
``conf/algo/<name>.yaml`` is always named, whatever runs are plotted beside it ("MBPO
[algo.model_nll_beta=0.5]"). An empty or missing directory is
one line on stderr (exit status 1).
"""

from __future__ import annotations

import argparse
import functools
import math
import pathlib
import re
import sys
from dataclasses import dataclass

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from omegaconf import DictConfig, OmegaConf  # noqa: E402

HERE = pathlib.Path(__file__).resolve().parent
SMOOTH_CONF = HERE / "conf" / "smooth"
ALGO_CONF = HERE / "conf" / "algo"

ALGO_LABELS = {
    # name: (baseline label, smoothed label)
    "dreamer": ("DreamerV3", "DreamSmooth-{kernel}"),
    "tdmpc": ("TD-MPC", "{label} + DreamSmooth-{kernel}"),
    "tdmpc2": ("TD-MPC2", "{label} + DreamSmooth-{kernel}"),
    "mbpo": ("MBPO", "{label} + DreamSmooth-{kernel}"),
}
KERNEL_LABELS = {
    "gaussian": "Gaussian",
    "uniform": "Uniform",
    "uniform_past": "Uniform-Past",
    "uniform_future": "Uniform-Future",
    "ema": "EMA",
    "custom": "Custom",
}
from dreamsmooth.backends.common.metrics import ENV_STEPS, EVAL_RETURN as RETURN, EVAL_SCORE as SCORE  # noqa: E402
from dreamsmooth.backends.common.metrics import rate_key  # noqa: E402

RATE_ALL = rate_key("all")


# ---------------------------------------------------------------------------- loading

@dataclass
class Run:
    path: pathlib.Path
    cfg: DictConfig
    metrics: pd.DataFrame

    @property
    def env(self) -> str:
        return str(self.cfg.env.name)

    @property
    def seed(self) -> int:
        return int(self.cfg.seed)

    @property
    def kernel(self) -> str:
        return str(self.cfg.smooth.kernel)

    def curve_files(self) -> dict[int, list[pathlib.Path]]:
        """Saved reward curves by eval step."""
        out: dict[int, list[pathlib.Path]] = {}
        for f in sorted((self.path / "curves").glob("step*_ep*.npz")):
            m = re.fullmatch(r"step(\d+)_ep(\d+)\.npz", f.name)
            if m:
                out.setdefault(int(m.group(1)), []).append(f)
        return out


def find_runs(root: str | pathlib.Path) -> list[Run]:
    """Every run directory under ``root`` (``root`` itself included), except the earlier runs that
    ``resume=restart`` moved into a run's ``archive/`` folder. A run whose ``metrics.csv`` is
    damaged (:func:`dreamsmooth.backends.common.run_logger.read_metrics`: also a last row cut before
    its end of line) is skipped with one line on stderr naming the file."""
    from dreamsmooth.backends.common.run_logger import read_metrics

    root = pathlib.Path(root)
    runs = []
    for cfg_path in sorted(root.rglob("config.yaml")):
        run_dir = cfg_path.parent
        if run_dir.name == ".hydra" or not (run_dir / "metrics.csv").exists():
            continue
        if "archive" in run_dir.relative_to(root).parts:
            continue
        cfg = OmegaConf.load(cfg_path)
        if not all(k in cfg for k in ("algo", "env", "smooth", "seed")):
            continue
        found = read_metrics(run_dir / "metrics.csv")
        if found.problem is not None:
            print(f"plot: skipping the run in {run_dir}: {found.problem}", file=sys.stderr)
            continue
        metrics = pd.read_csv(run_dir / "metrics.csv")
        runs.append(Run(run_dir, cfg, metrics))
    return runs


# ---------------------------------------------------------------------------- names

def _smooth_defaults(kernel: str) -> dict:
    path = SMOOTH_CONF / f"{kernel}.yaml"
    return dict(OmegaConf.to_container(OmegaConf.load(path))) if path.exists() else {}


#: algo keys that name a method rather than set it
_ALGO_NAMING = ("name", "label", "smoothed_label")


@functools.lru_cache(maxsize=None)
def _algo_defaults(name: str) -> dict[str, str]:
    path = ALGO_CONF / f"{name}.yaml"
    return _flat_config(OmegaConf.create({"algo": OmegaConf.load(path)})) if path.exists() else {}


def algo_settings(cfg: DictConfig) -> dict[str, str]:
    """``{"algo.model_nll_beta": "0.5", ...}``: the run's algo keys whose values differ from
    ``conf/algo/<name>.yaml`` (keys that file lacks are left to :func:`differing_settings`)."""
    defaults = _algo_defaults(str(cfg.algo.name))
    run = _flat_config(OmegaConf.create({"algo": cfg.algo}))
    return {k: v for k, v in sorted(run.items())
            if k in defaults and k.split(".")[1] not in _ALGO_NAMING and v != defaults[k]}


def method_label(cfg: DictConfig) -> str:
    """The paper's name for a run's method, e.g. ``DreamerV3``, ``DreamSmooth-Gaussian``."""
    name = str(cfg.algo.name)
    base, smoothed = ALGO_LABELS.get(name, (name, "{label} + DreamSmooth-{kernel}"))
    label = str(cfg.algo.get("label", base))
    kernel = str(cfg.smooth.kernel)
    if kernel == "none":
        return label
    text = str(cfg.algo.get("smoothed_label", smoothed)).format(label=label, kernel=KERNEL_LABELS.get(kernel, kernel))
    defaults = _smooth_defaults(kernel)
    if "auto" in defaults.values():  # e.g. ema's alpha: the paper's value for the run's env
        try:
            from dreamsmooth import envs

            paper = envs.paper_smoothing(str(cfg.env.name), kernel)
        except Exception:  # envs not importable or env unknown here: no paper value to compare to
            paper = {}
        defaults = {k: paper.get(k, v) if v == "auto" else v for k, v in defaults.items()}
    changed = [f"{k}={v}" for k, v in OmegaConf.to_container(cfg.smooth).items()
               if k != "kernel" and k in defaults and defaults[k] != v]
    return f"{text} ({', '.join(changed)})" if changed else text


#: Config keys that do not change what a run computes (conf/config.yaml's override_dirname
#: exclusions, the seed and what the harness fills in), so runs differing in them are seeds of
#: one line; ``steps`` is a budget, not a setting (a longer run of the same config is the same line).
NOT_SETTINGS = ("seed", "steps", "device", "logger", "threads", "progress", "plot", "resume", "eval_episodes",
                "checkpoint_every", "checkpoint_minutes", "log_every", "eval_every")


def _flat_config(cfg: DictConfig) -> dict[str, str]:
    """``{"algo.preset": "tiny", ...}`` of every leaf, values as text, without :data:`NOT_SETTINGS`."""
    out: dict[str, str] = {}

    def walk(node, prefix):
        if isinstance(node, dict):
            if not node:
                out[prefix[:-1]] = "{}"
            for k, v in node.items():
                walk(v, f"{prefix}{k}.")
        else:
            out[prefix[:-1]] = repr(node) if isinstance(node, (list, tuple)) else str(node)

    walk(OmegaConf.to_container(cfg, resolve=False), "")
    return {k: v for k, v in out.items() if k.split(".")[0] not in NOT_SETTINGS}


def differing_settings(flats: list[dict[str, str]]) -> list[str]:
    """For flat configs (:func:`_flat_config`) of runs that belong together, each one's
    ``"key=value, ..."`` of the keys whose values are not the same in all of them (``<unset>``
    where a run lacks the key); ``""`` where none differ."""
    keys = sorted({k for f in flats for k in f})
    varying = [k for k in keys if len({f.get(k, "<unset>") for f in flats}) > 1]
    return [", ".join(f"{k}={f.get(k, '<unset>')}" for k in varying) for f in flats]


def _methods(runs: list[Run]) -> dict[str, list[Run]]:
    """Lines of a figure: label -> runs that differ only in the seed (and :data:`NOT_SETTINGS`).

    Runs are grouped by the paper's method name (:func:`method_label`) and then by every other
    config key whose value differs among the runs of that name; those keys are added to the label
    (``DreamerV3 [algo.preset=paper]``), so that two configurations are never pooled as seeds.
    """
    # varying keys are found per (method, env): each figure panel is one env, and the labels of a
    # panel's runs must be the same whether the panel's runs or a whole multi-env sweep is grouped
    by_label: dict[tuple[str, str], list[Run]] = {}
    for r in runs:
        by_label.setdefault((method_label(r.cfg), str(OmegaConf.select(r.cfg, "env.name"))), []).append(r)
    out: dict[str, list[Run]] = {}
    for (label, _env), group in by_label.items():
        # algo settings off their conf defaults are named whatever else is plotted beside them
        named = [algo_settings(r.cfg) for r in group]
        named_keys = {k for n in named for k in n}
        flats = [{k: v for k, v in _flat_config(r.cfg).items() if k not in named_keys} for r in group]
        for r, n, extra in zip(group, named, differing_settings(flats)):
            parts = ", ".join([*(f"{k}={v}" for k, v in n.items()), *([extra] if extra else [])])
            out.setdefault(f"{label} [{parts}]" if parts else label, []).append(r)
    # per algorithm: the baseline first, then its smoothed variants
    return dict(sorted(out.items(), key=lambda kv: (str(kv[1][0].cfg.algo.name), kv[1][0].kernel != "none", kv[0])))


def _seed_count(runs: list[Run]) -> int:
    return len({r.seed for r in runs})


def _colors(runs: list[Run]) -> dict[str, str]:
    """One colour per method, the same in every figure."""
    return {m: f"C{i % 10}" for i, m in enumerate(_methods(runs))}


def source_names(env: str, n: int) -> list[str]:
    try:
        from dreamsmooth import envs

        names = list(envs.reward_sources(env))
    except Exception:  # envs not importable here or env unknown: fall back to ids
        names = []
    return [names[i] if i < len(names) else f"source {i}" for i in range(n)]


def score_key(runs: list[Run]) -> str:
    return SCORE if all(SCORE in r.metrics and r.metrics[SCORE].notna().any() for r in runs) else RETURN


def _by_env(runs: list[Run]) -> dict[str, list[Run]]:
    out: dict[str, list[Run]] = {}
    for r in runs:
        out.setdefault(r.env, []).append(r)
    return dict(sorted(out.items()))


def _save(fig, out_dir: pathlib.Path, stem: str) -> list[pathlib.Path]:
    paths = [out_dir / f"{stem}.png", out_dir / f"{stem}.pdf"]
    for p in paths:
        fig.savefig(p, dpi=150, bbox_inches="tight")
    plt.close(fig)
    return paths


def _grid(n: int, size=(4.5, 3.4)):
    cols = min(n, 3)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(size[0] * cols, size[1] * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, list(axes.flat[:n])


# ---------------------------------------------------------------------------- figures

def x_key(runs: list[Run]) -> str:
    """Environment frames (``env_steps``: agent steps x action repeat, the paper's x-axis) where
    every run logs them, else agent steps (``step``)."""
    return ENV_STEPS if all(ENV_STEPS in r.metrics for r in runs) else "step"


def seed_curves(runs: list[Run], key: str) -> pd.DataFrame:
    """x x seeds table of ``key`` (NaN where a seed has no value at an x; x from :func:`x_key`)."""
    cols, x = {}, x_key(runs)
    for r in runs:
        if key in r.metrics:
            s = r.metrics[[x, key]].dropna().groupby(x)[key].last()
            cols[f"{r.seed}:{r.path}"] = s
    return pd.DataFrame(cols).sort_index()


def score_label(env: str) -> str:
    """The y-axis name of ``eval/score`` on ``env`` (its task metric: "tasks completed" for
    RoboDesk, "goals completed" for Hand, "Crafter score (%)"), "task score" where unknown."""
    try:
        from dreamsmooth import envs

        label = envs.task_metrics(env).score_label
    except Exception:  # envs not importable here or env unknown
        return "task score"
    return "task score" if label == "return" else label


def _is_task_score(runs: list[Run]) -> bool:
    """Whether ``eval/score`` is a task metric (it equals the return for envs without one)."""
    for r in runs:
        if SCORE in r.metrics and RETURN in r.metrics:
            both = r.metrics[[SCORE, RETURN]].dropna()
            if len(both) and not np.allclose(both[SCORE], both[RETURN]):
                return True
    return False


def plot_learning_curves(runs: list[Run], out_dir: pathlib.Path) -> list[pathlib.Path]:
    envs = _by_env(runs)
    colors = _colors(runs)
    fig, axes = _grid(len(envs))
    counts: list[int] = []
    for ax, (env, env_runs) in zip(axes, envs.items()):
        key = score_key(env_runs)
        for method, mruns in _methods(env_runs).items():
            table = seed_curves(mruns, key)
            if table.empty:
                continue
            steps = table.index.to_numpy()
            med = table.median(axis=1, skipna=True).to_numpy()
            n = table.shape[1]
            counts.append(n)
            ax.plot(steps, med, color=colors[method], label=f"{method} (n={n})",
                    marker="." if len(steps) < 20 else None)
            if n > 1:
                ax.fill_between(steps, table.min(axis=1).to_numpy(), table.max(axis=1).to_numpy(),
                                color=colors[method], alpha=0.2, linewidth=0)
        ax.set_title(env)
        ax.set_xlabel("environment frames" if x_key(env_runs) == ENV_STEPS else "agent steps")
        ax.set_ylabel(score_label(env) if key == SCORE and _is_task_score(env_runs) else "episode return (raw reward)")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize="small")
    fig.suptitle(learning_curves_title(counts))
    fig.tight_layout()
    return _save(fig, out_dir, "learning_curves")


def subtask_names(env: str, runs: list[Run]) -> list[str]:
    """The env's subtasks (:func:`dreamsmooth.envs.task_metrics`) whose ``eval/<subtask>`` column
    some run logged, in the env's order."""
    try:
        from dreamsmooth import envs

        names = list(envs.task_metrics(env).subtasks)
    except Exception:  # envs not importable here or env unknown: no subtasks
        return []
    from dreamsmooth.backends.common.metrics import subtask_key

    return [n for n in names if any(subtask_key(n) in r.metrics and r.metrics[subtask_key(n)].notna().any()
                                    for r in runs)]


def plot_subtask_curves(runs: list[Run], out_dir: pathlib.Path) -> list[pathlib.Path]:
    """Per env with per-subtask metrics: one panel per subtask (success rate in % over the
    evaluation's episodes against env frames), a line per method: median over seeds, min-max
    shaded where n > 1 (the paper's per-subtask appendix figures)."""
    from dreamsmooth.backends.common.metrics import subtask_key

    colors, paths = _colors(runs), []
    for env, env_runs in _by_env(runs).items():
        names = subtask_names(env, env_runs)
        if not names:
            continue
        fig, axes = _grid(len(names), size=(3.8, 2.8))
        counts: list[int] = []
        for ax, name in zip(axes, names):
            for method, mruns in _methods(env_runs).items():
                table = seed_curves(mruns, subtask_key(name))
                if table.empty:
                    continue
                steps, n = table.index.to_numpy(), table.shape[1]
                counts.append(n)
                ax.plot(steps, table.median(axis=1).to_numpy(), color=colors[method], label=f"{method} (n={n})",
                        marker="." if len(steps) < 20 else None)
                if n > 1:
                    ax.fill_between(steps, table.min(axis=1).to_numpy(), table.max(axis=1).to_numpy(),
                                    color=colors[method], alpha=0.2, linewidth=0)
            ax.set_title(name, fontsize="medium")
            ax.set_ylim(-3, 103)
            ax.set_xlabel("environment frames" if x_key(env_runs) == ENV_STEPS else "agent steps", fontsize="small")
            ax.set_ylabel("success rate (%)", fontsize="small")
            ax.grid(alpha=0.3)
        handles, labels = axes[0].get_legend_handles_labels()
        if handles:
            fig.legend(handles, labels, fontsize="small", loc="upper right", bbox_to_anchor=(1.0, 0.93))
        fig.suptitle(f"{env}: per-subtask success, " + learning_curves_title(counts).split(" (", 1)[1].rstrip(")"))
        fig.tight_layout(rect=(0, 0, 0.85 if handles else 1, 0.95))
        paths += _save(fig, out_dir, f"subtask_curves_{env}")
    return paths


def learning_curves_title(seed_counts: list[int]) -> str:
    """The title of the learning curves for lines of ``seed_counts`` seeds each: it promises
    min-max shading only where a line has more than one seed."""
    if not seed_counts or max(seed_counts) <= 1:
        return "Learning curves (one seed per line, n=1: no spread shown)"
    if min(seed_counts) <= 1:
        return "Learning curves (median over seeds, min-max shaded where n > 1)"
    return "Learning curves (median over seeds, min-max shaded)"


def plot_reward_curves(runs: list[Run], out_dir: pathlib.Path) -> list[pathlib.Path]:
    from dreamsmooth.backends.common.diagnostics import load_reward_curves

    paths = []
    for env, env_runs in _by_env(runs).items():
        panels = []
        for method, mruns in _methods(env_runs).items():
            for r in sorted(mruns, key=lambda r: r.seed):
                files = r.curve_files()
                if files:
                    step = max(files)
                    panels.append((method, r, step, load_reward_curves(files[step][0])))
                    break
        if not panels:
            continue
        fig, axes = plt.subplots(len(panels), 1, figsize=(10, 2.6 * len(panels)), squeeze=False)
        n_src = 1 + max(int(c["source"].max(initial=0)) for *_, c in panels)
        names = source_names(env, n_src)
        colors = plt.cm.tab10(np.arange(10))
        for ax, (method, r, step, c) in zip(axes[:, 0], panels):
            t = np.arange(len(c["raw"]))
            ax.plot(t, c["raw"], color="0.55", lw=1.0, label="raw reward")
            if r.kernel != "none":
                ax.plot(t, c["smoothed"], color="C0", lw=1.4, label="smoothed reward (target)")
            ax.plot(t, c["predicted"], color="C1", lw=1.2, ls="--", label="predicted reward")
            dense = events_are_dense(c["source"])
            hit = events_predicted(c["smoothed"] if r.kernel != "none" else c["raw"], c["predicted"])
            for sid in range(1, n_src):
                ev = np.flatnonzero(c["source"] == sid)
                if not ev.size:
                    continue
                color = colors[(sid + 2) % 10]
                if dense:  # a rug of ticks along the bottom: markers on the curves would hide them
                    ax.plot(ev, np.full(ev.shape, 0.015), ls="none", marker="|", ms=6, mew=0.8, color=color,
                            transform=ax.get_xaxis_transform(), zorder=1.5,
                            label=f"event: {names[sid]} ({ev.size}, ticks)")
                else:
                    ax.scatter(ev, c["raw"][ev], marker="v", s=28, color=color, zorder=3,
                               label=f"sparse event: {names[sid]}")
            _shade_missed(ax, np.flatnonzero((c["source"] > 0) & ~hit), int(np.count_nonzero(c["source"] > 0)),
                          len(c["raw"]), dense)
            ax.set_title(f"{method}, seed {r.seed}, evaluation at {step} env steps", fontsize="medium")
            ax.set_ylabel("reward")
            ax.grid(alpha=0.3)
            ax.legend(fontsize="x-small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
        axes[-1, 0].set_xlabel("episode step")
        fig.suptitle(f"{env}: raw, smoothed and predicted reward over one evaluation episode")
        fig.tight_layout()
        paths += _save(fig, out_dir, f"reward_curves_{env}")
    return paths


def events_predicted(target, predicted) -> np.ndarray:
    """bool ``[T]``: whether the model predicted the reward at each step, by the rule of
    :func:`dreamsmooth.backends.common.diagnostics.reward_prediction_rates` (at least half the
    target's magnitude in its direction; a target of 0 is never predicted). ``target``: the
    reward the model was trained on (smoothed, or raw for the baseline)."""
    target, predicted = np.asarray(target, np.float64), np.asarray(predicted, np.float64)
    return predicted * np.sign(target) > 0.5 * np.abs(target)


def _shade_missed(ax, missed: np.ndarray, events: int, length: int, dense: bool) -> None:
    """Shade the steps of missed events red (at least 1/150 of the episode wide, so that a single
    step stays visible), labelled "missed: k of n events"."""
    if not events:
        return
    half = max(0.5, length / 300)
    label = f"missed: {missed.size} of {events} events"
    if dense:  # one red tick per missed event above the event ticks
        ax.plot(missed, np.full(missed.shape, 0.05), ls="none", marker="|", ms=6, mew=0.8, color="red",
                transform=ax.get_xaxis_transform(), zorder=1.5, label=label)
        return
    for i, t in enumerate(missed):
        ax.axvspan(t - half, t + half, color="red", alpha=0.18, lw=0, zorder=0, label=label if i == 0 else None)
    if not missed.size:  # say so in the legend: every event predicted
        ax.plot([], [], ls="none", label=label)


#: Episodes with more events than this share of steps (or more than DENSE_EVENTS events) draw them as
#: ticks along the x-axis instead of markers on the curves.
DENSE_EVENT_SHARE = 0.05
DENSE_EVENTS = 30


def events_are_dense(source: np.ndarray) -> bool:
    """Whether an episode's events (``source > 0``, ``[T]``) are too many to mark on the curves."""
    n = int(np.count_nonzero(np.asarray(source) > 0))
    return n > DENSE_EVENTS or n > DENSE_EVENT_SHARE * max(len(source), 1)


def prediction_rates(run: Run) -> dict[int, tuple[float, int]]:
    """source id -> (rate, events) over all episodes of the run's latest saved evaluation."""
    from dreamsmooth.backends.common.diagnostics import load_reward_curves, reward_prediction_rates

    files = run.curve_files()
    if not files:
        return {}
    curves = [load_reward_curves(f) for f in files[max(files)]]
    cat = {k: np.concatenate([c[k] for c in curves]) for k in ("smoothed", "predicted", "source")}
    rates = reward_prediction_rates(cat["smoothed"], cat["predicted"], cat["source"])
    return {int(k.split("/")[1]): (v, int(rates[f"events/{k.split('/')[1]}"]))
            for k, v in rates.items() if re.fullmatch(r"rate/\d+", k)}


def plot_prediction_rates(runs: list[Run], out_dir: pathlib.Path) -> list[pathlib.Path]:
    envs = _by_env(runs)
    data = {}
    for env, env_runs in envs.items():
        per_method = {}
        for method, mruns in _methods(env_runs).items():
            per_seed = [prediction_rates(r) for r in mruns]
            per_seed = [p for p in per_seed if p]
            if per_seed:
                per_method[method] = per_seed
        if per_method:
            data[env] = per_method
    if not data:
        return []
    fig = prediction_rates_figure(data, _colors(runs))
    return _save(fig, out_dir, "reward_prediction_rates")


def prediction_rates_figure(data: dict[str, dict[str, list[dict[int, tuple[float, int]]]]], colors: dict[str, str]):
    """Bars of ``data`` (env -> method -> per-seed :func:`prediction_rates`): median over seeds,
    min-max error bars, the value above each bar; the legend (with n seeds per method) sits
    outside the axes, so that it never covers a bar or its value."""
    fig, axes = _grid(len(data), size=(5.5, 3.6))
    for ax, (env, per_method) in zip(axes, data.items()):
        sources = sorted({s for seeds in per_method.values() for p in seeds for s in p})
        names = source_names(env, max(sources) + 1)
        width = 0.8 / len(per_method)
        x = np.arange(len(sources))
        for i, (method, seeds) in enumerate(per_method.items()):
            vals = np.array([[p.get(s, (np.nan, 0))[0] for s in sources] for p in seeds])
            med = np.nanmedian(vals, axis=0) if np.isfinite(vals).any() else np.full(len(sources), np.nan)
            lo, hi = np.nanmin(vals, axis=0), np.nanmax(vals, axis=0)
            bars = ax.bar(x + (i - (len(per_method) - 1) / 2) * width, med, width, label=f"{method} (n={len(seeds)})",
                          color=colors[method], yerr=np.vstack([med - lo, hi - med]) if len(seeds) > 1 else None,
                          capsize=2)
            ax.bar_label(bars, labels=[f"{v:.2f}" for v in med], fontsize="xx-small", padding=1)
        ax.set_xticks(x, [names[s] for s in sources], rotation=30, ha="right", fontsize="small")
        ax.set_ylim(0, 1.1)
        ax.set_ylabel("reward prediction rate")
        ax.set_title(env)
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize="x-small", loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    n_max = max(len(seeds) for per_method in data.values() for seeds in per_method.values())
    spread = ", median over seeds, min-max bars" if n_max > 1 else ""
    fig.suptitle(f"Sparse rewards predicted (predicted > 0.5 x target), latest evaluation{spread}")
    fig.tight_layout()
    return fig


def _last(run: Run, key: str) -> float | None:
    """The last logged value of ``key`` in ``run`` (None if it never was)."""
    if key not in run.metrics:
        return None
    values = run.metrics[key].dropna()
    return float(values.iloc[-1]) if len(values) else None


def final_scores_table(runs: list[Run]) -> str:
    """Markdown table: final score per env and method, median and [min, max] over seeds, and the
    sparse-reward prediction rate (``eval/rate/all``: events predicted at their step above half the
    training target) of each run's last evaluation, median [min, max] over seeds ("n/a" where the
    runs log none: dense envs, or no event in the evaluation episodes)."""
    lines = ["| env | method | final score (median) | range over seeds | seeds | agent steps "
             "| sparse-reward prediction rate at the last eval: median [min, max] |",
             "|---|---|---|---|---|---|---|"]
    for env, env_runs in _by_env(runs).items():
        key = score_key(env_runs)
        for method, mruns in _methods(env_runs).items():
            finals, steps = [], []
            for r in mruns:
                s = r.metrics[["step", key]].dropna() if key in r.metrics else pd.DataFrame()
                if len(s):
                    finals.append(float(s[key].iloc[-1]))
                    steps.append(int(s["step"].iloc[-1]))
            rates = [v for v in (_last(r, RATE_ALL) for r in mruns) if v is not None]
            rate = f"{np.median(rates):.2f} [{min(rates):.2f}, {max(rates):.2f}]" if rates else "n/a"
            if not finals:
                lines.append(f"| {env} | {method} | n/a | | {len(mruns)} | | {rate} |")
                continue
            what = "score" if key == SCORE and _is_task_score(mruns) else "return"
            lines.append(f"| {env} | {method} | {np.median(finals):.4g} ({what}) | "
                         f"[{min(finals):.4g}, {max(finals):.4g}] | {len(finals)} | "
                         f"{min(steps)}" + (f"-{max(steps)}" if max(steps) != min(steps) else "") + f" | {rate} |")
    return "\n".join(lines) + "\n"


def make_all(root: str | pathlib.Path, out_dir: str | pathlib.Path | None = None) -> list[pathlib.Path]:
    """Every figure and the table for the runs under ``root``; returns the files written."""
    root = pathlib.Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"no runs: {root} is not a directory")
    runs = find_runs(root)
    if not runs:
        raise FileNotFoundError(f"no runs (a directory with config.yaml and metrics.csv, as benchmarks/run.py "
                                f"writes) under {root}")
    out = pathlib.Path(out_dir) if out_dir is not None else root / "plots"
    out.mkdir(parents=True, exist_ok=True)
    files = (plot_learning_curves(runs, out) + plot_subtask_curves(runs, out) + plot_reward_curves(runs, out)
             + plot_prediction_rates(runs, out))
    table = out / "final_scores.md"
    table.write_text(final_scores_table(runs))
    return files + [table]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("root", help="a sweep directory (or any directory containing runs)")
    parser.add_argument("--out", help="output directory (default: <root>/plots)")
    args = parser.parse_args(argv)
    try:
        files = make_all(args.root, args.out)
    except FileNotFoundError as e:
        print(f"plot.py: {e}", file=sys.stderr)
        return 1
    print((pathlib.Path(files[-1])).read_text())
    print("\n".join(str(f) for f in files))
    return 0


if __name__ == "__main__":
    sys.exit(main())
