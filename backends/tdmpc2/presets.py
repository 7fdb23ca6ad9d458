"""Hyper-parameter presets of the TD-MPC backend and their resolution from ``cfg.algo``.

``paper``: DreamSmooth (Lee et al., ICLR 2024) Table 2 for TD-MPC: latent dimension 128, 64 CNN
channels with pixels, 6 planning iterations with pixels and 12 with proprioception; everything
else TD-MPC2's defaults (nicklashansen/tdmpc2 ``config.yaml``, 5M model: enc_dim 256, mlp_dim
512, 5 Qs, 101 bins, horizon 3, 512 samples / 64 elites / 24 prior trajectories, batch 256,
lr 3e-4, encoder lr x0.3, one update per env step after ``max(1000, 5 * episode_length)``
random seed steps that are followed by as many pre-training updates). Table 2's iteration
counts are kept for 20-dim actions too (Hand): TD-MPC2's "+2 iterations if action_dim >= 20"
(also in torchrl's planner) is cancelled in this preset (``large_action_extra_iterations``).

``tiny``: learns on a 2-core CPU in minutes. Changes from ``paper``: latent 64, mlp/enc width
128, 16 CNN channels, 2 Qs, planning with 64 samples / 8 elites / 8 prior trajectories and 2
iterations (3 with pixels); batch 64; 0.25 updates per env step, 1000 seed steps and 250
pre-training updates; buffer 100k; updates run after every 8 env steps (``collect_steps``)
instead of after each step. Horizon, losses, learning rates, discounting and the rest of
the algorithm are unchanged.

Any key of a preset can be overridden from the Hydra group (``algo.latent_dim=256``); ``null``
means "use the preset's value". ``iterations`` may be a single int or ``{state: n, pixels: m}``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from dreamsmooth.backends.common.config import Settings, preset_with_overrides

_COMMON: dict[str, Any] = dict(
    # architecture
    latent_dim=128, mlp_dim=512, enc_dim=256, num_enc_layers=2, num_channels=64, num_q=5,
    dropout=0.01, simnorm_dim=8, num_bins=101, vmin=-10.0, vmax=10.0,
    log_std_min=-10.0, log_std_max=2.0,
    # planning
    horizon=3, num_samples=512, num_elites=64, num_pi_trajs=24,
    iterations={"state": 12, "pixels": 6}, min_std=0.05, max_std=2.0, temperature=0.5,
    # optimisation
    batch_size=256, lr=3e-4, enc_lr_scale=0.3, grad_clip_norm=20.0, tau=0.01, rho=0.5,
    consistency_coef=20.0, reward_coef=0.1, value_coef=0.1, termination_coef=1.0,
    entropy_coef=1e-4,
    # discount heuristic (reference): clip((L/denom - 1)/(L/denom), min, max); or fixed
    discount=None, discount_denom=5.0, discount_min=0.95, discount_max=0.995,
    # data
    buffer_size=1_000_000, seed_steps=None, pretrain_updates=None, update_ratio=1.0,
    collect_steps=1,  # env steps per collector batch (updates follow each batch)
    episodic=False,  # reference `episodic`: termination head in loss and planner
    # TD-MPC2 (and torchrl's planner) add 2 MPPI iterations when action_dim >= 20 (e.g. Hand);
    # the paper preset turns this off so that Hand plans with exactly Table 2's 12 / 6.
    large_action_extra_iterations=True,
    num_envs=1,
)

PRESETS: dict[str, dict[str, Any]] = {
    "paper": {**_COMMON, "large_action_extra_iterations": False},
    "tiny": {
        **_COMMON,
        "latent_dim": 64, "mlp_dim": 128, "enc_dim": 128, "num_channels": 16, "num_q": 2,
        "num_samples": 64, "num_elites": 8, "num_pi_trajs": 8,
        "iterations": {"state": 2, "pixels": 3},
        "batch_size": 64, "update_ratio": 0.25, "seed_steps": 1000, "pretrain_updates": 250,
        "buffer_size": 100_000, "collect_steps": 8,
    },
}


@dataclass(frozen=True)
class TdMpc2Config(Settings):
    """The resolved TD-MPC2 settings (:func:`resolve`): every key of a preset, with ``iterations``
    picked for the observation kind and ``seed_steps``, ``pretrain_updates`` and ``discount`` filled
    in; ``preset`` is the preset's name. The values live in :data:`PRESETS` only."""

    # architecture
    latent_dim: int
    mlp_dim: int
    enc_dim: int
    num_enc_layers: int
    num_channels: int
    num_q: int
    dropout: float
    simnorm_dim: int
    num_bins: int
    vmin: float
    vmax: float
    log_std_min: float
    log_std_max: float
    # planning
    horizon: int
    num_samples: int
    num_elites: int
    num_pi_trajs: int
    iterations: int
    min_std: float
    max_std: float
    temperature: float
    # optimisation
    batch_size: int
    lr: float
    enc_lr_scale: float
    grad_clip_norm: float
    tau: float
    rho: float
    consistency_coef: float
    reward_coef: float
    value_coef: float
    termination_coef: float
    entropy_coef: float
    discount: float  # null in a preset: the reference heuristic from the episode length
    discount_denom: float
    discount_min: float
    discount_max: float
    # data
    buffer_size: int
    seed_steps: int  # null in a preset: max(1000, 5 * episode length)
    pretrain_updates: int  # null in a preset: seed_steps
    update_ratio: float
    collect_steps: int
    episodic: bool
    large_action_extra_iterations: bool
    num_envs: int
    preset: str


def resolve(algo_cfg: Any, pixels: bool, episode_length: int | None) -> TdMpc2Config:
    """Preset values overridden by non-null keys of ``algo_cfg``; derived values filled in."""
    preset, p = preset_with_overrides(PRESETS, algo_cfg, "tdmpc2")
    it = p["iterations"]
    if not isinstance(it, int):
        it = dict(it)["pixels" if pixels else "state"]
    p["iterations"] = int(it)
    ep_len = episode_length or 1000
    if p["seed_steps"] is None:
        p["seed_steps"] = max(1000, 5 * ep_len)
    if p["pretrain_updates"] is None:
        p["pretrain_updates"] = p["seed_steps"]
    if p["discount"] is None:
        from .model import discount_from_episode_length
        p["discount"] = discount_from_episode_length(
            episode_length, p["discount_denom"], p["discount_min"], p["discount_max"])
    p["preset"] = preset
    return TdMpc2Config(**p)


def planner_iterations_arg(p: TdMpc2Config, action_dim: int) -> int:
    """The ``iterations`` to give torchrl's planner, which adds 2 itself for ``action_dim >= 20``,
    so that it runs ``p.iterations`` (+2 only with ``large_action_extra_iterations``)."""
    if action_dim >= 20 and not p.large_action_extra_iterations:
        if p.iterations <= 2:
            raise ValueError("iterations must exceed 2 to cancel the large-action bonus")
        return int(p.iterations) - 2
    return int(p.iterations)
