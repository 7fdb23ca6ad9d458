"""A scripted controller for ``robodesk`` (state): demonstrations that reach the sparse rewards.

Random play on RoboDesk never completes a task, and a CPU cannot afford training a policy that does, so
the reward-model study (``benchmarks/reward_prediction.py data=scripted``) takes its RoboDesk
episodes from this hand-written controller. It reads only the state observation (the layout of
:mod:`dreamsmooth.envs.robodesk`) and acts through the env's own action space (end-effector xyz
deltas in [-1, 1], wrist, gripper):

1. ``flat_block_in_bin``: go above a point 7 cm behind the flat block on the line from the bin's
   centre through the block, descend to 4 cm above the desk, push the block along that line
   (correcting sideways drift) until it drops off the front edge into the bin.
2. ``upright_block_off_table``: the same push towards +x (the desk's right edge), coming down
   20 cm to the block's left at desk height, on a line 2 cm in front of its centre
   (:data:`UPRIGHT_PUSH`; version 1 came down 12 cm away, landed on the block and stalled).
3. ``push_green``: go above the green button and press down (only reached if 2 succeeds).

Which task is current is read from the state, with RoboDesk's own success tests: the flat block
inside the bin's box means task 1 is done, the upright block below z 0.6 that task 2 is. ``version``
picks the task-2 push (1: the first RoboDesk study data; 2, the default). With
``explore=True`` Gaussian noise (``noise``, in action units) is added to the xyz command, so that
episodes differ and also cover failed pushes. Measured success: ``benchmarks/results/reward_prediction``.
"""

from __future__ import annotations

import numpy as np
import torch

from .robodesk import STATE_DIM

# Offsets into the ``robodesk`` state observation (see robodesk.py's docstring): robot qpos (9),
# qvel (9), end effector (3), object qpos (drawer, slide, 3 buttons, 3 lights, then the ball,
# upright block and flat block free joints: position + quaternion each), object qvel (26).
EE = slice(18, 21)
UPRIGHT_BLOCK = slice(36, 39)
FLAT_BLOCK = slice(43, 46)

BIN_CENTRE = np.array([0.40, 0.50])  # RoboDesk's _put_in_bin box: x 0.28-0.52, y 0.38-0.62, z 0-0.4
GREEN_BUTTON = np.array([-0.25, 0.625])
STEP_M = 0.04  # metres of position error that saturate the command (RoboDesk moves 1 cm per unit per repeat)

APPROACH, DESCEND, PUSH = 0, 1, 2
#: ``upright_block_off_table`` push per controller version, metres: (approach offset to the block's
#: left, push height, closest the hand's centre may come to the block's centre along the push before
#: it counts as past it, sideways offset of the push line from the block's centre in y). Version 1
#: (the first study data) comes down 12 cm from the block, where the hand lands on it and stalls;
#: version 2 comes down 20 cm away at desk height (on a line centred on the block, the hand mostly
#: slides it a few mm per pass; 2 cm in front it tips and pushes it off the right edge).
UPRIGHT_PUSH = {1: (0.12, 0.87, 0.09, 0.0), 2: (0.20, 0.80, 0.05, -0.02)}
VERSION = 2
DESCEND_TOL = 0.04  # m above the push height that counts as down (the hand may rest on the block)
FLAT_OFFSET = 0.07  # m behind the flat block's centre where the hand comes down


def flat_block_in_bin(pos: np.ndarray) -> bool:
    """RoboDesk's success test of ``flat_block_in_bin`` on the block position ``pos`` [3] (m)."""
    return bool(0.28 < pos[0] < 0.52 and 0.38 < pos[1] < 0.62 and 0.0 < pos[2] < 0.4)


def current_task(obs: np.ndarray) -> int:
    """Index into ``robodesk.TASKS`` of the task still to be done, from a state observation [76]."""
    if not flat_block_in_bin(obs[FLAT_BLOCK]):
        return 0
    return 1 if obs[UPRIGHT_BLOCK][2] >= 0.6 else 2


