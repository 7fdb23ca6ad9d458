"""TD-MPC's update (nicklashansen/tdmpc ``TDMPC.update`` / ``update_pi`` / ``_td_target``).

For a batch of ``B`` windows of ``H`` steps (observations ``o_0..o_H`` ``[B, H+1, ...]``,
actions ``a_t`` ``[B, H, A]``, rewards ``r_t`` and terminations ``[B, H, 1]``, importance weights
``w`` ``[B]``), with ``z_0 = h(aug(o_0))`` and ``z_{t+1}, r^_t = next(z_t, a_t)``:

* TD target ``y_t = r_t + gamma (1 - term_t) min(Q1', Q2')(h(o'_{t+1}), pi(h(o'_{t+1}), min_std))``
  (online encoder and policy, target Qs; ``o'`` a fresh random shift, no gradient);
* consistency ``c = sum_t rho^t mean_d (z_{t+1} - h'(o'_{t+1}))^2`` (target encoder ``h'``);
* reward ``l_r = sum_t rho^t (r^_t - r_t)^2``; value ``l_v = sum_t rho^t ((Q1 - y_t)^2 + (Q2 - y_t)^2)``
  with ``Q = Q(z_t, a_t)``; new priority ``sum_t rho^t (|Q1 - y_t| + |Q2 - y_t|)``;
* model loss ``mean_B w (2 c + 0.5 l_r + 0.1 l_v) / H`` (each term clamped at 1e4, the reference's
  coefficients as defaults), gradient norm clipped at 10, Adam;
* policy loss ``-sum_{t=0..H} rho^t mean_B min(Q1, Q2)(z_t, pi(z_t, min_std))`` on the detached
  latents (only the policy's parameters move), clipped at 10, its own Adam;
* every ``update_freq``-th update (the first included) the target network (a copy of the whole
  model) moves by ``tau``: ``theta' <- (1 - tau) theta' + tau theta``.

``term_t`` is ours (the reference's tasks never terminate; TD-MPC2 and this project stop TD targets
at stored terminations). Random shifts only with pixels (pad ``img_size / 21``, the reference's).
"""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F

from dreamsmooth.backends.common.metrics import ACTOR_LOSS, CRITIC_LOSS, MODEL_LOSS, REWARD_LOSS
from dreamsmooth.backends.common.augment import ShiftAug

from .model import TOLD


