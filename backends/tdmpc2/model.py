"""TD-MPC2 networks: world model (state or pixel encoder), Q ensemble, policy prior.

The state encoder, dynamics, reward head, Q ensemble and policy prior are torchrl's own
TD-MPC2 builders (through :mod:`dreamsmooth.backends.common.torchrl_private`), which match
nicklashansen/tdmpc2 ``common/layers.py``/``world_model.py`` layer for layer (Linear -> [Dropout
on the first Q layer only] -> LayerNorm -> Mish; SimNorm after a LayerNorm on the encoder and
dynamics outputs; trunc-normal(0.02) weights, zero biases, zero-initialised last layer of the
reward head and of every Q-function). ``tests/test_tdmpc2_model.py`` checks those facts.

Deviations (ours, each tested in ``tests/test_tdmpc2_model.py``):

* torchrl 0.15 has no TD-MPC2 pixel encoder, so :class:`PixelEncoder` is ours, after the
  reference's ``layers.conv``: random-shift augmentation (pad 3, applied whenever the encoder
  runs, as in the reference, where ``ShiftAug`` is part of the encoder), ``/255 - 0.5``, four
  convolutions (7/2, 5/2, 3/2, 3/1) with ReLU between them, flatten, SimNorm. The reference ties the
  latent size to the conv output (``num_channels * 4 * 4``); DreamSmooth's TD-MPC settings (latent
  128 with 64 channels, i.e. 1024 conv features) need a projection, so when the sizes differ we add
  ``Linear -> LayerNorm`` before SimNorm (TD-MPC 2022 also ended its pixel encoder with a Linear).
* torchrl's TD-MPC2 loss and planner treat the observation as a vector (they take batch dims as
  ``obs.shape[:-1]`` and index time with ``select(-2, ...)``). Pixels therefore travel through
  them flattened to ``[..., 3*64*64]`` under the key ``"pixels_flat"`` and :class:`PixelEncoder`
  restores the image shape itself, which keeps torchrl's loss code unchanged for pixels.
* Optional termination head (``episodic=True``; the reference's ``cfg.episodic``): an MLP
  ``latent -> 1`` logit trained with BCE on the next latent; torchrl's loss and planner have none.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn as nn
from tensordict.nn import TensorDictModule
from torchrl.modules import WorldModel
from torchrl.modules.models.tdmpc2 import SimplicialNormalization
from dreamsmooth.backends.common.augment import ShiftAug
from dreamsmooth.backends.common.torchrl_private import (
    make_tdmpc2_mlp,
    make_tdmpc2_policy_prior,
    make_tdmpc2_q_ensemble,
    make_tdmpc2_world_model,
)

PIXEL_SHAPE = (3, 64, 64)
PIXELS_FLAT_KEY = "pixels_flat"


class PixelEncoder(nn.Module):
    """TD-MPC2 conv encoder for 64x64 RGB, taking flattened ``[..., 3*64*64]`` uint8/float input."""

    def __init__(self, latent_dim: int, num_channels: int, simnorm_dim: int, shift_pad: int = 3):
        super().__init__()
        self.aug = ShiftAug(shift_pad)
        c = num_channels
        self.convs = nn.Sequential(
            nn.Conv2d(3, c, 7, stride=2), nn.ReLU(),
            nn.Conv2d(c, c, 5, stride=2), nn.ReLU(),
            nn.Conv2d(c, c, 3, stride=2), nn.ReLU(),
            nn.Conv2d(c, c, 3, stride=1), nn.Flatten(),
        )
        conv_out = c * 4 * 4  # 64 -> 29 -> 13 -> 6 -> 4
        if conv_out == latent_dim:
            self.proj = nn.Identity()
        else:
            self.proj = nn.Sequential(nn.Linear(conv_out, latent_dim), nn.LayerNorm(latent_dim))
            nn.init.trunc_normal_(self.proj[0].weight, std=0.02)
            nn.init.zeros_(self.proj[0].bias)
        self.simnorm = SimplicialNormalization(simnorm_dim)

    def forward(self, flat: torch.Tensor) -> torch.Tensor:
        lead = flat.shape[:-1]
        x = flat.reshape(-1, *PIXEL_SHAPE).float()
        x = self.aug(x)
        x = x / 255.0 - 0.5
        z = self.simnorm(self.proj(self.convs(x)))
        return z.reshape(*lead, z.shape[-1])


@dataclass
class Networks:
    world_model: WorldModel
    policy_prior: TensorDictModule
    q_ensemble: nn.Module
    termination: TensorDictModule | None
    observation_key: str

    def modules(self) -> dict[str, nn.Module]:
        out = {"world_model": self.world_model, "policy_prior": self.policy_prior,
               "q_ensemble": self.q_ensemble}
        if self.termination is not None:
            out["termination"] = self.termination
        return out


def build_networks(
    *,
    pixels: bool,
    obs_dim: int | None,
    action_dim: int,
    latent_dim: int,
    mlp_dim: int,
    enc_dim: int,
    num_enc_layers: int,
    num_channels: int,
    num_q: int,
    num_bins: int,
    vmin: float,
    vmax: float,
    dropout: float,
    simnorm_dim: int,
    log_std_min: float,
    log_std_max: float,
    episodic: bool = False,
) -> Networks:
    """Build all TD-MPC2 components; ``obs_dim`` is the vector size for state observations."""
    enc_depth = max(num_enc_layers - 1, 1)  # reference: max(num_enc_layers-1, 1) hidden layers
    if pixels:
        # torchrl's builder makes a state encoder; build with a dummy size and swap in ours.
        wm = make_tdmpc2_world_model(
            observation_dim=1, action_dim=action_dim, latent_dim=latent_dim,
            encoder_dim=enc_dim, encoder_depth=enc_depth, mlp_dim=mlp_dim,
            simnorm_dim=simnorm_dim, num_bins=num_bins, observation_key=PIXELS_FLAT_KEY,
        )
        encoder = TensorDictModule(
            PixelEncoder(latent_dim, num_channels, simnorm_dim),
            in_keys=[PIXELS_FLAT_KEY], out_keys=["latent"],
        )
        wm = WorldModel(encoder, wm.dynamics, wm.reward_head)
        obs_key = PIXELS_FLAT_KEY
    else:
        if not obs_dim:
            raise ValueError("obs_dim is required for state observations")
        wm = make_tdmpc2_world_model(
            observation_dim=obs_dim, action_dim=action_dim, latent_dim=latent_dim,
            encoder_dim=enc_dim, encoder_depth=enc_depth, mlp_dim=mlp_dim,
            simnorm_dim=simnorm_dim, num_bins=num_bins, observation_key="observation",
        )
        obs_key = "observation"
    q = make_tdmpc2_q_ensemble(
        latent_dim=latent_dim, action_dim=action_dim, mlp_dim=mlp_dim, num_q=num_q,
        num_bins=num_bins, vmin=vmin, vmax=vmax, dropout=dropout,
    )
    pi = make_tdmpc2_policy_prior(
        latent_dim=latent_dim, action_dim=action_dim, mlp_dim=mlp_dim,
        log_std_min=log_std_min, log_std_max=log_std_max,
    )
    term = None
    if episodic:
        term = TensorDictModule(
            make_tdmpc2_mlp(in_features=latent_dim, out_features=1, depth=2, num_cells=mlp_dim),
            in_keys=["latent"], out_keys=["termination_logit"],
        )
    return Networks(wm, pi, q, term, obs_key)


def discount_from_episode_length(episode_length: int | None, denom: float = 5.0,
                                 dmin: float = 0.95, dmax: float = 0.995) -> float:
    """The reference's heuristic: ``clip((L/denom - 1) / (L/denom), dmin, dmax)``."""
    if not episode_length or not math.isfinite(episode_length):
        return dmax
    frac = episode_length / denom
    return float(min(max((frac - 1) / frac, dmin), dmax))