def _towards(ee: np.ndarray, target: np.ndarray) -> np.ndarray:
    return np.clip((target - ee) / STEP_M, -1.0, 1.0)


class ScriptedDeskPolicy:
    """Batched scripted policy with the agents' ``act`` protocol, for the loop's ``EnvStepper``.

    ``act(obs, state, explore)``: ``obs["observation"]`` float32 [n, 76], ``obs["is_init"]`` bool
    [n] (True on an episode's first step); ``state`` the per-env phase, int64 [n]. Returns the
    action float32 [n, 5] in [-1, 1] and the new state.
    """

    device = torch.device("cpu")

    def __init__(self, noise: float = 0.3, seed: int = 0, version: int = VERSION):
        if not noise >= 0:
            raise ValueError(f"noise must be >= 0 (action units), got {noise!r}")
        if version not in UPRIGHT_PUSH:
            raise ValueError(f"version must be one of {sorted(UPRIGHT_PUSH)}, got {version!r}")
        self.noise = float(noise)
        self.version = int(version)
        self.rng = np.random.default_rng(seed)

    def initial_state(self, n: int) -> torch.Tensor:
        return torch.zeros(n, 2, dtype=torch.long)  # phase, task the phase belongs to

    def act(self, obs, state: torch.Tensor, explore: bool = True):
        x = obs["observation"].detach().cpu().numpy().astype(np.float64)
        if x.ndim != 2 or x.shape[1] != STATE_DIM:
            raise ValueError(f"ScriptedDeskPolicy needs the robodesk state observation [n, {STATE_DIM}], "
                             f"got {tuple(x.shape)}")
        state = state.clone()
        if "is_init" in obs.keys():
            state[obs["is_init"].reshape(-1).cpu()] = 0
        actions = np.zeros((len(x), 5))
        for i, row in enumerate(x):
            task = current_task(row)
            if int(state[i, 1]) != task:
                state[i] = torch.tensor([APPROACH, task])
            actions[i, :3], state[i, 0] = self._step(row, task, int(state[i, 0]), UPRIGHT_PUSH[self.version])
        actions[:, 4] = -1.0  # gripper closed: a narrower hand to push with
        if explore and self.noise > 0:
            actions[:, :3] += self.rng.normal(0.0, self.noise, (len(x), 3))
        return torch.as_tensor(np.clip(actions, -1.0, 1.0), dtype=torch.float32), state

    @staticmethod
    def _step(row: np.ndarray, task: int, phase: int, upright: tuple[float, ...]) -> tuple[np.ndarray, int]:
        ee = row[EE]
        if task == 2:
            if phase == APPROACH and np.linalg.norm(ee[:2] - GREEN_BUTTON) < 0.015:
                phase = PUSH
            return _towards(ee, np.r_[GREEN_BUTTON, 0.95 if phase == APPROACH else 0.70]), phase
        if task == 0:
            obj = row[FLAT_BLOCK]
            d, offset, z, contact = BIN_CENTRE - obj[:2], FLAT_OFFSET, 0.80, FLAT_OFFSET - 0.03
        else:
            offset, z, contact, dy = upright
            obj = row[UPRIGHT_BLOCK] + np.array([0.0, dy, 0.0])  # the hand's line, beside the block's centre
            d = np.array([1.0, 0.0])
        d = d / max(np.linalg.norm(d), 1e-6)
        behind = obj[:2] - offset * d
        if phase == APPROACH:
            if np.linalg.norm(ee[:2] - behind) < 0.015:
                phase = DESCEND
            return _towards(ee, np.r_[behind, 1.0]), phase
        if phase == DESCEND:
            if ee[2] - z < DESCEND_TOL:
                phase = PUSH
            return _towards(ee, np.r_[behind, z]), phase
        rel = ee[:2] - obj[:2]
        along = float(rel @ d)
        perp = rel - along * d
        if along > -contact or np.linalg.norm(perp) > 0.03:  # lost contact: go round again
            return _towards(ee, np.r_[behind, 1.0]), APPROACH
        return _towards(ee, np.r_[obj[:2] + 0.10 * d - 1.5 * perp, z]), PUSH
