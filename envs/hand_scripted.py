"""A scripted controller for ``hand`` (state): demonstrations that reach the goal orientations.

Random play on Hand, and the policies a CPU can train in hours, rarely reach a goal orientation (3 goals
in the 64 episodes of the best TD-MPC2 run here), so the reward-model study
(``benchmarks/reward_prediction.py env=hand data=scripted``) takes its Hand episodes from this
controller: predictive sampling on the env's own simulator (true dynamics, no learning). At each
agent step it copies the current MuJoCo state into a scratch ``MjData``, rolls out ``samples``
action sequences of ``horizon`` agent steps (the nominal sequence, shifted by one step, and
``samples - 1`` Gaussian perturbations of it with std ``sigma``), scores each by the summed cost
``angle(cube, current goal) + 20 * |cube position - its position at the episode's start|`` (rad,
m), executes the first action of the cheapest and keeps it as the next nominal. ``noise`` adds
Gaussian exploration noise (action units) to the executed action, so that episodes also differ in
how the cube is moved.

It needs the simulator, not only the observation: :meth:`ScriptedHandPolicy.bind` is given the
torchrl envs it will act in (``benchmarks/reward_prediction.py`` does this) and finds each one's
Gymnasium-Robotics env. The rollouts step MuJoCo as the env's own ``step`` does (control = the
actuators' centre + action x half range, clipped; ``n_substeps`` physics steps per agent step) and
never touch the env's own ``MjData``. Measured success: ``benchmarks/results/reward_prediction``.
"""

from __future__ import annotations

import numpy as np
import torch

from .hand import GOAL_QUATERNIONS

ACTION_DIM = 20
POSITION_COST = 20.0  # per metre the cube moves away from where it started (keeps it in the palm)


def rotation_angle(quat: np.ndarray, goal: np.ndarray) -> float:
    """Angle (rad, in [0, pi]) of the rotation between two unit quaternions (w, x, y, z)."""
    q = quat / np.linalg.norm(quat)
    g = goal / np.linalg.norm(goal)
    return float(2.0 * np.arccos(min(1.0, abs(float(np.dot(q, g))))))


def simulator(env):
    """The Gymnasium-Robotics env inside a torchrl env made by :func:`dreamsmooth.envs.make`
    (through any ``TransformedEnv`` layers); ``TypeError`` if ``env`` is not a ``hand`` env."""
    base = env
    while hasattr(base, "base_env"):
        base = base.base_env
    inner = getattr(base, "_env", None)
    sim = getattr(inner, "unwrapped", None)
    if sim is None or not all(hasattr(sim, a) for a in ("model", "data", "goal_index", "_switch_pending", "n_substeps")):
        raise TypeError(f"ScriptedHandPolicy needs a 'hand' env made by dreamsmooth.envs.make, got {type(env).__name__}")
    return sim


class _Planner:
    """Predictive sampling for one env: its simulator, a scratch copy and the action scaling."""

    def __init__(self, sim):
        import mujoco

        self.mujoco, self.sim = mujoco, sim
        self.model = sim.model
        self.scratch = mujoco.MjData(self.model)
        self.spec = mujoco.mjtState.mjSTATE_INTEGRATION
        self.buffer = np.zeros(mujoco.mj_stateSize(self.model, self.spec))
        ctrl = self.model.actuator_ctrlrange
        self.low, self.high = ctrl[:, 0], ctrl[:, 1]
        self.centre, self.half = (ctrl[:, 1] + ctrl[:, 0]) / 2.0, (ctrl[:, 1] - ctrl[:, 0]) / 2.0
        joint = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, "object:joint")
        self.qadr = int(self.model.jnt_qposadr[joint])

    def goal(self) -> np.ndarray:
        """The goal quaternion of the env's next step (the env switches goals one step after a success)."""
        index = int(self.sim.goal_index) + int(bool(self.sim._switch_pending))
        quat = GOAL_QUATERNIONS[index % len(GOAL_QUATERNIONS)]
        return quat / np.linalg.norm(quat)

    def cube_position(self, data) -> np.ndarray:
        return data.qpos[self.qadr:self.qadr + 3].copy()

    def cost(self, actions: np.ndarray, goal_quat: np.ndarray, start: np.ndarray) -> float:
        """Summed cost of ``actions`` [H, 20] from the env's current state."""
        m = self.mujoco
        m.mj_getState(self.model, self.sim.data, self.buffer, self.spec)
        m.mj_setState(self.model, self.scratch, self.buffer, self.spec)
        total = 0.0
        for a in actions:
            self.scratch.ctrl[:] = np.clip(self.centre + a * self.half, self.low, self.high)
            m.mj_step(self.model, self.scratch, nstep=int(self.sim.n_substeps))
            q = self.scratch.qpos[self.qadr:self.qadr + 7]
            total += rotation_angle(q[3:], goal_quat) + POSITION_COST * float(np.linalg.norm(q[:3] - start))
        return total


