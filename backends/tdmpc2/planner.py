"""Batched MPPI planner on top of torchrl's :class:`~torchrl.modules.TdMpc2Planner`.

Checked against nicklashansen/tdmpc2 ``TDMPC2._plan``/``_estimate_value``: torchrl's per-env
``_plan_single`` follows the reference step for step (policy-prior trajectories rolled with the
*sampled* prior action, warm start from the previous mean shifted by one step, sampled actions
clamped to [-1, 1], value = sum of discounted decoded rewards ``r(z_t, a_t)`` plus the discounted
average of two random Q-functions at the terminal latent with a prior action, ``nan_to_num(0)``
(here an error, see below),
top-k elites, ``exp(temperature * (v - max v))`` weights, weighted mean and std clamped to
[min_std, max_std], a Gumbel-max draw of one elite sequence from the final scores, and exploration
noise ``std[0] * N(0, 1)`` on its first action when not evaluating). ``+2`` iterations for
``action_dim >= 20`` is in torchrl's constructor too.

The MPPI iterations are the shared batched planner :mod:`dreamsmooth.backends.common.mppi`
(also TD-MPC 2022's); this class gives it TD-MPC2's value estimate and prior rollout.

Deviations, all tested in ``tests/test_tdmpc2_planner.py``:

* torchrl plans every environment of a batch in a Python loop (``for index in
  range(latent.shape[0]): self._plan_single(...)``). :class:`BatchedTdMpc2Planner` plans all
  environments at once with batched tensors (same maths per environment). One difference from
  looping: the two Q-functions that ``TdMpc2QEnsemble.reduce`` draws at random are shared by all
  environments within one iteration (in the loop, and in the single-env reference, each env
  draws its own pair); per environment the distribution is the same.
* torchrl refuses a termination head (``NotImplementedError``); with ``termination`` given, we
  mask rewards and the bootstrap after a predicted termination (``sigmoid > 0.5``), as the
  reference does with ``cfg.episodic``.
* Pixels: torchrl flattens the observation as a vector (``reshape(-1, obs.shape[-1])``), which
  breaks for images; we read ``"pixels"`` and flatten each image to the encoder's
  ``"pixels_flat"`` input (see :mod:`.model`).
* NaN values: the reference replaces them by 0 (``nan_to_num(0)``), so a diverged model plans on
  zeros without a word; :meth:`BatchedTdMpc2Planner.plan` raises :class:`PlannerNaNError` instead,
  naming how many candidates were NaN and whether the latent already was (one device sync per
  plan). ``+-inf`` become the largest finite values of their sign, which the elite refit handles
  (an ``exp`` of ``-inf`` is a weight of 0). Tested in ``tests/test_run_safety.py``.
* Planner statistics of the last call (elite value, std, score of the chosen sequence) are kept
  in :attr:`last_stats` for logging.
"""

from __future__ import annotations

from contextlib import contextmanager

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torchrl.envs.utils import ExplorationType, exploration_type
from torchrl.modules import TdMpc2Planner
from torchrl.modules.models.tdmpc2 import symlog_two_hot_decode

from dreamsmooth.backends.common import mppi
from dreamsmooth.backends.common.mppi import PlannerNaNError, finite_values, refit_elites  # noqa: F401 (re-exported)
from dreamsmooth.backends.common.torchrl_private import (planner_next_latent, planner_policy_action, planner_q_value,
                                                      planner_step, q_ensemble_template)

from .model import PIXELS_FLAT_KEY


