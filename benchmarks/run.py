#!/usr/bin/env python
"""Train one backend on one environment with one reward smoothing: the benchmark harness.

    python benchmarks/run.py                                   # the default job (see conf/config.yaml)
    python benchmarks/run.py algo=tdmpc env=hand-pixel smooth=gaussian smooth.sigma=5 seed=1
    python benchmarks/run.py -m algo=dreamer,tdmpc smooth=none,gaussian,ema seed=0,1,2   # a sweep

Config groups (benchmarks/conf/): ``algo`` (one yaml per backend, written with the backend),
``env`` (every name of :func:`dreamsmooth.envs.names`), ``smooth`` (RewardSmoother kwargs).
The harness validates the whole config before training, writes ``config.yaml`` (resolved) into
the run directory (Hydra's output dir), shows a progress bar, calls the backend's ``train(cfg,
run_dir)`` (which resumes from ``run_dir``'s checkpoint if there is one) and finally writes
``results.md`` and the run's plots (``plots/``). It knows nothing about any algorithm: the
backend is found through ``algo.entry`` and declares the observations it accepts in
``algo.observations``.
"""

from __future__ import annotations

import csv
import importlib
import importlib.util
import json
import math
import pathlib
import difflib
import random
import shutil
import sys
import time
from collections.abc import Callable

import hydra
import numpy as np
import torch
from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, ListConfig, OmegaConf, open_dict

HERE = pathlib.Path(__file__).resolve().parent
CONF_DIR = HERE / "conf"
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

#: Top-level keys every run has (conf/config.yaml), with the condition each must satisfy.
RUN_KEYS = ("seed", "steps", "eval_every", "eval_episodes", "checkpoint_every", "device", "logger")
#: Optional top-level keys the training loop reads (dreamsmooth.backends.common.loop).
LOOP_KEYS = ("log_every", "checkpoint_minutes", "video")
#: Config subtrees that define what a run computes; a run dir is resumed only if they match.
IDENTITY_KEYS = ("algo", "env", "smooth", "seed", "replay")
#: Observation keys an env may provide (dreamsmooth.envs observation_spec).
OBSERVATION_KEYS = ("observation", "pixels")


class ConfigError(ValueError):
    """A bad configuration, detected before training starts. The message names the key."""


# ---------------------------------------------------------------------------- config groups

def algo_names() -> list[str]:
    """Backends with a config group ``conf/algo/<name>.yaml``."""
    return sorted(p.stem for p in (CONF_DIR / "algo").glob("*.yaml"))


def env_names() -> list[str]:
    from dreamsmooth import envs

    return list(envs.names())


_REGISTERED_ENVS: set[str] = set()


def register_env_configs() -> None:
    """Make ``env=<name>`` work for every env name: names without their own yaml in
    ``conf/env/`` get a generated group entry ``{name: <name>, options: {}}``."""
    cs = ConfigStore.instance()
    have = {p.stem for p in (CONF_DIR / "env").glob("*.yaml")}
    try:
        names = env_names()
    except ImportError:  # envs package broken: validation reports it
        return
    for name in names:
        if name not in have:
            cs.store(group="env", name=name, node={"name": name, "options": {}})
            _REGISTERED_ENVS.add(name)


def isolate_config_store() -> None:
    """Remove other libraries' entries from Hydra's global ConfigStore where they collide with
    this config. ``import torchrl.trainers`` (which the backends use) registers groups ``env``,
    ``logger``, ... there; composing after that would offer torchrl's env configs as ``env=``
    options and read ``logger=wandb`` as a group choice. The CLI composes before any backend is
    imported (and launchers restore that state per job); call this before composing in-process
    again (tests, notebooks)."""
    repo = ConfigStore.instance().repo
    for key in ("algo", "smooth", *RUN_KEYS, *LOOP_KEYS, "threads", "progress", "plot"):
        repo.pop(key, None)
    env = repo.get("env")
    if isinstance(env, dict):
        for entry in list(env):
            if entry.removesuffix(".yaml") not in _REGISTERED_ENVS:
                del env[entry]


