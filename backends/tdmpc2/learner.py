"""TD-MPC2 update: torchrl's ``TdMpc2Loss`` + ``TdMpc2OptimizationStepper``, our optimizers.

Checked against nicklashansen/tdmpc2 ``TDMPC2._update``/``update_pi``/``_td_target``: torchrl's
loss matches the reference (TD targets ``r + gamma (1 - terminated) min_2 Q_target(z', pi(z'))``
from the online encoder on the next observations under ``no_grad``; the latent rollout from the
first encoded observation; consistency MSE, soft cross-entropy reward and value losses on
symlog two-hot targets, each weighted by ``rho**t`` and divided by the horizon (value also by
``num_q``); policy loss ``-(entropy_coef * scaled_entropy + Q_avg / scale)`` weighted by ``rho**t``
over the ``horizon + 1`` detached latents, with the running 5%-95% percentile scale updated from
the first time step). torchrl's stepper runs the reference order: model step, then policy step
on the rollout latents, then the Polyak update of the target Qs. ``tests/test_tdmpc2_loss.py``
recomputes the three model losses by hand.

Ours, not torchrl's (tested in ``tests/test_tdmpc2_loss.py``):

* Optimizers as in the reference: one Adam for encoder (lr * ``enc_lr_scale``), dynamics, reward,
  Qs (and termination head); a separate Adam with ``eps=1e-5`` for the policy prior; gradient
  norm clipping at ``grad_clip_norm`` for both. torchrl's trainer leaves the optimizers to the user.
* ``TdMpc2OptimizationStepper.step`` wants a torchrl ``Trainer`` only to read ``loss_module``,
  ``clip_norm`` and ``clip_grad_norm``; we pass a small stand-in object carrying those.
* :class:`EpisodicTdMpc2Loss` adds the reference's optional termination loss
  (``termination_coef * BCE(termination(z_{t+1}), terminated_t)`` on the rolled-out latents),
  which torchrl's loss does not have.
* Metric names: the stepper's ``loss_model`` / ``loss_actor`` are logged as ``model_loss`` /
  ``actor_loss``, and the reward and value losses without their coefficients as ``reward_loss`` /
  ``critic_loss`` (:class:`RecordingTdMpc2Loss`; the shared names of common/metrics.py).
"""

from __future__ import annotations

import types

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import TdMpc2Loss
from torchrl.trainers.algorithms.tdmpc2 import TdMpc2OptimizationStepper

from dreamsmooth.backends.common.metrics import ACTOR_LOSS, CRITIC_LOSS, MODEL_LOSS, REWARD_LOSS
from dreamsmooth.backends.common.torchrl_private import loss_sequence_tensors

from .model import Networks

#: torchrl's stepper output -> the shared names (common/metrics.py); its ``loss_reward`` and
#: ``loss_value`` (multiplied by their coefficients) are replaced by the unweighted terms
RENAMED = {"loss_model": MODEL_LOSS, "loss_actor": ACTOR_LOSS}


class RecordingTdMpc2Loss(TdMpc2Loss):
    """TdMpc2Loss that keeps the last model loss's reward and value terms without their coefficients
    (``last_terms``: ``{"reward": float, "value": float}``)."""

    last_terms: dict[str, float] | None = None

    def model_loss(self, sample: TensorDictBase):
        total, meta = super().model_loss(sample)
        self.last_terms = {k: float(meta.get(f"loss_{k}").detach()) for k in ("reward", "value")}
        return total, meta


class EpisodicTdMpc2Loss(RecordingTdMpc2Loss):
    """TdMpc2Loss plus the reference's termination-prediction loss (``cfg.episodic``)."""

    def __init__(self, *args, termination, termination_coef: float = 1.0, **kwargs):
        super().__init__(*args, **kwargs)
        self.termination = termination
        self.termination_coef = float(termination_coef)

    def _rollout(self, observation, action):
        out = super()._rollout(observation, action)
        self._rollout_latents = out[0]  # [..., H + 1, D], still attached to the graph
        return out

    def model_loss(self, sample: TensorDictBase):
        total, meta = super().model_loss(sample)
        _, _, _, _, terminated = loss_sequence_tensors(self, sample)
        z_next = self._rollout_latents[..., 1:, :]
        self._rollout_latents = None
        td = TensorDict({"latent": z_next}, batch_size=z_next.shape[:-1])
        logits = self.termination(td).get("termination_logit")
        term_loss = F.binary_cross_entropy_with_logits(logits, terminated.to(logits.dtype))
        meta.set("loss_termination", term_loss.detach())
        self.last_termination_loss = float(term_loss.detach())
        return total + self.termination_coef * term_loss, meta


class TdMpc2Learner:
    """Owns the loss, the two optimizers and torchrl's optimization stepper."""

    def __init__(self, nets: Networks, *, horizon: int, discount: float, rho: float,
                 consistency_coef: float, reward_coef: float, value_coef: float,
                 entropy_coef: float, termination_coef: float = 1.0, lr: float,
                 enc_lr_scale: float, grad_clip_norm: float, tau: float, scale_tau: float = 0.01):
        common = dict(horizon=horizon, discount=discount, rho=rho,
                      consistency_coef=consistency_coef, reward_coef=reward_coef,
                      value_coef=value_coef, entropy_coef=entropy_coef, scale_tau=scale_tau,
                      observation_key=nets.observation_key)
        if nets.termination is not None:
            self.loss = EpisodicTdMpc2Loss(nets.world_model, nets.policy_prior, nets.q_ensemble,
                                           termination=nets.termination,
                                           termination_coef=termination_coef, **common)
        else:
            self.loss = RecordingTdMpc2Loss(nets.world_model, nets.policy_prior, nets.q_ensemble, **common)
        wm = nets.world_model
        groups = [
            {"params": list(wm.encoder.parameters()), "lr": lr * enc_lr_scale},
            {"params": list(wm.dynamics.parameters())},
            {"params": list(wm.reward_head.parameters())},
            {"params": list(nets.q_ensemble.parameters())},
        ]
        if nets.termination is not None:
            groups.append({"params": list(nets.termination.parameters())})
        self.optim_model = torch.optim.Adam(groups, lr=lr)
        self.optim_pi = torch.optim.Adam(nets.policy_prior.parameters(), lr=lr, eps=1e-5)
        self.stepper = TdMpc2OptimizationStepper(self.loss, self.optim_model, self.optim_pi,
                                                 target_tau=tau)
        self._trainer_view = types.SimpleNamespace(
            loss_module=self.loss, clip_norm=float(grad_clip_norm), clip_grad_norm=True,
            process_group=None, target_net_updater=None)
        self.nets = nets

    @property
    def updates(self) -> int:
        return self.stepper.update_count

    def update(self, batch: TensorDictBase) -> dict[str, float]:
        out = self.stepper.step(self._trainer_view, batch)
        metrics = {RENAMED.get(k, k): float(v) for k, v in out.items()
                   if v.numel() == 1 and k not in ("loss_reward", "loss_value")}
        metrics[REWARD_LOSS], metrics[CRITIC_LOSS] = self.loss.last_terms["reward"], self.loss.last_terms["value"]
        if isinstance(self.loss, EpisodicTdMpc2Loss):
            metrics["loss_termination"] = self.loss.termination_coef * self.loss.last_termination_loss
        return metrics

    def state_dict(self) -> dict:
        return {"stepper": self.stepper.state_dict(), "scale": self.loss.scale.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.stepper.load_state_dict(state["stepper"])
        self.loss.scale.load_state_dict(state["scale"])
