#!/usr/bin/env python
"""Draw the paper's figures from the runs under a directory (a sweep, or one run).

    python benchmarks/plot.py multirun/2026-01-01_12-00-00          # writes <dir>/plots/
    python benchmarks/plot.py runs/ --out figures/ --aggregate iqm

A run is any directory holding ``config.yaml`` (written by ``benchmarks/run.py``) and
``metrics.csv`` (written by ``RunLogger``). Every other folder with a ``config.yaml`` is named on
stderr with the reason it is skipped (no ``metrics.csv`` yet, a reward-prediction study run such as
the main job's, an archived earlier run, a damaged ``metrics.csv``, not a run.py config). Written,
as PNG and PDF, x-axes in environment frames (``env_steps``) wherever the runs log them:

- ``learning_curves``: per env (the paper's Figs. 8, 9, 17, 18), the paper's metric against env
  frames, one line per configuration with its number of seeds n: the median over seeds with
  min-max shading where n > 1. The metric is the env's task score (``eval/score``: tasks or goals
  completed), Crafter's score over the training episodes (``train/score``, as the paper) where the
  runs log it, else the raw return (``eval/return``; DMC, Atari);
- ``aggregate_<family>`` (``dmc``, ``atari``) where the runs cover at least two tasks of the family
  (the paper's Figs. 8e/f): the return / 1000 (DMC) or the human-normalised score (Atari, the
  random and human scores of :data:`plot_aggregate.ATARI_RANDOM_HUMAN`) against env frames, a line
  per method: mean over tasks of each task's mean over seeds, +- the std over tasks
  (``--aggregate mean``, default), or the interquartile mean of all runs x tasks with a 95 %
  stratified-bootstrap interval (``--aggregate iqm``, rliable's definitions); the numbers in
  ``aggregate_<family>.csv``. ``learning_curves`` are the per-task figure beside it;
- ``reward_curves_<env>``: raw, smoothed (the training target) and predicted reward over one
  evaluation episode (the latest saved one, lowest seed), sparse events marked on the curve, or as
  ticks along the x-axis where they are dense; events the model missed (predicted <= 0.5 x
  target, the rule of ``dreamsmooth.backends.common.diagnostics``) shaded red and counted in the
  legend (the paper's Figs. 2 and 6: Fig. 2 is a baseline run, Fig. 6 a smoothed one);
- ``reward_episodes_<env>``: ground-truth and predicted reward over the first 5 episodes of the
  latest saved evaluation, a column per method (lowest seed), events the model missed and false
  positives marked (the paper's Figs. 20-21);
- ``subtask_curves_<env>``: where the runs log the env's per-subtask metrics (``eval/<subtask>``:
  goals, tasks, achievements; success rate in %), one panel per subtask, lines as in the learning
  curves (the paper's Fig. 3 for RoboDesk; the same figure for Hand's goals);
- ``reward_prediction_rates``: per env and sparse reward source, the fraction of events the
  model predicts (predicted > 0.5 x target, see ``dreamsmooth.backends.common.diagnostics``)
  at the latest saved evaluation, median over seeds with min-max bars (Fig. 7);

and ``final_scores.md``: the final score per env and method, median and range over seeds.
A panel without a finished evaluation says so. Runs of an experiment config
(``conf/experiment/*.yaml``) carry its ``figure`` block: every figure drawn from them names the
paper's figure and, in a footnote, the "settings not from the paper" it lists (and a ``-cpu``
variant's size).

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
import textwrap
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
if str(HERE) not in sys.path:  # plot_aggregate beside this file, also when run.py loads it by path
    sys.path.insert(0, str(HERE))
import plot_aggregate  # noqa: E402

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
from dreamsmooth.backends.common import metrics as _metrics  # noqa: E402
from dreamsmooth.backends.common.metrics import ENV_STEPS, EVAL_RETURN as RETURN, EVAL_SCORE as SCORE  # noqa: E402
from dreamsmooth.backends.common.metrics import rate_key  # noqa: E402

RATE_ALL = rate_key("all")
#: Crafter's score over all training episodes so far (the paper's Crafter y-axis)
TRAIN_SCORE = getattr(_metrics, "TRAIN_SCORE", "train/score")
#: what an empty panel says
NO_EVALUATION = "no finished evaluation yet"
#: episodes of the reward-episodes figure (the paper's Figs. 20-21 show 5)
EPISODES_SHOWN = 5
AGGREGATES = ("mean", "iqm")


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

    @property
    def figure(self) -> dict:
        """The run's ``figure`` block (its experiment config's paper figure and settings not from
        the paper; ``{}`` for a run outside the experiment configs)."""
        block = self.cfg.get("figure")
        return OmegaConf.to_container(block) if isinstance(block, DictConfig) else {}

    def curve_files(self) -> dict[int, list[pathlib.Path]]:
        """Saved reward curves by eval step, each step's files in episode order."""
        out: dict[int, list[tuple[int, pathlib.Path]]] = {}
        for f in (self.path / "curves").glob("step*_ep*.npz"):
            m = re.fullmatch(r"step(\d+)_ep(\d+)\.npz", f.name)
            if m:
                out.setdefault(int(m.group(1)), []).append((int(m.group(2)), f))
        return {step: [f for _, f in sorted(files)] for step, files in sorted(out.items())}