register_env_configs()
isolate_config_store()
# conf/config.yaml's hydra.run.dir: runs/<algo>/<env>/<overrides or "default">
OmegaConf.register_new_resolver("ds_run_name", lambda overrides: overrides or "default", replace=True)


# ---------------------------------------------------------------------------- validation

def _allowed(values) -> str:
    values = list(values)
    return ", ".join(map(str, values))


def _flat(node, prefix: str = "") -> dict[str, object]:
    if isinstance(node, (DictConfig, dict)):
        out: dict[str, object] = {}
        items = node.items() if isinstance(node, dict) else ((k, node[k]) for k in node.keys())
        for k, v in items:
            out.update(_flat(v, f"{prefix}{k}."))
        return out or {prefix[:-1]: {}}
    if isinstance(node, ListConfig):
        return {prefix[:-1]: OmegaConf.to_container(node, resolve=True)}
    return {prefix[:-1]: node}


def resolve_entry(cfg: DictConfig) -> Callable:
    """The backend's ``train`` from ``algo.entry`` (``"package.module:function"``)."""
    entry = cfg.algo.get("entry")
    if not isinstance(entry, str) or ":" not in entry:
        raise ConfigError(f"algo.entry: expected 'module:function', got {entry!r}")
    module_name, func_name = entry.split(":", 1)
    try:
        module = importlib.import_module(module_name)
    except ImportError as e:
        raise ConfigError(f"algo.entry: cannot import {module_name!r} ({e})") from e
    func = getattr(module, func_name, None)
    if not callable(func):
        raise ConfigError(f"algo.entry: {module_name!r} has no function {func_name!r}")
    return func


def _check_int(cfg: DictConfig, key: str, minimum: int) -> None:
    value = cfg.get(key)
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(f"{key}: must be an integer >= {minimum}, got {value!r}")


def resolve_device(value: str) -> str:
    """``auto`` -> ``cuda`` when available else ``cpu``; otherwise checked as a torch device
    (:func:`dreamsmooth.backends.common.devices.resolve_device`, which every backend uses)."""
    from dreamsmooth.backends.common.devices import resolve_device as _resolve

    try:
        return str(_resolve(value))
    except ValueError as e:
        raise ConfigError(str(e)) from e


def observation_keys(env_cfg: DictConfig, known: list[str]) -> list[str]:
    """Observation keys (``observation``/``pixels``) the configured env provides; builds it once,
    so that unknown names (``make`` accepts more than :func:`names` lists), missing packages and
    bad options fail here, before training."""
    from dreamsmooth import envs

    options = env_cfg.get("options")
    options = {} if options is None else OmegaConf.to_container(options, resolve=True)
    try:
        env = envs.make(env_cfg.name, **options)
    except KeyError as e:  # envs.UnknownEnvironmentError
        raise ConfigError(f"env.name: unknown environment {env_cfg.name!r}; allowed values: {_allowed(known)} "
                          f"(and other DMC/Atari/Meta-World tasks by name) [{e}]") from e
    except ImportError as e:
        raise ConfigError(f"env.name: {env_cfg.name!r} cannot be built here: {e}") from e
    except (ValueError, TypeError) as e:
        raise ConfigError(f"env.options: {env_cfg.name!r} rejects options {options}: {e}") from e
    try:
        keys = set(env.observation_spec.keys())
    finally:
        env.close()
    return [k for k in OBSERVATION_KEYS if k in keys]


#: A ``smooth.<param>`` value that means "the paper's setting for this env" (conf/smooth/ema.yaml).
AUTO = "auto"


