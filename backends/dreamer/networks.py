"""DreamerV3 networks: multi-key encoder/decoder, RSSM, MLP heads, in two architectures.

``cfg.arch='2023'`` (default): the 2023 reference's layers (LayerNorm, LayerNorm GRU, 4 x 4 stride-2
convolutions, learned initial state), our own code in :mod:`.layers` because torchrl ships only the
2024 design. ``cfg.arch='torchrl'``: torchrl's modules, :class:`RSSMPriorV3`
(``recurrent_model='block_gru'``), :class:`RSSMPosteriorV3` (``use_rms_norm=True``),
:class:`DreamerV3MLP`, :class:`DreamerV3ImageEncoder`, :class:`DreamerV3ImageDecoder` (RMSNorm, block
GRU with ``gru_blocks`` blocks, odd kernels: ``cnn_kernel`` 5), with a zero initial state. Both
share the straight-through categorical sampler of torchrl and the layout fix below.

Deviations (each has a test in tests/test_dreamer_pieces.py):

- RSSM layout. torchrl's :class:`RSSMRolloutV3` encodes only ``("next", obs)`` and, on a reset step,
  zeroes state, belief *and the action* of that step. With torchrl's step layout (root obs_t, action
  a_t, next obs_{t+1}) that means the first observation of an episode is never encoded and the first
  action is dropped. The reference (danijar) encodes obs_0 at ``is_first`` from the initial state and
  then obs_1 with a_0. :meth:`RSSM.observe` does the same: where a step is an episode's first, it
  first builds the start state ``z_0 = post(h_0, e(obs_0))`` with ``h_0 = f(z_init, h_init, 0)``
  (exactly what the acting path :meth:`RSSM.obs_step` does at a reset), then steps with a_0 to
  obs_1. ``(z_init, h_init)`` is the learned initial state for ``arch='2023'`` (``tanh`` of a
  parameter and the mode of its prior, reference ``initial: learned``), zeros for ``'torchrl'``.
- Zero-initialised output layers (``outscale=0``) for reward and critic, as the reference.
- Head outputs (logits, means) are float32 also under bfloat16 autocast (reference: ``astype(f32)``).
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F
from torchrl.modules.models.model_based import (
    DreamerV3ImageDecoder,
    DreamerV3ImageEncoder,
    DreamerV3MLP,
    RSSMPosteriorV3,
    RSSMPriorV3,
)

from dreamsmooth.backends.common.torchrl_private import (rssm_posterior_logits, rssm_update_belief,
                                                      straight_through_categorical)

from . import layers
from .dists import symlog
from .presets import ARCHS, DreamerConfig


def check_arch(cfg: DreamerConfig) -> str:
    if cfg.arch not in ARCHS:
        raise ValueError(f"arch must be one of {list(ARCHS)}, got {cfg.arch!r}")
    return cfg.arch


class _Float32(nn.Module):
    """Casts a head's output to float32 (torchrl's MLP under autocast returns bfloat16)."""

    def __init__(self, net: nn.Module):
        super().__init__()
        self.net = net

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x).float()


def split_keys(obs_shapes: dict[str, tuple]) -> tuple[list[str], list[str]]:
    cnn = [k for k, s in obs_shapes.items() if len(s) == 3]
    mlp = [k for k, s in obs_shapes.items() if len(s) == 1]
    other = [k for k, s in obs_shapes.items() if len(s) not in (1, 3)]
    if other:
        raise ValueError(f"observations must be vectors [D] or images [C,H,W]; got {other}")
    return cnn, mlp


class MultiEncoder(nn.Module):
    """Images (concatenated along channels) -> CNN; vectors (concatenated, symlog) -> MLP; outputs
    concatenated, as the reference's ``MultiEncoder``."""

    def __init__(self, obs_shapes: dict[str, tuple], cfg: DreamerConfig):
        super().__init__()
        self.cnn_keys, self.mlp_keys = split_keys(obs_shapes)
        self.out_dim = 0
        if self.cnn_keys:
            shapes = [tuple(obs_shapes[k]) for k in self.cnn_keys]
            if len({s[1:] for s in shapes}) != 1:
                raise ValueError(f"all image observations must share H, W: {shapes}")
            channels = sum(s[0] for s in shapes)
            self.image_shape = (channels, *shapes[0][1:])
            if check_arch(cfg) == "2023":
                _check_square(self.image_shape)
                self.cnn = layers.ConvEncoder(channels, self.image_shape[1], cfg.cnn_depth)
                self.out_dim += self.cnn.out_dim
            else:
                self.cnn = DreamerV3ImageEncoder(
                    in_channels=channels, depth=cfg.cnn_depth, mults=tuple(cfg.cnn_mults), kernel_size=cfg.cnn_kernel
                )
                self.out_dim += self.cnn.output_features(self.image_shape)
        if self.mlp_keys:
            self.vector_dim = sum(int(obs_shapes[k][0]) for k in self.mlp_keys)
            if check_arch(cfg) == "2023":
                self.mlp = layers.MLP(self.vector_dim, None, cfg.layers, cfg.units)
            else:
                self.mlp = DreamerV3MLP(self.vector_dim, None, depth=cfg.layers, num_cells=cfg.units)
            self.out_dim += cfg.units

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        outs = []
        if self.cnn_keys:
            images = [obs[k] for k in self.cnn_keys]
            image = images[0] if len(images) == 1 else torch.cat(images, -3)
            outs.append(self.cnn(image))
        if self.mlp_keys:
            vec = torch.cat([obs[k].float() for k in self.mlp_keys], -1)
            outs.append(self.mlp(symlog(vec)))
        return outs[0] if len(outs) == 1 else torch.cat(outs, -1)