#: the keys a run.py config has
RUN_CONFIG_KEYS = ("algo", "env", "smooth", "seed")


def find_runs(root: str | pathlib.Path, skipped: list[tuple[pathlib.Path, str]] | None = None) -> list[Run]:
    """Every run directory under ``root`` (``root`` itself included). Every other directory with a
    ``config.yaml`` (Hydra's ``.hydra/`` aside) is skipped with one line on stderr naming it and
    why, and appended to ``skipped`` as ``(dir, reason)``: an earlier run that ``resume=restart``
    moved into a run's ``archive/``, a reward-prediction study run (``rates.csv``: the main job's
    runs, drawn by ``benchmarks/reward_prediction.py``), a run without ``metrics.csv`` yet, a
    config that is not run.py's, a damaged ``metrics.csv``
    (:func:`dreamsmooth.backends.common.run_logger.read_metrics`: also a last row cut before its end
    of line)."""
    from dreamsmooth.backends.common.run_logger import read_metrics

    root = pathlib.Path(root)
    runs = []
    skipped = [] if skipped is None else skipped

    def skip(run_dir: pathlib.Path, why: str) -> None:
        skipped.append((run_dir, why))
        print(f"plot: skipped {run_dir}: {why}", file=sys.stderr)

    for cfg_path in sorted(root.rglob("config.yaml")):
        run_dir = cfg_path.parent
        if run_dir.name == ".hydra":
            continue
        if "archive" in run_dir.relative_to(root).parts:
            skip(run_dir, "an earlier run that resume=restart moved into archive/")
            continue
        if not (run_dir / "metrics.csv").exists():
            if (run_dir / "rates.csv").exists():
                skip(run_dir, "a reward-prediction study run (rates.csv, no metrics.csv): benchmarks/"
                              "reward_prediction.py draws its figures (for the main job: benchmarks/main_job.py "
                              "--report-only --out <its folder>)")
            else:
                skip(run_dir, "no metrics.csv yet (the run has not logged a row)")
            continue
        try:
            cfg = OmegaConf.load(cfg_path)
        except Exception as e:  # noqa: BLE001 - a damaged yaml is named, not fatal
            skip(run_dir, f"config.yaml cannot be read ({type(e).__name__}: {e})")
            continue
        missing = [k for k in RUN_CONFIG_KEYS if not isinstance(cfg, DictConfig) or k not in cfg]
        if missing:
            skip(run_dir, f"config.yaml lacks {', '.join(missing)}: not a benchmarks/run.py run")
            continue
        found = read_metrics(run_dir / "metrics.csv")
        if found.problem is not None:
            skip(run_dir, str(found.problem))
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
#: exclusions, the seed and what the harness fills in; ``figure``, what the figures say), so runs
#: differing in them are seeds of one line; ``steps`` is a budget, not a setting (a longer run of the same config is the same line).
NOT_SETTINGS = ("seed", "steps", "device", "logger", "threads", "progress", "plot", "resume", "eval_episodes",
                "checkpoint_every", "checkpoint_minutes", "log_every", "eval_every", "figure")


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


