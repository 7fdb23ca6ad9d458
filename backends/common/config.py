"""The run's settings, read once: :class:`RunConfig` (the harness's top-level keys) and the helpers
every backend uses to build its own frozen settings dataclass from a preset and ``cfg.algo``.

The harness config may be an omegaconf ``DictConfig``, a ``dict`` or a plain object (tests build
all three); :func:`RunConfig.from_config` accepts each, checks every value and gives one frozen
object the training loop reads. Its defaults are the only defaults of these keys:
``benchmarks/conf/config.yaml`` restates them for Hydra and ``tests/test_run_config.py`` checks that
the two agree.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any


def cfg_get(cfg, key: str, default=None):
    """``cfg[key]`` (or ``cfg.key``), with ``default`` where it is missing or ``None``
    (a ``null`` in a backend's yaml means "use the preset's value")."""
    try:
        value = cfg.get(key, default)
    except AttributeError:
        value = getattr(cfg, key, default)
    return default if value is None else value


def plain(value):
    """``value`` with omegaconf containers turned into dicts and lists (resolved), and a plain
    object's attributes (``types.SimpleNamespace``, a dataclass) into a dict; other values unchanged."""
    try:
        from omegaconf import DictConfig, ListConfig, OmegaConf
    except ImportError:  # pragma: no cover - omegaconf is a dependency
        DictConfig = ListConfig = ()
    if isinstance(value, (DictConfig, ListConfig)):
        return OmegaConf.to_container(value, resolve=True)
    if isinstance(value, Mapping):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if hasattr(value, "__dict__") and not callable(value) and type(value).__module__ in ("types", "argparse"):
        return {k: plain(v) for k, v in vars(value).items()}
    return value


# ---------------------------------------------------------------------------- the run's settings

#: ``video`` values: the first evaluation episode as a video (:mod:`.video`)
VIDEO_MODES = ("auto", "true", "false")
#: ``resume`` values (benchmarks/run.py): ``auto`` resumes a run dir's checkpoint, ``restart`` first
#: moves the run dir's files into an archive
RESUME_MODES = ("auto", "restart")


@dataclass(frozen=True)
class EnvConfig:
    """``env``: a :func:`dreamsmooth.envs.make` name (or ``py:<module>:<factory>`` / ``gym:<id>``,
    :func:`.loop.make_env`) and its keyword options. ``record_state``: also store the env's state
    vector, unseen by the agent (:mod:`.record_state`; pixel envs with a state vector).
    ``workers``: the worker processes the training envs step in (:mod:`.env_pool`): ``0`` in this
    process, ``N`` (dividing ``algo.num_envs``), or ``"auto"``; the stored steps do not depend on it.
    ``overlap``: run the updates the update ratio owes after a chunk while the next chunk's envs
    step (:mod:`.loop`: one chunk of data lag, the same update count at every chunk's end).
    ``eval_worker`` (default true): with ``workers`` >= 1, the evaluation env steps in a worker
    process of its own (:func:`.env_pool.make_eval_env`); the evaluation's results do not depend
    on it."""

    name: str
    options: dict = field(default_factory=dict)
    record_state: bool = False
    workers: int | str = 0
    overlap: bool = False
    eval_worker: bool = True

    @property
    def eval_workers(self) -> int | str:
        """The ``workers`` setting the evaluation env follows (:func:`.env_pool.make_eval_env`):
        ``workers``, or ``0`` (this process) with ``eval_worker`` false."""
        return self.workers if self.eval_worker else 0

    def make_options(self) -> dict:
        """The options :func:`.loop.make_env` takes: ``options`` plus ``record_state`` when set."""
        return {**self.options, "record_state": True} if self.record_state else dict(self.options)


@dataclass(frozen=True)
class ReplayConfig:
    """``replay``: sparse-reward oversampling of the replay windows (:mod:`.sparse_sampler`, the
    paper's Fig. 10). ``oversample_sparse``: probability in [0, 1) that a window is drawn among those
    holding a step with ``|reward| >= sparse_threshold`` (0: uniform windows); ``sparse_reward``:
    ``smoothed`` or ``raw``, the reward that is thresholded."""

    oversample_sparse: float = 0.0
    sparse_threshold: float = 50.0
    sparse_reward: str = "smoothed"

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class RunConfig:
    """Every top-level setting of a run (what ``benchmarks/conf/config.yaml`` holds besides its
    groups), checked. Budgets and periods count *agent steps* (policy decisions of all envs
    together; ``env_steps`` in the logs are frames, agent steps x action repeat).

    - ``algo``: the backend's own keys (a plain dict; each backend builds its typed settings from
      it); ``env``: :class:`EnvConfig`; ``smooth``: :class:`dreamsmooth.RewardSmoother` keyword
      arguments (``{"kernel": "none"}`` when absent); ``replay``: :class:`ReplayConfig`.
    - ``seed``; ``steps`` the budget; ``eval_every`` / ``checkpoint_every`` periods (0: only at the
      end), ``log_every`` (>= 1); ``checkpoint_minutes`` a wall-clock checkpoint period;
      ``eval_episodes`` per evaluation.
    - ``device``: ``auto|cpu|cuda|cuda:N`` (resolved by :func:`.runtime.setup`); ``threads``: torch
      CPU threads (0: torch's default); ``logger``: ``csv``, ``tensorboard``, ``wandb`` or a list;
      ``video``: ``auto|true|false``.
    - ``progress`` / ``plot`` / ``resume``: the harness's progress bar, end-of-run plots and
      what it does with a run dir that holds a run (benchmarks/run.py).
    """

    env: EnvConfig
    algo: dict = field(default_factory=dict)
    smooth: dict = field(default_factory=lambda: {"kernel": "none"})
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    seed: int = 0
    steps: int = 8000
    eval_every: int = 2000
    eval_episodes: int = 2
    checkpoint_every: int = 2000
    checkpoint_minutes: float = 5.0
    log_every: int = 1000
    device: str = "auto"
    logger: str | tuple = "tensorboard"
    video: str = "auto"
    threads: int = 1
    progress: bool = True
    plot: bool = True
    resume: str = "auto"
    #: what benchmarks/plot.py writes on an experiment's figures (conf/experiment/*.yaml: the paper's
    #: figure, the settings not from the paper); training does not read it
    figure: dict = field(default_factory=dict)

    #: the top-level scalar keys (those with a default in this class and in the harness yaml)
    SCALAR_KEYS = ("seed", "steps", "eval_every", "eval_episodes", "checkpoint_every", "checkpoint_minutes",
                   "log_every", "device", "logger", "video", "threads", "progress", "plot", "resume")

    @property
    def sparse_threshold(self) -> float | None:
        """``algo.sparse_threshold``: the event threshold of the reward-prediction rates for envs
        without reward-source labels (``None``: the evaluation's default)."""
        value = self.algo.get("sparse_threshold")
        return None if value is None else float(value)

    @classmethod
    def from_config(cls, cfg) -> "RunConfig":
        """The :class:`RunConfig` of a harness config (``DictConfig``, ``dict`` or an object with
        attributes). A missing or ``null`` key takes its default; a value of the wrong type or out of
        range raises ``ValueError`` naming the key and the allowed values; unknown keys under
        ``replay`` too, and unknown top-level keys (Hydra's own ``hydra`` node aside)."""
        if isinstance(cfg, RunConfig):
            return cfg
        top = plain(cfg)
        if isinstance(top, Mapping):
            allowed = {f.name for f in dataclasses.fields(cls)}
            unknown = sorted(str(k) for k in top if k not in allowed and k != "hydra")
            if unknown:
                raise ValueError(f"unknown top-level keys {unknown}; allowed: {', '.join(sorted(allowed))}")
        get = lambda key: plain(cfg_get(cfg, key))  # noqa: E731
        env = get("env")
        if env is None:
            raise ValueError("env: missing; expected {name: <dreamsmooth.envs name>, options: {...}}")
        if isinstance(env, str):
            env = {"name": env}
        if not isinstance(env, Mapping) or not isinstance(env.get("name"), str) or not env.get("name"):
            raise ValueError(f"env.name: expected an environment name (a string), got {env!r}")
        unknown = sorted(set(env) - {"name", "options", "record_state", "workers", "overlap", "eval_worker"})
        if unknown:
            raise ValueError(f"env: unknown keys {unknown}; allowed: name, options, record_state, workers, overlap, "
                             "eval_worker")
        flags = {}
        for key, default in (("overlap", False), ("eval_worker", True)):
            flags[key] = default if env.get(key) is None else env[key]
            if not isinstance(flags[key], bool):
                raise ValueError(f"env.{key}: expected true or false, got {flags[key]!r}")
        workers = 0 if env.get("workers") is None else env["workers"]
        if workers != "auto" and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 0):
            raise ValueError(f"env.workers: expected an integer >= 0 or 'auto', got {workers!r}")
        record_state = False if env.get("record_state") is None else env["record_state"]
        if not isinstance(record_state, bool):
            raise ValueError(f"env.record_state: expected true or false, got {record_state!r}")
        options = env.get("options") or {}
        if not isinstance(options, Mapping):
            raise ValueError(f"env.options: expected a mapping of keyword arguments, got {options!r}")
        algo = get("algo") or {}
        if not isinstance(algo, Mapping):
            raise ValueError(f"algo: expected a mapping of the backend's keys, got {algo!r}")
        smooth = get("smooth") or {"kernel": "none"}
        if not isinstance(smooth, Mapping):
            raise ValueError(f"smooth: expected RewardSmoother keyword arguments (a mapping), got {smooth!r}")
        values: dict[str, Any] = dict(env=EnvConfig(str(env["name"]), dict(options), record_state, workers=workers,
                                                **flags), algo=dict(algo),
                                      smooth=dict(smooth), replay=_replay_config(get("replay")))
        figure = get("figure") or {}
        if not isinstance(figure, Mapping):
            raise ValueError(f"figure: expected a mapping (conf/experiment/*.yaml's figure block), got {figure!r}")
        values["figure"] = dict(figure)
        defaults = {f.name: f.default for f in dataclasses.fields(cls)}
        for key in cls.SCALAR_KEYS:
            value = get(key)
            values[key] = defaults[key] if value is None else value
        for key, minimum in (("seed", 0), ("steps", 1), ("eval_every", 0), ("eval_episodes", 1),
                             ("checkpoint_every", 0), ("log_every", 1), ("threads", 0)):
            values[key] = _integer(key, values[key], minimum)
        minutes = values["checkpoint_minutes"]
        if isinstance(minutes, bool) or not isinstance(minutes, (int, float)) or not minutes > 0:
            raise ValueError(f"checkpoint_minutes: must be a number > 0, got {minutes!r}")
        values["checkpoint_minutes"] = float(minutes)
        values["video"] = str(values["video"]).lower()  # a bool gives "true"/"false"
        if values["video"] not in VIDEO_MODES:
            raise ValueError(f"video: expected one of {', '.join(VIDEO_MODES)}, got {get('video')!r}")
        values["resume"] = str(values["resume"])
        if values["resume"] not in RESUME_MODES:
            raise ValueError(f"resume: expected one of {', '.join(RESUME_MODES)}, got {values['resume']!r}")
        for key in ("progress", "plot"):
            if not isinstance(values[key], bool):
                raise ValueError(f"{key}: expected true or false, got {values[key]!r}")
        from .run_logger import _parse_backends

        logger = values["logger"]
        _parse_backends(logger)  # raises naming logger and the allowed values
        values["logger"] = logger if isinstance(logger, str) else tuple(str(b) for b in logger)
        from .devices import resolve_device

        values["device"] = str(values["device"])
        resolve_device(values["device"])  # raises naming device and the allowed values
        return cls(**values)

    def as_dict(self) -> dict:
        """Plain values (``env``/``replay`` as dicts), e.g. to compare with a yaml."""
        return plain(self)


