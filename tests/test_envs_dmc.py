"""DeepMind Control suite through dreamsmooth.envs: specs, 1000-step episodes, pixels,
threshold-labelled sparse rewards."""

import numpy as np
import pytest
import torch

import dreamsmooth.envs  # noqa: E402,F401  (first: it chooses MUJOCO_GL before dm_control loads)

pytest.importorskip("dm_control")

from dreamsmooth.envs import make, reward_sources  # noqa: E402  (sets MUJOCO_GL first)
from dreamsmooth.envs import dmc  # noqa: E402

torch.set_num_threads(1)


def test_dmc_state_specs_episode_and_truncation():
    env = make("dmc-cartpole-swingup_sparse", seed=0)
    obs = env.observation_spec["observation"]
    assert obs.shape == (5,) and obs.dtype == torch.float32
    assert env.action_spec.shape == (1,)
    assert "pixels" not in env.observation_spec.keys()
    td = env.rollout(2000, break_when_any_done=True)
    # 1000 environment steps at action repeat 2
    assert td.shape == (500,) == (env.max_episode_steps,)
    nxt = td["next"]
    assert nxt["truncated"][-1].item() and not nxt["terminated"].any()
    assert not nxt["done"][:-1].any()
    assert nxt["reward"].dtype == torch.float32
    assert nxt["reward_source"].shape == (500, 1) and nxt["reward_source"].dtype == torch.int64
    # rewards are summed over the 2 repeated steps, each in [0, 1]
    assert (nxt["reward"] >= 0).all() and (nxt["reward"] <= 2).all()


def test_dmc_sparse_reward_fires_at_success_state():
    """Put the cartpole upright and centred: swingup_sparse pays 1 per env step,
    so the agent step pays 2 and is labelled as a sparse event."""
    env = make("dmc-cartpole-swingup_sparse", seed=0)
    assert reward_sources("dmc-cartpole-swingup_sparse") == ["none", "reward_above_threshold"]
    td = env.reset()
    physics = env.dmc_physics
    with physics.reset_context():
        physics.named.data.qpos["slider"] = 0.0
        physics.named.data.qpos["hinge_1"] = 0.0  # pole upright
        physics.named.data.qvel[:] = 0.0
    td["action"] = torch.zeros(1)
    nxt = env.step(td)["next"]
    assert nxt["reward"].item() == pytest.approx(2.0)
    assert nxt["reward_source"].item() == 1
    # hanging down: no reward, no event
    with physics.reset_context():
        physics.named.data.qpos["hinge_1"] = np.pi
        physics.named.data.qvel[:] = 0.0
    nxt["action"] = torch.zeros(1)
    nxt = env.step(nxt)["next"]
    assert nxt["reward"].item() == 0.0 and nxt["reward_source"].item() == 0


def test_dmc_pixels_fast_render():
    env = make("dmc-walker-walk-pixel", seed=0, fast_render=True)
    spec = env.observation_spec["pixels"]
    assert spec.shape == (3, 64, 64) and spec.dtype == torch.uint8
    assert "observation" not in env.observation_spec.keys()
    td = env.rollout(5)
    px = td["next", "pixels"]
    assert px.shape == (5, 3, 64, 64) and px.dtype == torch.uint8
    assert px.float().std() > 10
    assert not torch.equal(px[0], px[-1])  # the walker moves


def test_dmc_pixels_with_state_default_render():
    env = make("dmc-cartpole-swingup-pixel", seed=0, with_state=True)
    td = env.rollout(3)
    assert td["next", "observation"].shape == (3, 5)
    assert td["next", "pixels"].float().std() > 10


def test_dmc_names_cover_paper_and_suite_benchmark():
    from dm_control import suite

    bench = {f"{d}-{t}" for d, t in suite.BENCHMARKING}
    assert bench <= set(dmc.BENCHMARKING)
    names = set(dmc.names())
    for t in dmc.PAPER_TASKS + dmc.SPARSE_TASKS:
        assert f"dmc-{t}" in names and f"dmc-{t}-pixel" in names
    for t in set(dmc.PAPER_TASKS) | set(dmc.SPARSE_TASKS):
        d, task = t.split("-")
        assert (d, task) in suite.ALL_TASKS