def _memo(run: Run, fn):
    """``fn(run.cfg)``, computed once per run (a figure groups the same runs many times)."""
    cache = run.__dict__.setdefault("_memo", {})
    if fn.__name__ not in cache:
        cache[fn.__name__] = fn(run.cfg)
    return cache[fn.__name__]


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
        by_label.setdefault((_memo(r, method_label), str(OmegaConf.select(r.cfg, "env.name"))), []).append(r)
    out: dict[str, list[Run]] = {}
    for (label, _env), group in by_label.items():
        # algo settings off their conf defaults are named whatever else is plotted beside them
        named = [_memo(r, algo_settings) for r in group]
        named_keys = {k for n in named for k in n}
        flats = [{k: v for k, v in _memo(r, _flat_config).items() if k not in named_keys} for r in group]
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



# ---------------------------------------------------------------------------- layout

#: font size of the footnote (points)
FOOTNOTE_SIZE = 7


def _wrap(text: str, width_in: float, fontsize_pt: float) -> str:
    """``text`` broken into lines that fit ``width_in`` inches at ``fontsize_pt`` (a character
    is taken as 0.6 em wide, wider than the average of the default sans-serif font)."""
    chars = max(20, int(width_in * 72 / (0.6 * fontsize_pt)))
    return "\n".join(textwrap.fill(part, chars, break_on_hyphens=False) for part in text.split("\n"))


def _suptitle(fig, text: str, fontsize: float = 11) -> None:
    """The figure's title, wrapped to the figure's width (it is never clipped at the edges)."""
    fig.suptitle(_wrap(text, 0.95 * fig.get_figwidth(), fontsize), fontsize=fontsize)


def _add_unique(items: list, value) -> None:
    if value not in (None, "") and str(value) not in items:
        items.append(str(value))


def footnote_text(runs: list[Run]) -> str | None:
    """What a figure drawn from ``runs`` says about its experiment configs (the runs' ``figure``
    blocks): their paper figure and ``settings not from the paper: ...`` (each config's
    ``not_from_paper`` items and a ``-cpu`` variant's ``cpu_size``); None for runs without one."""
    configs: list[str] = []
    papers: list[str] = []
    items: list[str] = []
    for r in runs:
        block = r.figure
        if not block:
            continue
        _add_unique(configs, block.get("config"))
        _add_unique(papers, block.get("paper"))
        for item in block.get("not_from_paper") or []:
            _add_unique(items, item)
        if block.get("cpu_size"):
            _add_unique(items, f"CPU size ({block.get('config', 'a -cpu config')}): {block['cpu_size']}")
    if not (configs or papers or items):
        return None
    where = ", ".join(f"conf/experiment/{c}.yaml" for c in configs) or "an experiment config"
    lines = [f"runs of {where}" + (f" (the paper's {'; '.join(papers)})" if papers else "")]
    lines.append("settings not from the paper: " + ("; ".join(items) if items else "none listed"))
    return "\n".join(lines)


def _footnote(fig, runs: list[Run]) -> None:
    """:func:`footnote_text` in a band added below the panels: the figure grows by the band's
    height and the constrained layout keeps to the area above it."""
    text = footnote_text(runs)
    if not text:
        return
    text = _wrap(text, 0.98 * fig.get_figwidth(), FOOTNOTE_SIZE)
    band = (text.count("\n") + 1) * FOOTNOTE_SIZE * 1.4 / 72 + 0.12  # inches
    height = fig.get_figheight()
    fig.set_figheight(height + band)
    share = band / (height + band)
    engine = fig.get_layout_engine()
    if engine is not None:  # every figure here has constrained layout
        engine.set(rect=(0, share, 1, 1 - share))
    fig.text(0.01, share - 0.04 / (height + band), text, ha="left", va="top", fontsize=FOOTNOTE_SIZE, color="0.25")


def _note_empty(ax, text: str = NO_EVALUATION) -> None:
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", color="0.4")


def _legend_outside(fig, axes) -> None:
    """One legend for all panels (each label once), in an empty slot of the grid, else to the
    right of the last panel (constrained layout keeps room for it): it covers no data, no axis
    label, not the title and not the footnote."""
    axes = list(axes)
    seen: dict[str, object] = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(label, handle)
    if not seen:
        return
    spare = [ax for ax in fig.axes if not ax.get_visible()]
    if spare:  # an empty slot of the grid holds it
        spare[0].set_visible(True)
        spare[0].set_axis_off()
        spare[0].legend(list(seen.values()), list(seen), loc="upper left", borderaxespad=0.0, fontsize="small")
    else:
        axes[-1].legend(list(seen.values()), list(seen), loc="upper left", bbox_to_anchor=(1.02, 1.0),
                        borderaxespad=0.0, fontsize="small")