def apply_paper_smoothing(cfg: DictConfig) -> dict[str, object]:
    """Replace each ``auto`` value under ``cfg.smooth`` by the paper's setting for ``cfg.env.name``
    (:func:`dreamsmooth.envs.paper_smoothing`: Table 1, e.g. EMA alpha 0.3 on Hand, 0.33 on DMC), in
    place, so that the run's config.yaml holds the number; returns ``{param: value}`` set."""
    from dreamsmooth import envs

    auto = [k for k in cfg.smooth if k != "kernel" and isinstance(cfg.smooth[k], str) and cfg.smooth[k] == AUTO]
    if not auto:
        return {}
    kernel = str(cfg.smooth.get("kernel"))
    try:
        paper = envs.paper_smoothing(str(cfg.env.name), kernel)
    except KeyError as e:  # envs.UnknownEnvironmentError
        raise ConfigError(f"env.name: unknown environment {cfg.env.name!r}; allowed values: "
                          f"{_allowed(env_names())} [{e}]") from e
    except ValueError as e:
        raise ConfigError(f"smooth.{auto[0]}: 'auto' needs a paper setting: {e}") from e
    missing = [k for k in auto if k not in paper]
    if missing:
        raise ConfigError(f"smooth.{missing[0]}: 'auto' but kernel {kernel!r} has no such parameter "
                          f"(it takes {', '.join(paper) or 'none'})")
    applied = {k: paper[k] for k in auto}
    with open_dict(cfg):
        for k, v in applied.items():
            cfg.smooth[k] = v
    return applied


def validate(cfg: DictConfig, build_env: bool = True) -> Callable:
    """Check ``cfg`` completely before training; return the backend's train function.

    Raises :class:`ConfigError` naming the offending key and the allowed values. Resolves
    ``device: auto`` in place. ``build_env=False`` skips the observation-kind check, which
    constructs the env once.
    """
    from dreamsmooth import RewardSmoother
    from dreamsmooth.backends.common.run_logger import _parse_backends

    for key in ("algo", "env", "smooth", *RUN_KEYS):
        if key not in cfg:
            raise ConfigError(f"{key}: missing from the config")
    algos = algo_names()
    if cfg.algo.get("name") not in algos:
        raise ConfigError(f"algo.name: unknown algorithm {cfg.algo.get('name')!r}; allowed values: {_allowed(algos)}")
    train = resolve_entry(cfg)

    names = env_names()
    if not isinstance(cfg.env.get("name"), str) or (not build_env and cfg.env.name not in names):
        raise ConfigError(f"env.name: unknown environment {cfg.env.get('name')!r}; allowed values: {_allowed(names)}")

    applied = apply_paper_smoothing(cfg)
    if applied:
        settings = ", ".join(f"smooth.{k}={v}" for k, v in applied.items())
        print(f"{settings}: the paper's setting for {cfg.env.name} (Table 1); set {settings.split('=')[0]}=<value> "
              "to change it", flush=True)
    try:
        RewardSmoother(**OmegaConf.to_container(cfg.smooth, resolve=True))
    except (ValueError, TypeError) as e:
        raise ConfigError(f"smooth: {e}") from e
    try:  # replay.* (sparse-reward oversampling, backends/common/sparse_sampler.py); its messages name the key
        from dreamsmooth.backends.common.sparse_sampler import from_config

        from_config(OmegaConf.to_container(cfg.replay, resolve=True) if cfg.get("replay") is not None else None)
    except ValueError as e:
        raise ConfigError(str(e)) from e

    _check_int(cfg, "seed", 0)
    _check_int(cfg, "steps", 1)
    _check_int(cfg, "eval_every", 1)
    _check_int(cfg, "eval_episodes", 1)
    _check_int(cfg, "checkpoint_every", 1)
    if "threads" in cfg:
        _check_int(cfg, "threads", 0)
    if "log_every" in cfg:
        _check_int(cfg, "log_every", 1)
    if "checkpoint_minutes" in cfg:
        value = cfg.get("checkpoint_minutes")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value <= 0:
            raise ConfigError(f"checkpoint_minutes: must be a number > 0, got {value!r}")
    if "video" in cfg and str(cfg.get("video")).lower() not in ("auto", "true", "false"):
        raise ConfigError(f"video: expected auto, true or false, got {cfg.get('video')!r}")
    try:
        loggers = _parse_backends(cfg.logger)
    except ValueError as e:
        raise ConfigError(str(e)) from e
    if "wandb" in loggers and importlib.util.find_spec("wandb") is None:
        raise ConfigError("logger: 'wandb' needs the wandb package (pip install wandb); allowed values here: csv, tensorboard")
    device = resolve_device(str(cfg.device))
    with open_dict(cfg):
        cfg.device = device

    accepted = cfg.algo.get("observations")
    if accepted is not None:
        bad = [k for k in accepted if k not in OBSERVATION_KEYS]
        if bad:
            raise ConfigError(f"algo.observations: unknown {bad}; allowed values: {_allowed(OBSERVATION_KEYS)}")
    if build_env:
        provided = observation_keys(cfg.env, names)
        if accepted is not None and not set(provided) & set(accepted):
            raise ConfigError(
                f"env: {cfg.env.name} provides observations {provided}, but algo {cfg.algo.name} "
                f"accepts algo.observations = {list(accepted)}; choose an env with one of these "
                f"(e.g. the -pixel variant) or another algo"
            )
    return train


