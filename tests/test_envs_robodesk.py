"""RoboDesk three-task sequence (robodesk, robodesk-pixel)."""

import pytest
import torch

import dreamsmooth.envs  # noqa: E402,F401  (first: it chooses MUJOCO_GL before dm_control loads)

pytest.importorskip("robodesk")
pytest.importorskip("dm_control")

from dreamsmooth.envs import make, reward_sources  # noqa: E402
from dreamsmooth.envs.robodesk import TASK_BONUS, TASKS  # noqa: E402

torch.set_num_threads(1)


def _step(env, td):
    td = td.clone()
    td["action"] = torch.zeros(5)
    return env.step(td)["next"]


def test_robodesk_state_specs_length_truncation_and_no_render():
    env = make("robodesk", seed=0)
    assert env.observation_spec["observation"].shape == (76,)
    assert env.observation_spec["observation"].dtype == torch.float32
    assert env.action_spec.shape == (5,)
    assert "pixels" not in env.observation_spec.keys()
    desk = env.base_env._env.desk
    calls = []
    desk.render = lambda *a, **k: calls.append(1)  # the state variant must never render
    td = env.rollout(1000, break_when_any_done=True)
    assert calls == []
    assert td.shape == (300,) == (env.max_episode_steps,)  # 2400 env steps at action repeat 8
    assert desk.num_steps == 2400
    nxt = td["next"]
    assert nxt["truncated"][-1].item() and not nxt["terminated"].any()
    assert not nxt["done"][:-1].any()
    # dense rewards: 8 repeats of a reward in [0, 1]
    assert (nxt["reward"] >= 0).all() and (nxt["reward"] <= 8).all()


def test_robodesk_seeded_resets_are_reproducible():
    a, b = make("robodesk", seed=3), make("robodesk", seed=3)
    assert torch.equal(a.reset()["observation"], b.reset()["observation"])


def test_robodesk_tasks_complete_in_order_with_bonus():
    env = make("robodesk", seed=0)
    assert reward_sources("robodesk") == ["none", *TASKS]
    td = env.reset()
    ph = env.base_env._env.desk.physics
    nxt = _step(env, td)
    assert nxt["reward_source"].item() == 0 and nxt["reward"].item() < TASK_BONUS

    # out of order: pushing the upright block off the table first pays no bonus
    saved = ph.named.data.qpos["upright_block"].copy()
    ph.named.data.qpos["upright_block"][:3] = [-0.8, 0.3, 0.3]
    ph.forward()
    nxt = _step(env, nxt)
    assert nxt["reward_source"].item() == 0 and nxt["task_index"].item() == 0
    ph.named.data.qpos["upright_block"][:] = saved
    ph.named.data.qvel["upright_block"][:] = 0
    ph.forward()
    nxt = _step(env, nxt)

    # 1. flat block into the bin
    ph.named.data.qpos["flat_block"][:3] = [0.4, 0.5, 0.15]
    ph.named.data.qvel["flat_block"][:] = 0
    ph.forward()
    nxt = _step(env, nxt)
    assert nxt["reward"].item() > TASK_BONUS
    assert nxt["reward_source"].item() == 1 and nxt["tasks_completed"].item() == 1
    assert nxt["task_index"].item() == 0
    nxt = _step(env, nxt)  # next task is set on the following step
    assert nxt["task_index"].item() == 1 and nxt["reward_source"].item() == 0
    assert nxt["reward"].item() < TASK_BONUS

    # 2. upright block off the table
    ph.named.data.qpos["upright_block"][:3] = [-0.8, 0.3, 0.3]
    ph.named.data.qvel["upright_block"][:] = 0
    ph.forward()
    nxt = _step(env, nxt)
    assert nxt["reward"].item() > TASK_BONUS
    assert nxt["reward_source"].item() == 2 and nxt["tasks_completed"].item() == 2
    nxt = _step(env, nxt)
    assert nxt["task_index"].item() == 2 and nxt["reward_source"].item() == 0

    # 3. press the green button (held down by a force on its slide joint)
    ph.named.data.qfrc_applied["green_button"] = -2.0
    nxt = _step(env, nxt)
    assert nxt["reward"].item() > TASK_BONUS
    assert nxt["reward_source"].item() == 3 and nxt["tasks_completed"].item() == 3
    # all done: still pressed, but no further bonus
    nxt = _step(env, nxt)
    assert nxt["reward_source"].item() == 0 and nxt["reward"].item() < TASK_BONUS
    assert nxt["tasks_completed"].item() == 3


def test_robodesk_pixels_fast_render():
    env = make("robodesk-pixel", seed=0, fast_render=True)
    assert env.observation_spec["pixels"].shape == (3, 64, 64)
    assert env.observation_spec["pixels"].dtype == torch.uint8
    td = env.rollout(2)
    px = td["next", "pixels"]
    assert px.shape == (2, 3, 64, 64) and px.dtype == torch.uint8
    assert px.float().std() > 10


@pytest.mark.slow
def test_robodesk_pixels_default_render_upstream_size():
    env = make("robodesk-pixel", seed=0, render_size=120, with_state=True)
    td = env.rollout(3)
    assert td["next", "pixels"].float().std() > 10
    assert td["next", "observation"].shape == (3, 76)