def _save(fig, out_dir: pathlib.Path, stem: str) -> list[pathlib.Path]:
    paths = [out_dir / f"{stem}.png", out_dir / f"{stem}.pdf"]
    for p in paths:
        fig.savefig(p, dpi=150, bbox_inches="tight")
    plt.close(fig)
    return paths


def _grid(n: int, size=(4.5, 3.4)):
    cols = min(n, 3)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(size[0] * cols, size[1] * rows), squeeze=False,
                             layout="constrained")
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, list(axes.flat[:n])


# ---------------------------------------------------------------------------- learning curves

def x_key(runs: list[Run]) -> str:
    """Environment frames (``env_steps``: agent steps x action repeat, the paper's x-axis) where
    every run logs them, else agent steps (``step``)."""
    return ENV_STEPS if all(ENV_STEPS in r.metrics for r in runs) else "step"


def x_label(runs: list[Run]) -> str:
    return "environment frames" if x_key(runs) == ENV_STEPS else "agent steps"


def seed_curves(runs: list[Run], key: str) -> pd.DataFrame:
    """x x seeds table of ``key`` (NaN where a seed has no value at an x; x from :func:`x_key`)."""
    cols, x = {}, x_key(runs)
    for r in runs:
        if key in r.metrics and x in r.metrics:
            s = r.metrics[[x, key]].dropna().groupby(x)[key].last()
            if len(s):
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


def curve_key(runs: list[Run]) -> str:
    """The learning curves' metric: ``train/score`` where every run logs it (Crafter's score over
    all training episodes, the paper's Crafter y-axis), else :func:`score_key`."""
    if runs and all(TRAIN_SCORE in r.metrics and r.metrics[TRAIN_SCORE].notna().any() for r in runs):
        return TRAIN_SCORE
    return score_key(runs)


def curve_label(env: str, key: str, runs: list[Run]) -> str:
    """The y-axis name of ``key`` on ``env``."""
    if key == TRAIN_SCORE:
        return f"{score_label(env)}, training episodes"
    if key == SCORE and _is_task_score(runs):
        return score_label(env)
    return "episode return (raw reward)"


def _draw_methods(ax, methods: dict[str, list[Run]], key: str, colors: dict[str, str], counts: list[int]) -> bool:
    """A line per method (median over seeds, min-max shaded where n > 1); whether any was drawn."""
    drawn = False
    for method, mruns in methods.items():
        table = seed_curves(mruns, key)
        if table.empty:
            continue
        steps, n = table.index.to_numpy(), table.shape[1]
        counts.append(n)
        ax.plot(steps, table.median(axis=1, skipna=True).to_numpy(), color=colors[method], label=f"{method} (n={n})",
                marker="." if len(steps) < 20 else None)
        if n > 1:
            ax.fill_between(steps, table.min(axis=1).to_numpy(), table.max(axis=1).to_numpy(),
                            color=colors[method], alpha=0.2, linewidth=0)
        drawn = True
    return drawn


def learning_curves_figure(runs: list[Run]):
    """Per env a panel of the paper's metric (:func:`curve_key`) against env frames."""
    envs = _by_env(runs)
    colors = _colors(runs)
    fig, axes = _grid(len(envs))
    counts: list[int] = []
    for ax, (env, env_runs) in zip(axes, envs.items()):
        key = curve_key(env_runs)
        if not _draw_methods(ax, _methods(env_runs), key, colors, counts):
            _note_empty(ax)
        ax.set_title(env)
        ax.set_xlabel(x_label(env_runs))
        ax.set_ylabel(curve_label(env, key, env_runs))
        ax.grid(alpha=0.3)
    _legend_outside(fig, axes)
    _suptitle(fig, learning_curves_title(counts))
    _footnote(fig, runs)
    return fig


def plot_learning_curves(runs: list[Run], out_dir: pathlib.Path) -> list[pathlib.Path]:
    return _save(learning_curves_figure(runs), out_dir, "learning_curves")


