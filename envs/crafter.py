"""Crafter (``crafter``): 64x64 images, 17 discrete actions, Crafter's own reward.

Reward (Crafter's): +1 the first time in an episode each of the 22 achievements
is unlocked, plus (health change) / 10 per step (so +-0.1 per health point).
Episodes: Crafter's 10000-step limit (truncated), or the player's death
(terminated: Crafter's discount is 0 there), action repeat 1.

Specs: "pixels" uint8 [3, 64, 64]; action one-hot [17] (torchrl's default
encoding of a Discrete space; ``categorical_action_encoding=True`` for an integer
index). Per step: ("next", "reward_source") = 1 + index (in
``crafter.constants.achievements``, alphabetical) of the achievement unlocked
for the first time this episode at that step, 0 otherwise (should two unlock on
the same step, the first in that order is reported); ("next", "achievements")
bool [22], the achievements unlocked so far this episode (its value at the last
step is the episode's unlock record for the Crafter score, the geometric mean
over achievements of the success rates: crafter's ``info["achievements"]`` counts
>= 1, as crafter's own analysis reads them); ("next", "health") int.

Determinism: crafter 1.8.3 keeps each chunk's creatures in a ``set`` of objects hashed by
identity, and its spawn/despawn step draws from the world's seeded RNG in that set's iteration
order, i.e. in memory-address order: the same seed and actions give other episodes in another
process (danijar/crafter issues 31 and 36). :func:`make` replaces those sets by insertion-ordered
ones (:class:`InsertionOrderedSet`), so that an env seed fixes the episodes; the dynamics'
distribution is Crafter's (the order of creatures within a chunk has no meaning).
"""

from __future__ import annotations

import collections

import numpy as np
import torch

from .common import gym_to_torchrl, require

LENGTH = 10000
IMAGE_SIZE = 64


# crafter.constants.achievements (1.8.3), alphabetical; the tests check they agree.
ACHIEVEMENTS = (
    "collect_coal", "collect_diamond", "collect_drink", "collect_iron",
    "collect_sapling", "collect_stone", "collect_wood", "defeat_skeleton",
    "defeat_zombie", "eat_cow", "eat_plant", "make_iron_pickaxe", "make_iron_sword",
    "make_stone_pickaxe", "make_stone_sword", "make_wood_pickaxe", "make_wood_sword",
    "place_furnace", "place_plant", "place_stone", "place_table", "wake_up",
)


class InsertionOrderedSet:
    """The ``set`` operations crafter's ``World`` uses on its chunks (add, remove, iteration,
    ``len``, ``in``), iterating in insertion order instead of hash (memory-address) order."""

    def __init__(self):
        self._items: dict = {}

    def add(self, obj) -> None:
        self._items[obj] = None

    def remove(self, obj) -> None:
        del self._items[obj]  # KeyError for a missing object, as set.remove

    def __iter__(self):
        return iter(list(self._items))

    def __len__(self) -> int:
        return len(self._items)

    def __contains__(self, obj) -> bool:
        return obj in self._items


def make_world_deterministic(world) -> None:
    """After every ``world.reset`` (crafter's ``Env.reset`` calls it), the chunks' object sets are
    :class:`InsertionOrderedSet` s. Raises ``RuntimeError`` if this crafter keeps its chunks otherwise."""
    if not isinstance(getattr(world, "_chunks", None), collections.defaultdict):
        raise RuntimeError("this crafter version keeps its chunks otherwise: envs/crafter.py cannot make it deterministic")
    reset = world.reset

    def ordered_reset(seed=None):
        reset(seed=seed)
        world._chunks = collections.defaultdict(InsertionOrderedSet)

    world.reset = ordered_reset
    world._chunks = collections.defaultdict(InsertionOrderedSet)


def achievements() -> list[str]:
    return list(ACHIEVEMENTS)


def _crafter_gymnasium_class():
    gym = require("gymnasium", "crafter")
    crafter = require("crafter", "crafter")
    names = list(crafter.constants.achievements)
    if tuple(names) != ACHIEVEMENTS:
        raise RuntimeError(f"this crafter version has other achievements: {names}")

    class Crafter(gym.Env):
        """Gymnasium view of ``crafter.Env`` (which uses the old gym API)."""

        metadata = {"render_modes": []}

        def __init__(self, *, size: int, length: int, seed: int | None):
            self.env = crafter.Env(size=(size, size), length=length, reward=True, seed=seed)
            make_world_deterministic(self.env._world)  # noqa: SLF001
            self.observation_space = gym.spaces.Dict(
                {"pixels": gym.spaces.Box(0, 255, (size, size, 3), np.uint8)}
            )
            self.action_space = gym.spaces.Discrete(len(crafter.constants.actions))
            self._unlocked = np.zeros(len(names), dtype=bool)

        def _info(self, source: int, health: int):
            return {
                "reward_source": np.array([source], dtype=np.int64),
                "achievements": self._unlocked.copy(),
                "health": np.array([health], dtype=np.int64),
            }

        def reset(self, *, seed=None, options=None):
            if seed is not None:  # crafter seeds each world with hash((seed, episode))
                self.env._seed = int(seed)  # noqa: SLF001
                self.env._episode = 0  # noqa: SLF001
            obs = self.env.reset()
            self._unlocked[:] = False
            return {"pixels": np.asarray(obs, dtype=np.uint8)}, self._info(0, self.env._player.health)  # noqa: SLF001

        def step(self, action):
            obs, reward, done, info = self.env.step(int(action))
            counts = info["achievements"]
            new = [i for i, n in enumerate(names) if counts[n] > 0 and not self._unlocked[i]]
            source = 1 + new[0] if new else 0
            self._unlocked[new] = True
            dead = info["discount"] == 0
            terminated = bool(done and dead)
            truncated = bool(done and not dead)
            return (
                {"pixels": np.asarray(obs, dtype=np.uint8)},
                float(reward),
                terminated,
                truncated,
                self._info(source, self.env._player.health),  # noqa: SLF001
            )

    return Crafter, len(names)


def make(
    name: str = "crafter",
    *,
    size: int = IMAGE_SIZE,
    length: int = LENGTH,
    seed: int | None = None,
    categorical_action_encoding: bool = False,
    fast_render: bool = False,
    device: str = "cpu",
):
    """``fast_render`` is accepted so one option set can be passed to every family;
    it has no effect here (2-D sprites, no MuJoCo rendering)."""
    Crafter, n = _crafter_gymnasium_class()
    gym_env = Crafter(size=size, length=length, seed=seed)
    info = {
        "reward_source": ((1,), torch.int64),
        "achievements": ((n,), torch.bool),
        "health": ((1,), torch.int64),
    }
    env = gym_to_torchrl(
        gym_env, info_keys=info, pixels=True, seed=seed, device=device,
        categorical_action_encoding=categorical_action_encoding,
    )
    env.max_episode_steps = length
    return env


def reward_sources(name: str | None = None) -> list[str]:
    return ["none", *achievements()]


def task_metrics(name: str | None = None):
    """``eval/score``: the Crafter score in percent over the evaluation's episodes;
    ``eval/<achievement>``: each achievement's success rate in percent. Its ``running()``
    (:class:`~.scoring.CrafterScore`) gives the benchmark's own score, over every training episode:
    ``train/score`` and ``train/achievement/<name>`` (0/1 per episode)."""
    from .scoring import CrafterMetrics

    return CrafterMetrics(ACHIEVEMENTS)


def names() -> list[str]:
    return ["crafter"]
