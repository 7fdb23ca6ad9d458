"""Name -> environment family dispatch for :func:`dreamsmooth.envs.make`."""

from __future__ import annotations

import importlib

from .common import EXTRA_HINT, UnknownEnvironmentError, as_env

# family module, and how a name selects it
_EXACT = {
    "hand": "hand",
    "hand-pixel": "hand",
    "robodesk": "robodesk",
    "robodesk-pixel": "robodesk",
    "crafter": "crafter",
    "earthmoving": "earthmoving",
    "spike": "spike",
    "spike-pixel": "spike",
}
_PREFIX = {
    "dmc-": "dmc",
    "atari-": "atari",
    "metaworld-": "metaworld",
}
# The paper's Table 1 EMA coefficient where it is not the default 0.33 (Earthmoving, DMC).
_PAPER_EMA_ALPHA = {"hand": 0.3, "robodesk": 0.3, "crafter": 0.3, "atari": 0.3}
_FAMILIES = ("hand", "robodesk", "crafter", "dmc", "atari", "metaworld", "earthmoving", "spike")


def family(name: str) -> str:
    if not isinstance(name, str):
        raise TypeError(f"environment names are strings, got {type(name).__name__}")
    if name in _EXACT:
        return _EXACT[name]
    for prefix, fam in _PREFIX.items():
        if name.startswith(prefix) and len(name) > len(prefix):
            return fam
    raise UnknownEnvironmentError(
        f"unknown environment {name!r}. Known: hand, hand-pixel, robodesk, "
        "robodesk-pixel, crafter, earthmoving, spike, spike-pixel, dmc-<domain>-<task>[-pixel], "
        "atari-<game>, metaworld-<task>[-pixel]; see dreamsmooth.envs.names(). "
        f"(The environments themselves need the optional extra: {EXTRA_HINT})"
    )


def _module(fam: str):
    return importlib.import_module(f"{__package__}.{fam}")


def make(name: str, **options):
    """Builds environment ``name`` as a torchrl ``EnvBase`` (see package docs)."""
    fam = family(name)
    env = _module(fam).make(name, **options)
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

    if kernel not in KERNEL_PARAMETERS or kernel == "custom":
        allowed = ", ".join(k for k in KERNEL_PARAMETERS if k != "custom")
        raise ValueError(f"kernel: the paper has no settings for {kernel!r}; allowed values: {allowed}")
    params = dict(KERNEL_PARAMETERS[kernel])
    if kernel == "ema":
        params["alpha"] = _PAPER_EMA_ALPHA.get(family(name), params["alpha"])
    return params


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