def learning_curves_title(seed_counts: list[int]) -> str:
    """The title of the learning curves for lines of ``seed_counts`` seeds each: it promises
    min-max shading only where a line has more than one seed."""
    if not seed_counts or max(seed_counts) <= 1:
        return "Learning curves (one seed per line, n=1: no spread shown)"
    if min(seed_counts) <= 1:
        return "Learning curves (median over seeds, min-max shaded where n > 1)"
    return "Learning curves (median over seeds, min-max shaded)"


# ---------------------------------------------------------------------------- aggregates (Figs. 8e/f)

def aggregate_table(runs: list[Run], statistic: str = "mean", reps: int = 2000) -> pd.DataFrame:
    """Per env family (DMC, Atari) with at least two tasks among ``runs``, per method and env-frame
    count at which every task has an evaluation: the aggregate of the normalised final-evaluation
    returns (:func:`plot_aggregate.normalised_score`). ``statistic="mean"``: ``value`` = the mean over
    tasks of each task's mean over seeds, ``low``/``high`` = value -+ the std over tasks;
    ``"iqm"``: the interquartile mean of all runs x tasks, ``low``/``high`` its 95 % stratified
    bootstrap interval (``reps`` resamples). Columns: family, method, x, x_unit, statistic, value,
    low, high, tasks, runs, task_names (``;``-separated)."""
    if statistic not in AGGREGATES:
        raise ValueError(f"statistic: expected one of {', '.join(AGGREGATES)}, got {statistic!r}")
    rows = []
    for fam in plot_aggregate.FAMILIES:
        fam_runs = [r for r in runs if plot_aggregate.family(r.env) == fam]
        usable = []
        for env in sorted({r.env for r in fam_runs}):
            try:
                plot_aggregate.normalised_score(env, 0.0)
                usable.append(env)
            except ValueError as e:
                print(f"plot: {env} left out of the {fam} aggregate: {e}", file=sys.stderr)
        if len(usable) < 2:
            continue
        fam_runs = [r for r in fam_runs if r.env in usable]
        unit = x_key(fam_runs)
        for method, mruns in _methods(fam_runs).items():
            per_env: dict[str, pd.DataFrame] = {}
            for env in usable:
                table = seed_curves([r for r in mruns if r.env == env], RETURN).dropna(how="all")
                if not table.empty:
                    per_env[env] = pd.DataFrame(plot_aggregate.normalised_score(env, table.to_numpy()),
                                                index=table.index)
            if not per_env:
                continue
            common = sorted(set.intersection(*(set(t.index) for t in per_env.values())))
            for x in common:
                per_task = [t.loc[x].dropna().to_numpy() for t in per_env.values()]
                if statistic == "mean":
                    value, std = plot_aggregate.mean_std_over_tasks(per_task)
                    low, high = value - std, value + std
                else:
                    value = plot_aggregate.interquartile_mean(np.concatenate(per_task))
                    low, high = plot_aggregate.stratified_bootstrap_ci(per_task, reps=reps)
                rows.append({"family": fam, "method": method, "x": int(x), "x_unit": unit, "statistic": statistic,
                             "value": value, "low": low, "high": high, "tasks": len(per_task),
                             "runs": int(sum(p.size for p in per_task)), "task_names": ";".join(per_env)})
    columns = ["family", "method", "x", "x_unit", "statistic", "value", "low", "high", "tasks", "runs", "task_names"]
    return pd.DataFrame(rows, columns=columns)


def aggregate_figures(runs: list[Run], table: pd.DataFrame) -> dict[str, object]:
    """``{"aggregate_<family>": figure}`` of :func:`aggregate_table`'s rows: a line per method."""
    colors, figs = _colors(runs), {}
    for fam, rows in table.groupby("family", sort=False):
        statistic = rows["statistic"].iloc[0]
        fig, ax = plt.subplots(figsize=(9.0, 4.2), layout="constrained")
        tasks = sorted({t for names in rows["task_names"] for t in names.split(";")})
        for method, m in rows.groupby("method", sort=False):
            m = m.sort_values("x")
            label = f"{method} ({m['tasks'].max()} tasks, {m['runs'].max()} runs)"
            ax.plot(m["x"], m["value"], color=colors.get(method, "C0"), label=label,
                    marker="." if len(m) < 20 else None)
            ax.fill_between(m["x"], m["low"], m["high"], color=colors.get(method, "C0"), alpha=0.2, linewidth=0)
        fam_runs = [r for r in runs if r.env in tasks]
        ax.set_xlabel("environment frames" if rows["x_unit"].iloc[0] == ENV_STEPS else "agent steps")
        ax.set_ylabel(plot_aggregate.NORMALISED_LABEL[fam] + (", IQM" if statistic == "iqm" else ""))
        ax.grid(alpha=0.3)
        _legend_outside(fig, [ax])
        how = ("mean over tasks of the seed mean, ± std over tasks" if statistic == "mean"
               else "interquartile mean of runs x tasks, 95 % stratified bootstrap interval")
        _suptitle(fig, f"{fam.upper() if fam == 'dmc' else fam.capitalize()}, {len(tasks)} tasks: {how}\n"
                       f"tasks: {', '.join(tasks)}", fontsize=10)
        _footnote(fig, fam_runs)
        figs[f"aggregate_{fam}"] = fig
    return figs


