"""The DreamerV3 agent: world model + actor-critic, their optimisers, one update, and acting."""

from __future__ import annotations

import torch
from torch import nn

from .behavior import ActorCritic
from .presets import PRECISIONS, DreamerConfig
from .world_model import WorldModel


def autocast(cfg: DreamerConfig, device: torch.device):
    """bfloat16 autocast of the forward passes when ``cfg.precision == 'bfloat16'`` (float32
    parameters and optimiser; norms, logits and losses stay float32, see layers.py/networks.py)."""
    if cfg.precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {list(PRECISIONS)}, got {cfg.precision!r}")
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=cfg.precision == "bfloat16")


def _make_opt(params, lr, eps, kind):
    params = [p for p in params if p.requires_grad]
    if kind == "adam":
        return torch.optim.Adam(params, lr=lr, eps=eps)
    if kind == "dreamerv3":
        from torchrl.trainers.algorithms.dreamer_v3 import DreamerV3Optimizer

        return DreamerV3Optimizer(params, lr=lr)
    raise ValueError(f"optimizer must be 'adam' or 'dreamerv3', got {kind!r}")


class DreamerAgent(nn.Module):
    def __init__(self, obs_shapes: dict[str, tuple], action_dim: int, discrete: bool, cfg: DreamerConfig):
        super().__init__()
        self.cfg = cfg
        self.discrete = discrete
        self.action_dim = action_dim
        self.wm = WorldModel(obs_shapes, action_dim, cfg)
        self.ac = ActorCritic(self.wm.rssm.feat_dim, action_dim, discrete, cfg)
        self.model_opt = _make_opt(self.wm.parameters(), cfg.model_lr, cfg.model_eps, cfg.optimizer)
        self.actor_opt = _make_opt(self.ac.actor.parameters(), cfg.actor_lr, cfg.actor_eps, cfg.optimizer)
        self.critic_opt = _make_opt(self.ac.critic.parameters(), cfg.critic_lr, cfg.critic_eps, cfg.optimizer)
        self._actor_params = list(self.ac.actor.parameters())
        self._carry = None  # carry_state: last posterior of the previous batch (the loop checkpoints it)
        autocast(cfg, torch.device("cpu"))  # validates cfg.precision
        if cfg.compile:
            self.wm.rssm.compile_step()
            self.ac.compile_imagination()

    # ------------------------------------------------------------------ training
    def _step(self, opt, params, loss, clip, grads=None):
        if grads is None:
            opt.zero_grad(set_to_none=True)
            loss.backward()
        else:
            for p, g in zip(params, grads):
                p.grad = g
        norm = torch.nn.utils.clip_grad_norm_(params, clip) if clip else torch.zeros(())
        opt.step()
        return float(norm)

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    def train_world_model(self, batch: dict) -> tuple[dict, dict]:
        """One world-model update on ``batch``. With ``carry_state`` (the 2023 reference's training
        loop) each batch row starts from the last posterior state of the same row of the previous
        batch (detached; an unrelated window of the replay), the first batch from the initial
        state; otherwise every window starts from the initial state."""
        start = self._carry if self.cfg.carry_state else None
        if start is not None and start[0].shape[0] != batch["action"].shape[0]:
            start = None  # a batch of another size (e.g. a diagnostic call)
        with autocast(self.cfg, self.device):
            loss, metrics, starts = self.wm.loss(batch, start)
        self._carry = starts.pop("last")
        metrics["wm/grad_norm"] = self._step(self.model_opt, list(self.wm.parameters()), loss, self.cfg.model_clip)
        return metrics, starts

    def train_behavior(self, starts: dict) -> dict:
        with autocast(self.cfg, self.device):
            actor_loss, metrics, traj = self.ac.actor_loss(self.wm, starts)
        # Only the actor is updated by the actor loss; autograd.grad keeps world-model/critic grads out
        # (with backprop gradients the loss depends on them).
        grads = torch.autograd.grad(actor_loss, self._actor_params, allow_unused=True)
        grads = [torch.zeros_like(p) if g is None else g for p, g in zip(self._actor_params, grads)]
        metrics["actor/grad_norm"] = self._step(self.actor_opt, self._actor_params, actor_loss, self.cfg.actor_clip, grads)
        with autocast(self.cfg, self.device):
            critic_loss, cmetrics = self.ac.critic_loss(traj)
        metrics.update(cmetrics)
        metrics["critic/grad_norm"] = self._step(
            self.critic_opt, list(self.ac.critic.parameters()), critic_loss, self.cfg.critic_clip
        )
        self.ac.update_slow()
        return metrics

    def train_step(self, batch: dict) -> dict:
        metrics, starts = self.train_world_model(batch)
        metrics.update(self.train_behavior(starts))
        return metrics

    def optim_state_dict(self) -> dict:
        return {
            "model": self.model_opt.state_dict(),
            "actor": self.actor_opt.state_dict(),
            "critic": self.critic_opt.state_dict(),
        }

    def load_optim_state_dict(self, state: dict) -> None:
        self.model_opt.load_state_dict(state["model"])
        self.actor_opt.load_state_dict(state["actor"])
        self.critic_opt.load_state_dict(state["critic"])

    # ------------------------------------------------------------------ acting
    @torch.no_grad()
    def initial_state(self, batch: int) -> dict:
        stoch, deter = (x.clone() for x in self.wm.rssm.initial((batch,)))
        return {"stoch": stoch, "deter": deter, "action": torch.zeros(batch, self.action_dim)}

    @torch.no_grad()
    def act(self, obs: dict, is_first: torch.Tensor, state: dict, explore: bool = True) -> tuple[torch.Tensor, dict, torch.Tensor]:
        """One policy step for a batch of envs. Returns (action in [-1, 1] or one-hot, new state,
        predicted reward of the state just observed, i.e. of the reward that led to ``obs``)."""
        with autocast(self.cfg, self.device):
            embed = self.wm.encoder(obs)
            stoch, deter, _ = self.wm.rssm.obs_step(state["stoch"], state["deter"], state["action"], embed, is_first)
            feat = self.wm.rssm.feat(stoch, deter)
            pred_reward = self.wm.reward(feat)
            dist = self.ac.policy(feat)
            action = dist.sample() if explore else dist.mode()
        if not self.discrete:
            action = action.clamp(-1.0, 1.0)
        return action, {"stoch": stoch, "deter": deter, "action": action}, pred_reward