class ScriptedHandPolicy:
    """Batched predictive-sampling controller with the agents' ``act`` protocol (``EnvStepper``).

    ``act(obs, state, explore)``: ``obs["is_init"]`` bool [n, 1] (True on an episode's first
    step); ``state`` float32 [n, horizon * 20 + 3] (the nominal action sequence, then the cube's
    starting position in m). Returns the action float32 [n, 20] in [-1, 1] and the new state.
    :meth:`bind` must be called first with the ``n`` envs it acts in.
    """

    device = torch.device("cpu")
    version = 1  # reward_prediction's data cache keys on it and the noise: raise it when the planner changes

    def __init__(self, noise: float = 0.0, seed: int = 0, samples: int = 16, horizon: int = 6, sigma: float = 0.3,
                 version: int = 1):
        if version != self.version:  # the one version so far (benchmarks/reward_prediction.py's script_version)
            raise ValueError(f"version must be 1 (the only Hand controller), got {version!r}")
        if not noise >= 0:
            raise ValueError(f"noise must be >= 0 (action units), got {noise!r}")
        if not (isinstance(samples, int) and samples >= 2):
            raise ValueError(f"samples must be an integer >= 2, got {samples!r}")
        if not (isinstance(horizon, int) and horizon >= 1):
            raise ValueError(f"horizon must be an integer >= 1 (agent steps), got {horizon!r}")
        if not sigma > 0:
            raise ValueError(f"sigma must be > 0 (action units), got {sigma!r}")
        self.noise, self.samples, self.horizon, self.sigma = float(noise), samples, horizon, float(sigma)
        self.rng = np.random.default_rng(seed)
        self.planners: list[_Planner] = []

    def bind(self, envs) -> None:
        """Plan on the simulators of ``envs`` (torchrl ``hand`` envs, one per batch row)."""
        self.planners = [_Planner(simulator(e)) for e in envs]

    def initial_state(self, n: int) -> torch.Tensor:
        return torch.zeros(n, self.horizon * ACTION_DIM + 3)

    def act(self, obs, state: torch.Tensor, explore: bool = True):
        n = state.shape[0]
        if len(self.planners) != n:
            raise RuntimeError(f"ScriptedHandPolicy.bind was given {len(self.planners)} envs, act {n} rows: "
                               "call bind(envs) with the envs it acts in")
        is_init = obs["is_init"].reshape(-1).cpu().numpy() if "is_init" in obs.keys() else np.zeros(n, bool)
        state = state.clone()
        actions = np.zeros((n, ACTION_DIM))
        for i, planner in enumerate(self.planners):
            row = state[i].numpy().astype(np.float64)
            nominal, start = row[:-3].reshape(self.horizon, ACTION_DIM), row[-3:]
            if is_init[i]:
                nominal, start = np.zeros_like(nominal), planner.cube_position(planner.sim.data)
            goal = planner.goal()
            candidates = nominal[None] + self.sigma * self.rng.standard_normal((self.samples, self.horizon, ACTION_DIM))
            candidates[0] = nominal
            candidates = np.clip(candidates, -1.0, 1.0)
            best = candidates[int(np.argmin([planner.cost(c, goal, start) for c in candidates]))]
            actions[i] = best[0]
            nominal = np.concatenate([best[1:], best[-1:]])
            state[i] = torch.as_tensor(np.concatenate([nominal.reshape(-1), start]), dtype=state.dtype)
        if explore and self.noise > 0:
            actions += self.rng.normal(0.0, self.noise, actions.shape)
        return torch.as_tensor(np.clip(actions, -1.0, 1.0), dtype=torch.float32), state


__all__ = ["ScriptedHandPolicy", "rotation_angle", "simulator"]
