"""The paper's RoboDesk task: ``robodesk`` (state, never renders) and ``robodesk-pixel``.

RoboDesk (Franka arm at a desk, dm_control physics) with three tasks to be done
in order: ``flat_block_in_bin``, ``upright_block_off_table``, ``push_green``.
Reward per agent step: RoboDesk's dense reward of the current task (summed over
the 8 repeated steps, each in [0, 1]) plus ``TASK_BONUS`` (+300) on the step at
which the current task's success test first passes; the next task becomes
current at the start of the following step. After the last task, no further
bonus. Action repeat 8, episodes of 2400 environment steps = 300 agent steps,
ended as truncated (RoboDesk's own length limit; no terminal state).

Specs: action float32 [5] in [-1, 1] (end-effector xyz deltas, wrist, gripper).
``robodesk``: "observation" float32 [76] = robot qpos (9), robot qvel (9),
end-effector position (3), object qpos (29), object qvel (26). (Upstream fills
its ``qpos_objects`` entry with velocities; this uses the positions.)
``robodesk-pixel``: "pixels" uint8 [3, 64, 64], rendered as in the paper's code
(camera frame rendered at ``render_size`` pixels, cropped to the desk, resized
with Lanczos; ``render_size=120`` gives upstream RoboDesk's images), plus
"observation" if ``with_state``. The state variant skips RoboDesk's per-step
render entirely. Per step: ("next", "reward_source") = 1 + index of the task
completed at that step, ("next", "tasks_completed"), ("next", "task_index").

Two upstream details kept as they are, because the paper's results depend on
them: ``original_pos`` holds live views of the body positions, so the "other
objects did not move" terms are always satisfied (otherwise, after the flat
block is in the bin, ``upright_block_off_table`` could never succeed); object
positions are randomised with the global ``np.random`` (here swapped for a
per-env RandomState around each reset, so seeds are reproducible and the
global generator is untouched). Pillow >= 10 removed ``Image.ANTIALIAS``:
``Image.LANCZOS`` is the same filter.
"""

from __future__ import annotations

import numpy as np
import torch

from .common import flat_float32, gym_to_torchrl, require
from .rendering import KeptCamera, apply_fast_render

TASKS = ("flat_block_in_bin", "upright_block_off_table", "push_green")
TASK_BONUS = 300.0
ACTION_REPEAT = 8
ENV_STEPS = 2400
IMAGE_SIZE = 64
REWARD_SOURCES = ["none", *TASKS]
STATE_DIM = 9 + 9 + 3 + 29 + 26


def _upstream_free_camera(camera) -> None:
    """Upstream RoboDesk's view: the free camera at distance 1.8, azimuth 90, elevation -60."""
    cam = camera._render_camera  # noqa: SLF001
    cam.distance, cam.azimuth, cam.elevation = 1.8, 90, -60
    cam.lookat[:] = [0, 0.535, 1.1]


