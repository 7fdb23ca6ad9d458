"""TD-MPC (2022) behind the loop's agent protocol (:mod:`dreamsmooth.backends.common.agent`).

Acting: encode the observation (pixels: the last ``frame_stack`` frames, :mod:`.frames`), plan
with :class:`~.planner.TdMpcPlanner`; the agent's state per env is the warm-start mean
``[B, H, A]`` and, with pixels, the previous ``frame_stack - 1`` frames. Updates: windows of
``horizon + frame_stack - 1`` steps inside one episode (the first ``frame_stack - 1`` only give
the first stack its older frames), sampled by prioritised replay; :meth:`priorities` hands the new
priorities back to the loop. Reward diagnostics: ``R(h(o_t), a_t)`` along the episode.

Schedules (planning horizon, exploration std) read the loop's clock (``bind_clock``): agent steps
taken so far, the seed steps of random actions included; an agent outside a loop stands at step 0.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from dreamsmooth.backends.common.actions import needs_unit_scaling, unit_action_env
from dreamsmooth.backends.common.agent import PRIORITY_WEIGHT, Clock, PrioritizedReplay, TrainSpec
from dreamsmooth.backends.common.config import cfg_get
from dreamsmooth.backends.common.env_info import episode_length, observation_info

from . import presets
from .frames import stack_frames, step_stack
from .learner import TdMpcLearner
from .model import TOLD
from .planner import TdMpcPlanner, resize_mean
from .schedules import Linear, planning_horizon


class TdMpc:
    """TD-MPC (Hansen, Wang, Su 2022) with the settings ``p`` of :func:`.presets.resolve`."""

    def __init__(self, p: presets.TdMpcConfig, *, pixels: bool, obs_dim: int | None, action_dim: int, scale_actions: bool, device):
        self.p, self.pixels, self.device = p, pixels, torch.device(device)
        self.action_dim, self.scale_actions = int(action_dim), scale_actions
        self.obs_key = "pixels" if pixels else "observation"
        self.k = int(p.frame_stack) if pixels else 1
        self.model = TOLD(obs_dim=obs_dim, pixels=pixels, action_dim=action_dim, latent_dim=p.latent_dim,
                          enc_dim=p.enc_dim, mlp_dim=p.mlp_dim, num_channels=p.num_channels,
                          frame_stack=self.k).to(self.device).eval()
        self.planner = TdMpcPlanner(
            self.model, action_dim=action_dim, discount=p.discount, policy_std=p.min_std,
            num_samples=p.num_samples, num_elites=p.num_elites, num_pi_trajs=p.num_pi_trajs,
            iterations=p.iterations, temperature=p.temperature, momentum=p.momentum, max_std=p.max_std)
        self.learner = TdMpcLearner(
            self.model, horizon=p.horizon, discount=p.discount, rho=p.rho,
            consistency_coef=p.consistency_coef, reward_coef=p.reward_coef, value_coef=p.value_coef,
            lr=p.lr, grad_clip_norm=p.grad_clip_norm, tau=p.tau, update_freq=p.update_freq,
            policy_std=p.min_std, shift_pad=p.shift_pad if pixels else 0)
        self.horizon_schedule = Linear.parse(p.horizon_schedule)
        self.std_schedule = Linear.parse(p.std_schedule)
        per = PrioritizedReplay(p.per_alpha, p.per_beta, p.per_eps) if p.per else None
        self.spec = TrainSpec(
            capacity=int(p.buffer_size), batch_size=int(p.batch_size), length=int(p.horizon) + self.k - 1,
            across_episodes=False, obs_keys=(self.obs_key,), learning_starts=int(p.seed_steps),
            update_ratio=float(p.update_ratio), pretrain_updates=int(p.pretrain_updates),
            collect_steps=int(p.collect_steps), num_envs=int(p.num_envs), prioritized=per)
        self.clock: Clock = Clock()  # the loop's, once bound (bind_clock)

    # ------------------------------------------------------------------ schedules
    def bind_clock(self, clock: Clock) -> None:
        """The loop's read-only clock: the schedules' agent steps."""
        self.clock = clock

    @property
    def step(self) -> int:
        """Agent steps for the schedules (the loop's clock)."""
        return self.clock.agent_steps

    def plan_horizon(self) -> int:
        return planning_horizon(self.horizon_schedule, self.p.horizon, self.step)

    def plan_min_std(self) -> float:
        return self.std_schedule(self.step)

    # ------------------------------------------------------------------ acting
    def wrap_env(self, env):
        """Actions scaled to the planner's [-1, 1] where the env's bounds differ, float32 observations."""
        return unit_action_env(env, self.scale_actions)

    def initial_state(self, batch: int):
        return None  # (warm-start mean, frame history): none before the first step

    @torch.no_grad()
    def act(self, obs: TensorDictBase, state, explore: bool):
        mean, history = state if state is not None else (None, None)
        is_init = obs.get("is_init").reshape(-1).to(torch.bool)
        x = obs.get(self.obs_key)
        if self.pixels:
            x, history = step_stack(history, x, is_init, self.k)
        z = self.model.h(x.float())
        horizon = self.plan_horizon()
        action, mean, self._last_stats = self.planner.plan(z, resize_mean(mean, horizon), is_init, explore,
                                                           horizon, self.plan_min_std())
        return action, (mean, history)

    def stats(self) -> dict[str, float]:
        out = {f"plan/{k}": v for k, v in getattr(self, "_last_stats", {}).items()}
        out.update({"plan/horizon": float(self.plan_horizon()), "plan/min_std": self.plan_min_std()})
        return out

    # ------------------------------------------------------------------ learning
    def _windows(self, batch: TensorDictBase):
        """``[B, horizon + k - 1]`` steps -> observations ``[B, H+1, ...]`` (stacked), actions
        ``[B, H, A]``, rewards and terminations ``[B, H, 1]`` (the last ``H`` steps)."""
        k, H = self.k, int(self.p.horizon)
        obs, nxt = batch.get(self.obs_key), batch.get(("next", self.obs_key))
        frames = torch.cat([obs, nxt[:, -1:]], dim=1)  # [B, L + 1, ...]
        if self.pixels:
            is_init = batch.get("is_init").reshape(*batch.shape)
            is_init = torch.cat([is_init, torch.zeros_like(is_init[:, :1])], dim=1)
            frames = stack_frames(frames, is_init, k)
        obs_stack = frames[:, k - 1:].float()  # [B, H + 1, ...]
        sl = slice(k - 1, k - 1 + H)
        reward = batch.get(("next", "reward"))[:, sl].reshape(-1, H, 1).float()
        term = batch.get(("next", "terminated"), None)
        term = torch.zeros_like(reward) if term is None else term[:, sl].reshape(-1, H, 1).float()
        return obs_stack, batch.get("action")[:, sl].float(), reward, term

    def update(self, batch: TensorDictBase) -> dict[str, float]:
        obs, action, reward, term = self._windows(batch)
        w = batch.get(PRIORITY_WEIGHT, None)
        weight = torch.ones(obs.shape[0], device=obs.device) if w is None else w.reshape(obs.shape[0], -1)[:, 0].float()
        return self.learner.update(obs, action, reward, term, weight)

    def priorities(self) -> torch.Tensor:
        """The last update's new priority of each window ``[B]`` (its TD error, see :mod:`.learner`)."""
        if self.learner.last_priorities is None:
            raise RuntimeError("priorities() before the first update")
        return self.learner.last_priorities

    @torch.no_grad()
    def predict_rewards(self, episode: TensorDictBase) -> torch.Tensor:
        x = episode.get(self.obs_key)
        if self.pixels:
            is_init = torch.zeros(1, x.shape[0], dtype=torch.bool, device=x.device)
            is_init[0, 0] = True
            x = stack_frames(x.unsqueeze(0), is_init, self.k)[0]
        z = self.model.h(x.float())
        _, r = self.model.next(z, episode.get("action").float())
        return r.squeeze(-1)

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        return {"model": self.model.state_dict(), "learner": self.learner.state_dict(),
                "params": self.p.as_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.model.load_state_dict(state["model"])
        self.learner.load_state_dict(state["learner"])


def build_agent(cfg, env, device) -> TdMpc:
    """The TD-MPC agent for the harness config ``cfg`` and an env like ``env``."""
    env_cfg = cfg_get(cfg, "env", {})
    pixels, obs_dim = observation_info(env)
    length = episode_length(env, str(cfg_get(env_cfg, "name", "")), dict(cfg_get(env_cfg, "options", {}) or {}))
    p = presets.resolve(cfg_get(cfg, "algo"), pixels, length)
    spec = env.full_action_spec[env.action_key]
    return TdMpc(p, pixels=pixels, obs_dim=obs_dim, action_dim=int(spec.shape[-1]),
                 scale_actions=needs_unit_scaling(spec, "TD-MPC"), device=device)