# ---------------------------------------------------------------------------- run directory

def prepare_run_dir(cfg: DictConfig, run_dir: pathlib.Path) -> bool:
    """Write ``run_dir/config.yaml``; return True when ``run_dir`` already holds this run.

    A run dir that holds a run with a different algo/env/smooth/seed is refused (the error
    names the differing keys), so that resuming never mixes two configurations.
    """
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / "config.yaml"
    resumed = path.exists()
    if resumed:
        old = OmegaConf.load(path)
        # a subtree the old run did not record (``replay`` before it existed) is not compared
        keys = [key for key in IDENTITY_KEYS if key in old]
        new_flat = {k: v for key in keys if key in cfg for k, v in _flat(cfg[key], f"{key}.").items()}
        old_flat = {k: v for key in keys if key in old for k, v in _flat(old[key], f"{key}.").items()}
        diff = sorted(k for k in set(new_flat) | set(old_flat) if new_flat.get(k) != old_flat.get(k))
        if diff:
            details = "; ".join(f"{k}: {old_flat.get(k)!r} -> {new_flat.get(k)!r}" for k in diff)
            raise ConfigError(
                f"{run_dir} holds a different run ({details}); choose another hydra.run.dir"
            )
    path.write_text(OmegaConf.to_yaml(cfg, resolve=True))
    return resumed


# ---------------------------------------------------------------------------- progress

class ProgressBar:
    """tqdm bar of env steps with the last return; installed as the common.progress reporter."""

    RETURN_KEYS = ("eval/return", "train/return")

    def __init__(self, total: int, initial: int, enabled: bool = True) -> None:
        from tqdm.auto import tqdm

        self.bar = tqdm(total=total, initial=min(initial, total), unit="step", dynamic_ncols=True,
                        disable=not enabled, smoothing=0.1)
        self.postfix: dict[str, str] = {}
        self.first_step: int | None = None
        self.last_step: int | None = None

    def __call__(self, step: int, metrics) -> None:
        if self.first_step is None:
            self.first_step = step
        self.last_step = step
        for key in self.RETURN_KEYS:
            if key in metrics and math.isfinite(float(metrics[key])):
                self.postfix[key.split("/")[0] + "_return"] = f"{float(metrics[key]):.4g}"
                break
        step = min(step, self.bar.total)
        if step > self.bar.n:
            self.bar.update(step - self.bar.n)
        if self.postfix:
            self.bar.set_postfix(self.postfix, refresh=False)

    def close(self) -> None:
        self.bar.close()


# ---------------------------------------------------------------------------- results

def results_table(run_dir: pathlib.Path, final: dict | None, max_rows: int = 10) -> str:
    """Markdown: the last evaluations of the run and the metrics ``train()`` returned."""
    from dreamsmooth.backends.common import metrics

    lines = [f"# {run_dir}", ""]
    path = run_dir / "metrics.csv"
    rows = []
    if path.exists():
        with open(path, newline="") as f:
            rows = [r for r in csv.DictReader(f) if r.get(metrics.EVAL_RETURN)]
    if rows:
        shown = (metrics.ENV_STEPS, metrics.EVAL_RETURN, metrics.EVAL_SCORE, metrics.EVAL_RETURN_SMOOTHED,
                 metrics.EVAL_RATE_ALL, metrics.EVAL_FALSE_POSITIVE_RATE)
        cols = ["step"] + [c for c in shown if c in rows[0]]
        lines += ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
        for r in rows[-max_rows:]:
            lines.append("| " + " | ".join(_fmt(r.get(c, "")) for c in cols) + " |")
        lines.append("")
    if final:
        lines += ["| final metric | value |", "|---|---|"]
        lines += [f"| {k} | {_fmt(v)} |" for k, v in final.items()]
    return "\n".join(lines) + "\n"


