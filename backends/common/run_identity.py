"""A run's identity: the settings that decide what a run dir's checkpoint computes, so that a
checkpoint is only ever resumed by the run that wrote it.

The identity (:func:`run_identity`) is a flat dict of the keys a resumed run must share with the
run that wrote the checkpoint: ``algo.name``, ``algo.preset``, ``env.name``, ``env.options`` (the
whole mapping), ``env.record_state`` (where true), every ``smooth.*`` key, ``seed`` and the ``replay.*`` settings (absent ones at
their defaults). The training loop stores it in every checkpoint (``state["identity"]``) and
:func:`check_resume` compares it with the resuming run's config before any state is loaded: a
difference raises :class:`RunIdentityError` naming each differing key with both values, and for a
checkpoint of another algorithm which algorithm wrote it.

A checkpoint written before identities were recorded (no ``"identity"`` key) is resumed only if
``run_dir/config.yaml`` (the harness writes it) exists and holds the same identity as the
resuming config; otherwise nothing tells which run it belongs to, and it is refused.

Every error says how to go on without losing anything: resume with the checkpoint's settings,
use a new run dir, or (benchmarks/run.py) ``resume=restart``, which moves the run dir's files into
``run_dir/archive/<time>/`` and starts a new run there.
"""

from __future__ import annotations

import pathlib
from collections.abc import Mapping

from .config import ReplayConfig, cfg_get, plain as _plain

#: ``replay.*`` values of a config that does not set them (their one definition: config.ReplayConfig)
REPLAY_DEFAULTS = ReplayConfig().as_dict()
#: the file the harness writes beside the checkpoint (benchmarks/run.py)
CONFIG_FILE = "config.yaml"


class RunIdentityError(ValueError):
    """A run dir's checkpoint belongs to another run; the message names the differing keys."""


def run_identity(cfg) -> dict:
    """The identity of the run ``cfg`` describes (the harness config: ``DictConfig`` or ``dict``):
    ``{"algo.name": ..., "algo.preset": ..., "env.name": ..., "env.options": {...}, "seed": ...,
    "smooth.<key>": ..., "replay.<key>": ...}``, plain Python values."""
    algo = _plain(cfg_get(cfg, "algo", {})) or {}
    env = _plain(cfg_get(cfg, "env", {})) or {}
    if isinstance(env, str):
        env = {"name": env}
    smooth = _plain(cfg_get(cfg, "smooth", {})) or {"kernel": "none"}
    replay = {**REPLAY_DEFAULTS, **{k: v for k, v in (_plain(cfg_get(cfg, "replay", {})) or {}).items()
                                    if v is not None}}
    out = {"algo.name": algo.get("name"), "algo.preset": algo.get("preset"),
           "env.name": env.get("name"), "env.options": dict(env.get("options") or {}),
           "seed": int(cfg_get(cfg, "seed", 0))}
    if env.get("record_state"):  # only when set: the identity of every other run is as before (record_state.py)
        out["env.record_state"] = True
    out.update({f"smooth.{k}": v for k, v in sorted(smooth.items())})
    out.update({f"replay.{k}": v for k, v in sorted(replay.items())})
    return out


def differences(saved: Mapping, current: Mapping) -> list[tuple[str, object, object]]:
    """``[(key, saved value, current value)]`` for every identity key whose values differ (a key
    one side lacks counts as ``None``), sorted by key, ``algo.name`` first."""
    keys = sorted(set(saved) | set(current), key=lambda k: (k != "algo.name", k))
    return [(k, saved.get(k), current.get(k)) for k in keys if saved.get(k) != current.get(k)]


def _way_out(run_dir: pathlib.Path, diff: list[tuple[str, object, object]]) -> str:
    settings = " ".join(f"{k}={v}" for k, v, _ in diff if k != "algo.name" and not isinstance(v, dict))
    resume = f"run with the checkpoint's settings ({settings}) to resume it, " if settings else ""
    return (f"{resume}pass a new run dir (hydra.run.dir=<dir>), or pass resume=restart (benchmarks/run.py) to "
            f"move {run_dir}'s files into {run_dir}/archive/<time>/ and start a new run there; nothing is deleted")


def mismatch_message(run_dir, diff: list[tuple[str, object, object]], what: str = "its checkpoint") -> str:
    """The error for a run dir whose ``what`` holds the identity ``diff`` differs from."""
    run_dir = pathlib.Path(run_dir)
    details = "; ".join(f"{k}: {old!r} ({what}) vs {new!r} (this run)" for k, old, new in diff)
    head = f"{run_dir} holds another run ({details})"
    if diff and diff[0][0] == "algo.name":
        head = (f"{run_dir}'s checkpoint was written by algo {diff[0][1]!r}, not by this run's algo "
                f"{diff[0][2]!r} ({details})")
    why = ("resuming would mix two smoothings in one replay buffer" if any(k.startswith("smooth.") for k, _, _ in diff)
           else "resuming would continue that run under this run's settings")
    return f"{head}: {why}; " + _way_out(run_dir, diff)


def check_resume(state: Mapping, cfg, run_dir) -> None:
    """Raise :class:`RunIdentityError` unless the checkpoint ``state`` of ``run_dir`` was written
    by the run ``cfg`` describes (module docstring); a checkpoint without a recorded identity is
    compared with ``run_dir/config.yaml`` instead, and refused without one."""
    run_dir = pathlib.Path(run_dir)
    current = run_identity(cfg)
    saved = state.get("identity") if isinstance(state, Mapping) else None
    if isinstance(saved, Mapping):
        diff = differences(saved, current)
        if diff:
            raise RunIdentityError(mismatch_message(run_dir, diff))
        return
    path = run_dir / CONFIG_FILE
    recorded = None
    try:
        from omegaconf import OmegaConf

        recorded = OmegaConf.load(path) if path.is_file() and path.read_text().strip() else None
    except Exception:  # noqa: BLE001 - any unreadable config.yaml is "no record"
        recorded = None
    if recorded is None or not isinstance(_plain(recorded), Mapping) or "algo" not in recorded:
        raise RunIdentityError(
            f"{run_dir}'s checkpoint records no run identity (it predates them) and {path} is missing or empty, "
            f"so nothing tells which run the checkpoint belongs to: restore {path} from a backup (Hydra keeps a "
            f"copy of the composed config in {run_dir}/.hydra/config.yaml), " + _way_out(run_dir, []))
    diff = differences(run_identity(recorded), current)
    if diff:
        raise RunIdentityError(mismatch_message(run_dir, diff, what=str(path)))