@pytest.mark.parametrize(
    "task", sorted(set(dmc.PAPER_TASKS) | set(dmc.SPARSE_TASKS) | set(dmc.BENCHMARKING))
)
def test_dmc_listed_tasks_construct_and_step(task):
    env = make(f"dmc-{task}", seed=0)
    td = env.rollout(3)
    assert td["next", "observation"].dtype == torch.float32
    assert td.shape == (3,)


@pytest.mark.slow
def test_dmc_pixel_full_episode_default_render():
    env = make("dmc-cheetah-run-pixel", seed=0)
    td = env.rollout(2000, break_when_any_done=True)
    assert td.shape == (500,)
    assert td["next", "truncated"][-1].item()


def test_dmc_fast_render_changes_the_model_and_the_image():
    slow = make("dmc-cheetah-run-pixel", seed=0)
    fast = make("dmc-cheetah-run-pixel", seed=0, fast_render=True)
    m = fast.dmc_physics.model
    assert (m.light_castshadow == 0).all() and (m.mat_reflectance == 0).all()
    assert m.vis.quality.offsamples == 0
    assert slow.dmc_physics.model.vis.quality.offsamples > 0
    a, b = slow.reset()["pixels"], fast.reset()["pixels"]
    assert a.shape == b.shape == (3, 64, 64)
    assert not torch.equal(a, b)
    assert (a.float() - b.float()).abs().mean() < 40  # same scene, different shading


@pytest.mark.parametrize("with_state", [False, True])
def test_dmc_pixels_kept_camera_match_physics_render(with_state, monkeypatch):
    """The pixel env renders through one kept camera: each frame equals dm_control's own
    ``Physics.render`` of the same state (the reference), state entries unchanged, and the
    camera is built once for the env's life, not once per frame."""
    from dm_control import mujoco as dm_mujoco

    built = []
    original_init = dm_mujoco.Camera.__init__

    def counting_init(self, *args, **kwargs):
        built.append(1)
        original_init(self, *args, **kwargs)

    env = make("dmc-cartpole-swingup-pixel", seed=0, with_state=with_state)
    monkeypatch.setattr(dm_mujoco.Camera, "__init__", counting_init)
    physics = env.dmc_physics
    td = env.reset()
    torch.manual_seed(0)
    for _ in range(30):
        td = env.rand_step(td)["next"]
        reference = physics.render(height=64, width=64, camera_id=0)  # builds its own camera: counted
        np.testing.assert_array_equal(td["pixels"].permute(1, 2, 0).numpy(), reference)
        if with_state:  # cartpole's observation: cart position, pole cos/sin, velocities
            expected = np.concatenate([physics.bounded_position(), physics.velocity()]).astype(np.float32)
            np.testing.assert_allclose(td["observation"].numpy(), expected, rtol=1e-6)
    assert len(built) == 30 + 1  # 30 references, and the env's first render after the patch
    env.close()


def test_kept_camera_follows_a_new_physics_object():
    """A KeptCamera handed a different Physics builds a camera for it: the frame is that
    physics' own ``Physics.render`` (cartpole then cheetah), not the first scene's."""
    from dm_control import suite

    from dreamsmooth.envs.rendering import KeptCamera

    camera = KeptCamera(64, 64, 0)
    for domain, task in (("cartpole", "swingup"), ("cheetah", "run"), ("cartpole", "swingup")):
        physics = suite.load(domain, task, task_kwargs={"random": 0}).physics
        np.testing.assert_array_equal(camera.render(physics), physics.render(height=64, width=64, camera_id=0))
    camera.free()
    camera.free()  # a second free is a no-op