def _classes():
    gym = require("gymnasium", "robodesk")
    upstream = require("robodesk.robodesk", "robodesk")
    PIL_Image = require("PIL.Image", "robodesk")
    require("dm_control.mujoco", "robodesk")  # KeptCamera renders with dm_control's Camera

    class Desk(upstream.RoboDesk):
        """Upstream RoboDesk with a paper-style renderer and an optional no-render path."""

        def __init__(self, *, render: bool, image_size: int, render_size: int, fast_render: bool):
            super().__init__(
                task=TASKS[0],
                reward="dense",
                action_repeat=ACTION_REPEAT,
                episode_length=ENV_STEPS,
                image_size=image_size,
            )
            self._render_images = render
            self._render_size = render_size
            self._camera = KeptCamera(render_size, render_size, -1, setup=_upstream_free_camera)
            if fast_render:
                apply_fast_render(self.physics.model.ptr)

        def close(self):
            self._camera.free()
            return super().close()

        def render(self, mode="rgb_array", resize=True):
            s = self._render_size
            image = self._camera.render(self.physics)
            if not resize:
                return image
            k = s / 120.0  # upstream's crop box is for a 120 px frame
            box = (16.75 * k, 25.0 * k, 105.0 * k, 88.75 * k)
            img = PIL_Image.fromarray(image).crop(box)
            img = img.resize((self.image_size, self.image_size), resample=PIL_Image.LANCZOS)
            return np.asarray(img)

        def _get_obs(self):
            d = self.physics.data
            n = self.num_joints
            obs = {
                "qpos_robot": d.qpos[:n].copy(),
                "qvel_robot": d.qvel[:n].copy(),
                "end_effector": self.physics.named.data.site_xpos["end_effector"].copy(),
                "qpos_objects": d.qpos[n:].copy(),
                "qvel_objects": d.qvel[n:].copy(),
            }
            if self._render_images:
                obs["image"] = self.render(resize=True)
            return obs

    class TaskSequence(gym.Env):
        """Gymnasium view of ``Desk`` running the three tasks in order."""

        metadata = {"render_modes": []}

        def __init__(self, *, pixels, with_state, image_size, render_size, fast_render):
            self.desk = Desk(
                render=pixels, image_size=image_size, render_size=render_size,
                fast_render=fast_render,
            )
            self._pixels, self._state = pixels, (not pixels) or with_state
            spaces = {}
            if self._state:
                spaces["observation"] = gym.spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32)
            if self._pixels:
                spaces["pixels"] = gym.spaces.Box(0, 255, (image_size, image_size, 3), np.uint8)
            self.observation_space = gym.spaces.Dict(spaces)
            self.action_space = gym.spaces.Box(-1.0, 1.0, (5,), np.float32)
            self._rng = np.random.RandomState()
            self.task_index = 0
            self.tasks_completed = 0
            self._advance_pending = False

        def _convert(self, obs):
            out = {}
            if self._state:
                out["observation"] = flat_float32(
                    [obs[k] for k in ("qpos_robot", "qvel_robot", "end_effector", "qpos_objects", "qvel_objects")]
                )
            if self._pixels:
                out["pixels"] = np.array(obs["image"], dtype=np.uint8)  # PIL arrays are read-only
            return out

        def _info(self, source, active):
            return {
                "reward_source": np.array([source], dtype=np.int64),
                "tasks_completed": np.array([self.tasks_completed], dtype=np.int64),
                "task_index": np.array([active], dtype=np.int64),
            }

        def reset(self, *, seed=None, options=None):
            if seed is not None:
                self._rng = np.random.RandomState(seed)
            self.task_index = 0
            self.tasks_completed = 0
            self._advance_pending = False
            self.desk.task = TASKS[0]
            outer = np.random.get_state()
            np.random.set_state(self._rng.get_state())
            try:
                obs = self.desk.reset()
                self._rng.set_state(np.random.get_state())
            finally:
                np.random.set_state(outer)
            return self._convert(obs), self._info(0, 0)

        def step(self, action):
            if self._advance_pending:
                self.task_index = min(self.task_index + 1, len(TASKS) - 1)
                self.desk.task = TASKS[self.task_index]
                self._advance_pending = False
            active = self.task_index
            obs, reward, done, _ = self.desk.step(np.asarray(action, dtype=np.float64))
            source = 0
            if self.tasks_completed <= active and self.desk._get_task_reward(TASKS[active], "success") > 0.5:  # noqa: SLF001
                reward += TASK_BONUS
                self.tasks_completed = active + 1
                source = active + 1
                self._advance_pending = active < len(TASKS) - 1
            # RoboDesk's only "done" is its episode-length limit: a truncation.
            return self._convert(obs), float(reward), False, bool(done), self._info(source, active)

    return TaskSequence


def make(
    name: str,
    *,
    fast_render: bool = False,
    with_state: bool = False,
    size: int = IMAGE_SIZE,
    render_size: int = IMAGE_SIZE,
    seed: int | None = None,
    device: str = "cpu",
):
    pixels = name == "robodesk-pixel"
    TaskSequence = _classes()
    gym_env = TaskSequence(
        pixels=pixels, with_state=with_state, image_size=size, render_size=render_size,
        fast_render=fast_render,
    )
    info = {
        "reward_source": ((1,), torch.int64),
        "tasks_completed": ((1,), torch.int64),
        "task_index": ((1,), torch.int64),
    }
    env = gym_to_torchrl(gym_env, info_keys=info, pixels=pixels, seed=seed, device=device)
    env.max_episode_steps = ENV_STEPS // ACTION_REPEAT
    env.action_repeat = ACTION_REPEAT
    return env


def reward_sources(name: str | None = None) -> list[str]:
    return list(REWARD_SOURCES)


def task_metrics(name: str | None = None):
    """``eval/score``: tasks completed per episode (0-3, the maximum of ``tasks_completed`` over
    the episode, as the paper's code logs ``max_i_tasks_completed``); ``eval/<task>``: percent of
    episodes in which that task was completed."""
    from .scoring import GoalSequenceMetrics

    return GoalSequenceMetrics(TASKS, count_key="tasks_completed", label="tasks completed")


def names() -> list[str]:
    return ["robodesk", "robodesk-pixel"]
