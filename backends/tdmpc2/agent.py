"""TD-MPC2 behind the loop's agent protocol (:mod:`dreamsmooth.backends.common.agent`).

Acting: the batched MPPI planner (:mod:`.planner`) on the current observations, its warm-start
mean carried between steps as the agent's state (torchrl keeps it in the env's tensordict through
a primer; the loop keeps it here instead, with the same values). Updates: sampled slices of
``horizon`` transitions (``[batch_size, horizon]``, inside one episode) through torchrl's
``TdMpc2Loss`` and optimization stepper (:mod:`.learner`). Reward diagnostics: the reward head
``r(z_t, a_t)`` along the executed episode, ``z_t`` the encoding of the observation at step ``t``
and ``a_t`` the executed action (the one-step prediction the planner's first imagined step uses).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules.models.tdmpc2 import symlog_two_hot_decode

from dreamsmooth.backends.common.actions import needs_unit_scaling, unit_action_env
from dreamsmooth.backends.common.agent import TrainSpec
from dreamsmooth.backends.common.config import cfg_get
from dreamsmooth.backends.common.env_info import episode_length, observation_info

from . import presets
from .learner import TdMpc2Learner
from .model import PIXELS_FLAT_KEY, build_networks
from .planner import BatchedTdMpc2Planner


def prepare_sample(sample: TensorDictBase, pixels: bool) -> TensorDictBase:
    """Give pixel samples the flat ``"pixels_flat"`` view the torchrl loss reads (no copy), and a
    ``("next", "terminated")`` of zeros where the env has none."""
    if pixels:
        for prefix in ((), ("next",)):
            pix = sample.get((*prefix, "pixels"))
            sample.set((*prefix, PIXELS_FLAT_KEY), pix.reshape(*pix.shape[:-3], -1))
    if sample.get(("next", "terminated"), None) is None:
        r = sample.get(("next", "reward"))
        sample.set(("next", "terminated"), torch.zeros(r.shape, dtype=torch.bool, device=r.device))
    return sample


class TdMpc2:
    """TD-MPC2 (Hansen, Su, Wang 2024) with the settings ``p`` of :func:`.presets.resolve`."""

    def __init__(self, p: presets.TdMpc2Config, *, pixels: bool, obs_dim: int | None, action_dim: int, scale_actions: bool, device):
        self.p, self.pixels, self.device = p, pixels, torch.device(device)
        self.action_dim, self.scale_actions = action_dim, scale_actions
        self.obs_key = "pixels" if pixels else "observation"
        self.nets = build_networks(
            pixels=pixels, obs_dim=obs_dim, action_dim=action_dim,
            latent_dim=p.latent_dim, mlp_dim=p.mlp_dim, enc_dim=p.enc_dim,
            num_enc_layers=p.num_enc_layers, num_channels=p.num_channels, num_q=p.num_q,
            num_bins=p.num_bins, vmin=p.vmin, vmax=p.vmax, dropout=p.dropout,
            simnorm_dim=p.simnorm_dim, log_std_min=p.log_std_min,
            log_std_max=p.log_std_max, episodic=bool(p.episodic))
        for m in self.nets.modules().values():
            m.to(self.device)
        self.planner = BatchedTdMpc2Planner(
            self.nets.world_model, self.nets.policy_prior, self.nets.q_ensemble,
            termination=self.nets.termination, horizon=p.horizon, discount=p.discount,
            num_samples=p.num_samples, num_elites=p.num_elites,
            num_pi_trajs=p.num_pi_trajs,
            iterations=presets.planner_iterations_arg(p, action_dim), min_std=p.min_std,
            max_std=p.max_std, temperature=p.temperature, action_dim=action_dim)
        self.learner = TdMpc2Learner(
            self.nets, horizon=p.horizon, discount=p.discount, rho=p.rho,
            consistency_coef=p.consistency_coef, reward_coef=p.reward_coef,
            value_coef=p.value_coef, entropy_coef=p.entropy_coef,
            termination_coef=p.termination_coef, lr=p.lr, enc_lr_scale=p.enc_lr_scale,
            grad_clip_norm=p.grad_clip_norm, tau=p.tau)
        self.spec = TrainSpec(
            capacity=int(p.buffer_size), batch_size=int(p.batch_size), length=int(p.horizon),
            across_episodes=False, obs_keys=(self.obs_key,), learning_starts=int(p.seed_steps),
            update_ratio=float(p.update_ratio), pretrain_updates=int(p.pretrain_updates),
            collect_steps=int(p.collect_steps), num_envs=int(p.num_envs))

    # ------------------------------------------------------------------ acting
    def wrap_env(self, env):
        """Actions scaled to the planner's [-1, 1] where the env's bounds differ, float32 observations."""
        return unit_action_env(env, self.scale_actions)

    def initial_state(self, batch: int):
        return None  # no warm start: the planner starts from a zero mean

    @torch.no_grad()
    def act(self, obs: TensorDictBase, state, explore: bool):
        td = TensorDict({self.obs_key: obs.get(self.obs_key), self.planner.is_init_key: obs.get("is_init")},
                        batch_size=obs.batch_size, device=self.device)
        if state is not None:
            td.set(self.planner.prev_mean_key, state)
        with set_exploration_type(ExplorationType.RANDOM if explore else ExplorationType.DETERMINISTIC):
            self.planner(td)
        return td.get(self.planner.action_key), td.get(self.planner.next_prev_mean_key)

    def stats(self) -> dict[str, float]:
        return {f"plan/{k}": v for k, v in self.planner.pop_stats().items()}

    # ------------------------------------------------------------------ learning
    def update(self, batch: TensorDictBase) -> dict[str, float]:
        return self.learner.update(prepare_sample(batch, self.pixels))

    @torch.no_grad()
    def predict_rewards(self, episode: TensorDictBase) -> torch.Tensor:
        wm, q = self.nets.world_model, self.nets.q_ensemble
        obs = episode.get(self.obs_key)
        if self.pixels:
            obs = obs.reshape(obs.shape[0], -1)
        was_training = wm.training
        wm.eval()
        try:
            td = TensorDict({self.nets.observation_key: obs}, batch_size=[obs.shape[0]])
            wm.encode(td)
            td.set(wm.dynamics.in_keys[1], episode.get("action"))
            wm.step(td)
            logits = td.get(wm.reward_head.out_keys[0])
        finally:
            wm.train(was_training)
        return symlog_two_hot_decode(logits, q.vmin, q.vmax, q.num_bins).squeeze(-1)

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        return {"nets": {k: m.state_dict() for k, m in self.nets.modules().items()},
                "learner": self.learner.state_dict(), "params": self.p.as_dict()}

    def load_state_dict(self, state: dict) -> None:
        for k, m in self.nets.modules().items():
            m.load_state_dict(state["nets"][k])
        self.learner.load_state_dict(state["learner"])


def build_agent(cfg, env, device) -> TdMpc2:
    """The TD-MPC2 agent for the harness config ``cfg`` and an env like ``env``."""
    env_cfg = cfg_get(cfg, "env", {})
    pixels, obs_dim = observation_info(env)
    p = presets.resolve(cfg_get(cfg, "algo"), pixels,
                        episode_length(env, str(cfg_get(env_cfg, "name", "")), dict(cfg_get(env_cfg, "options", {}) or {})))
    spec = env.full_action_spec[env.action_key]
    return TdMpc2(p, pixels=pixels, obs_dim=obs_dim, action_dim=int(spec.shape[-1]),
                  scale_actions=needs_unit_scaling(spec, "TD-MPC"), device=device)
