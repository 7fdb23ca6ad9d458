"""Bounded continuous actions in [-1, 1], for agents whose policy acts there (TD-MPC, MBPO's SAC)."""

from __future__ import annotations

import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.transforms import ActionScaling, DoubleToFloat


def needs_unit_scaling(spec, algo: str) -> bool:
    """Whether the bounded continuous action ``spec`` differs from [-1, 1]; a ``ValueError`` naming
    ``algo`` for discrete or unbounded actions."""
    low, high = getattr(spec, "low", None), getattr(spec, "high", None)
    if low is None or not spec.dtype.is_floating_point:
        raise ValueError(f"{algo} needs bounded continuous actions, got {type(spec).__name__} ({spec.dtype})")
    if not torch.isfinite(low).all() or not torch.isfinite(high).all():
        raise ValueError(f"{algo} needs bounded continuous actions (finite low/high)")
    return not (torch.allclose(low, -torch.ones_like(low)) and torch.allclose(high, torch.ones_like(high)))


def unit_action_env(env, scale: bool):
    """``env`` with its actions mapped from [-1, 1] (torchrl's ``ActionScaling``) when ``scale``, and
    float32 observations (``DoubleToFloat``)."""
    env = env if isinstance(env, TransformedEnv) else TransformedEnv(env)
    if scale:
        env.append_transform(ActionScaling())
    env.append_transform(DoubleToFloat())
    return env