class TdMpcLearner:
    def __init__(self, model: TOLD, *, horizon: int, discount: float, rho: float, consistency_coef: float,
                 reward_coef: float, value_coef: float, lr: float, grad_clip_norm: float, tau: float,
                 update_freq: int, policy_std: float, shift_pad: int):
        self.model = model
        self.target = copy.deepcopy(model).requires_grad_(False)
        self.horizon, self.discount, self.rho = int(horizon), float(discount), float(rho)
        self.coef = dict(consistency=float(consistency_coef), reward=float(reward_coef), value=float(value_coef))
        self.grad_clip_norm, self.tau, self.update_freq = float(grad_clip_norm), float(tau), int(update_freq)
        self.policy_std = float(policy_std)
        self.aug = ShiftAug(shift_pad) if shift_pad > 0 else None
        self.optim = torch.optim.Adam(model.model_parameters(), lr=lr)
        self.pi_optim = torch.optim.Adam(model.policy.parameters(), lr=lr)
        self.updates = 0
        self.last_priorities: torch.Tensor | None = None

    def _augment(self, obs: torch.Tensor) -> torch.Tensor:
        """``obs`` [N, ...] -> float, randomly shifted if pixels."""
        obs = obs.float()
        return self.aug(obs) if self.aug is not None and obs.ndim == 4 else obs

    def losses(self, obs: torch.Tensor, action: torch.Tensor, reward: torch.Tensor, terminated: torch.Tensor,
               weight: torch.Tensor):
        """The model loss (to minimise), the detached latents ``[H+1]`` of ``[B, D]``, the new
        priorities ``[B]`` and the per-term means (shapes in the module docstring)."""
        B, H = action.shape[0], self.horizon
        if action.shape[1] != H:
            raise ValueError(f"windows must hold horizon={H} steps, got {action.shape[1]}")
        m = self.model
        nxt = obs[:, 1:].flatten(0, 1)  # [B*H, ...]
        with torch.no_grad():
            nxt = self._augment(nxt)
            next_z_target = self.target.h(nxt).view(B, H, -1)
            next_z = m.h(nxt)
            q_next = self.target.q_min(next_z, m.pi(next_z, self.policy_std)).view(B, H, 1)
            td_target = reward + self.discount * (1.0 - terminated) * q_next  # [B, H, 1]
        z = m.h(self._augment(obs[:, 0]))
        zs = [z.detach()]
        consistency = reward_loss = value_loss = priority = 0.0
        for t in range(H):
            q1, q2 = m.q(z, action[:, t])
            z, r_hat = m.next(z, action[:, t])
            zs.append(z.detach())
            rho, y = self.rho ** t, td_target[:, t]
            consistency = consistency + rho * (z - next_z_target[:, t]).pow(2).mean(-1, keepdim=True)
            reward_loss = reward_loss + rho * F.mse_loss(r_hat, reward[:, t], reduction="none")
            value_loss = value_loss + rho * (F.mse_loss(q1, y, reduction="none") + F.mse_loss(q2, y, reduction="none"))
            priority = priority + rho * ((q1 - y).abs() + (q2 - y).abs()).detach()
        total = (self.coef["consistency"] * consistency.clamp(max=1e4) + self.coef["reward"] * reward_loss.clamp(max=1e4)
                 + self.coef["value"] * value_loss.clamp(max=1e4)).squeeze(-1)  # [B]
        loss = (total * weight).mean() / H  # the reference scales the gradient by 1/H
        d = {"loss_consistency": consistency, REWARD_LOSS: reward_loss, CRITIC_LOSS: value_loss, MODEL_LOSS: total}
        terms = {k: float(v.detach().mean()) for k, v in d.items()}  # the shared names: common/metrics.py
        terms["loss_weighted"] = float((total.detach() * weight).mean())
        return loss, zs, priority.clamp(max=1e4).squeeze(-1), terms

    def policy_loss(self, zs: list[torch.Tensor]) -> torch.Tensor:
        loss = 0.0
        for t, z in enumerate(zs):
            loss = loss - self.model.q_min(z, self.model.pi(z, self.policy_std)).mean() * self.rho ** t
        return loss

    def update(self, obs, action, reward, terminated, weight) -> dict[str, float]:
        """One update; the new priorities are left in :attr:`last_priorities` ``[B]``."""
        self.model.train()
        loss, zs, priority, out = self.losses(obs, action, reward, terminated, weight)
        self.optim.zero_grad(set_to_none=True)
        loss.backward()
        out["grad_norm"] = float(torch.nn.utils.clip_grad_norm_(self.model.model_parameters(), self.grad_clip_norm))
        self.optim.step()

        q_params = self.model.q_parameters()
        for p in q_params:  # the policy loss moves the policy only
            p.requires_grad_(False)
        try:
            pi_loss = self.policy_loss(zs)
            self.pi_optim.zero_grad(set_to_none=True)
            pi_loss.backward()
            torch.nn.utils.clip_grad_norm_(self.model.policy.parameters(), self.grad_clip_norm)
            self.pi_optim.step()
        finally:
            for p in q_params:
                p.requires_grad_(True)
        out[ACTOR_LOSS] = float(pi_loss.detach())

        if self.updates % self.update_freq == 0:
            with torch.no_grad():
                for p, pt in zip(self.model.parameters(), self.target.parameters()):
                    pt.lerp_(p, self.tau)
        self.updates += 1
        self.model.eval()
        self.last_priorities = priority
        return out

    def state_dict(self) -> dict:
        return {"target": self.target.state_dict(), "optim": self.optim.state_dict(),
                "pi_optim": self.pi_optim.state_dict(), "updates": self.updates}

    def load_state_dict(self, state: dict) -> None:
        self.target.load_state_dict(state["target"])
        self.optim.load_state_dict(state["optim"])
        self.pi_optim.load_state_dict(state["pi_optim"])
        self.updates = int(state["updates"])
