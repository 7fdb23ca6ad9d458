"""Pieces shared by the environment families: errors, torchrl transforms, specs."""

from __future__ import annotations

import functools
import importlib
from typing import Sequence

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs import (
    Compose,
    EnvBase,
    GymWrapper,
    PermuteTransform,
    StepCounter,
    TransformedEnv,
)
from torchrl.envs.gym_like import default_info_dict_reader
from torchrl.envs.transforms import Transform

EXTRA_HINT = "pip install 'dreamsmooth[envs]'"

# Every env reports ("next", "reward_source") with this shape and dtype.
REWARD_SOURCE_KEY = "reward_source"
REWARD_SOURCE_SHAPE = (1,)


class UnknownEnvironmentError(KeyError):
    """Raised by :func:`dreamsmooth.envs.make` for a name it does not know."""

    def __str__(self) -> str:  # KeyError would print the message quoted
        return str(self.args[0]) if self.args else ""


class MissingDependencyError(ImportError):
    """An optional package an environment needs is not installed."""


def require(module: str, env_name: str):
    """Imports ``module`` or raises :class:`MissingDependencyError` naming the extra."""
    try:
        return importlib.import_module(module)
    except ImportError as err:
        raise MissingDependencyError(
            f"environment {env_name!r} needs the Python package {module!r}, which "
            f"could not be imported ({err}). Install the environment extra: {EXTRA_HINT}"
        ) from err


@functools.cache
def state_pixels_wrapper(gym):
    """The ``gym.Wrapper`` base of the MuJoCo families that offer state, pixels or both.

    Turns the env's observation into a dict: "observation" float32 [``state_dim``] (from
    :meth:`state`, a subclass's hook) unless ``pixels`` is set without ``with_state``, and
    "pixels" uint8 [size, size, 3] (HWC, from :meth:`image`; :func:`gym_to_torchrl` permutes it
    to CHW) when ``pixels``. ``gym`` is the imported gymnasium module (imported lazily, so that
    the family's extra stays optional).
    """

    class StatePixelsObservations(gym.Wrapper):
        state_dim: int

        def __init__(self, env, *, pixels: bool, with_state: bool, size: int):
            super().__init__(env)
            self._pixels, self._state = pixels, (not pixels) or with_state
            spaces = {}
            if self._state:
                spaces["observation"] = gym.spaces.Box(-np.inf, np.inf, (self.state_dim,), np.float32)
            if self._pixels:
                spaces["pixels"] = gym.spaces.Box(0, 255, (size, size, 3), np.uint8)
            self.observation_space = gym.spaces.Dict(spaces)

        def state(self, obs) -> np.ndarray:
            """The flat float32 [state_dim] state vector of the env's observation ``obs``."""
            raise NotImplementedError

        def image(self) -> np.ndarray:
            """The current frame, uint8 [size, size, 3]."""
            return self.env.render()

        def _convert(self, obs) -> dict:
            out = {}
            if self._state:
                out["observation"] = self.state(obs)
            if self._pixels:
                out["pixels"] = np.ascontiguousarray(self.image())
            return out

        def reset(self, **kwargs):
            obs, info = self.env.reset(**kwargs)
            return self._convert(obs), info

        def step(self, action):
            obs, reward, terminated, truncated, info = self.env.step(action)
            return self._convert(obs), reward, terminated, truncated, info

    return StatePixelsObservations


def int_spec() -> Unbounded:
    return Unbounded(shape=REWARD_SOURCE_SHAPE, dtype=torch.int64)


def gym_to_torchrl(
    gym_env,
    *,
    info_keys: dict[str, tuple[tuple[int, ...], torch.dtype]],
    pixels: bool,
    max_steps: int | None = None,
    seed: int | None = None,
    device: str | torch.device = "cpu",
    categorical_action_encoding: bool = False,
    extra_transforms: Sequence[Transform] = (),
) -> TransformedEnv:
    """Wraps a gymnasium env (that we built) with torchrl's GymWrapper + transforms.

    ``info_keys`` maps info-dict entries to (shape, dtype); they are read by
    torchrl's ``default_info_dict_reader`` into the step's "next" tensordict
    ("reward_source" must be among them). ``pixels``: the env emits an HWC uint8
    "pixels" entry, permuted here to CHW. ``max_steps``: episode length in agent
    steps, ended as *truncated* by torchrl's ``StepCounter``.
    """
    base = GymWrapper(
        gym_env, device=device, categorical_action_encoding=categorical_action_encoding
    )
    specs = {
        k: Unbounded(shape=shape, dtype=dtype, device=device)
        for k, (shape, dtype) in info_keys.items()
    }
    if info_keys:
        base.set_info_dict_reader(
            default_info_dict_reader(list(info_keys), spec=Composite(specs, shape=()))
        )
    transforms: list[Transform] = []
    if pixels:
        transforms.append(PermuteTransform((-1, -3, -2), in_keys=["pixels"]))
    if max_steps is not None:
        transforms.append(StepCounter(max_steps=max_steps))
    transforms.extend(extra_transforms)
    env = TransformedEnv(base, Compose(*transforms))
    if seed is not None:
        env.set_seed(seed)
    return env


class ThresholdRewardSource(Transform):
    """Labels sparse-reward events by a threshold on the step's reward.

    Writes ``("next", "reward_source")``: 1 where ``reward >= threshold``,
    2 where ``reward <= -threshold`` (if ``negative`` is True), else 0. Used by
    the families that have no labelled sparse sources (DMC, Atari).
    """

    def __init__(self, threshold: float, negative: bool = False):
        super().__init__(in_keys=["reward"], out_keys=[REWARD_SOURCE_KEY])
        if threshold < 0:
            raise ValueError("threshold must be >= 0")
        self.threshold = float(threshold)
        self.negative = bool(negative)

    def _label(self, reward: torch.Tensor) -> torch.Tensor:
        src = torch.zeros(reward.shape, dtype=torch.int64, device=reward.device)
        if self.threshold == 0:
            pos, neg = reward > 0, reward < 0
        else:
            pos, neg = reward >= self.threshold, reward <= -self.threshold
        src[pos] = 1
        if self.negative:
            src[neg] = 2
        return src

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase):
        reward = next_tensordict.get("reward")
        next_tensordict.set(REWARD_SOURCE_KEY, self._label(reward))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase):
        shape = (*tensordict_reset.batch_size, *REWARD_SOURCE_SHAPE)
        tensordict_reset.set(
            REWARD_SOURCE_KEY,
            torch.zeros(shape, dtype=torch.int64, device=tensordict_reset.device),
        )
        return tensordict_reset

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        observation_spec[REWARD_SOURCE_KEY] = Unbounded(
            shape=(*observation_spec.shape, *REWARD_SOURCE_SHAPE),
            dtype=torch.int64,
            device=observation_spec.device,
        )
        return observation_spec


def flat_float32(parts: Sequence[np.ndarray]) -> np.ndarray:
    return np.concatenate([np.asarray(p, dtype=np.float32).ravel() for p in parts])


def as_env(env: EnvBase, name: str, options: dict) -> EnvBase:
    """Tags the env with its registry name and options (for run configs) and ``action_repeat``
    (environment frames per agent step; 1 unless the family set it)."""
    if not isinstance(getattr(env, "action_repeat", None), int):
        env.action_repeat = 1
    env.dreamsmooth_name = name
    env.dreamsmooth_options = dict(options)
    return env
