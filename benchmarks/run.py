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

A run dir holds one run. Its default name is built from the overridden keys with every part a
safe file name (``runs/tdmpc2/hand/seed-1_smooth-ema``; no ``/``, ``..``, ``=`` or ``,``); an
existing dir of the earlier naming (``seed=1,smooth=ema``) is still found. Before training,
:func:`prepare_run_dir` refuses a run dir that holds another run (its config.yaml differs in an
identity key, or its checkpoint lacks a config.yaml beside it), an earlier run's metrics without a
checkpoint, and a budget below the step the run reached; the checkpoint's own record of its run
is checked by the training loop (:mod:`dreamsmooth.backends.common.run_identity`). Every refusal
says how to go on without losing a file; ``resume=restart`` moves the run dir's files into
``<run dir>/archive/<time>/`` and starts a new run there. A config error removes the run dir only
when Hydra created it for this start; in a sweep (``-m``) it fails that job alone (the error in
the job's log), the other jobs run, and the command ends with a summary and a non-zero status.
"""

from __future__ import annotations

import contextlib
import csv
import importlib
import importlib.util
import json
import logging
import math
import os
import pathlib
import shutil
import sys
import tempfile
import time
import types
import urllib.parse
from collections.abc import Callable

import hydra
from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, ListConfig, OmegaConf, open_dict

HERE = pathlib.Path(__file__).resolve().parent
CONF_DIR = HERE / "conf"
REPO = HERE.parent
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


# ---------------------------------------------------------------------------- torch-free modules

def light_module(folder: str, module: str) -> types.ModuleType:
    """``<folder>/<module>.py`` of this checkout (``envs/catalog.py``, ``smoothing/kernels.py``,
    ``backends/common/run_logger.py``) imported without the ``dreamsmooth`` package's
    ``__init__``, which imports torch: for the checks that run before anything imports torch, so
    that ``--help``, ``--list`` and a config error answer quickly. A copy beside the real module,
    used only for pure checks (it holds no state the run uses)."""
    package = "_dreamsmooth_light_" + folder.replace("/", "_")
    if package not in sys.modules:
        stub = types.ModuleType(package)
        stub.__path__ = [str(REPO / folder)]
        sys.modules[package] = stub
    return importlib.import_module(f"{package}.{module}")


def _catalog() -> types.ModuleType:
    return light_module("envs", "catalog")


# ---------------------------------------------------------------------------- config groups

def algo_names() -> list[str]:
    """Backends with a config group ``conf/algo/<name>.yaml``."""
    return sorted(p.stem for p in (CONF_DIR / "algo").glob("*.yaml"))


def env_names() -> list[str]:
    """:func:`dreamsmooth.envs.names`, read from ``envs/names.json`` without importing torch while
    that file is current (:func:`dreamsmooth.envs.catalog.listed_names`), else from the registry."""
    listed = _catalog().listed_names()
    if listed is not None:
        return listed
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
    for key in ("algo", "smooth", *RUN_KEYS, *LOOP_KEYS, "threads", "progress", "plot", "resume"):
        repo.pop(key, None)
    env = repo.get("env")
    if isinstance(env, dict):
        for entry in list(env):
            if entry.removesuffix(".yaml") not in _REGISTERED_ENVS:
                del env[entry]


register_env_configs()
isolate_config_store()


# ---------------------------------------------------------------------------- run directory names

def path_part(value: str) -> str:
    """``value`` as one safe path component: every character outside ``[A-Za-z0-9._+@-]`` is
    %-escaped (``/`` -> ``%2F``, ``=`` -> ``%3D``, ``,`` -> ``%2C``), and a result of ``.``/``..``/empty
    is escaped too, so that no config value can make a run dir name leave its parent."""
    text = urllib.parse.quote(str(value), safe="+@-._")
    return text if text.strip(".") else text.replace(".", "%2E") or "%00"


def run_name(override_dirname: str) -> str:
    """A run dir name from Hydra's ``override_dirname`` (``key=value,key=value``, conf/config.yaml
    sets which keys count): ``key-value_key-value``, each key and value through :func:`path_part`
    (so without ``/``, ``=``, ``,``: it can be passed back as ``hydra.run.dir=`` unquoted);
    ``default`` when no key is overridden."""
    if not override_dirname:
        return "default"
    pairs = []
    for item in _split_overrides(override_dirname):
        key, sep, value = item.partition("=")
        pairs.append(f"{path_part(key)}-{path_part(value)}" if sep else path_part(key))
    return "_".join(pairs)


def _split_overrides(text: str) -> list[str]:
    """``a=1,b=[2,3]`` -> ``["a=1", "b=[2,3]"]``: Hydra's override_dirname items (a comma inside
    brackets, braces or quotes belongs to the value)."""
    items, depth, quote, current = [], 0, None, ""
    for ch in text:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "[{(":
            depth += 1
        elif ch in "]})":
            depth -= 1
        elif ch == "," and depth == 0:
            items.append(current)
            current = ""
            continue
        current += ch
    return [*items, current] if current else items


def run_dir_path(root: str, algo: str, env: str, override_dirname: str) -> str:
    """conf/config.yaml's ``hydra.run.dir``: ``<root>/<algo>/<env>/<run_name>``, each part a safe
    path component. A run dir of the earlier naming (``<root>/<algo>/<env>/<override_dirname>``,
    e.g. ``seed=1,smooth=none``) that holds a run is used instead, so that its command still
    resumes it."""
    parts = [path_part(algo), path_part(env)]
    legacy_name = override_dirname or "default"
    legacy = pathlib.Path(root, str(algo), str(env), legacy_name)
    if (all("/" not in str(p) and str(p).strip(".") for p in (algo, env, legacy_name))
            and (legacy / "config.yaml").is_file()):
        return str(legacy)
    return str(pathlib.Path(root, *parts, run_name(override_dirname)))


def sweep_subdir(sweep_dir: str, algo: str, env: str, override_dirname: str) -> str:
    """conf/config.yaml's ``hydra.sweep.subdir``: :func:`run_dir_path` inside ``sweep_dir``, relative to it."""
    return str(pathlib.Path(run_dir_path(sweep_dir, algo, env, override_dirname)).relative_to(sweep_dir))


