"""MBPO's policy learner: SAC (Haarnoja et al. 2018, the variant without a value network) on plain tensors.

The same math as torchrl's ``SACLoss(num_qvalue_nets=2, loss_function="l2", delay_qvalue=True)``
with its TD(0) target and ``SoftUpdate``, written out here because that loss costs more than the
update itself at MBPO's sizes: every call goes through TensorDicts, a vmapped functional Q and
per-call parameter views. Here the Q ensemble is one module whose layers are batched matmuls over
``[num_q, B, d]`` and the actor is the plain network behind the acting ``ProbabilisticActor``.

Per step on ``(s, a, r, s', terminated)`` (``alpha = exp(log_alpha)``, held constant in the actor
and critic terms):

* target ``y = r + gamma * (1 - terminated) * min_i (Qtarget_i(s', a') - alpha * log pi(a'|s'))``
  with ``a' ~ pi(s')``, no gradient;
* ``loss_qvalue = mean_b sum_i (Q_i(s, a) - y)^2``;
* ``loss_actor = mean_b (alpha * log pi(a~|s) - min_i Q_i(s, a~))`` with ``a~ ~ pi(s)``
  reparameterised and the Q weights held constant (gradients reach the actor only);
* ``loss_alpha = mean_b (-log_alpha * (log pi(a~|s) + target_entropy))``, ``log pi`` held constant;
* one backward of the sum, one Adam step (lr ``lr``) of the actor, Q and alpha parameters, then
  ``Qtarget <- (1 - tau) Qtarget + tau Q``.

The policy is a tanh Gaussian (torchrl's ``TanhNormal`` in [-1, 1], which the acting actor uses), its
action and log-probability from the same pre-tanh draw (``rsample_and_log_prob``), as torchrl's loss
takes them; :func:`tanh_normal_rsample` does that draw's arithmetic without the distribution objects.
"""

from __future__ import annotations

import copy
import math

import torch
from torch import nn
from torch.nn import functional as F

from .ensemble import EnsembleLinear


class _ClampedTanh(torch.autograd.Function):
    """``tanh(x)`` clamped to ``+-(1 - resolution)`` of the dtype (so that ``atanh`` and
    ``log(1 - y^2)`` stay finite) with the gradient ``1 - y^2`` of the clamped value, also where
    the clamp is active: torchrl's ``TanhNormal`` transform (``safe_tanh``)."""

    @staticmethod
    def forward(ctx, x):
        lim = 1.0 - torch.finfo(x.dtype).resolution
        y = x.tanh().clamp_(-lim, lim)
        ctx.save_for_backward(y)
        return y

    @staticmethod
    def backward(ctx, grad):
        (y,) = ctx.saved_tensors
        return grad * (1 - y.pow(2))


def tanh_normal_rsample(loc: torch.Tensor, scale: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """A reparameterised draw ``a = tanh(u)``, ``u = loc + scale * eps`` ``[N, a]``, of torchrl's
    ``TanhNormal(loc, scale)`` in [-1, 1] and its log-probability ``[N]`` (the arithmetic of its
    ``rsample_and_log_prob``: the Normal's log-density of ``u`` minus ``log |d tanh / du|`` in
    the stable form ``2 (log 2 - u - softplus(-2 u))``), written out because building the
    distribution objects costs more per call than this arithmetic at SAC's batch sizes."""
    u = loc + torch.randn_like(loc) * scale
    log_normal = -((u - loc) ** 2) / (2 * scale ** 2) - scale.log() - math.log(math.sqrt(2 * math.pi))
    log_det = 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))
    return _ClampedTanh.apply(u), log_normal.sum(-1) - log_det.sum(-1)


class QEnsemble(nn.Module):
    """``num_q`` independent MLPs ``[obs, action] -> Q`` (``depth`` ReLU layers of ``hidden``),
    each layer one batched matmul over the members. Initialised as ``nn.Linear`` (weights and
    biases uniform in ``+-1/sqrt(fan_in)``), each member drawn independently.

    The first layer's weight ``[num_q, obs_dim + action_dim, hidden]`` is applied as its
    observation rows and its action rows separately (``b + [o, a] W = (b + o W_o) + a W_a``), so
    that the observations' share can serve two passes over the same observations
    (:meth:`obs_share`, :meth:`from_obs_share`) and a pass that differentiates the actions only
    does not compute the gradient for the observations' columns."""

    def __init__(self, num_q: int, obs_dim: int, action_dim: int, hidden: int, depth: int):
        super().__init__()
        sizes = [obs_dim + action_dim] + [hidden] * depth + [1]
        self.num_q, self.obs_dim = num_q, obs_dim
        self.layers = nn.ModuleList(EnsembleLinear(num_q, a, b) for a, b in zip(sizes[:-1], sizes[1:]))
        with torch.no_grad():
            for layer in self.layers:
                bound = 1.0 / math.sqrt(layer.weight.shape[1])
                layer.weight.uniform_(-bound, bound)
                layer.bias.uniform_(-bound, bound)

    def _weights(self, i: int, frozen: bool) -> tuple[torch.Tensor, torch.Tensor]:
        layer = self.layers[i]
        return (layer.weight.detach(), layer.bias.detach()) if frozen else (layer.weight, layer.bias)

    def obs_share(self, obs: torch.Tensor, *, frozen: bool = False) -> torch.Tensor:
        """The first layer's bias plus the observations' part, ``b + o W_o`` ``[num_q, N, hidden]``
        of ``obs [N, o]``."""
        w, b = self._weights(0, frozen)
        return torch.baddbmm(b, obs.unsqueeze(0).expand(self.num_q, *obs.shape), w[:, :self.obs_dim])

    def from_obs_share(self, share: torch.Tensor, action: torch.Tensor, *, frozen: bool = False) -> torch.Tensor:
        """``Q [num_q, N]`` from :meth:`obs_share` ``[num_q, N, hidden]`` and ``action [N, a]``."""
        w, _ = self._weights(0, frozen)
        h = torch.baddbmm(share, action.unsqueeze(0).expand(self.num_q, *action.shape), w[:, self.obs_dim:])
        for i in range(1, len(self.layers)):
            h = F.relu(h, inplace=True)  # the matmul's backward does not need its output
            w, b = self._weights(i, frozen)
            if i < len(self.layers) - 1:
                h = torch.baddbmm(b, h, w)
            else:  # one output: a product and a sum, whose backward is cheaper than a width-1 matmul's
                h = (h * w.transpose(1, 2)).sum(-1, keepdim=True) + b
        return h.squeeze(-1)

    def forward(self, obs: torch.Tensor, action: torch.Tensor, *, frozen: bool = False) -> torch.Tensor:
        """``Q [num_q, N]`` of ``obs [N, o]``, ``action [N, a]``; ``frozen``: the weights held
        constant (gradients reach the inputs only)."""
        return self.from_obs_share(self.obs_share(obs, frozen=frozen), action, frozen=frozen)


