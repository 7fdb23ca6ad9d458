"""DeepMind Control suite: ``dmc-<domain>-<task>`` and ``dmc-<domain>-<task>-pixel``.

Protocol (DreamerV3's ``dmc`` settings): action repeat 2 (torchrl ``frame_skip``,
rewards summed), the suite's own 1000-environment-step episodes (so 500 agent
steps), ended as *truncated* (dm_env discount 1 at the last step), 64x64 images
from camera 0 (camera 2 for quadruped).

Sparse-reward events: DMC has no labelled sources, so ``reward_source`` is 1 on
agent steps whose summed reward is ``>= sparse_threshold``; the default
threshold is ``0.5 * action_repeat`` (half the largest possible agent-step
reward, since suite rewards are in [0, 1] per environment step). In the 0/1
sparse tasks (cartpole-*_sparse, ball_in_cup-catch, reacher-*, ...) that is
every step at which the task is solved on at least one of the repeated steps.
"""

from __future__ import annotations

import collections

from torchrl.envs import (
    CatTensors,
    Compose,
    DMControlWrapper,
    DoubleToFloat,
    FlattenObservation,
    PermuteTransform,
    TransformedEnv,
)

from .common import ThresholdRewardSource, require
from .rendering import KeptCamera, apply_fast_render

ACTION_REPEAT = 2
IMAGE_SIZE = 64
DEFAULT_CAMERAS = {"quadruped": 2}

# DMC tasks for the aggregate panel (our choice: the paper does not name its seven, see envs/README.md)
# and the suite's sparse-reward tasks.
PAPER_TASKS = (
    "acrobot-swingup",
    "cartpole-swingup_sparse",
    "cheetah-run",
    "finger-turn_hard",
    "hopper-hop",
    "quadruped-run",
    "walker-run",
)
SPARSE_TASKS = (
    "cartpole-balance_sparse",
    "cartpole-swingup_sparse",
    "ball_in_cup-catch",
    "reacher-easy",
    "reacher-hard",
    "finger-turn_easy",
    "finger-turn_hard",
    "acrobot-swingup_sparse",
    "pendulum-swingup",
)
# dm_control.suite.BENCHMARKING (checked against the installed suite by the tests).
BENCHMARKING = (
    "acrobot-swingup", "acrobot-swingup_sparse", "ball_in_cup-catch",
    "cartpole-balance", "cartpole-balance_sparse", "cartpole-swingup",
    "cartpole-swingup_sparse", "cheetah-run", "finger-spin", "finger-turn_easy",
    "finger-turn_hard", "fish-upright", "fish-swim", "hopper-stand", "hopper-hop",
    "humanoid-stand", "humanoid-walk", "humanoid-run", "manipulator-bring_ball",
    "pendulum-swingup", "point_mass-easy", "reacher-easy", "reacher-hard",
    "swimmer-swimmer6", "swimmer-swimmer15", "walker-stand", "walker-walk",
    "walker-run",
)

REWARD_SOURCES = ["none", "reward_above_threshold"]


def _repeat_env(dm_env, repeat: int):
    """A dm_env that repeats each action ``repeat`` times (rewards summed).

    Used under dm_control's pixels wrapper so that an agent step renders one
    frame, not one per repeated physics step (torchrl's ``frame_skip`` would
    call the pixels wrapper, and so render, ``repeat`` times).
    """
    import dm_env as dm_env_lib

    class _Repeat(dm_env_lib.Environment):
        def __init__(self, env):
            self._env = env

        physics = property(lambda self: self._env.physics)
        task = property(lambda self: self._env.task)

        def reset(self):
            return self._env.reset()

        def step(self, action):
            reward, discount = 0.0, 1.0
            for _ in range(repeat):
                ts = self._env.step(action)
                reward += ts.reward or 0.0
                discount *= 1.0 if ts.discount is None else ts.discount
                if ts.last():
                    break
            return ts._replace(reward=reward, discount=discount)

        def observation_spec(self):
            return self._env.observation_spec()

        def action_spec(self):
            return self._env.action_spec()

        def reward_spec(self):
            return self._env.reward_spec()

        def discount_spec(self):
            return self._env.discount_spec()

        def close(self):
            return self._env.close()

    return _Repeat(dm_env)


def _pixels_env(env, *, pixels_only: bool, size: int, camera: int):
    """dm_control's pixels wrapper (observation ``"pixels"``, uint8 ``[size, size, 3]``, beside
    the state entries unless ``pixels_only``) rendering through a :class:`.rendering.KeptCamera`
    instead of ``Physics.render``'s new camera per frame (the same images)."""
    from dm_control.suite.wrappers import pixels as dm_pixels

    class _KeptCameraPixels(dm_pixels.Wrapper):
        def __init__(self):
            super().__init__(env, pixels_only=pixels_only,
                             render_kwargs={"height": size, "width": size, "camera_id": camera})
            self.camera = KeptCamera(size, size, camera)

        def _add_pixel_observation(self, time_step):  # dm_control's, with the kept camera
            if self._pixels_only:
                observation = collections.OrderedDict()
            elif self._observation_is_dict:
                observation = type(time_step.observation)(time_step.observation)
            else:
                observation = collections.OrderedDict([(dm_pixels.STATE_KEY, time_step.observation)])
            observation[self._observation_key] = self.camera.render(self._env.physics)
            return time_step._replace(observation=observation)

        def close(self):
            self.camera.free()
            return self._env.close()

    return _KeptCameraPixels()