def _fmt(value) -> str:
    try:
        return f"{float(value):.4g}"
    except (TypeError, ValueError):
        return str(value)


# ---------------------------------------------------------------------------- entry points

def _plot_module():
    """benchmarks/plot.py, loaded by path: launchers (submitit) run the task function in processes
    whose sys.path does not hold benchmarks/."""
    if "plot" in sys.modules and getattr(sys.modules["plot"], "__file__", None) == str(HERE / "plot.py"):
        return sys.modules["plot"]
    name = "dreamsmooth_benchmarks_plot"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, HERE / "plot.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def run(cfg: DictConfig, run_dir: str | pathlib.Path) -> dict[str, float]:
    """Validate ``cfg``, then train (or resume) the run in ``run_dir``; returns train()'s metrics."""
    from dreamsmooth.backends.common import checkpoint, progress

    run_dir = pathlib.Path(run_dir)
    train = validate(cfg)
    prepare_run_dir(cfg, run_dir)
    resumed = checkpoint.exists(run_dir)
    start = (checkpoint.saved_step(run_dir) or 0) if resumed else 0
    seed_everything(int(cfg.seed))
    if cfg.get("threads"):
        torch.set_num_threads(int(cfg.threads))
    bar = ProgressBar(int(cfg.steps), start, enabled=bool(cfg.get("progress", True)))
    previous = progress.set_reporter(bar)
    started, status = time.time(), "failed"
    try:
        final = train(cfg, run_dir) or {}
        status = "finished"
    finally:
        progress.set_reporter(previous)
        bar.close()
        with open(run_dir / "starts.log", "a") as f:
            f.write(f"{time.strftime('%Y-%m-%dT%H:%M:%S')} resumed={resumed} first_step={bar.first_step} "
                    f"last_step={bar.last_step} steps={cfg.steps} {status} after {time.time() - started:.1f}s\n")
    final = {str(k): float(v) for k, v in dict(final).items()}
    (run_dir / "final_metrics.json").write_text(json.dumps(final, indent=2) + "\n")
    table = results_table(run_dir, final)
    (run_dir / "results.md").write_text(table)
    if cfg.get("plot", True):
        files = _plot_module().make_all(run_dir, run_dir / "plots")
        table += "\nplots: " + ", ".join(str(f) for f in files if f.suffix == ".png") + "\n"
    print(table)
    return final


def remove_stub_run_dir(run_dir: str | pathlib.Path, stop_at: str | pathlib.Path | None = None) -> bool:
    """Delete ``run_dir`` if it holds only what Hydra writes when a job starts (``.hydra/``, a
    ``*.log``) and no run (no ``config.yaml``), then those of its parents inside ``stop_at``
    (default: the working directory, e.g. ``runs/<algo>/<env>``) that are left empty. For a config
    that fails validation: no stub run directory is left behind. Returns whether ``run_dir`` was
    removed."""
    run_dir = pathlib.Path(run_dir).resolve()
    stop = pathlib.Path(stop_at or pathlib.Path.cwd()).resolve()
    if not run_dir.is_dir() or (run_dir / "config.yaml").exists():
        return False
    for p in run_dir.iterdir():
        if not ((p.name == ".hydra" and p.is_dir()) or (p.is_file() and p.suffix == ".log")):
            return False
    shutil.rmtree(run_dir)
    parent = run_dir.parent
    while parent != stop and stop in parent.parents and not any(parent.iterdir()):
        parent.rmdir()
        parent = parent.parent
    return True