OmegaConf.register_new_resolver("ds_run_dir", run_dir_path, replace=True)
OmegaConf.register_new_resolver("ds_sweep_subdir", sweep_subdir, replace=True)
OmegaConf.register_new_resolver("ds_path_part", path_part, replace=True)
# benchmarks/conf/reward_prediction.yaml's name: the override_dirname as it was, made one safe component
OmegaConf.register_new_resolver("ds_run_name", lambda overrides: legacy_run_name(overrides), replace=True)


def legacy_run_name(override_dirname: str) -> str:
    """The override_dirname itself (``seed=1,smooth=none``) with ``/`` and ``\\`` escaped and a
    name of only dots escaped: one path component; ``default`` when empty."""
    if not override_dirname:
        return "default"
    name = override_dirname.replace("%", "%25").replace("/", "%2F").replace("\\", "%5C")
    return name if name.strip(".") else name.replace(".", "%2E")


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


def _entry_parts(cfg: DictConfig) -> tuple[str, str]:
    entry = cfg.algo.get("entry")
    if not isinstance(entry, str) or ":" not in entry:
        raise ConfigError(f"algo.entry: expected 'module:function', got {entry!r}")
    module_name, func_name = entry.split(":", 1)
    return module_name, func_name


def resolve_entry(cfg: DictConfig) -> Callable:
    """The backend's ``train`` from ``algo.entry`` (``"package.module:function"``)."""
    module_name, func_name = _entry_parts(cfg)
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


def observation_keys(env_cfg: DictConfig) -> list[str]:
    """Observation keys (``observation``/``pixels``) the configured env provides; builds it once,
    so that unknown names (``make`` accepts more than :func:`names` lists), missing packages and
    bad options fail here, before training."""
    from dreamsmooth import envs

    options = env_cfg.get("options")
    options = {} if options is None else OmegaConf.to_container(options, resolve=True)
    try:
        env = envs.make(env_cfg.name, **options)
    except KeyError as e:  # envs.UnknownEnvironmentError: names the closest registered names
        raise ConfigError(f"env.name: {e}") from e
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