def _numpy_compat() -> None:
    """dm_control 1.0.28's quadruped calls ``np.in1d``, removed in NumPy 2.4."""
    import numpy as np

    if not hasattr(np, "in1d"):
        np.in1d = lambda ar1, ar2, **kw: np.isin(ar1, ar2, **kw).ravel()


def parse(name: str) -> tuple[str, str, bool]:
    """``dmc-<domain>-<task>[-pixel]`` -> (domain, task, pixels)."""
    body = name[len("dmc-"):]
    pixels = body.endswith("-pixel")
    if pixels:
        body = body[: -len("-pixel")]
    domain, sep, task = body.partition("-")
    if not sep or not domain or not task:
        raise ValueError(f"DMC names are dmc-<domain>-<task>[-pixel], got {name!r}")
    return domain, task, pixels


def make(
    name: str,
    *,
    action_repeat: int = ACTION_REPEAT,
    size: int = IMAGE_SIZE,
    camera: int | None = None,
    fast_render: bool = False,
    with_state: bool = False,
    sparse_threshold: float | None = None,
    seed: int | None = None,
    device: str = "cpu",
):
    """Builds a DMC task as a torchrl env.

    Keys: state variant "observation" (float32, the suite's observations
    concatenated in spec order); pixel variant "pixels" (uint8 [3, size, size]),
    plus "observation" if ``with_state``. Actions: the suite's bounded
    continuous actions (float64 as dm_control defines them, in [-1, 1] for the
    suite). ``fast_render``: see :data:`dreamsmooth.envs.rendering.FAST_RENDER_DOC`.
    """
    domain, task, pixels = parse(name)
    suite = require("dm_control.suite", name)
    _numpy_compat()
    if (domain, task) not in suite.ALL_TASKS:
        from .common import UnknownEnvironmentError

        raise UnknownEnvironmentError(
            f"unknown DMC task {domain}-{task} in {name!r}; dm_control.suite has e.g. "
            + ", ".join(f"{d}-{t}" for d, t in suite.BENCHMARKING[:6])
            + ", ..."
        )
    task_kwargs = {"random": seed} if seed is not None else {}
    dm_env = suite.load(domain, task, task_kwargs=task_kwargs)
    if fast_render:
        apply_fast_render(dm_env.physics.model.ptr)
    if camera is None:
        camera = DEFAULT_CAMERAS.get(domain, 0)
    state_keys = list(dm_env.observation_spec().keys())

    if pixels:
        wrapped = _pixels_env(_repeat_env(dm_env, action_repeat), pixels_only=not with_state, size=size,
                              camera=camera)
        base = DMControlWrapper(wrapped, device=device)
    else:
        base = DMControlWrapper(dm_env, frame_skip=action_repeat, device=device)
    transforms = []
    keep_state = (not pixels) or with_state
    if keep_state:
        # multi-dimensional entries (e.g. manipulator's arm_pos [8, 2]) are flattened first
        for key, spec in dm_env.observation_spec().items():
            if len(spec.shape) > 1:
                transforms.append(
                    FlattenObservation(-len(spec.shape), -1, in_keys=[key], allow_positive_dim=False)
                )
        transforms.append(
            CatTensors(
                in_keys=state_keys, out_key="observation", unsqueeze_if_oor=True, sort=False
            )
        )
    transforms.append(DoubleToFloat())
    if pixels:
        transforms.append(PermuteTransform((-1, -3, -2), in_keys=["pixels"]))
    if sparse_threshold is None:
        sparse_threshold = 0.5 * action_repeat
    transforms.append(ThresholdRewardSource(sparse_threshold))
    env = TransformedEnv(base, Compose(*transforms))
    env.dmc_physics = dm_env.physics
    # the suite's time limit in control steps, over the repeat (1000 // 2 = 500 for every task here)
    limit = dm_env._step_limit  # noqa: SLF001
    env.max_episode_steps = -(-int(limit) // action_repeat) if limit != float("inf") else None
    env.action_repeat = int(action_repeat)
    return env


def reward_sources(name: str | None = None) -> list[str]:
    return list(REWARD_SOURCES)


def names() -> list[str]:
    tasks = sorted(set(BENCHMARKING) | set(PAPER_TASKS) | set(SPARSE_TASKS))
    return [f"dmc-{t}" for t in tasks] + [f"dmc-{t}-pixel" for t in tasks]


__all__ = ["make", "names", "reward_sources", "PAPER_TASKS", "SPARSE_TASKS", "parse"]