def _integer(key: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        if isinstance(value, float) and value.is_integer() and value >= minimum:
            return int(value)
        raise ValueError(f"{key}: must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _replay_config(replay) -> ReplayConfig:
    if replay is None:
        return ReplayConfig()
    if not isinstance(replay, Mapping):
        raise ValueError(f"replay: expected a mapping with keys {', '.join(_REPLAY_KEYS)}, got {replay!r}")
    unknown = sorted(set(replay) - set(_REPLAY_KEYS))
    if unknown:
        raise ValueError(f"replay: unknown keys {unknown}; allowed: {', '.join(_REPLAY_KEYS)}")
    defaults = ReplayConfig()
    values = {k: getattr(defaults, k) if replay.get(k) is None else replay[k] for k in _REPLAY_KEYS}
    fraction = values["oversample_sparse"]
    if isinstance(fraction, bool) or not isinstance(fraction, (int, float)) or not 0 <= fraction < 1:
        raise ValueError(f"replay.oversample_sparse must be a probability in [0, 1), got {fraction!r}")
    out = ReplayConfig(float(fraction), values["sparse_threshold"], str(values["sparse_reward"]))
    from .sparse_sampler import from_config

    from_config(out.as_dict())  # the sampler's own checks (threshold, sparse_reward), naming the key
    return out


_REPLAY_KEYS = tuple(f.name for f in dataclasses.fields(ReplayConfig))


# ---------------------------------------------------------------------------- backend settings

class Settings:
    """Mixin of the backends' frozen settings dataclasses (:class:`..tdmpc.presets.TdMpcConfig`,
    ...): ``replace``, ``as_dict`` (plain values, for checkpoints) and ``names``."""

    def replace(self, **changes):
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))


def preset_with_overrides(presets: dict[str, dict], algo_cfg, algo: str) -> tuple[str, dict]:
    """``(name, settings)``: the preset ``algo_cfg.preset`` (default ``tiny``) of ``presets`` with
    every non-null key of ``algo_cfg`` replacing the preset's value (omegaconf values as plain
    dicts and lists). The harness's shared keys (:data:`dreamsmooth.backends.registry.SHARED_ALGO_KEYS`)
    are skipped; an unknown preset raises ``ValueError`` and an unknown key ``KeyError``, both
    naming ``algo``'s allowed values."""
    from dreamsmooth.backends.registry import SHARED_ALGO_KEYS

    items = plain(algo_cfg) if algo_cfg is not None else {}
    items = dict(items or {})
    preset = items.get("preset") or "tiny"
    if preset not in presets:
        raise ValueError(f"unknown {algo} preset {preset!r}; choose from {sorted(presets)}")
    settings = dict(presets[preset])
    for k, v in items.items():
        if k in SHARED_ALGO_KEYS or v is None:
            continue
        if k not in settings:
            raise KeyError(f"unknown {algo} key algo.{k}; the {algo} settings are {sorted(settings)}")
        settings[k] = v
    return preset, settings