def paper_smoothing(name: str, kernel: str) -> dict[str, object]:
    """:func:`dreamsmooth.envs.paper_smoothing` without importing torch; an unknown env name
    raises a ``KeyError`` whose message names the closest registered names."""
    catalog = _catalog()
    if kernel == "ema" and catalog.family_of(name) is None:
        raise KeyError(catalog.unknown_message(name, env_names()))
    return catalog.paper_smoothing(name, kernel, light_module("smoothing", "kernels").KERNEL_PARAMETERS)


def apply_paper_smoothing(cfg: DictConfig) -> dict[str, object]:
    """Replace each ``auto`` value under ``cfg.smooth`` by the paper's setting for ``cfg.env.name``
    (:func:`dreamsmooth.envs.paper_smoothing`: Table 1, e.g. EMA alpha 0.3 on Hand, 0.33 on DMC), in
    place, so that the run's config.yaml holds the number; returns ``{param: value}`` set."""
    auto = [k for k in cfg.smooth if k != "kernel" and isinstance(cfg.smooth[k], str) and cfg.smooth[k] == AUTO]
    if not auto:
        return {}
    kernel = str(cfg.smooth.get("kernel"))
    try:
        paper = paper_smoothing(str(cfg.env.name), kernel)
    except KeyError as e:
        raise ConfigError(f"env.name: {e.args[0]}") from e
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


def check_config(cfg: DictConfig, build_env: bool = True) -> None:
    """The checks of :func:`validate` that need neither torch nor a backend nor an env package:
    every key but those checked by importing the backend (``algo.entry``), building the smoother
    (``smooth.gamma`` / ``smooth.boundary``) and the replay sampler (``replay.*``), resolving
    ``device`` and building the env. Raises :class:`ConfigError` naming the key and the allowed
    values; replaces ``smooth.<param>: auto`` by the paper's setting in place."""
    for key in ("algo", "env", "smooth", *RUN_KEYS):
        if key not in cfg:
            raise ConfigError(f"{key}: missing from the config")
    algos = algo_names()
    if cfg.algo.get("name") not in algos:
        raise ConfigError(f"algo.name: unknown algorithm {cfg.algo.get('name')!r}; allowed values: {_allowed(algos)}")
    _entry_parts(cfg)

    name = cfg.env.get("name")
    if not isinstance(name, str):
        raise ConfigError(f"env.name: expected an environment name (a string), got {name!r}")
    if _catalog().family_of(name) is None or (not build_env and name not in env_names()):
        raise ConfigError(f"env.name: {_catalog().unknown_message(name, env_names())}")

    applied = apply_paper_smoothing(cfg)
    if applied:
        settings = ", ".join(f"smooth.{k}={v}" for k, v in applied.items())
        print(f"{settings}: the paper's setting for {cfg.env.name} (Table 1); set {settings.split('=')[0]}=<value> "
              "to change it", flush=True)
    smooth = OmegaConf.to_container(cfg.smooth, resolve=True)
    kernel_params = {k: v for k, v in smooth.items() if k not in ("kernel", "gamma", "boundary")}
    try:  # the kernel and its parameters, as RewardSmoother checks them first
        light_module("smoothing", "kernels").make_kernel(smooth.get("kernel", "gaussian"), **kernel_params)
    except (ValueError, TypeError) as e:
        raise ConfigError(f"smooth: {e}") from e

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
    if str(cfg.get("resume", "auto")) not in RESUME_MODES:
        raise ConfigError(f"resume: expected one of {_allowed(RESUME_MODES)}, got {cfg.get('resume')!r}")
    try:
        loggers = light_module("backends/common", "run_logger")._parse_backends(cfg.logger)
    except ValueError as e:
        raise ConfigError(str(e)) from e
    if "wandb" in loggers and importlib.util.find_spec("wandb") is None:
        raise ConfigError("logger: 'wandb' needs the wandb package (pip install wandb); allowed values here: csv, tensorboard")
    accepted = cfg.algo.get("observations")
    if accepted is not None:
        bad = [k for k in accepted if k not in OBSERVATION_KEYS]
        if bad:
            raise ConfigError(f"algo.observations: unknown {bad}; allowed values: {_allowed(OBSERVATION_KEYS)}")


