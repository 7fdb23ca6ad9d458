"""The Hand demonstration controller (envs/hand_scripted.py): predictive sampling on the simulator."""

import numpy as np
import pytest
import torch

import dreamsmooth.envs  # noqa: F401  (first: it chooses MUJOCO_GL before dm_control loads)

pytest.importorskip("gymnasium_robotics")
pytest.importorskip("mujoco")

from dreamsmooth.envs import make, scripted_policy  # noqa: E402
from dreamsmooth.envs.hand import GOAL_BONUS, GOAL_QUATERNIONS  # noqa: E402
from dreamsmooth.envs.hand_scripted import ScriptedHandPolicy, rotation_angle  # noqa: E402

torch.set_num_threads(1)


def _about_z(theta):
    return np.array([np.cos(theta / 2), 0.0, 0.0, np.sin(theta / 2)])


@pytest.mark.parametrize("a, b", [(0.0, 0.5), (0.3, -1.2), (-3.0, 3.0), (1.0, 1.0)])
def test_rotation_angle_of_two_rotations_about_z(a, b):
    expected = abs((a - b + np.pi) % (2 * np.pi) - np.pi)  # the shorter way round
    assert rotation_angle(_about_z(a), _about_z(b)) == pytest.approx(expected, abs=1e-6)
    assert rotation_angle(-_about_z(a), 3.0 * _about_z(b)) == pytest.approx(expected, abs=1e-6)  # sign, scale


def test_planner_rollouts_step_like_the_env_and_leave_its_state_alone():
    env = make("hand", seed=3)
    td = env.reset()
    policy = scripted_policy("hand", noise=0.0, seed=0)
    policy.bind([env])
    planner = policy.planners[0]
    sim = planner.sim
    qpos, qvel = sim.data.qpos.copy(), sim.data.qvel.copy()
    start = planner.cube_position(sim.data)
    action = np.random.default_rng(0).uniform(-1, 1, 20)
    cost = planner.cost(action[None], planner.goal(), start)
    assert np.array_equal(sim.data.qpos, qpos) and np.array_equal(sim.data.qvel, qvel)
    # the same action through the env's own step: the cube ends where the rollout said it would
    td["action"] = torch.as_tensor(action, dtype=torch.float32)
    env.step(td)
    cube = sim.data.qpos[planner.qadr:planner.qadr + 7]
    expected = rotation_angle(cube[3:], GOAL_QUATERNIONS[0]) + 20.0 * np.linalg.norm(cube[:3] - start)
    assert cost == pytest.approx(expected, rel=1e-6, abs=1e-9)


@pytest.mark.slow
def test_controller_reaches_the_first_goal_from_starts_far_from_it():
    """In at least 2 of the first 3 seeded episodes that start at least 1 rad from goal 0 the
    controller reaches it within the 300-step episode (not every start: the cube can slip or stall)."""
    reached, tried = 0, 0
    for seed in range(20):
        if tried == 3:
            break
        env = make("hand", seed=seed)
        policy = ScriptedHandPolicy(noise=0.0, seed=seed)
        policy.bind([env])
        td, state, first = env.reset(), policy.initial_state(1), True
        planner = policy.planners[0]
        cube = planner.sim.data.qpos[planner.qadr + 3:planner.qadr + 7]
        if rotation_angle(cube, GOAL_QUATERNIONS[0]) < 1.0:  # near the goal: it could be reached by luck
            continue
        tried += 1
        for _ in range(env.max_episode_steps):
            obs = {"observation": td["observation"].unsqueeze(0), "is_init": torch.tensor([[first]])}
            action, state = policy.act(obs, state, explore=False)
            assert action.shape == (1, 20) and action.abs().max() <= 1
            td["action"] = action[0]
            nxt = env.step(td)["next"]
            if nxt["reward_source"].item():
                assert nxt["reward_source"].item() == 1 and nxt["reward"].item() > GOAL_BONUS - 5
                reached += 1
                break
            td, first = nxt, False
    assert tried == 3 and reached >= 2, f"goal 0 reached in {reached} of {tried} episodes"


def test_controller_needs_bind_and_a_hand_env():
    policy = ScriptedHandPolicy()
    obs = {"observation": torch.zeros(1, 68), "is_init": torch.ones(1, 1, dtype=torch.bool)}
    with pytest.raises(RuntimeError, match="bind"):
        policy.act(obs, policy.initial_state(1))
    with pytest.raises(TypeError, match="'hand' env"):
        policy.bind([make("dmc-cartpole-balance", seed=0)])


@pytest.mark.parametrize("kwargs, name", [({"noise": -0.1}, "noise"), ({"samples": 1}, "samples"),
                                          ({"horizon": 0}, "horizon"), ({"sigma": 0.0}, "sigma"),
                                          ({"version": 2}, "version")])
def test_controller_rejects_bad_settings_by_name(kwargs, name):
    with pytest.raises(ValueError, match=name):
        ScriptedHandPolicy(**kwargs)