# ---------------------------------------------------------------------------- per-subtask curves (Fig. 3)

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


#: what the subtask figure of an env family shows, and where the paper has it
SUBTASK_TITLES = {"hand": "per-goal success (as the paper's Fig. 3 shows it for RoboDesk's tasks)",
                  "robodesk": "per-task success (the paper's Fig. 3)",
                  "crafter": "per-achievement success"}


def subtask_figures(runs: list[Run]) -> dict[str, object]:
    """Per env with per-subtask metrics: one panel per subtask (success rate in % over the
    evaluation's episodes against env frames), a line per method: median over seeds, min-max
    shaded where n > 1 (the paper's Fig. 3 and its per-subtask appendix figures)."""
    from dreamsmooth.backends.common.metrics import subtask_key

    colors, figs = _colors(runs), {}
    for env, env_runs in _by_env(runs).items():
        names = subtask_names(env, env_runs)
        if not names:
            continue
        fig, axes = _grid(len(names), size=(3.8, 2.8))
        counts: list[int] = []
        for ax, name in zip(axes, names):
            if not _draw_methods(ax, _methods(env_runs), subtask_key(name), colors, counts):
                _note_empty(ax)
            ax.set_title(name, fontsize="medium")
            ax.set_ylim(-3, 103)
            ax.set_xlabel(x_label(env_runs), fontsize="small")
            ax.set_ylabel("success rate (%)", fontsize="small")
            ax.grid(alpha=0.3)
        _legend_outside(fig, axes)
        what = SUBTASK_TITLES.get(env.split("-", 1)[0], "per-subtask success")
        _suptitle(fig, f"{env}: {what}, " + learning_curves_title(counts).split(" (", 1)[1].rstrip(")"))
        _footnote(fig, env_runs)
        figs[f"subtask_curves_{env}"] = fig
    return figs


def plot_subtask_curves(runs: list[Run], out_dir: pathlib.Path) -> list[pathlib.Path]:
    return [p for stem, fig in subtask_figures(runs).items() for p in _save(fig, out_dir, stem)]


# ---------------------------------------------------------------------------- reward curves (Figs. 2, 6, 20-21)

def _latest_curves(runs: list[Run], episodes: int):
    """Per method (lowest seed with saved curves): (method, run, step, curves of its latest
    evaluation's first ``episodes`` episodes)."""
    from dreamsmooth.backends.common.diagnostics import load_reward_curves

    out = []
    for method, mruns in _methods(runs).items():
        for r in sorted(mruns, key=lambda r: r.seed):
            files = r.curve_files()
            if files:
                step = max(files)
                out.append((method, r, step, [load_reward_curves(f) for f in files[step][:episodes]]))
                break
    return out