def validate(cfg: DictConfig, build_env: bool = True) -> Callable:
    """Check ``cfg`` completely before training; return the backend's train function.

    First :func:`check_config` (nothing imported but this checkout's torch-free modules), then
    what needs the backend, torch or the env: ``algo.entry``, the whole smoother, ``replay``,
    ``device`` and the observation kinds the env provides. Raises :class:`ConfigError` naming
    the offending key and the allowed values. Resolves ``device: auto`` in place.
    ``build_env=False`` skips the observation-kind check, which constructs the env once.
    """
    check_config(cfg, build_env)
    train = resolve_entry(cfg)
    from dreamsmooth import RewardSmoother

    try:
        RewardSmoother(**OmegaConf.to_container(cfg.smooth, resolve=True))
    except (ValueError, TypeError) as e:
        raise ConfigError(f"smooth: {e}") from e
    try:  # replay.* (sparse-reward oversampling, backends/common/sparse_sampler.py); its messages name the key
        from dreamsmooth.backends.common.sparse_sampler import from_config

        from_config(OmegaConf.to_container(cfg.replay, resolve=True) if cfg.get("replay") is not None else None)
    except ValueError as e:
        raise ConfigError(str(e)) from e
    device = resolve_device(str(cfg.device))
    with open_dict(cfg):
        cfg.device = device
    if build_env:
        accepted = cfg.algo.get("observations")
        provided = observation_keys(cfg.env)
        if accepted is not None and not set(provided) & set(accepted):
            raise ConfigError(
                f"env: {cfg.env.name} provides observations {provided}, but algo {cfg.algo.name} "
                f"accepts algo.observations = {list(accepted)}; choose an env with one of these "
                f"(e.g. the -pixel variant) or another algo"
            )
    return train


# ---------------------------------------------------------------------------- run directory

#: ``resume`` values (conf/config.yaml)
RESUME_MODES = ("auto", "restart")
#: what ``resume=restart`` leaves in place: Hydra's files of the current start, the lock, the archive
KEEP_ON_RESTART = (".hydra", ".lock", "archive", "run.log")