@hydra.main(config_path="conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> dict[str, float]:
    run_dir = HydraConfig.get().runtime.output_dir
    try:
        return run(cfg, run_dir)
    except ConfigError as e:
        remove_stub_run_dir(run_dir)
        print(f"config error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    except KeyboardInterrupt as e:  # the loop checkpoints on SIGINT/SIGTERM and says so
        print(f"\ninterrupted: {e}" if str(e) else "\ninterrupted", file=sys.stderr)
        raise SystemExit(130) from None


# ---------------------------------------------------------------------------- command line

#: The config groups the command line picks with ``group=option``.
GROUPS = ("algo", "env", "smooth")


def group_options(group: str) -> list[str]:
    """The options of config group ``group`` (``algo``, ``env``, ``smooth``)."""
    if group not in GROUPS:
        raise ValueError(f"group: expected one of {', '.join(GROUPS)}, got {group!r}")
    have = sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml")) if (CONF_DIR / group).is_dir() else []
    if group == "env":
        try:
            have = sorted(set(have) | set(env_names()))
        except ImportError:
            pass
    return have


def unknown_choice(argv: list[str]) -> str | None:
    """One line for the first ``group=option`` of ``argv`` whose option does not exist (a
    comma-separated sweep list checks each item), with the closest names and how to list all;
    ``None`` when every choice exists. Hydra itself would print its whole option list (200 envs)."""
    for arg in argv:
        key, sep, value = arg.partition("=")
        key = key.lstrip("+~")
        if not sep or key not in GROUPS or any(c in value for c in "()[]{}$*"):
            continue
        options = group_options(key)
        for choice in (v.strip() for v in value.split(",")):
            if choice and choice not in options:
                close = difflib.get_close_matches(choice, options, n=4, cutoff=0.0)
                hint = f"closest: {', '.join(close)}" if close else "no close match"
                extra = " (other DMC/Atari/Meta-World tasks: env.name=<name>)" if key == "env" else ""
                return (f"config error: {key}={choice} is not an option ({hint}); "
                        f"all {len(options)}: python benchmarks/run.py --list {key}{extra}")
    return None


def usage() -> str:
    """The main keys, printed before Hydra's own ``--help``."""
    algos = ", ".join(algo_names())
    kernels = ", ".join(group_options("smooth"))
    return "\n".join([
        "benchmarks/run.py: train one backend on one environment with one reward smoothing.",
        "  python benchmarks/run.py [key=value ...]        one run (its dir: runs/<algo>/<env>/<overrides>)",
        "  python benchmarks/run.py -m key=a,b ...          a sweep (joblib here, submitit on SLURM)",
        "Main keys:",
        f"  algo=<name>     the backend: {algos}",
        "  env=<name>      the environment, e.g. hand, robodesk-pixel, crafter, dmc-walker-walk, atari-pong;",
        "                  all: python benchmarks/run.py --list env",
        f"  smooth=<name>   the reward smoothing: {kernels}; its parameters as smooth.sigma=5, smooth.alpha=0.5",
        "  steps=<n>       budget in agent steps (environment frames = steps x action repeat)",
        "  seed=<n>        random seed (one run dir per seed)",
        "  device=<name>   auto (cuda if available), cpu, cuda, cuda:<index>",
        "Hydra's help (every group option and the full config) follows.",
        "",
    ])


def cli(argv: list[str]) -> None:
    """``--list <group>``, the usage lines before ``--help``, and one line for an unknown option;
    everything else is Hydra's ``main``."""
    if argv[:1] == ["--list"]:
        group = argv[1] if len(argv) > 1 else ""
        if group not in GROUPS:
            print(f"usage: python benchmarks/run.py --list {{{','.join(GROUPS)}}}", file=sys.stderr)
            raise SystemExit(2)
        print("\n".join(group_options(group)))
        return
    if "--help" in argv or "-h" in argv:
        print(usage(), flush=True)
    else:
        line = unknown_choice(argv)
        if line is not None:
            print(line, file=sys.stderr)
            raise SystemExit(2)
    main()


if __name__ == "__main__":
    cli(sys.argv[1:])
