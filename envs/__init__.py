"""Environments for dreamsmooth: one name each, built as torchrl environments.

    from dreamsmooth.envs import make, names, reward_sources
    env = make("hand-pixel", fast_render=True, seed=0)
    td = env.rollout(10)
    td["next", "pixels"]          # uint8 [10, 3, 64, 64]
    td["next", "reward_source"]   # int64 [10, 1]; id into reward_sources("hand-pixel")
    task_metrics("hand").summarise(episodes)  # {"score": goals completed, "goal_0": % ...}

Conventions (every family):
  * "observation": float32 vector (state variants), "pixels": uint8 [3, 64, 64]
    (pixel variants, channels first);
  * ("next", "reward_source"): int64 [1] per step, 0 = no sparse reward, otherwise
    the index of the source in ``reward_sources(name)``;
  * episodes that end on a time limit are ``truncated`` (not ``terminated``);
    ``env.max_episode_steps`` is that limit in agent steps;
  * a missing optional package raises ``MissingDependencyError`` (an ImportError)
    that says ``pip install 'dreamsmooth[envs]'``; an unknown name raises
    ``UnknownEnvironmentError`` (a KeyError).

See envs/README.md for each family's protocol, observation/action specs,
reward sources and measured speeds.
"""

from .quiet import silence_third_party as _silence_third_party
from .rendering import configure_gl as _configure_gl

# gym's notice, dm_control's absl and torchrl's INFO lines: off before anything imports them.
_silence_third_party()

# MuJoCo and dm_control read MUJOCO_GL once, on import: choose it before either.
_configure_gl()

# torchrl (-> tensordict -> torch._dynamo -> triton) is imported before any EGL or
# OSMesa context exists: loading triton's LLVM after Mesa's llvmpipe has been
# initialised segfaults the process (seen with torch 2.15 / triton 3.9 / Mesa 22.3).
import torchrl  # noqa: E402,F401

from .common import (  # noqa: E402
    EXTRA_HINT,
    MissingDependencyError,
    ThresholdRewardSource,
    UnknownEnvironmentError,
)
from .registry import (  # noqa: E402
    family,
    make,
    names,
    paper_smoothing,
    reward_sources,
    scripted_policy,
    task_metrics,
)
from .rendering import FAST_RENDER_DOC, apply_fast_render, gl_backend  # noqa: E402

__all__ = [
    "make",
    "names",
    "reward_sources",
    "task_metrics",
    "paper_smoothing",
    "scripted_policy",
    "family",
    "MissingDependencyError",
    "UnknownEnvironmentError",
    "ThresholdRewardSource",
    "EXTRA_HINT",
    "FAST_RENDER_DOC",
    "apply_fast_render",
    "gl_backend",
]
