"""Name -> environment family dispatch for :func:`dreamsmooth.envs.make`."""

from __future__ import annotations

import importlib

from . import catalog
from .catalog import FAMILIES as _FAMILIES
from .common import EXTRA_HINT, UnknownEnvironmentError, as_env


def family(name: str) -> str:
    """The family module that builds environment ``name`` (``dmc`` for ``dmc-walker-walk``).

    An unknown name raises :class:`UnknownEnvironmentError` with the closest registered names:
    within the family its prefix selects (``dmc-cartpol-swingup``: the closest ``dmc-*`` tasks),
    otherwise the closest of all and the list of families (:func:`.catalog.suggestion`)."""
    if not isinstance(name, str):
        raise TypeError(f"environment names are strings, got {type(name).__name__}")
    fam = catalog.family_of(name)
    if fam is not None:
        return fam
    raise UnknownEnvironmentError(
        f"{catalog.unknown_message(name, _known_names())}; see dreamsmooth.envs.names(). "
        f"(The environments themselves need the optional extra: {EXTRA_HINT})"
    )


def _known_names() -> list[str]:
    listed = catalog.listed_names()
    return listed if listed is not None else names()


def _module(fam: str):
    return importlib.import_module(f"{__package__}.{fam}")


def make(name: str, **options):
    """Builds environment ``name`` as a torchrl ``EnvBase`` (see package docs)."""
    fam = family(name)
    try:
        env = _module(fam).make(name, **options)
    except UnknownEnvironmentError as e:  # a task, game or variant the family does not have
        raise UnknownEnvironmentError(f"{e}; {catalog.suggestion(name, _known_names())}") from None
    return as_env(env, name, options)


def reward_sources(name: str) -> list[str]:
    """Sparse-reward source names of ``name``; index = id in ("next", "reward_source")."""
    fam = family(name)
    return _module(fam).reward_sources(name)


def task_metrics(name: str):
    """The :class:`~.scoring.TaskMetrics` of ``name``: what ``eval/score`` and
    ``eval/<subtask>`` mean for it (Hand goals, RoboDesk tasks, the Crafter score, Meta-World
    success; the raw return for DMC, Atari and the families without a ``task_metrics``)."""
    fam = family(name)
    factory = getattr(_module(fam), "task_metrics", None)
    if factory is None:
        from .scoring import ReturnMetrics

        return ReturnMetrics()
    return factory(name)


def paper_smoothing(name: str, kernel: str) -> dict[str, object]:
    """The paper's smoothing parameters (Table 1, the Crafter appendix) for kernel ``kernel`` on
    env ``name``, e.g. ``{"alpha": 0.3}`` for ``("hand", "ema")``, ``{"sigma": 3.0}`` for any
    Gaussian. Kernels as in :data:`dreamsmooth.kernels.KERNEL_PARAMETERS`; a
    ``ValueError`` names the allowed kernels."""
    from dreamsmooth.kernels import KERNEL_PARAMETERS

    if kernel == "ema":
        family(name)  # an unknown name raises UnknownEnvironmentError, with the closest names
    return catalog.paper_smoothing(name, kernel, KERNEL_PARAMETERS)


#: Scripted behaviour policies, by env name (the state observation they read): module, class.
_SCRIPTED = {"robodesk": ("robodesk_scripted", "ScriptedDeskPolicy"), "hand": ("hand_scripted", "ScriptedHandPolicy")}


def scripted_policy(name: str, **options):
    """A scripted controller for env ``name`` with the agents' ``act`` / ``initial_state``
    protocol (the data of ``benchmarks/reward_prediction.py data=scripted``); ``options`` go to
    its constructor (e.g. ``noise``). A ``ValueError`` names the envs that have one."""
    family(name)  # an unknown name raises UnknownEnvironmentError
    if name not in _SCRIPTED:
        raise ValueError(f"env: no scripted policy for {name!r}; envs with one: {', '.join(sorted(_SCRIPTED))}")
    module, cls = _SCRIPTED[name]
    return getattr(importlib.import_module(f"{__package__}.{module}"), cls)(**options)


def names() -> list[str]:
    """Every registered name (DMC, Atari and Meta-World list their standard sets;
    ``make`` also accepts any other suite task / ALE game / Meta-World v3 task)."""
    out: list[str] = []
    for fam in _FAMILIES:
        out.extend(_module(fam).names())
    return out


def write_names_file(path=catalog.NAMES_FILE) -> None:
    """Write :func:`names` into ``path`` (``envs/names.json``), the list that
    :func:`.catalog.listed_names` reads without importing the family modules. Run it after a
    change to a family module: ``python -c "from dreamsmooth.envs import registry; registry.write_names_file()"``."""
    import pathlib

    path = pathlib.Path(path)
    path.write_text(catalog.names_file_text(names(), path.parent))
