"""DreamerV3 actor-critic in imagination (2023 reference ``ImagActorCritic`` + ``VFunction``).

DEVIATION from torchrl: :class:`DreamerV3ActorLoss` / :class:`DreamerV3ValueLoss` imagine through a
:class:`DreamerEnv` rollout (TensorDict env machinery per imagined step, most of an S-size update's
time: docs/backends.md) and decode rewards/values with the raw-space
two-hot. Here imagination is a tensor loop over :meth:`RSSM.img_step`; the maths is the reference's:

- trajectory of ``H + 1`` states (the start + H imagined), actions from the policy on ``sg(state)``;
- ``cont`` = 1 - is_terminal for the start, the continue head's mode afterwards;
  ``weight = cumprod(discount * cont) / discount``;
- lambda return (:func:`lambda_return`) from rewards/values/conts of states 1..H, bootstrap ``v_H``;
- return normalisation with torchrl's :class:`PercentileValueNorm` (EMA of the 5th/95th percentiles,
  ``rate = 1 - decay``, scale ``max(1, high - low)``; checked equal to the reference's ``perc_ema``);
- actor: REINFORCE ``-log pi(a) sg(adv)`` (discrete) or backprop ``-adv`` (continuous, 2023), minus
  ``actent * entropy``, weighted by ``sg(weight)``;
- critic: two-hot NLL of ``sg(return)`` + ``slowreg`` * NLL of the slow critic's mean, weighted; the
  slow critic is a copy at the first update and then moves by ``slow_critic_fraction`` every
  ``slow_critic_update`` updates (reference ``SlowUpdater``).

Further differences of torchrl 0.15's losses from the 2023 reference (read in its code, so not
used): ``DreamerV3ActorLoss`` with the reparameterisation gradient maximises ``lambda_target /
scale`` without the baseline ``v(s_t)``, which in the reference carries gradient through the imagined
states for t >= 1; ``use_reinforce`` defaults to False for discrete actions too;
``DreamerV3ValueLoss`` defaults to a symlog-MSE critic with no slow-critic regulariser (reference:
two-hot critic, regulariser scale 1) and offers a replay-value loss that the 2023 version did not
have; ``DreamerV3ModelLoss`` applies symlog to image targets by default (reference: plain MSE on
[0, 1] pixels).
"""

from __future__ import annotations

import copy

import torch
from torch import nn
from torchrl.modules.value_norm import PercentileValueNorm

from dreamsmooth.backends.common.metrics import ACTOR_LOSS, CRITIC_LOSS

from .dists import BoundedNormal, OneHotST, TwoHot
from .networks import mlp_head
from .presets import DreamerConfig


def lambda_return(reward: torch.Tensor, value: torch.Tensor, cont: torch.Tensor, discount: float, lam: float) -> torch.Tensor:
    """TD(lambda) returns over a ``[H + 1, ...]`` trajectory (reference ``VFunction.score``).

    ``reward[t]``, ``cont[t]``, ``value[t]`` belong to state t; returns ``R[t]`` for t = 0..H-1:
    ``R[t] = r[t+1] + discount * c[t+1] * ((1 - lam) * v[t+1] + lam * R[t+1])`` with ``R[H] = v[H]``.
    """
    disc = discount * cont[1:]
    rew = reward[1:]
    interm = rew + disc * value[1:] * (1 - lam)
    out = [value[-1]]
    for t in reversed(range(disc.shape[0])):
        out.append(interm[t] + disc[t] * lam * out[-1])
    return torch.stack(list(reversed(out))[:-1])


