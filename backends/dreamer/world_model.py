"""DreamerV3 world model: encoder, RSSM, decoder, reward (two-hot) and continue heads, and its loss.

The reward head has its own size (``reward_layers`` x ``reward_units``, default the model's) and loss
(``reward_loss``: two-hot NLL, or L1 / L2 in symlog space, :func:`dists.reward_dist`) for the
DreamSmooth ablations (paper Figs. 11 and 12).

The loss follows the 2023 reference: ``dyn * max(free, KL[sg(post) || prior]) + rep * max(free,
KL[post || sg(prior)])`` with the KL summed over the latents before the free-bits clip (torchrl's
:func:`categorical_kl_terms`, which also applies the 1% unimix to both distributions as the
reference's ``_stats``), plus image MSE, vector symlog-MSE, two-hot reward NLL (or symlog L1/L2) and Bernoulli continue
NLL, each summed over its event dims and averaged over batch and time.

DEVIATION from torchrl's :class:`DreamerV3ModelLoss`: its default ``kl_mode='balanced'`` is DreamerV2's
alpha-balanced KL with free bits per latent; we use the reference's separate dyn/rep terms (its
``kl_mode='separate'`` maths, called directly) and our own symlog two-hot (see dists.TwoHot), and we
compute the loss on tensors rather than through its TensorDict world-model wrapper.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F
from torchrl.objectives.dreamer_v3 import categorical_kl_terms

from dreamsmooth.backends.common.metrics import MODEL_LOSS, REWARD_LOSS

from .dists import reward_dist
from .networks import RSSM, MultiDecoder, MultiEncoder, mlp_head
from .presets import DreamerConfig


class WorldModel(nn.Module):
    def __init__(self, obs_shapes: dict[str, tuple], action_dim: int, cfg: DreamerConfig):
        super().__init__()
        self.cfg = cfg
        self.obs_shapes = {k: tuple(v) for k, v in obs_shapes.items()}
        self.encoder = MultiEncoder(obs_shapes, cfg)
        self.rssm = RSSM(cfg, action_dim, self.encoder.out_dim)
        feat = self.rssm.feat_dim
        self.decoder = MultiDecoder(obs_shapes, feat, cfg)
        #: reward head output -> prediction (``mean``) and loss; ``twohot`` kept as the name of old checkpoints' buffer
        self.twohot = reward_dist(cfg.reward_loss, cfg.bins, cfg.twohot_space)
        self.reward_head = mlp_head(feat, self.twohot.outputs, cfg, outscale=0.0,  # zero-init output, as reference
                                    depth=cfg.reward_layers, width=cfg.reward_units)
        self.cont_head = mlp_head(feat, 1, cfg, outscale=1.0)

    def reward(self, feat: torch.Tensor) -> torch.Tensor:
        """Predicted reward ``[...]`` of model states ``feat [..., feat_dim]``."""
        return self.twohot.mean(self.reward_head(feat))

    def cont(self, feat: torch.Tensor) -> torch.Tensor:
        """Mode of the continue head (the reference's ``imag_cont: mode``)."""
        return (self.cont_head(feat).squeeze(-1) > 0).float()

    def _encode_first(self, obs_first: dict[str, torch.Tensor], is_first: torch.Tensor, embed: torch.Tensor):
        """Embeddings of the root observations, computed only at episode starts (rare)."""
        out = torch.zeros_like(embed)
        idx = is_first.nonzero(as_tuple=True)
        if idx[0].numel():
            out = out.index_put(idx, self.encoder({k: v[idx] for k, v in obs_first.items()}))
        return out

    @torch.no_grad()
    def predicted_rewards(self, batch: dict) -> torch.Tensor:
        """The reward head along ``batch``'s sequences [B, T] (posterior states of the filter, as in
        training): the prediction for each transition's reward."""
        embed = self.encoder(batch["obs"])
        embed_first = self._encode_first(batch["obs_first"], batch["is_first"], embed)
        post = self.rssm.observe(embed, batch["action"], batch["is_first"], embed_first, None)
        return self.reward(self.rssm.feat(post["stoch"], post["deter"]))

    def loss(self, batch: dict, start: tuple | None = None) -> tuple[torch.Tensor, dict, dict]:
        """``batch``: obs (dict [B,T,...] of next obs), obs_first (dict of root obs), action [B,T,A],
        reward [B,T] (smoothed), terminated [B,T] bool, is_first [B,T] bool. ``start``: the RSSM
        state ``(stoch [B, S*C], deter [B, D])`` the windows begin from (default: the initial
        state). The returned starts carry ``"last"``, the windows' final posterior state."""
        cfg = self.cfg
        embed = self.encoder(batch["obs"])
        embed_first = self._encode_first(batch["obs_first"], batch["is_first"], embed)
        post = self.rssm.observe(embed, batch["action"], batch["is_first"], embed_first, start)
        feat = self.rssm.feat(post["stoch"], post["deter"])
        dyn, rep = categorical_kl_terms(post["post_logits"], post["prior_logits"], free_nats=cfg.free_bits, unimix=cfg.unimix)
        rec = self.decoder.loss(feat, batch["obs"])
        reward_logits = self.reward_head(feat)
        reward_loss = self.twohot.loss(reward_logits, batch["reward"].float())
        cont_target = 1.0 - batch["terminated"].float()
        cont_loss = F.binary_cross_entropy_with_logits(self.cont_head(feat).squeeze(-1), cont_target, reduction="none")
        losses = {"dyn": dyn, "rep": rep, "reward": reward_loss.mean(), "cont": cont_loss.mean()}
        zero = torch.zeros((), device=feat.device)
        image_loss = sum((v.mean() for k, v in rec.items() if k in self.decoder.cnn_keys), zero)
        vector_loss = sum((v.mean() for k, v in rec.items() if k in self.decoder.mlp_keys), zero)
        losses["image"], losses["vector"] = image_loss, vector_loss
        total = (
            cfg.dyn_scale * dyn
            + cfg.rep_scale * rep
            + cfg.image_scale * image_loss
            + cfg.vector_scale * vector_loss
            + cfg.reward_scale * losses["reward"]
            + cfg.cont_scale * losses["cont"]
        )
        with torch.no_grad():
            pred_reward = self.twohot.mean(reward_logits)
            metrics = {f"wm/{k}_loss": float(v) for k, v in losses.items() if k != "reward"}
            metrics[REWARD_LOSS] = float(losses["reward"])  # the shared names (common/metrics.py)
            metrics[MODEL_LOSS] = float(total)
            metrics["wm/reward_pred_max"] = float(pred_reward.abs().max())
            metrics["wm/reward_data_max"] = float(batch["reward"].abs().max())
            # entropy of the sampled (1% unimix) posterior, as the reference's post_ent
            probs = post["post_logits"].softmax(-1)
            probs = (1.0 - self.cfg.unimix) * probs + self.cfg.unimix / probs.shape[-1]
            metrics["wm/post_entropy"] = float(-(probs * probs.clamp_min(1e-12).log()).sum((-1, -2)).mean())
        starts = {
            "stoch": post["stoch"].detach(),
            "deter": post["deter"].detach(),
            "cont": cont_target.detach(),
        }
        starts["last"] = (starts["stoch"][:, -1], starts["deter"][:, -1])
        return total, metrics, starts
