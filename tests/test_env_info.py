"""backends/common/env_info: the observation kind and episode length the TD-MPC agents read from an env."""

from __future__ import annotations

import pytest
import torch
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import GymWrapper, TransformedEnv
from torchrl.envs.transforms import StepCounter

from dreamsmooth.backends.common.env_info import episode_length, observation_info

gym = pytest.importorskip("gymnasium")


def test_vector_observation_gives_its_size():
    env = GymWrapper(gym.make("Pendulum-v1"))
    assert observation_info(env) == (False, 3)


def test_pixels_of_the_encoder_shape_are_used_alone_and_other_shapes_are_refused():
    class Spec:
        def __init__(self, spec):
            self.observation_spec = spec

    pixels = Composite(pixels=Bounded(0, 255, shape=(3, 64, 64), dtype=torch.uint8), observation=Unbounded(shape=(5,)))
    assert observation_info(Spec(pixels)) == (True, None)
    wrong = Composite(pixels=Bounded(0, 255, shape=(3, 84, 84), dtype=torch.uint8))
    with pytest.raises(ValueError, match=r"pixels \[3, 64, 64\], got \[3, 84, 84\]"):
        observation_info(Spec(wrong))
    with pytest.raises(ValueError, match="'observation' or 'pixels'"):
        observation_info(Spec(Composite(state=Unbounded(shape=(2,)))))


def test_episode_length_from_the_gymnasium_spec_through_transforms():
    """CartPole-v1 registers max_episode_steps=500; the wrapper holds the gymnasium env."""
    env = TransformedEnv(GymWrapper(gym.make("CartPole-v1")), StepCounter())
    assert episode_length(env) == 500


def test_episode_length_of_dm_control_names_is_1000_control_steps_over_the_action_repeat():
    env = GymWrapper(gym.make("Pendulum-v1"))
    assert episode_length(env, "dmc-walker-walk", {"action_repeat": 4}) == 250
    assert episode_length(env, "dmc-walker-walk", {"action_repeat": 1}) == 1000


def test_an_attribute_on_the_env_wins():
    env = GymWrapper(gym.make("CartPole-v1"))
    env.max_episode_steps = 77
    assert episode_length(env) == 77