class ActorCritic(nn.Module):
    def __init__(self, feat_dim: int, action_dim: int, discrete: bool, cfg: DreamerConfig):
        super().__init__()
        self.cfg = cfg
        self.discrete = discrete
        self.action_dim = action_dim
        # continuous: mean and std outputs, two output layers in the reference
        self.actor = mlp_head(feat_dim, action_dim if discrete else 2 * action_dim, cfg, outscale=1.0, parts=1 if discrete else 2)
        self.critic = mlp_head(feat_dim, cfg.bins, cfg, outscale=0.0)
        self.slow_critic = copy.deepcopy(self.critic).requires_grad_(False)
        lo, hi = cfg.retnorm_percentiles
        self.retnorm = PercentileValueNorm(
            shape=1, quantiles=(lo / 100.0, hi / 100.0), rate=1.0 - cfg.retnorm_decay, min_scale=cfg.retnorm_min_scale
        )
        self.twohot = TwoHot(cfg.bins, cfg.twohot_space)
        self.register_buffer("critic_updates", torch.zeros((), dtype=torch.long))
        self.grad = cfg.actor_grad_disc if discrete else cfg.actor_grad_cont
        if self.grad not in ("reinforce", "backprop"):
            raise ValueError(f"actor gradient must be reinforce or backprop, got {self.grad!r}")

    def policy(self, feat: torch.Tensor):
        out = self.actor(feat)
        if self.discrete:
            return OneHotST(out, self.cfg.actor_unimix)
        return BoundedNormal(out, self.cfg.actor_minstd, self.cfg.actor_maxstd)

    def value(self, feat: torch.Tensor, slow: bool = False) -> torch.Tensor:
        net = self.slow_critic if slow else self.critic
        return self.twohot.mean(net(feat))

    def _imagine_step(self, rssm, stoch, deter):
        """One imagined step. Also returns the policy's entropy and the log-probability of the
        (stopped) sampled action at this state: the reference re-evaluates the actor on the stopped
        trajectory for these, which gives the same values; reusing them saves that second pass."""
        dist = self.policy(rssm.feat(stoch, deter).detach())
        action = dist.sample()
        logp = dist.log_prob(action.detach())
        stoch, deter = rssm.img_step(stoch, deter, action)
        return action, stoch, deter, dist.entropy(), logp

    def compile_imagination(self, **kwargs) -> None:
        """torch.compile one imagination step (policy sample + prior step); see benchmarks."""
        self._step_fn = torch.compile(self._imagine_step, dynamic=False, **kwargs)

    def imagine(self, wm, starts: dict, horizon: int) -> dict:
        """Roll the policy out in the world model from every start state (flattened)."""
        stoch = starts["stoch"].reshape(-1, starts["stoch"].shape[-1])
        deter = starts["deter"].reshape(-1, starts["deter"].shape[-1])
        rssm = wm.rssm
        step = getattr(self, "_step_fn", None) or self._imagine_step
        stochs, deters, actions, ents, logps = [stoch], [deter], [], [], []
        for _ in range(horizon):
            action, stoch, deter, ent, logp = step(rssm, stoch, deter)
            actions.append(action)
            ents.append(ent)
            logps.append(logp)
            stochs.append(stoch)
            deters.append(deter)
        feat = rssm.feat(torch.stack(stochs), torch.stack(deters))
        # states 0..H-1 have an action; the last state's action is never used by the losses
        traj = {"feat": feat, "action": torch.stack(actions), "entropy": torch.stack(ents), "logp": torch.stack(logps)}
        first_cont = starts["cont"].reshape(-1)
        cont = wm.cont(feat[1:])
        traj["cont"] = torch.cat([first_cont[None], cont], 0)
        disc = self.cfg.discount
        traj["weight"] = torch.cumprod(disc * traj["cont"], 0) / disc
        return traj

    def actor_loss(self, wm, starts: dict) -> tuple[torch.Tensor, dict, dict]:
        cfg = self.cfg
        backprop = self.grad == "backprop"
        with torch.set_grad_enabled(backprop):
            traj = self.imagine(wm, starts, cfg.imag_horizon)
            reward = wm.reward(traj["feat"])
            value = self.value(traj["feat"])
            ret = lambda_return(reward, value, traj["cont"], cfg.discount, cfg.return_lambda)
        if self.training:
            self.retnorm.update(ret.detach().reshape(-1, 1))
        scale = self.retnorm.scale().squeeze(-1).detach()
        adv = (ret - value[:-1]) / scale
        if backprop:
            loss = -adv
            ent = traj["entropy"]  # computed in imagination, with the actor's graph
        else:
            # imagination ran without gradients: score the stopped actions on the stopped states
            policy = self.policy(traj["feat"][:-1].detach())
            loss = -policy.log_prob(traj["action"].detach()) * adv.detach()
            ent = policy.entropy()
        loss = loss - cfg.actent * ent
        weight = traj["weight"].detach()[:-1]
        loss = (loss * weight).mean()
        out = {
            "feat": traj["feat"].detach(),
            "ret": ret.detach(),
            "weight": traj["weight"].detach(),
        }
        act = traj["action"].detach().float()
        act = act.argmax(-1).float() if self.discrete else act
        metrics = {
            ACTOR_LOSS: float(loss.detach()),
            "actor/entropy": float(ent.detach().mean()),
            "actor/return_mean": float(ret.detach().mean()),
            "actor/return_scale": float(scale),
            "actor/imag_reward_mean": float(reward[1:].detach().mean()),
            "actor/adv_mean": float(adv.detach().mean()),
            # the reference's tensorstats of the imagined actions (continuous: sampled, before the env's clip)
            "actor/action_mag": float(act.abs().max()),
            "actor/action_std": float(act.std()),
        }
        return loss, metrics, out

    def critic_loss(self, traj: dict) -> tuple[torch.Tensor, dict]:
        cfg = self.cfg
        feat = traj["feat"][:-1]
        logits = self.critic(feat)
        loss = self.twohot.loss(logits, traj["ret"])
        if cfg.slowreg:
            with torch.no_grad():
                slow_target = self.value(feat, slow=True)
            loss = loss + cfg.slowreg * self.twohot.loss(logits, slow_target)
        loss = (loss * traj["weight"][:-1]).mean()
        with torch.no_grad():
            metrics = {CRITIC_LOSS: float(loss), "critic/value_mean": float(self.twohot.mean(logits).mean())}
        return loss, metrics

    @torch.no_grad()
    def update_slow(self) -> None:
        n = int(self.critic_updates)
        if n == 0:
            mix = 1.0
        elif n % self.cfg.slow_critic_update == 0:
            mix = self.cfg.slow_critic_fraction
        else:
            mix = 0.0
        if mix:
            for s, p in zip(self.slow_critic.parameters(), self.critic.parameters()):
                s.lerp_(p, mix)
        self.critic_updates += 1