class MultiDecoder(nn.Module):
    """Features -> image means (MSE on [0, 1] pixels, summed) and vector predictions in symlog space
    (symlog-MSE, summed), as the reference's ``MultiDecoder`` (``image_dist: mse``,
    ``vector_dist: symlog_mse``)."""

    def __init__(self, obs_shapes: dict[str, tuple], feat_dim: int, cfg: DreamerConfig):
        super().__init__()
        self.obs_shapes = {k: tuple(v) for k, v in obs_shapes.items()}
        self.cnn_keys, self.mlp_keys = split_keys(obs_shapes)
        if self.cnn_keys:
            shapes = [self.obs_shapes[k] for k in self.cnn_keys]
            channels = sum(s[0] for s in shapes)
            image_shape = (channels, *shapes[0][1:])
            if check_arch(cfg) == "2023":
                self.cnn = layers.ConvDecoder(feat_dim, image_shape, cfg.cnn_depth)
            else:
                self.cnn = _Float32(
                    DreamerV3ImageDecoder(
                        in_features=feat_dim,
                        image_shape=image_shape,
                        depth=cfg.cnn_depth,
                        mults=tuple(cfg.cnn_mults),
                        kernel_size=cfg.cnn_kernel,
                        num_blocks=1,  # 2023: a dense projection to the 4x4 map
                    )
                )
        if self.mlp_keys:
            self.vector_dims = [int(self.obs_shapes[k][0]) for k in self.mlp_keys]
            if check_arch(cfg) == "2023":
                self.mlp = layers.MLP(feat_dim, sum(self.vector_dims), cfg.layers, cfg.units)
                for part in self.mlp.out.weight.data.split(self.vector_dims, 0):
                    layers.init_weight(part, "uniform")  # one output layer per key in the reference
            else:
                self.mlp = _Float32(DreamerV3MLP(feat_dim, sum(self.vector_dims), depth=cfg.layers, num_cells=cfg.units))

    def forward(self, feat: torch.Tensor) -> dict[str, torch.Tensor]:
        out = {}
        if self.cnn_keys:
            image = self.cnn(feat)
            sizes = [self.obs_shapes[k][0] for k in self.cnn_keys]
            for k, part in zip(self.cnn_keys, image.split(sizes, -3)):
                out[k] = part
        if self.mlp_keys:
            vec = self.mlp(feat)
            for k, part in zip(self.mlp_keys, vec.split(self.vector_dims, -1)):
                out[k] = part
        return out

    def loss(self, feat: torch.Tensor, obs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Per-key loss with the batch shape of ``feat`` (summed over the observation dims)."""
        pred = self(feat)
        losses = {}
        for k in self.cnn_keys:
            target = obs[k]
            target = target.float() / 255.0 if not target.is_floating_point() else target
            losses[k] = (pred[k] - target).pow(2).flatten(-3).sum(-1)
        for k in self.mlp_keys:
            losses[k] = (pred[k] - symlog(obs[k].float())).pow(2).sum(-1)
        return losses


class _Core2023(nn.Module):
    """The 2023 reference RSSM's networks (``img_in``, GRU, ``img_out``/``img_stats``,
    ``obs_out``/``obs_stats``) and its learned initial state."""

    def __init__(self, cfg: DreamerConfig, action_dim: int, embed_dim: int):
        super().__init__()
        flat = cfg.stoch * cfg.classes
        self.img_in = layers.Dense(flat + action_dim, cfg.units)
        self.gru = layers.LayerNormGRU(cfg.units, cfg.deter)
        self.img_out = layers.Dense(cfg.deter, cfg.units)
        self.img_stats = layers.out_linear(cfg.units, flat)
        self.obs_out = layers.Dense(cfg.deter + embed_dim, cfg.units)
        self.obs_stats = layers.out_linear(cfg.units, flat)
        self.initial_deter = nn.Parameter(torch.zeros(cfg.deter))

    def update_belief(self, stoch, deter, action):
        return self.gru(self.img_in(torch.cat([stoch, action.to(stoch.dtype)], -1)), deter)

    def prior_logits(self, deter):
        return self.img_stats(self.img_out(deter)).float()

    def post_logits(self, deter, embed):
        return self.obs_stats(self.obs_out(torch.cat([deter, embed.to(deter.dtype)], -1))).float()

    def start(self, classes: int) -> tuple[torch.Tensor, torch.Tensor]:
        deter = torch.tanh(self.initial_deter)[None]
        logits = self.prior_logits(deter)
        stoch = F.one_hot(logits.reshape(1, -1, classes).argmax(-1), classes).to(deter.dtype).flatten(-2)
        return stoch, deter


class _CoreTorchRL(nn.Module):
    """torchrl's :class:`RSSMPriorV3` / :class:`RSSMPosteriorV3`, zero initial state."""

    def __init__(self, cfg: DreamerConfig, action_dim: int, embed_dim: int):
        super().__init__()
        self.prior = RSSMPriorV3(
            action_shape=(action_dim,),
            hidden_dim=cfg.units,
            rnn_hidden_dim=cfg.deter,
            num_categoricals=cfg.stoch,
            num_classes=cfg.classes,
            action_dim=action_dim,
            recurrent_model="block_gru",
            num_blocks=cfg.gru_blocks,
            num_layers=1,
            prior_num_layers=1,
            unimix=cfg.unimix,
        )
        self.posterior = RSSMPosteriorV3(
            hidden_dim=cfg.units,
            num_categoricals=cfg.stoch,
            num_classes=cfg.classes,
            rnn_hidden_dim=cfg.deter,
            obs_embed_dim=embed_dim,
            use_rms_norm=True,
            num_layers=1,
            unimix=cfg.unimix,
        )
        self.flat, self.deter = cfg.stoch * cfg.classes, cfg.deter

    # the private helpers below are the ones torchrl's own RSSMStateEstimatorV3 / RSSMRolloutV3 use
    def update_belief(self, stoch, deter, action):
        return rssm_update_belief(self.prior, stoch, deter, action)

    def prior_logits(self, deter):
        return self.prior.rnn_to_prior_projector(deter).float()

    def post_logits(self, deter, embed):
        return rssm_posterior_logits(self.posterior, deter, embed).float().flatten(-2)

    def start(self, classes: int) -> tuple[torch.Tensor, torch.Tensor]:
        weight = next(self.posterior.parameters())
        return weight.new_zeros(1, self.flat), weight.new_zeros(1, self.deter)