def test_scripted_policy_reads_the_state_layout_and_robodesks_own_success_test():
    from dreamsmooth.envs.robodesk_scripted import EE, FLAT_BLOCK, UPRIGHT_BLOCK, current_task

    env = make("robodesk", seed=1)
    td = env.reset()
    obs = td["observation"].numpy()
    desk = env.base_env._env.desk
    ph = desk.physics
    # the slices are the physics' own positions (independent of the observation code)
    assert obs[EE] == pytest.approx(ph.named.data.site_xpos["end_effector"], abs=1e-6)
    assert obs[FLAT_BLOCK] == pytest.approx(ph.named.data.xpos["flat_block"], abs=1e-6)
    assert obs[UPRIGHT_BLOCK] == pytest.approx(ph.named.data.xpos["upright_block"], abs=1e-6)
    assert current_task(obs) == 0
    # the flat block inside the bin: RoboDesk's own success test and current_task agree
    ph.named.data.qpos["flat_block"][:3] = [0.4, 0.5, 0.15]
    ph.forward()
    td = _step(env, td)
    assert desk._get_task_reward("flat_block_in_bin", "success") == 1  # noqa: SLF001
    assert current_task(td["observation"].numpy()) == 1
    ph.named.data.qpos["upright_block"][:3] = [-0.8, 0.3, 0.3]
    ph.forward()
    assert current_task(_step(env, td)["observation"].numpy()) == 2


def test_scripted_policy_puts_the_flat_block_in_the_bin():
    from dreamsmooth.envs import scripted_policy

    env = make("robodesk", seed=0)
    policy = scripted_policy("robodesk", noise=0.0)
    state = policy.initial_state(1)
    td = env.reset()
    # a defined start: the flat block 0.3 m right of centre, the upright block out of the way
    ph = env.base_env._env.desk.physics
    ph.named.data.qpos["flat_block"][:2] = [0.30, 0.66]
    ph.named.data.qpos["upright_block"][:2] = [-0.30, 0.85]
    ph.forward()
    td = _step(env, td)
    first = True
    for t in range(env.max_episode_steps - 1):
        obs = {"observation": td["observation"].unsqueeze(0), "is_init": torch.tensor([first])}
        action, state = policy.act(obs, state, explore=False)
        assert action.shape == (1, 5) and action.abs().max() <= 1
        td["action"] = action[0]
        nxt = env.step(td)["next"]
        if nxt["reward_source"].item() == 1:
            break
        td, first = nxt, False
    else:
        pytest.fail("the scripted controller did not put the flat block in the bin within an episode")
    assert nxt["reward"].item() > TASK_BONUS


def test_scripted_policy_pushes_the_upright_block_off_the_table():
    """Controller version 2 also does the second task (version 1 stalled on top of the block):
    with its exploration noise, in seeded episodes, the upright block leaves the table after the
    flat block is in the bin (RoboDesk's own success test). Not from every start: about 3 of 5
    episodes that complete task 1 also complete task 2, so any of three episodes may show it."""
    from dreamsmooth.envs import scripted_policy

    for seed in (100, 103, 104):
        env = make("robodesk", seed=seed)
        policy = scripted_policy("robodesk", noise=0.3, seed=0)
        state, td, first, sources = policy.initial_state(1), env.reset(), True, []
        for t in range(env.max_episode_steps):
            obs = {"observation": td["observation"].unsqueeze(0), "is_init": torch.tensor([first])}
            action, state = policy.act(obs, state, explore=True)
            td["action"] = action[0]
            nxt = env.step(td)["next"]
            if nxt["reward_source"].item():
                sources.append(nxt["reward_source"].item())
                assert nxt["reward"].item() > TASK_BONUS
            if 2 in sources:
                break
            td, first = nxt, False
        if 2 in sources:
            assert sources == [1, 2]  # in order, each once
            assert env.base_env._env.desk.physics.named.data.qpos["upright_block"][2] < 0.6
            return
    pytest.fail("in none of three episodes did the scripted controller push the upright block off the table")


def test_scripted_policy_bad_input_names_the_problem():
    from dreamsmooth.envs import scripted_policy
    from dreamsmooth.envs.robodesk_scripted import ScriptedDeskPolicy

    with pytest.raises(ValueError, match="no scripted policy for 'dmc-cartpole-balance'; envs with one: hand, robodesk"):
        scripted_policy("dmc-cartpole-balance")
    with pytest.raises(ValueError, match="noise must be >= 0"):
        ScriptedDeskPolicy(noise=-1.0)
    with pytest.raises(ValueError, match=r"version must be one of \[1, 2\]"):
        ScriptedDeskPolicy(version=3)
    with pytest.raises(ValueError, match=r"state observation \[n, 76\]"):
        ScriptedDeskPolicy().act({"observation": torch.zeros(1, 10)}, ScriptedDeskPolicy().initial_state(1))


def test_robodesk_pixels_kept_camera_matches_a_fresh_camera_per_frame(monkeypatch):
    """Frames come from one kept camera: each equals a camera built for that frame with
    upstream's free-camera setup (the reference), and no camera is built per step."""
    import numpy as np
    from dm_control import mujoco as dm_mujoco

    env = make("robodesk-pixel", seed=0, fast_render=True)
    desk = env.base_env._env.desk
    td = env.reset()
    built = []
    original_init = dm_mujoco.Camera.__init__

    def counting_init(self, *args, **kwargs):
        built.append(1)
        original_init(self, *args, **kwargs)

    monkeypatch.setattr(dm_mujoco.Camera, "__init__", counting_init)
    torch.manual_seed(0)
    for _ in range(5):
        td = env.rand_step(td)["next"]
        s = desk._render_size
        fresh = dm_mujoco.Camera(physics=desk.physics, height=s, width=s, camera_id=-1)
        cam = fresh._render_camera
        cam.distance, cam.azimuth, cam.elevation = 1.8, 90, -60
        cam.lookat[:] = [0, 0.535, 1.1]
        reference = fresh.render()
        fresh._scene.free()
        np.testing.assert_array_equal(desk.render(resize=False), reference)
    assert len(built) == 5  # the references only
    env.close()
