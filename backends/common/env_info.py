"""What an agent reads from an env before building its networks: the observation kind
(``"observation"`` vector or ``"pixels"`` uint8 [3, 64, 64], used alone) and the episode length
(for the discount heuristic and the seed steps). Used by both TD-MPC backends; the envs
themselves come from the training loop (:func:`dreamsmooth.envs.make`)."""

from __future__ import annotations

from typing import Any

from torchrl.envs import EnvBase

from .torchrl_private import wrapped_env

PIXEL_SHAPE = (3, 64, 64)


def observation_info(env: EnvBase) -> tuple[bool, int | None]:
    """``(pixels, obs_dim)``: pixels if the env has a ``"pixels"`` entry (used alone, shape
    :data:`PIXEL_SHAPE`), else the size of its ``"observation"`` vector."""
    spec = env.observation_spec
    if "pixels" in spec.keys():
        shape = tuple(spec["pixels"].shape[-3:])
        if shape != PIXEL_SHAPE:
            raise ValueError(f"the TD-MPC pixel encoders expect pixels {list(PIXEL_SHAPE)}, got {list(shape)}")
        return True, None
    if "observation" not in spec.keys():
        raise ValueError("env must provide 'observation' or 'pixels'")
    return False, int(spec["observation"].shape[-1])


def episode_length(env: EnvBase, name: str = "", options: dict | None = None) -> int | None:
    """Best-effort fixed episode length in agent steps (for the discount heuristic and seed
    steps), or ``None`` when the env does not say."""
    if name.startswith("dmc-"):  # dm_control suite: 1000 control steps / action repeat
        try:
            from dreamsmooth.envs import dmc as ds_dmc
            repeat = int((options or {}).get("action_repeat", ds_dmc.ACTION_REPEAT))
        except (ImportError, AttributeError):
            repeat = int((options or {}).get("frame_skip", 1))
        return 1000 // max(repeat, 1)
    for attr in ("max_episode_steps", "episode_length"):
        v = getattr(env, attr, None)
        if isinstance(v, int) and v > 0:
            return v
    base: Any = env
    while hasattr(base, "base_env"):
        base = base.base_env
    for attr in ("max_episode_steps", "episode_length", "_max_episode_steps"):
        v = getattr(base, attr, None)
        if isinstance(v, int) and v > 0:
            return v
    inner = wrapped_env(base)
    spec = getattr(inner, "spec", None)  # gymnasium
    if spec is not None and getattr(spec, "max_episode_steps", None):
        return int(spec.max_episode_steps)
    try:  # dm_control (its step limit has no public accessor)
        limit = inner._step_limit
        if limit and limit != float("inf"):
            return int(limit)
    except (AttributeError, TypeError, ValueError, OverflowError):
        pass
    return None