def write_atomic(path: pathlib.Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file (fsynced, then renamed over ``path``):
    a crash leaves the old file or the new one, never half of one."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    from dreamsmooth.backends.common.checkpoint import fsync_dir

    fsync_dir(path.parent)


def _has_rows(path: pathlib.Path) -> bool:
    """Whether a metrics.csv holds anything besides its header line."""
    try:
        with open(path, "rb") as f:
            f.readline()
            return bool(f.read(1 << 16).strip())
    except OSError:
        return False


def _restart_advice(run_dir: pathlib.Path) -> str:
    return (f"pass a new run dir (hydra.run.dir=<dir>), or resume=restart to move {run_dir}'s files into "
            f"{run_dir}/archive/<time>/ and start a new run there (nothing is deleted)")


def archive_run(run_dir: pathlib.Path, keep=KEEP_ON_RESTART) -> pathlib.Path | None:
    """``resume=restart``: move everything in ``run_dir`` except ``keep`` into
    ``run_dir/archive/<YYYYmmdd-HHMMSS>/`` (renames, nothing copied or deleted); returns that
    folder, or ``None`` when there was nothing to move."""
    entries = sorted(p for p in run_dir.iterdir() if p.name not in keep) if run_dir.is_dir() else []
    if not entries:
        return None
    stamp = time.strftime("%Y%m%d-%H%M%S")
    target = run_dir / "archive" / stamp
    n = 1
    while target.exists():
        target, n = run_dir / "archive" / f"{stamp}-{n}", n + 1
    target.mkdir(parents=True)
    for p in entries:
        os.replace(p, target / p.name)
    return target


def prepare_run_dir(cfg: DictConfig, run_dir: pathlib.Path) -> bool:
    """Check that ``run_dir`` can hold this run, then write ``run_dir/config.yaml`` (atomically);
    return True when ``run_dir`` already holds this run (its config.yaml exists).

    Refused with a :class:`ConfigError` that names the key or file and a way out that loses
    nothing: a run dir whose config.yaml records another run (the differing algo/env/smooth/
    seed/replay keys, :data:`IDENTITY_KEYS`), a checkpoint beside a missing, empty or unreadable
    config.yaml (nothing tells which run it is), metrics (``metrics.csv`` rows) without a
    checkpoint (an earlier run's, which a new run would overwrite), and a budget ``steps`` below the
    agent step the run's checkpoint reached.
    """
    from dreamsmooth.backends.common import checkpoint

    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / "config.yaml"
    has_checkpoint = bool(checkpoint.generations(run_dir))
    old = None
    if path.exists():
        try:
            old = OmegaConf.load(path) if path.read_text().strip() else None
        except Exception as e:  # noqa: BLE001 - a damaged yaml: refused below when a checkpoint needs it
            if has_checkpoint:
                raise ConfigError(f"{path} cannot be read ({type(e).__name__}: {e}), so nothing tells which run "
                                  f"the checkpoint in {run_dir} belongs to: restore it from a backup (Hydra keeps "
                                  f"a copy in {run_dir}/.hydra/config.yaml), or {_restart_advice(run_dir)}") from None
        if old is not None and not isinstance(old, DictConfig):
            old = None
    resumed = old is not None
    if has_checkpoint and old is None:
        raise ConfigError(f"{path} is missing or empty beside the checkpoint in {run_dir}, so nothing tells which run "
                          f"that checkpoint belongs to (resuming it under this config could mix two runs): restore "
                          f"{path} from a backup (Hydra keeps a copy of the composed config in "
                          f"{run_dir}/.hydra/config.yaml), or {_restart_advice(run_dir)}")
    if old is not None:
        # a subtree the old run did not record (``replay`` before it existed) is not compared
        keys = [key for key in IDENTITY_KEYS if key in old]
        new_flat = {k: v for key in keys if key in cfg for k, v in _flat(cfg[key], f"{key}.").items()}
        old_flat = {k: v for key in keys if key in old for k, v in _flat(old[key], f"{key}.").items()}
        diff = sorted(k for k in set(new_flat) | set(old_flat) if new_flat.get(k) != old_flat.get(k))
        if diff:
            details = "; ".join(f"{k}: {old_flat.get(k)!r} -> {new_flat.get(k)!r}" for k in diff)
            back = " ".join(f"{k}={old_flat[k]}" for k in diff if k in old_flat and not isinstance(old_flat[k], dict))
            raise ConfigError(
                f"{run_dir} holds a different run ({details}); to resume it run with its settings"
                + (f" ({back})" if back else "") + f", or {_restart_advice(run_dir)}")
    if not has_checkpoint and _has_rows(run_dir / "metrics.csv"):
        raise ConfigError(f"{run_dir} holds metrics from an earlier run ({run_dir / 'metrics.csv'}) but no checkpoint "
                          f"to resume it from, and a new run would overwrite them: {_restart_advice(run_dir)}")
    reached = checkpoint.saved_step(run_dir) if has_checkpoint else None
    if reached is not None and int(cfg.steps) < int(reached):
        raise ConfigError(f"steps: {run_dir} holds a run that reached agent step {reached}, beyond steps={cfg.steps}: "
                          f"pass steps>={reached} to resume it (at steps={reached} a finished run only writes its "
                          f"results again), or {_restart_advice(run_dir)}")
    write_atomic(path, OmegaConf.to_yaml(cfg, resolve=True))
    return resumed


# ---------------------------------------------------------------------------- progress

# the bar (a terminal) or the plain lines (a log, a sweep job): dreamsmooth.backends.common.progress.Display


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


def start_line(cfg: DictConfig, run_dir: pathlib.Path, resume_step: int | None) -> str:
    """The one line a run prints when it starts: what it trains, where, and whether it resumes."""
    params = ", ".join(f"{k}={v}" for k, v in cfg.smooth.items() if k != "kernel")
    smooth = f"{cfg.smooth.kernel}({params})" if params else str(cfg.smooth.kernel)
    state = "new run" if resume_step is None else f"resuming from agent step {resume_step} of {cfg.steps}"
    return (f"dreamsmooth: algo={cfg.algo.name} env={cfg.env.name} smooth={smooth} seed={cfg.seed} "
            f"device={cfg.device} run dir: {run_dir} ({state})")


def run(cfg: DictConfig, run_dir: str | pathlib.Path) -> dict[str, float]:
    """Validate ``cfg``, then train (or resume) the run in ``run_dir``; returns train()'s metrics."""
    run_dir = pathlib.Path(run_dir)
    train = validate(cfg)
    from dreamsmooth.backends.common import checkpoint, progress
    from dreamsmooth.backends.common.run_lock import RunLock

    with RunLock(run_dir):  # no other process is using the run dir while it is checked or archived
        if str(cfg.get("resume", "auto")) == "restart":
            archived = archive_run(run_dir)
            if archived is not None:
                print(f"resume=restart: the earlier run's files are in {archived}", flush=True)
        prepare_run_dir(cfg, run_dir)
    resumed = checkpoint.exists(run_dir)
    start = (checkpoint.saved_step(run_dir) or 0) if resumed else 0
    print(start_line(cfg, run_dir, start if resumed else None), flush=True)
    in_sweep = bool(os.environ.get(SWEEP_RECORD_ENV))  # sweep jobs: one plain line each, named by run dir
    bar = progress.Display(int(cfg.steps), start, enabled=bool(cfg.get("progress", True)),
                           name=run_dir.name if in_sweep else None)
    previous = progress.set_reporter(bar)
    started, status = time.time(), "failed"
    try:
        final = train(cfg, run_dir) or {}
        status = "finished"
    except KeyboardInterrupt as e:  # a deliberate stop (the loop's Interrupted: checkpointed)
        name = getattr(e, "signal_name", None)
        status = f"stopped by {name}" if name else "stopped by a second SIGINT (no checkpoint written)"
        raise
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


#: what Hydra writes into ``.hydra/`` when a job starts
HYDRA_FILES = ("config.yaml", "hydra.yaml", "overrides.yaml")
#: environment variable naming the file where the jobs of a sweep record their outcome (:func:`cli`)
SWEEP_RECORD_ENV = "DREAMSMOOTH_SWEEP_RECORD"
log = logging.getLogger("benchmarks.run")


def is_hydra_stub(run_dir: str | pathlib.Path, job_log: str) -> bool:
    """Whether ``run_dir`` holds nothing but what Hydra wrote as this job started: ``.hydra/``
    with its own files and an empty ``job_log``. Checked when the job starts, so that a config
    error removes only a directory this start created, never a folder that held anything before."""
    try:
        entries = list(pathlib.Path(run_dir).iterdir())
        for p in entries:
            if p.name == ".hydra" and p.is_dir():
                if any(q.name not in HYDRA_FILES for q in p.iterdir()):
                    return False
            elif not (p.name == job_log and p.is_file() and p.stat().st_size == 0):
                return False
    except OSError:
        return False
    return True


def record_job(run_dir, status: str, error: str = "") -> None:
    """Append this sweep job's outcome to the sweep's record (:func:`cli`), if there is one."""
    path = os.environ.get(SWEEP_RECORD_ENV)
    if not path:
        return
    hc = HydraConfig.get()
    line = json.dumps({"num": hc.job.num, "overrides": list(hc.overrides.task), "dir": str(run_dir),
                       "log": str(pathlib.Path(run_dir) / f"{hc.job.name}.log"), "status": status, "error": error})
    try:
        with open(path, "a") as f:
            f.write(line + "\n")
    except OSError:  # a job on another host (SLURM): its outcome is in its own log
        pass


#: refusals of a run besides :class:`ConfigError`, reported as config errors: (module, exception class)
REFUSALS = (("dreamsmooth.backends.common.run_identity", "RunIdentityError"),
            ("dreamsmooth.backends.common.run_lock", "RunDirLocked"))


def refusals() -> tuple[type[BaseException], ...]:
    """:class:`ConfigError` and the :data:`REFUSALS` whose modules are imported (an exception of a
    module not imported cannot have been raised), so that a config error imports nothing more."""
    found = [getattr(sys.modules[module], name) for module, name in REFUSALS if module in sys.modules]
    return (ConfigError, *found)


@hydra.main(config_path="conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> dict[str, float] | None:
    from hydra.types import RunMode

    hc = HydraConfig.get()
    run_dir = hc.runtime.output_dir
    stub = is_hydra_stub(run_dir, f"{hc.job.name}.log")  # before this job writes anything
    sweep = hc.mode == RunMode.MULTIRUN
    job = contextlib.nullcontext()
    if sweep and os.environ.get(SWEEP_RECORD_ENV):  # the sweep's parent forwards SIGINT/SIGTERM to this job
        from dreamsmooth.backends.common import interrupt

        job = interrupt.SweepJob(os.environ[SWEEP_RECORD_ENV] + ".jobs")
        if job.sweep_stopped():
            if stub:
                remove_stub_run_dir(run_dir)
            record_job(run_dir, "not started", "the sweep was stopped before this job started")
            return None
    try:
        with job:
            final = run(cfg, run_dir)
    except refusals() as e:
        message = f"config error: {e}"
        if sweep:  # this job fails alone; a SystemExit would stop the launcher's other jobs too
            log.error(message)
            record_job(run_dir, "failed", message)
            return None
        if stub:
            remove_stub_run_dir(run_dir)
        print(message, file=sys.stderr)
        raise SystemExit(2) from None
    except KeyboardInterrupt as e:  # the loop checkpoints on SIGINT/SIGTERM and says so
        print(f"\ninterrupted: {e}" if str(e) else "\ninterrupted", file=sys.stderr)
        if sweep:  # the launcher's worker returns; the parent reports every job
            record_job(run_dir, "stopped", str(e) or "interrupted (no checkpoint written)")
            return None
        # everything is written and closed: run the exit handlers (multiprocessing's release its
        # semaphores, logging flushes) and exit, skipping the interpreter's teardown of
        # torch/MuJoCo (seconds), so that Ctrl-C ends the process within seconds
        import atexit

        atexit._run_exitfuncs()
        sys.stdout.flush(), sys.stderr.flush()
        os._exit(130)
    except Exception as e:
        if sweep:
            record_job(run_dir, "failed", f"{type(e).__name__}: {e}")
        raise
    if sweep:
        record_job(run_dir, "finished")
    return final


def sweep_summary(record: str | pathlib.Path) -> list[dict]:
    """Print the outcome of a sweep's jobs from its record (one JSON line per job) to stderr;
    returns the failed jobs."""
    jobs = []
    try:
        lines = pathlib.Path(record).read_text().splitlines()
    except OSError:
        lines = []
    for line in lines:
        try:
            jobs.append(json.loads(line))
        except ValueError:
            continue
    jobs.sort(key=lambda j: j.get("num", 0))
    stopped = [j for j in jobs if j.get("status") in ("stopped", "not started")]  # a SIGINT/SIGTERM: resumable
    failed = [j for j in jobs if j.get("status") not in ("finished", "stopped", "not started")]
    if not jobs:
        return failed
    print(f"sweep: {len(jobs) - len(failed) - len(stopped)} of {len(jobs)} jobs finished"
          + (f", {len(stopped)} stopped" if stopped else "") + (f", {len(failed)} failed:" if failed else ""),
          file=sys.stderr)
    for j in stopped:
        print(f"  job #{j.get('num')} ({' '.join(j.get('overrides', []))}) {j.get('status')}: {j.get('error')}",
              file=sys.stderr)
    for j in failed:
        print(f"  job #{j.get('num')} ({' '.join(j.get('overrides', []))}) failed: {j.get('error')} "
              f"[its log: {j.get('log')}]", file=sys.stderr)
    return failed


# ---------------------------------------------------------------------------- command line

#: The config groups the command line picks with ``group=option``.
GROUPS = ("algo", "env", "smooth", "experiment")


def group_options(group: str) -> list[str]:
    """The options of config group ``group`` (``algo``, ``env``, ``smooth``, ``experiment``: the
    paper's figures, ``+experiment=<name>``)."""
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
                if key == "env":  # ranked within the family the name's prefix selects (catalog.suggestion)
                    hint = _catalog().suggestion(choice, options)
                    extra = " (other DMC/Atari/Meta-World tasks: env.name=<name>)"
                else:
                    close = _catalog().closest(choice, options)
                    hint, extra = (f"closest: {', '.join(close)}" if close else "no options"), ""
                return (f"config error: {arg.partition('=')[0]}={choice} is not an option ({hint}); "
                        f"all {len(options)}: python benchmarks/run.py --list {key}{extra}")
    return None


def list_text(groups=GROUPS, width: int = 100) -> str:
    """``--list``: every option of each of ``groups``, under a line naming how to pick one."""
    import textwrap

    lines = []
    for group in groups:
        options = group_options(group)
        how = "+experiment=<name>" if group == "experiment" else f"{group}=<name>"
        lines.append(f"{group} ({how}, {len(options)}):")
        lines += textwrap.wrap(", ".join(options), width, initial_indent="  ", subsequent_indent="  ",
                               break_on_hyphens=False)
    return "\n".join(lines)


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
        "  +experiment=<name>  a paper figure's config (conf/experiment/); every group's options: --list",
        "Every group's options and the config (with the overrides given) follow; Hydra's own flags: --hydra-help.",
        "",
    ])