class Sac(nn.Module):
    """SAC on ``actor_net`` (``obs [N, o] -> (loc, scale) [N, a]``, the acting actor's network) and
    a fresh Q ensemble, on ``device``; see the module docstring for the losses. ``target_entropy``:
    a number or ``"auto"`` (``-action_dim``)."""

    def __init__(self, actor_net: nn.Module, *, obs_dim: int, action_dim: int, hidden: int, depth: int,
                 gamma: float, tau: float, lr: float, alpha_init: float, target_entropy, num_q: int = 2,
                 device="cpu"):
        super().__init__()
        self.actor_net = actor_net
        self.q = QEnsemble(num_q, obs_dim, action_dim, hidden, depth)
        self.q_target = copy.deepcopy(self.q).requires_grad_(False)
        self.log_alpha = nn.Parameter(torch.tensor(math.log(float(alpha_init))))
        self.target_entropy = -float(action_dim) if target_entropy == "auto" else float(target_entropy)
        self.gamma, self.tau, self.action_dim = float(gamma), float(tau), action_dim
        self.to(device)
        # Adam is per parameter: one optimiser over the actor, Q and alpha parameters is the same
        # update as one each, in one fused kernel call (torch has it for CPU and CUDA)
        self.optimizer = torch.optim.Adam([*self.actor_net.parameters(), *self.q.parameters(), self.log_alpha],
                                          lr=lr, fused=True)

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action ``[N, a]`` in [-1, 1] of the policy at ``obs`` and its log-probability ``[N]``."""
        return tanh_normal_rsample(*self.actor_net(obs))

    def losses(self, obs, action, reward, next_obs, terminated) -> dict[str, torch.Tensor]:
        """The SAC losses of a batch (``reward``, ``terminated`` ``[N, 1]`` or ``[N]``) and the
        ``alpha`` and ``entropy`` (``-mean log pi``) diagnostics."""
        alpha = self.log_alpha.detach().exp()
        reward, terminated = reward.reshape(-1), terminated.reshape(-1)
        with torch.no_grad():
            next_action, next_logp = self.sample(next_obs)
            next_value = (self.q_target(next_obs, next_action) - alpha * next_logp).min(0).values
            target = reward + self.gamma * (~terminated.bool()).to(reward.dtype) * next_value
        share = self.q.obs_share(obs)  # the observations' part of the first layer, for both Q passes
        loss_q = ((self.q.from_obs_share(share, action) - target) ** 2).sum(0).mean()
        new_action, logp = self.sample(obs)
        min_q = self.q.from_obs_share(share.detach(), new_action, frozen=True).min(0).values
        loss_actor = (alpha * logp - min_q).mean()
        loss_alpha = (-self.log_alpha * (logp.detach() + self.target_entropy)).mean()
        return {"loss_actor": loss_actor, "loss_qvalue": loss_q, "loss_alpha": loss_alpha, "alpha": alpha,
                "entropy": -logp.detach().mean()}

    def step(self, obs, action, reward, next_obs, terminated) -> dict[str, torch.Tensor]:
        """One SAC update (losses, one backward, Adam steps, soft target update); the detached losses."""
        out = self.losses(obs, action, reward, next_obs, terminated)
        self.optimizer.zero_grad(set_to_none=True)
        (out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).backward()
        self.optimizer.step()
        with torch.no_grad():
            torch._foreach_lerp_(list(self.q_target.parameters()), list(self.q.parameters()), self.tau)
        return {k: v.detach() for k, v in out.items()}

    # ------------------------------------------------------------------ checkpoints
    def full_state_dict(self) -> dict:
        return {"module": self.state_dict(), "optimizer": self.optimizer.state_dict()}

    def load_full_state_dict(self, state: dict) -> None:
        self.load_state_dict(state["module"])
        self.optimizer.load_state_dict(state["optimizer"])