class BatchedTdMpc2Planner(TdMpc2Planner):
    """TD-MPC2 MPPI planner that plans a batch of environments in one pass."""

    def __init__(self, world_model, policy_prior, q_ensemble, *,
                 termination: TensorDictModule | None = None, pixel_key: str = "pixels", **kwargs):
        super().__init__(world_model, policy_prior, q_ensemble, **kwargs)
        self._termination = termination
        self.pixel_key = pixel_key
        self.reads_pixels = self.observation_key == PIXELS_FLAT_KEY
        if self.reads_pixels:
            self.in_keys = [pixel_key, self.is_init_key, self.prev_mean_key]
        self.last_stats: dict[str, float] = {}
        self._stats_sum: dict[str, float] = {}
        self._stats_n = 0
        self._module_cache: list | None = None

    @contextmanager
    def _inference_components(self):
        """Eval mode for all components while planning, restored afterwards.

        Same effect as torchrl's version, which walks ``module.train()``/``eval()`` recursively
        on every call, a noticeable share of a tiny-size plan; we flip the flags of a cached module
        list instead.
        """
        if self._module_cache is None:
            roots = [self.world_model, self.policy_prior, self.q_ensemble]
            # TdMpc2QEnsemble keeps its functional template (with the dropout layer) outside
            # the module tree, in __dict__; its own train() toggles it, so include it here.
            template = q_ensemble_template(self.q_ensemble)
            if template is not None:
                roots.append(template)
            if self._termination is not None:
                roots.append(self._termination)
            seen, mods = set(), []
            for root in roots:
                for m in root.modules():
                    if id(m) not in seen:
                        seen.add(id(m))
                        mods.append(m)
            self._module_cache = mods
        flags = [m.training for m in self._module_cache]
        try:
            for m in self._module_cache:
                m.training = False
            yield
        finally:
            for m, f in zip(self._module_cache, flags):
                m.training = f

    # ---------------------------------------------------------------- value estimate
    def _terminated(self, latent: torch.Tensor) -> torch.Tensor:
        td = TensorDict({"latent": latent}, batch_size=latent.shape[:-1])
        return (torch.sigmoid(self._termination(td).get("termination_logit")) > 0.5).to(latent.dtype)

    def _estimate_value(self, latent: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """``latent`` [..., D], ``actions`` [H, ..., A] -> value [..., 1]."""
        value = latent.new_zeros((*latent.shape[:-1], 1))
        alive = latent.new_ones((*latent.shape[:-1], 1))
        discount = 1.0
        z = latent
        for t in range(self.horizon):
            z, reward_logits = planner_step(self, z, actions[t])
            reward = symlog_two_hot_decode(reward_logits, self.q_ensemble.vmin,
                                           self.q_ensemble.vmax, self.q_ensemble.num_bins)
            value = value + discount * alive * reward
            discount = discount * self.discount
            if self._termination is not None:
                alive = alive * (1 - self._terminated(z))
        terminal_action = planner_policy_action(self, z)
        return value + discount * alive * planner_q_value(self, z, terminal_action)

    # ---------------------------------------------------------------- batched MPPI
    def _prior_rollout(self, z: torch.Tensor, horizon: int) -> torch.Tensor:
        """``z`` [B, P, D] -> the prior's actions [H, B, P, A], rolled with the sampled actions."""
        out = []
        for t in range(horizon - 1):
            out.append(planner_policy_action(self, z))
            z = planner_next_latent(self, z, out[-1])
        out.append(planner_policy_action(self, z))
        return torch.stack(out)

    def plan(self, latent: torch.Tensor, previous_mean: torch.Tensor | None,
             is_init: torch.Tensor, explore: bool) -> tuple[torch.Tensor, torch.Tensor]:
        """Plan for ``latent`` [B, D] (:func:`dreamsmooth.backends.common.mppi.plan`); returns
        actions [B, A] and fitted means [B, H, A]."""
        settings = mppi.MppiSettings(
            horizon=self.horizon, num_samples=self.num_samples, num_elites=self.num_elites,
            num_pi_trajs=self.num_pi_trajs, iterations=self.iterations, temperature=self.temperature,
            min_std=self.min_std, max_std=self.max_std, momentum=0.0, name="TD-MPC2")
        action, mean, self.last_stats = mppi.plan(
            latent, previous_mean, is_init, explore, settings,
            lambda z, a: self._estimate_value(z, a).squeeze(-1), self._prior_rollout, self.action_dim)
        for k, v in self.last_stats.items():
            self._stats_sum[k] = self._stats_sum.get(k, 0.0) + v
        self._stats_n += 1
        return action, mean

    def pop_stats(self) -> dict[str, float]:
        """Mean of :attr:`last_stats` over the plans since the previous call (then reset)."""
        out = {k: v / self._stats_n for k, v in self._stats_sum.items()} if self._stats_n else {}
        self._stats_sum, self._stats_n = {}, 0
        return out

    def _explore(self) -> bool:
        interaction = exploration_type()
        if interaction is None:
            return self.training
        return interaction is ExplorationType.RANDOM

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self.reads_pixels:
            pix = tensordict.get(self.pixel_key)
            batch_shape = pix.shape[:-3]
            flat_obs = pix.reshape(-1, pix.shape[-3:].numel())
        else:
            obs = tensordict.get(self.observation_key)
            batch_shape = obs.shape[:-1]
            flat_obs = obs.reshape(-1, obs.shape[-1])
        B = flat_obs.shape[0]
        prev = tensordict.get(self.prev_mean_key, None)
        if prev is not None:
            prev = prev.reshape(B, self.horizon, self.action_dim)
        is_init = tensordict.get(self.is_init_key, None)
        if is_init is None:
            is_init = torch.zeros(B, dtype=torch.bool, device=flat_obs.device)
        else:
            is_init = is_init.reshape(B).to(torch.bool)
        with self._inference_components():
            enc = TensorDict({self.world_model_observation_key: flat_obs}, batch_size=[B])
            latent = self.world_model.encode(enc).get(self.latent_key)
            action, mean = self.plan(latent, prev, is_init, self._explore())
        tensordict.set(self.action_key, action.reshape(*batch_shape, self.action_dim))
        tensordict.set(self.next_prev_mean_key, mean.reshape(*batch_shape, self.horizon, self.action_dim))
        return tensordict