def help_text(overrides: list[str]) -> str:
    """``--help``: :func:`usage`, every option of the command line's groups (:func:`list_text`) and the
    config composed with ``overrides``. Hydra's own ``--help`` lists the groups by copying its whole
    config store once per group (about a second per hundred envs); this composes once."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3", job_name="run"):
        cfg = compose(config_name="config", overrides=overrides)
    return "\n".join([usage(), "== Configuration groups ==", list_text(), "", "== Config ==",
                       OmegaConf.to_yaml(cfg)])


def _interrupt_module():
    """backends/common/interrupt.py (standard library only) loaded by path, without torch: the
    sweep's parent only forwards signals to its jobs."""
    name = "dreamsmooth_sweep_interrupt"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, HERE.parent / "backends" / "common" / "interrupt.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        sys.modules[name] = module
    return sys.modules[name]


def cli(argv: list[str]) -> None:
    """``--list [<group>]``, the usage lines before ``--help``, and one line for an unknown option;
    everything else is Hydra's ``main``."""
    if argv[:1] == ["--list"]:
        if len(argv) == 1:
            print(list_text())
            return
        group = argv[1]
        if group not in GROUPS or len(argv) > 2:
            print(f"usage: python benchmarks/run.py --list [{'|'.join(GROUPS)}]", file=sys.stderr)
            raise SystemExit(2)
        print("\n".join(group_options(group)))
        return
    line = unknown_choice(argv)
    if line is not None:
        print(line, file=sys.stderr)
        raise SystemExit(2)
    if "--help" in argv or "-h" in argv:
        print(help_text([a for a in argv if not a.startswith("-")]), end="", flush=True)
        return
    if not any(a in ("-m", "--multirun") for a in argv):
        main()
        return
    # a sweep: each job records its outcome; a job's config error fails that job alone
    fd, record = tempfile.mkstemp(prefix="dreamsmooth-sweep-", suffix=".jsonl")
    os.close(fd)
    os.environ[SWEEP_RECORD_ENV] = record
    parent = _interrupt_module().SweepParent(record + ".jobs")
    try:
        with parent:  # SIGINT/SIGTERM: every job stops with its checkpoint; this process waits for them
            main()
    finally:
        failed = sweep_summary(record)
        os.unlink(record)
    if parent.signal_name is not None:
        print(f"sweep: stopped by {parent.signal_name}; run the same command again to resume the stopped jobs",
              file=sys.stderr)
        raise SystemExit(130)
    if failed:
        raise SystemExit(f"sweep: job(s) {', '.join('#' + str(j.get('num')) for j in failed)} failed (see above)")


if __name__ == "__main__":
    cli(sys.argv[1:])