def reward_curves_figures(runs: list[Run]) -> dict[str, object]:
    figs = {}
    for env, env_runs in _by_env(runs).items():
        panels = [(m, r, s, c[0]) for m, r, s, c in _latest_curves(env_runs, 1)]
        if not panels:
            continue
        fig, axes = plt.subplots(len(panels), 1, figsize=(10, 2.6 * len(panels)), squeeze=False, layout="constrained")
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
            ax.set_title(f"{method}, seed {r.seed}, evaluation at {step} agent steps", fontsize="medium")
            ax.set_ylabel("reward")
            ax.grid(alpha=0.3)
            ax.legend(fontsize="x-small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
        axes[-1, 0].set_xlabel("episode step (agent steps)")
        _suptitle(fig, f"{env}: raw, smoothed and predicted reward over one evaluation episode")
        _footnote(fig, env_runs)
        figs[f"reward_curves_{env}"] = fig
    return figs


def plot_reward_curves(runs: list[Run], out_dir: pathlib.Path) -> list[pathlib.Path]:
    return [p for stem, fig in reward_curves_figures(runs).items() for p in _save(fig, out_dir, stem)]


def false_positives(target, predicted, source, threshold: float) -> np.ndarray:
    """bool ``[T]``: steps without a sparse event (``source == 0``) where the prediction is off
    the training target by more than ``threshold`` (the false positives of
    :func:`dreamsmooth.backends.common.diagnostics.reward_prediction_rates`, whose
    ``fp_threshold`` it takes)."""
    target, predicted = np.asarray(target, np.float64), np.asarray(predicted, np.float64)
    if not np.isfinite(threshold):
        return np.zeros(target.shape, bool)
    return (np.asarray(source) == 0) & (np.abs(predicted - target) > threshold)


def reward_episodes_figures(runs: list[Run]) -> dict[str, object]:
    """Per env: ground-truth (raw) and predicted reward over the first :data:`EPISODES_SHOWN`
    episodes of each method's latest saved evaluation (lowest seed), a column per method and a row
    per episode; sparse events marked, the missed ones shaded red, false positives crossed, their
    counts in each panel (the paper's Figs. 20-21)."""
    from dreamsmooth.backends.common.diagnostics import reward_prediction_rates

    figs = {}
    for env, env_runs in _by_env(runs).items():
        columns = _latest_curves(env_runs, EPISODES_SHOWN)
        if not columns:
            continue
        rows = max(len(c) for *_, c in columns)
        fig, axes = plt.subplots(rows, len(columns), figsize=(5.2 * len(columns), 1.9 * rows + 0.6), squeeze=False,
                                 layout="constrained")
        for j, (method, r, step, curves) in enumerate(columns):
            targets = [c["smoothed"] if r.kernel != "none" else c["raw"] for c in curves]
            threshold = reward_prediction_rates(np.concatenate(targets), np.concatenate([c["predicted"] for c in curves]),
                                                np.concatenate([c["source"] for c in curves]))["fp_threshold"]
            for i in range(rows):
                ax = axes[i, j]
                if i >= len(curves):
                    _note_empty(ax, "no such episode saved")
                    ax.set_axis_off()
                    continue
                c, target = curves[i], targets[i]
                t = np.arange(len(c["raw"]))
                ax.plot(t, c["raw"], color="0.45", lw=1.0, label="ground truth (raw reward)")
                if r.kernel != "none":
                    ax.plot(t, target, color="C0", lw=1.0, label="smoothed reward (target)")
                ax.plot(t, c["predicted"], color="C1", lw=1.0, ls="--", label="predicted reward")
                events = c["source"] > 0
                hit = events_predicted(target, c["predicted"])
                ax.scatter(t[events], c["raw"][events], marker="v", s=16, color="C2", zorder=3, label="sparse event")
                half = max(0.5, len(t) / 300)
                for k, s in enumerate(np.flatnonzero(events & ~hit)):
                    ax.axvspan(s - half, s + half, color="red", alpha=0.18, lw=0, zorder=0,
                               label="event missed (predicted <= 0.5 x target)" if k == 0 else None)
                fp = false_positives(target, c["predicted"], c["source"], threshold)
                ax.scatter(t[fp], c["predicted"][fp], marker="x", s=14, color="C3", zorder=3,
                           label="false positive")
                ax.text(0.01, 0.97, f"missed {int(np.count_nonzero(events & ~hit))} of {int(events.sum())} events, "
                        f"{int(fp.sum())} false positives", transform=ax.transAxes, va="top", fontsize="x-small")
                ax.set_ylabel(f"episode {i}\nreward", fontsize="small")
                ax.grid(alpha=0.3)
                if i == 0:
                    ax.set_title(f"{method}, seed {r.seed}, evaluation at {step} agent steps", fontsize="small")
                if i == len(curves) - 1:
                    ax.set_xlabel("episode step (agent steps)", fontsize="small")
        _legend_outside(fig, axes.flat)
        shown = max(len(c) for *_, c in columns)
        more = "" if shown >= EPISODES_SHOWN else f" (only {shown} saved: evaluate with eval_episodes >= {EPISODES_SHOWN})"
        _suptitle(fig, f"{env}: ground-truth and predicted reward over {shown} evaluation episode{'s' if shown != 1 else ''} "
                       f"per method{more}, "
                       f"as the paper's Figs. 20-21 ({EPISODES_SHOWN} episodes)")
        _footnote(fig, env_runs)
        figs[f"reward_episodes_{env}"] = fig
    return figs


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


def prediction_rates_figures(runs: list[Run]) -> dict[str, object]:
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
        return {}
    fig = prediction_rates_figure(data, _colors(runs))
    _footnote(fig, runs)
    return {"reward_prediction_rates": fig}


def plot_prediction_rates(runs: list[Run], out_dir: pathlib.Path) -> list[pathlib.Path]:
    return [p for stem, fig in prediction_rates_figures(runs).items() for p in _save(fig, out_dir, stem)]


def prediction_rates_figure(data: dict[str, dict[str, list[dict[int, tuple[float, int]]]]], colors: dict[str, str]):
    """Bars of ``data`` (env -> method -> per-seed :func:`prediction_rates`): median over seeds,
    min-max error bars, the value above each bar; the legend (with n seeds per method) sits
    outside the axes, so that it never covers a bar, its value or an axis label."""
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
    _legend_outside(fig, axes)
    n_max = max(len(seeds) for per_method in data.values() for seeds in per_method.values())
    spread = ", median over seeds, min-max bars" if n_max > 1 else ""
    _suptitle(fig, f"Sparse rewards predicted (predicted > 0.5 x target), latest evaluation{spread}")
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




def build_figures(runs: list[Run], aggregate: str = "mean") -> tuple[dict[str, object], pd.DataFrame]:
    """Every figure for ``runs`` (``{file stem: figure}``) and the aggregate table they were drawn
    from (:func:`aggregate_table`, empty where no family has two tasks)."""
    table = aggregate_table(runs, aggregate)
    figs = {"learning_curves": learning_curves_figure(runs)}
    for part in (aggregate_figures(runs, table), subtask_figures(runs), reward_curves_figures(runs),
                 reward_episodes_figures(runs), prediction_rates_figures(runs)):
        figs.update(part)
    return figs, table


def make_all(root: str | pathlib.Path, out_dir: str | pathlib.Path | None = None,
             aggregate: str = "mean") -> list[pathlib.Path]:
    """Every figure and the tables for the runs under ``root``; returns the files written, the
    final-scores table last. ``aggregate``: the statistic of the aggregate panels (``mean`` or
    ``iqm``, :func:`aggregate_table`)."""
    if aggregate not in AGGREGATES:
        raise ValueError(f"aggregate: expected one of {', '.join(AGGREGATES)}, got {aggregate!r}")
    root = pathlib.Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"no runs: {root} is not a directory")
    runs = find_runs(root)
    if not runs:
        raise FileNotFoundError(f"no runs (a directory with config.yaml and metrics.csv, as benchmarks/run.py "
                                f"writes) under {root}")
    out = pathlib.Path(out_dir) if out_dir is not None else root / "plots"
    out.mkdir(parents=True, exist_ok=True)
    figs, table = build_figures(runs, aggregate)
    files = [p for stem, fig in figs.items() for p in _save(fig, out, stem)]
    for fam, rows in table.groupby("family", sort=False):
        path = out / f"aggregate_{fam}.csv"
        rows.to_csv(path, index=False)
        files.append(path)
    final = out / "final_scores.md"
    final.write_text(final_scores_table(runs))
    return files + [final]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("root", help="a sweep directory (or any directory containing runs)")
    parser.add_argument("--out", help="output directory (default: <root>/plots)")
    parser.add_argument("--aggregate", choices=AGGREGATES, default="mean",
                        help="the aggregate panels (DMC, Atari): mean +- std over tasks (default), or the "
                             "interquartile mean with a 95%% stratified bootstrap interval (rliable)")
    args = parser.parse_args(argv)
    try:
        files = make_all(args.root, args.out, args.aggregate)
    except FileNotFoundError as e:
        print(f"plot.py: {e}", file=sys.stderr)
        return 1
    print((pathlib.Path(files[-1])).read_text())
    print("\n".join(str(f) for f in files))
    return 0


if __name__ == "__main__":
    sys.exit(main())