class RSSM(nn.Module):
    """Discrete RSSM driven by tensors (``cfg.arch`` picks the networks, see the module docstring).

    ``stoch`` is the flat one-hot sample ``[..., stoch * classes]``, ``deter`` the GRU state
    ``[..., deter]``; logits are ``[..., stoch, classes]`` float32.
    """

    def __init__(self, cfg: DreamerConfig, action_dim: int, embed_dim: int):
        super().__init__()
        self.stoch, self.classes, self.deter = cfg.stoch, cfg.classes, cfg.deter
        self.unimix = cfg.unimix
        self.core = (_Core2023 if check_arch(cfg) == "2023" else _CoreTorchRL)(cfg, action_dim, embed_dim)
        self.action_dim = action_dim
        self.action_clip = float(cfg.action_clip)
        self.feat_dim = cfg.stoch * cfg.classes + cfg.deter
        self._step_fn = self._observe_step

    def _update_belief(self, stoch, deter, action):
        """The GRU step with the reference's action clip: actions beyond ``action_clip`` in
        magnitude are scaled back to it, the scale without gradient (imagined continuous actions
        are unsquashed normal samples; the model was trained on env actions within [-1, 1])."""
        if self.action_clip > 0:
            action = action * (self.action_clip / torch.clamp(action.abs(), min=self.action_clip)).detach()
        return self.core.update_belief(stoch, deter, action)

    def _logits(self, flat: torch.Tensor) -> torch.Tensor:
        return flat.reshape(*flat.shape[:-1], self.stoch, self.classes)

    def sample(self, logits: torch.Tensor) -> torch.Tensor:
        return straight_through_categorical(logits, self.unimix).flatten(-2)

    def initial(self, batch_shape, device=None) -> tuple[torch.Tensor, torch.Tensor]:
        """The initial state ``(z_init, h_init)`` broadcast to ``batch_shape`` (before any step)."""
        stoch, deter = self.core.start(self.classes)
        shape = (*batch_shape, -1)
        return stoch.expand(shape), deter.expand(shape)

    def feat(self, stoch: torch.Tensor, deter: torch.Tensor) -> torch.Tensor:
        return torch.cat([stoch, deter.to(stoch.dtype)], -1)

    def _start_deter(self, like: torch.Tensor) -> torch.Tensor:
        """h_0 = f(z_init, h_init, a=0): the belief the acting path has at a reset."""
        stoch, deter = self.core.start(self.classes)
        return self._update_belief(stoch, deter, like.new_zeros(1, self.action_dim))

    def obs_step(self, stoch, deter, action, embed, reset):
        """Acting path: belief update with the previous action, then the posterior (no prior head).
        ``reset`` [...] bool replaces state and belief by the initial state and zeroes the previous
        action (a new episode)."""
        r = reset.reshape(*reset.shape, 1)
        stoch0, deter0 = self.core.start(self.classes)
        stoch = torch.where(r, stoch0, stoch)
        deter = torch.where(r, deter0, deter)
        action = torch.where(r, 0, action)
        deter = self._update_belief(stoch, deter, action)
        logits = self._logits(self.core.post_logits(deter, embed))
        return self.sample(logits), deter, logits

    def _observe_step(self, stoch, deter, action, embed):
        deter = self._update_belief(stoch, deter, action)
        return self._logits(self.core.post_logits(deter, embed)), deter

    def compile_step(self, **kwargs) -> None:
        """torch.compile the training observe step (belief update + posterior logits of one time step)."""
        self._step_fn = torch.compile(self._observe_step, dynamic=False, **kwargs)

    def observe(self, embed, action, is_first, embed_first=None, start=None):
        """Filter a training sequence in torchrl's step layout.

        Args:
            embed: ``[B, T, E]`` embeddings of ``("next", obs)`` (obs_{t+1}).
            action: ``[B, T, A]`` actions a_t (taken at obs_t).
            is_first: ``[B, T]`` bool, step t starts an episode (obs_t is a reset observation).
            embed_first: ``[B, T, E]`` embeddings of the root obs_t, read where ``is_first``.
            start: optional ``(stoch [B, S*C], deter [B, D])`` state before position 0 (the
                carried state, ``carry_state``); default the initial state. A row whose position
                0 starts an episode begins from the episode's start state either way.

        Returns dict of ``[B, T, ...]``: stoch, deter (posterior state after obs_{t+1}), prior_logits,
        post_logits. Position 0 of a sequence that is not an episode start begins from ``start``
        (default: the initial state).

        The prior logits do not feed back into the filter, so they are computed after the loop for
        all ``B x T`` beliefs in one batched call (the reference computes them inside its scan: the
        same values, fewer small matmuls).
        """
        B, T = action.shape[:2]
        # the reference's window start (train_initial, or the carried state) is an input of its loss,
        # so the learned initial state gets no gradient from it; only episode starts (below) train it
        stoch, deter = (x.detach() for x in self.initial((B,))) if start is None else start
        start_deter = self._start_deter(deter) if bool(is_first.any()) else None
        out = {"stoch": [], "deter": [], "post_logits": []}
        for t in range(T):
            first = is_first[:, t]
            if start_deter is not None and bool(first.any()):
                h0 = start_deter.expand(B, -1)
                z0 = self.sample(self._logits(self.core.post_logits(h0, embed_first[:, t])))
                m = first.unsqueeze(-1)
                stoch = torch.where(m, z0.to(stoch.dtype), stoch)
                deter = torch.where(m, h0.to(deter.dtype), deter)
            post_logits, deter = self._step_fn(stoch, deter, action[:, t], embed[:, t])
            stoch = self.sample(post_logits)
            out["stoch"].append(stoch)
            out["deter"].append(deter)
            out["post_logits"].append(post_logits)
        out = {k: torch.stack(v, 1) for k, v in out.items()}
        out["prior_logits"] = self._logits(self.core.prior_logits(out["deter"]))
        return out

    def img_step(self, stoch, deter, action):
        deter = self._update_belief(stoch, deter, action)
        return self.sample(self._logits(self.core.prior_logits(deter))), deter


def mlp_head(in_dim: int, out_dim: int, cfg: DreamerConfig, outscale: float = 1.0, parts: int = 1,
             depth: int | None = None, width: int | None = None) -> nn.Module:
    """An MLP head ``[..., in_dim] -> [..., out_dim]`` (float32) of ``depth`` x ``width`` hidden
    layers (default ``cfg.layers`` x ``cfg.units``: the reward-model-size ablation sets its own).
    ``parts``: the output is that many quantities, each initialised as its own layer (2023)."""
    depth = cfg.layers if depth is None else int(depth)
    width = cfg.units if width is None else int(width)
    if check_arch(cfg) == "2023":
        return layers.MLP(in_dim, out_dim, depth, width, outscale, parts)
    return _Float32(DreamerV3MLP(in_dim, out_dim, depth=depth, num_cells=width, outscale=outscale))


def _check_square(image_shape: tuple) -> None:
    if image_shape[1] != image_shape[2]:
        raise ValueError(f"arch='2023' needs square images, got {image_shape}")
