"""Output distributions of the DreamerV3 heads: symlog two-hot, symlog L1/L2 regression, unimix one-hot, bounded normal.

Built on torchrl's functional pieces (``symlog``/``symexp``, ``two_hot_encode``/``two_hot_decode``,
the support of ``default_bins``) with one deviation, see :class:`TwoHot`.
"""

from __future__ import annotations

import math

import torch
from torch import distributions as D
from torch.nn import functional as F
from torchrl.modules.functional import symexp, symlog
from torchrl.modules.models.model_based import two_hot_decode, two_hot_encode

from dreamsmooth.backends.common.torchrl_private import default_bins, unimix_probs

from .presets import REWARD_LOSSES  # twohot, l1, l2: DreamerConfig.reward_loss

__all__ = ["symlog", "symexp", "TwoHot", "SymlogRegression", "REWARD_LOSSES", "reward_dist", "unimix_logits", "OneHotST",
           "BoundedNormal"]


class TwoHot(torch.nn.Module):
    """Categorical scalar head target/prediction over ``bins`` classes.

    ``space='symlog'`` (DreamerV3 2023, ``symlog_and_twohot``): the support is
    ``linspace(-20, 20, bins)`` in symlog space; a target ``x`` is two-hot encoded at ``symlog(x)`` and
    the prediction is ``symexp(sum(p * support))``.

    ``space='raw'`` (torchrl's :class:`~torchrl.modules.SymExpTwoHot`, the later reference's
    ``symexp_twohot``): the support is ``symexp(linspace(-20, 20, bins))``, targets are interpolated in
    raw value space and the prediction is ``sum(p * support)``.

    DEVIATION from torchrl (paper preset uses ``symlog``): both round-trip a single target exactly,
    but they decode a spread-out distribution differently. For a reward head that puts mass ``q`` on
    a sparse reward ``R`` and ``1-q`` on 0 the raw decode is the mean ``q * R`` whereas the symlog
    decode is ``symexp(q * symlog(R))``, much smaller for small ``q``; the DreamSmooth paper's
    reward-prediction failure was measured with the symlog head.
    """

    def __init__(self, bins: int = 255, space: str = "symlog"):
        super().__init__()
        if space not in ("symlog", "raw"):
            raise ValueError(f"space must be 'symlog' or 'raw', got {space!r}")
        self.space = space
        self.num_bins = bins
        if space == "symlog":
            support = torch.linspace(-20.0, 20.0, bins)
        else:
            support = default_bins(bins)
        self.register_buffer("support", support, persistent=False)

    @property
    def outputs(self) -> int:
        """Width of the head's output layer (one logit per bin)."""
        return self.num_bins

    def _fwd(self, x: torch.Tensor) -> torch.Tensor:
        return symlog(x) if self.space == "symlog" else x

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return two_hot_encode(self._fwd(x), self.support)

    def mean(self, logits: torch.Tensor) -> torch.Tensor:
        value = two_hot_decode(logits, self.support)
        return symexp(value) if self.space == "symlog" else value

    def loss(self, logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Negative log-likelihood of ``target`` (shape = logits.shape[:-1])."""
        encoded = self.encode(target.detach())
        return -(encoded * torch.log_softmax(logits, -1)).sum(-1)


class SymlogRegression(torch.nn.Module):
    """Scalar regression in symlog space: the head outputs one number ``y`` ``[..., 1]``, the prediction
    is ``symexp(y)`` and the loss against a target ``x`` is ``|y - symlog(x)|`` (``kind='l1'``) or
    ``(y - symlog(x))**2`` (``kind='l2'``), distances below ``tol`` counted as 0.

    The 2023 reference's ``SymlogDist`` (jaxutils.py) with ``dist='abs'`` / ``'mse'`` and one event
    dim summed (a scalar reward: no sum), the ``symlog_mse`` head of its nets.py for L2; the
    DreamSmooth paper's L1/L2 reward-loss ablation (Fig. 12). No parameters; the loss has no 1/2.
    """

    def __init__(self, kind: str = "l2", tol: float = 1e-8):
        super().__init__()
        if kind not in ("l1", "l2"):
            raise ValueError(f"kind must be 'l1' or 'l2', got {kind!r}")
        self.kind, self.tol = kind, float(tol)

    @property
    def outputs(self) -> int:
        """Width of the head's output layer (one value)."""
        return 1

    def mean(self, out: torch.Tensor) -> torch.Tensor:
        """Prediction ``symexp(y)`` ``[...]`` from the head output ``[..., 1]``."""
        return symexp(out.squeeze(-1))

    def loss(self, out: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Per-element loss ``[...]`` of head output ``out [..., 1]`` against ``target [...]``."""
        diff = out.squeeze(-1) - symlog(target.detach())
        dist = diff.abs() if self.kind == "l1" else diff.square()
        return torch.where(dist < self.tol, torch.zeros_like(dist), dist)


def reward_dist(loss: str, bins: int = 255, twohot_space: str = "symlog") -> TwoHot | SymlogRegression:
    """The reward head's output distribution for ``DreamerConfig.reward_loss`` (one of
    :data:`REWARD_LOSSES`); ``bins``/``twohot_space`` only matter for ``'twohot'``."""
    if loss == "twohot":
        return TwoHot(bins, twohot_space)
    if loss in ("l1", "l2"):
        return SymlogRegression(loss)
    raise ValueError(f"reward_loss must be one of {list(REWARD_LOSSES)}, got {loss!r}")


def unimix_logits(logits: torch.Tensor, unimix: float) -> torch.Tensor:
    """Logits of ``(1 - unimix) * softmax(logits) + unimix / K`` (torchrl's ``_unimix_probs``)."""
    if not unimix:
        return logits
    return unimix_probs(logits, unimix).log()


class OneHotST:
    """One-hot categorical with straight-through sampling (discrete actions), unimix applied."""

    def __init__(self, logits: torch.Tensor, unimix: float = 0.0):
        self.logits = unimix_logits(logits, unimix)
        self.log_probs = torch.log_softmax(self.logits, -1)
        self.probs = self.log_probs.exp()

    def sample(self) -> torch.Tensor:
        index = torch.multinomial(self.probs.reshape(-1, self.probs.shape[-1]), 1).reshape(self.probs.shape[:-1])
        one_hot = F.one_hot(index, self.probs.shape[-1]).to(self.probs.dtype)
        return one_hot + self.probs - self.probs.detach()

    def mode(self) -> torch.Tensor:
        return F.one_hot(self.probs.argmax(-1), self.probs.shape[-1]).to(self.probs.dtype)

    def log_prob(self, action: torch.Tensor) -> torch.Tensor:
        return (action.detach() * self.log_probs).sum(-1)

    def entropy(self) -> torch.Tensor:
        return -(self.probs * self.log_probs).sum(-1)

    @property
    def minent(self) -> float:
        return 0.0

    @property
    def maxent(self) -> float:
        return math.log(self.probs.shape[-1])


class BoundedNormal:
    """DreamerV3 2023 continuous actor: Normal(tanh(mean), (max-min) * sigmoid(std + 2) + min), per-dim
    independent, summed log-prob/entropy. Samples are not squashed (the env wrapper clips)."""

    def __init__(self, out: torch.Tensor, minstd: float = 0.1, maxstd: float = 1.0):
        mean, std = out.chunk(2, -1)
        self.loc = torch.tanh(mean)
        self.scale = (maxstd - minstd) * torch.sigmoid(std + 2.0) + minstd
        self.dist = D.Normal(self.loc, self.scale, validate_args=False)
        self._dims = mean.shape[-1]
        self._minstd, self._maxstd = minstd, maxstd

    def sample(self) -> torch.Tensor:
        return self.dist.rsample()

    def mode(self) -> torch.Tensor:
        return self.loc

    def log_prob(self, action: torch.Tensor) -> torch.Tensor:
        return self.dist.log_prob(action).sum(-1)

    def entropy(self) -> torch.Tensor:
        return self.dist.entropy().sum(-1)

    @property
    def minent(self) -> float:
        return self._dims * (0.5 + 0.5 * math.log(2 * math.pi) + math.log(self._minstd))

    @property
    def maxent(self) -> float:
        return self._dims * (0.5 + 0.5 * math.log(2 * math.pi) + math.log(self._maxstd))
