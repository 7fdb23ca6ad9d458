"""Crafter through dreamsmooth.envs: specs, achievement unlocks as reward sources."""

import subprocess
import sys

import numpy as np
import pytest
import torch

import dreamsmooth.envs  # noqa: F401

pytest.importorskip("crafter")

from dreamsmooth.envs import make, reward_sources  # noqa: E402
from dreamsmooth.envs.crafter import ACHIEVEMENTS  # noqa: E402

torch.set_num_threads(1)


def _act(env, td, index):
    td = td.clone()
    a = torch.zeros(17, dtype=torch.int64)
    a[index] = 1
    td["action"] = a
    return env.step(td)["next"]


def test_crafter_achievement_table_matches_package():
    import crafter

    assert tuple(crafter.constants.achievements) == ACHIEVEMENTS
    assert reward_sources("crafter") == ["none", *ACHIEVEMENTS]


def test_crafter_specs_and_steps():
    env = make("crafter", seed=0)
    assert env.observation_spec["pixels"].shape == (3, 64, 64)
    assert env.observation_spec["pixels"].dtype == torch.uint8
    assert env.action_spec.shape == (17,)
    td = env.rollout(20, break_when_any_done=True)
    px = td["next", "pixels"]
    assert px.dtype == torch.uint8 and px.shape[1:] == (3, 64, 64) and px.float().std() > 10
    assert td["next", "achievements"].shape[-1] == 22
    assert td["next", "reward_source"].dtype == torch.int64


def test_crafter_collect_wood_unlock_fires_once():
    import crafter

    env = make("crafter", seed=0)
    td = env.reset()
    inner = env.base_env._env.env
    player = inner._player
    target = (player.pos[0] + player.facing[0], player.pos[1] + player.facing[1])
    inner._world[target] = "tree"
    do = crafter.constants.actions.index("do")
    wood = ACHIEVEMENTS.index("collect_wood")
    health = player.health
    nxt = _act(env, td, do)
    assert nxt["reward_source"].item() == 1 + wood
    assert nxt["achievements"][wood].item() and nxt["achievements"].sum().item() == 1
    assert nxt["reward"].item() == pytest.approx(1.0 + (player.health - health) / 10)
    # a second piece of wood is not a new unlock
    inner._world[target] = "tree"
    health = player.health
    nxt = _act(env, nxt, do)
    assert player.inventory["wood"] == 2
    assert nxt["reward_source"].item() == 0
    assert nxt["reward"].item() == pytest.approx((player.health - health) / 10)
    # a new episode forgets the unlocks
    td = env.reset()
    assert not td["achievements"].any()


def test_crafter_episode_length_truncates():
    env = make("crafter", seed=1, length=30)
    # sleep keeps the player still and (mostly) safe, so the time limit ends the episode
    sleep = 6
    td = env.reset()
    for t in range(30):
        nxt = _act(env, td, sleep)
        if nxt["done"].item():
            break
        td = nxt
    assert t == 29 and env.max_episode_steps == 30
    assert nxt["truncated"].item() and not nxt["terminated"].item()


@pytest.mark.slow
def test_crafter_death_terminates():
    env = make("crafter", seed=0)
    td = env.reset()
    inner = env.base_env._env.env
    inner._player.health = 0
    nxt = _act(env, td, 0)
    assert nxt["terminated"].item() and not nxt["truncated"].item()
    assert np.isclose(nxt["reward"].item(), -0.9, atol=0.11)


_WORLD_HASH = """
import hashlib, sys
if sys.argv[1] == "pure-python":
    sys.modules["numba"] = None  # opensimplex falls back to its pure-Python noise
import crafter, opensimplex.internals as osi
env = crafter.Env(seed=3)
env.reset()
compiled = hasattr(osi._noise3, "py_func")
print(compiled, hashlib.sha1(env._world._mat_map.tobytes()).hexdigest())
"""


def test_crafter_worlds_are_the_same_with_numba_compiled_noise():
    """numba (an envs dependency) makes opensimplex compile the noise of Crafter's world generation;
    the generated world must be the one the pure-Python noise gives for the same seed."""
    out = {}
    for mode in ("numba", "pure-python"):
        res = subprocess.run([sys.executable, "-c", _WORLD_HASH, mode], capture_output=True, text=True, timeout=600)
        assert res.returncode == 0, res.stderr[-2000:]
        compiled, digest = res.stdout.split()[-2:]
        out[mode] = (compiled, digest)
    assert out["numba"][0] == "True" and out["pure-python"][0] == "False"
    assert out["numba"][1] == out["pure-python"][1]


def _episodes(env, actions, length):
    """Pixels and rewards of ``env`` stepped with ``actions``, reset every ``length`` steps."""
    frames, rewards = [], []
    td = env.reset()
    for t, a in enumerate(actions):
        if t and t % length == 0:
            td = env.reset()
        nxt = _act(env, td, int(a))
        frames.append(nxt["pixels"])
        rewards.append(nxt["reward"].item())
        td = nxt
    return torch.stack(frames), rewards


def test_crafter_same_seed_and_actions_give_the_same_episodes():
    """Upstream crafter iterates each chunk's creatures in memory-address order, so two envs of one
    seed drift apart once creatures spawn or despawn (danijar/crafter #36); ours must not."""
    actions = np.random.default_rng(0).integers(0, 17, 900)
    ref_frames, ref_rewards = _episodes(make("crafter", seed=3, length=300), actions, 300)
    # other objects allocated in between: other addresses for the second env's creatures
    ballast = [object() for _ in range(1000)]
    frames, rewards = _episodes(make("crafter", seed=3, length=300), actions, 300)
    del ballast
    assert rewards == ref_rewards
    assert torch.equal(frames, ref_frames)


def test_insertion_ordered_set_keeps_insertion_order_and_set_errors():
    from dreamsmooth.envs.crafter import InsertionOrderedSet

    s, items = InsertionOrderedSet(), [object() for _ in range(50)]
    for x in items:
        s.add(x)
    s.add(items[0])  # already there: stays first
    s.remove(items[10])
    assert list(s) == items[:10] + items[11:] and len(s) == 49 and items[10] not in s and items[11] in s
    with pytest.raises(KeyError):
        s.remove(items[10])


def test_crafter_last_step_achievements_are_crafters_unlocks():
    """The episode record train/score reads (the last step's ``achievements``) is crafter's own
    ``info['achievements']`` counts thresholded at >= 1, as crafter's analysis scores them."""
    env = make("crafter", seed=2, length=150)
    env.set_seed(2)
    td = env.rollout(150, break_when_any_done=True)
    counts = env.base_env._env.env._player.achievements  # crafter's info['achievements'] at the end
    assert td["next", "done"][-1].item()
    expected = np.array([counts[name] >= 1 for name in ACHIEVEMENTS])
    assert expected.any()  # random play unlocks something in 150 steps (wake_up at least)
    np.testing.assert_array_equal(td["next", "achievements"][-1].numpy(), expected)
