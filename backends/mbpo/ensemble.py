"""MBPO's dynamics model: a probabilistic ensemble of MLPs, each a Gaussian over ``[reward, Δs]``.

Written from the descriptions in Janner et al. 2019 (MBPO) and Chua et al. 2018 (PETS) and the
behaviour of jannerm/mbpo (``mbpo/models/bnn.py``, ``constructor.py``) and facebookresearch/mbrl-lib
(``GaussianMLP``, ``ModelTrainer``); no code copied. What it does:

* ``ensemble_size`` members trained in one batched forward (weights ``[E, in, out]``), each
  ``layers`` hidden layers of ``hidden`` units with swish (SiLU) and an output of ``2 * out_dim``:
  mean and raw log-variance.
* Learned log-variance bounds (shared by the members, as in the references): ``max_logvar``
  (init 0.5) and ``min_logvar`` (init -10); ``logvar = max - softplus(max - raw)`` then
  ``logvar = min + softplus(logvar - min)``; the loss adds ``0.01 * (sum max - sum min)``.
* Loss: Gaussian NLL ``mean((mu - y)^2 exp(-logvar) + logvar)`` summed over members. L2 weight
  decay per layer (``weight_decay``: one value or one per layer, jannerm's 2.5e-5 ... 1e-4, on the
  weights, not the biases) is the optimiser's: one Adam parameter group per layer whose
  ``weight_decay`` adds ``d * W`` to the gradient, the gradient of a loss term ``d/2 * sum(W^2)``
  (jannerm's formulation), without computing that term; the reported loss leaves it out.
  ``nll_beta > 0``: beta-NLL (Seitzer et al., ICLR 2022; not in MBPO or its references), each
  element's NLL weighted by ``stop_gradient(var ** beta)``; ``beta = 1`` gives the mean the gradient
  of a plain MSE. With ``beta = 0`` (MBPO's loss) a learned variance can explain rare large targets
  (sparse rewards) as noise instead of fitting them (benchmarks/investigations/mbpo_nll_diagnosis.py).
* Normalisation: inputs and targets standardised with the statistics of the training data at each
  :meth:`fit` (jannerm standardises inputs only; the targets here too, so that the scalar reward and
  the state deltas get comparable weight; predictions are returned in the original units).
* :meth:`fit`: a held-out split (``holdout_ratio``, at most ``max_holdout``), minibatch epochs over
  a fresh random order per member; after each epoch each member's held-out MSE; a member whose
  held-out MSE improves by more than 1% (relative) is snapshotted; training stops after
  ``patience`` epochs without any member improving (or ``max_epochs``), the snapshots are restored
  and the ``num_elites`` members with the lowest held-out MSE become the elites
  (:meth:`select_elites`). The model is trained further (warm start) at every call, as MBPO does.
* :meth:`train_step` computes the gradient of :meth:`loss` without autograd: the hidden layers'
  passes are written out into buffers reused from step to step (:mod:`.backprop`) and the loss's
  gradient at the last layer's output is written by hand (:meth:`_loss_and_output_grad`); the
  same gradients as autograd's (``tests/test_mbpo.py``), in less time at the model's sizes.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from dreamsmooth.backends.common import interrupt, progress
from dreamsmooth.backends.common.metrics import MODEL_LOSS, REWARD_LOSS

from .adam import GroupedFusedAdam
from .backprop import SiluMlpBackprop


class EnsembleLinear(nn.Module):
    """``E`` independent linear layers applied to ``[E, N, in]`` in one batched matmul."""

    def __init__(self, ensemble_size: int, in_features: int, out_features: int):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(ensemble_size, in_features, out_features))
        self.bias = nn.Parameter(torch.zeros(ensemble_size, 1, out_features))
        nn.init.trunc_normal_(self.weight, std=1.0 / (2.0 * math.sqrt(in_features)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


class GaussianEnsemble(nn.Module):
    """``ensemble_size`` Gaussian MLPs ``x [in_dim] -> N(mean, var) [out_dim]``."""

    def __init__(self, in_dim: int, out_dim: int, *, ensemble_size: int = 7, num_elites: int = 5,
                 hidden: int = 200, layers: int = 4, weight_decay=(2.5e-5, 5e-5, 7.5e-5, 7.5e-5, 1e-4),
                 lr: float = 1e-3, nll_beta: float = 0.0):
        super().__init__()
        if not 1 <= num_elites <= ensemble_size:
            raise ValueError(f"num_elites must be in [1, ensemble_size={ensemble_size}], got {num_elites}")
        if not 0.0 <= float(nll_beta) <= 1.0:
            raise ValueError(f"nll_beta must lie in [0, 1] (0: MBPO's Gaussian NLL, 1: the mean fitted as by MSE), "
                             f"got {nll_beta}")
        self.nll_beta = float(nll_beta)
        self.in_dim, self.out_dim, self.ensemble_size, self.num_elites = in_dim, out_dim, ensemble_size, num_elites
        sizes = [in_dim] + [hidden] * layers + [2 * out_dim]
        self.layers = nn.ModuleList(EnsembleLinear(ensemble_size, a, b) for a, b in zip(sizes[:-1], sizes[1:]))
        decay = list(weight_decay) if isinstance(weight_decay, (list, tuple)) else [float(weight_decay)] * len(self.layers)
        if len(decay) != len(self.layers):
            raise ValueError(f"weight_decay needs one value or {len(self.layers)} (one per layer), got {len(decay)}")
        self.weight_decay = [float(d) for d in decay]
        self.max_logvar = nn.Parameter(torch.full((1, 1, out_dim), 0.5))
        self.min_logvar = nn.Parameter(torch.full((1, 1, out_dim), -10.0))
        for name, dim in (("in_mean", in_dim), ("out_mean", out_dim)):
            self.register_buffer(name, torch.zeros(dim))
        for name, dim in (("in_std", in_dim), ("out_std", out_dim)):
            self.register_buffer(name, torch.ones(dim))
        self.register_buffer("elites", torch.arange(num_elites))
        self._backprop: dict = {}  # train_step's buffers, by minibatch shape
        # torch's fused Adam (its one-pass kernel: the project's devices, CPU and CUDA, have it)
        self.optimizer = GroupedFusedAdam(self._param_groups(), lr=lr)

    def _param_groups(self) -> list[dict]:
        """Each layer's weight with its decay, then every other parameter undecayed (biases, bounds)."""
        weights = [{"params": [layer.weight], "weight_decay": d} for d, layer in zip(self.weight_decay, self.layers)]
        rest = [p for layer in self.layers for p in [layer.bias]] + [self.max_logvar, self.min_logvar]
        return weights + [{"params": rest, "weight_decay": 0.0}]

    # ------------------------------------------------------------------ forward
    def _forward_normalised(self, xn: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = xn if xn.ndim == 3 else xn.unsqueeze(0).expand(self.ensemble_size, *xn.shape)
        for i, layer in enumerate(self.layers):
            h = layer(h)
            if i < len(self.layers) - 1:
                h = F.silu(h)
        mean, raw = h.chunk(2, dim=-1)
        logvar = self.max_logvar - F.softplus(self.max_logvar - raw)
        logvar = self.min_logvar + F.softplus(logvar - self.min_logvar)
        return mean, logvar

    @torch.no_grad()
    def predict(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Every member's ``(mean, variance)`` ``[E, N, out_dim]`` in the original units for ``x [N, in_dim]``."""
        mean_n, logvar_n = self._forward_normalised((x - self.in_mean) / self.in_std)
        return mean_n * self.out_std + self.out_mean, logvar_n.exp() * self.out_std ** 2

    @torch.no_grad()
    def predict_elites(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The elites' mixture: mean ``[N, out]`` and total variance (mean of the members'
        variances + the variance of their means, i.e. aleatoric + epistemic)."""
        mean, var = self.predict(x)
        mean, var = mean[self.elites], var[self.elites]
        mu = mean.mean(0)
        return mu, var.mean(0) + mean.var(0, unbiased=False)

    # ------------------------------------------------------------------ training
    def loss(self, xn: torch.Tensor, yn: torch.Tensor) -> torch.Tensor:
        """Training loss on normalised ``xn [E, N, in]``, ``yn [E, N, out]``."""
        mean, logvar = self._forward_normalised(xn)
        nll = ((mean - yn) ** 2) * torch.exp(-logvar) + logvar
        if self.nll_beta > 0.0:
            nll = nll * torch.exp(self.nll_beta * logvar).detach()
        self.last_reward_nll = nll[..., 0].detach().mean()  # output 0 is the reward: its term, per member
        nll = nll.mean(dim=(1, 2)).sum()
        bounds = 0.01 * (self.max_logvar.sum() - self.min_logvar.sum())
        return nll + bounds  # weight decay: the optimiser's parameter groups

    def train_step(self, xn: torch.Tensor, yn: torch.Tensor) -> float:
        """One Adam step on the minibatch ``xn [E, N, in]``, ``yn [E, N, out]`` (normalised); its loss."""
        loss = self.backward(xn, yn)
        self.optimizer.step()
        return loss

    def backward(self, xn: torch.Tensor, yn: torch.Tensor) -> float:
        """Set every parameter's ``.grad`` to the gradient of :meth:`loss` on ``xn [E, N, in]``,
        ``yn [E, N, out]`` (overwritten, not accumulated); the loss. The hidden layers' two passes
        are :class:`.backprop.SiluMlpBackprop`'s (reused buffers, the forward's sigmoid reused),
        the loss's gradient at the last layer's output :meth:`_loss_and_output_grad`'s."""
        key = (tuple(xn.shape), xn.dtype, xn.device)
        if key not in self._backprop:
            if len(self._backprop) >= 2:  # fit's two shapes: the minibatch and an epoch's last one
                self._backprop.pop(next(iter(self._backprop)))
            self._backprop[key] = SiluMlpBackprop(self.layers, xn.shape, xn.dtype, xn.device)
        backprop = self._backprop[key]
        loss, grad_out, grad_max, grad_min = self._loss_and_output_grad(backprop.forward(xn), yn)
        for p, g in ((self.max_logvar, grad_max), (self.min_logvar, grad_min)):
            if p.grad is None or p.grad.shape != g.shape or p.grad.dtype != g.dtype:
                p.grad = g
            else:  # in place: the optimiser's step reuses its lists while the gradient tensors stay
                p.grad.copy_(g)
        backprop.backward(grad_out)
        return float(loss)

    @torch.no_grad()
    def _loss_and_output_grad(self, out: torch.Tensor, yn: torch.Tensor):
        """:meth:`loss` from the last layer's output, transposed, ``out [E, 2 D, N]`` (rows: the
        means, then the raw log-variances; contiguous rows make the elementwise work here fast)
        and its gradients by hand: ``(loss, d/d out [E, 2 D, N], d/d max_logvar, d/d min_logvar)``.
        With ``c = 1 / (N D)``, ``w`` the beta-NLL weight (1 for beta 0, held constant),
        ``t = (mu - y)^2 exp(-logvar)``, ``a = max - raw``, ``b = max - softplus(a) - min``
        (softplus' = sigmoid):
        ``d/d mu = 2 c w (mu - y) exp(-logvar)``, ``d/d logvar = c w (1 - t)``,
        ``d/d raw = d/d logvar * sigmoid(b) * sigmoid(a)``,
        ``d/d max = sum d/d logvar * sigmoid(b) (1 - sigmoid(a)) + 0.01``,
        ``d/d min = sum d/d logvar * (1 - sigmoid(b)) - 0.01`` (sums over members and rows)."""
        d = self.out_dim
        mean, raw = out[:, :d], out[:, d:]  # [E, D, N]
        mx, mn = self.max_logvar.view(1, d, 1), self.min_logvar.view(1, d, 1)
        a = torch.sub(mx, raw)
        b = torch.sub(mx, F.softplus(a)).sub_(mn)
        logvar = F.softplus(b).add_(mn)
        err = torch.sub(mean, yn.mT)
        inv_var = torch.neg(logvar).exp_()
        t = torch.mul(err, err).mul_(inv_var)
        nll = torch.add(t, logvar)
        scale = 1.0 / (mean.shape[2] * d)  # c, or c w [E, D, N] with beta-NLL weights
        if self.nll_beta > 0.0:
            weight = torch.exp(self.nll_beta * logvar)
            nll = nll.mul_(weight)
            scale = weight.mul_(scale)
        self.last_reward_nll = nll[:, 0].mean()
        loss = nll.mean(dim=(1, 2)).sum() + 0.01 * (self.max_logvar.sum() - self.min_logvar.sum())
        grad_out = torch.empty_like(out)
        torch.mul(err.mul_(inv_var), 2.0 * scale, out=grad_out[:, :d])
        grad_logvar = torch.rsub(t, 1.0).mul_(scale)
        grad_b = torch.mul(grad_logvar, b.sigmoid_())  # b and a are not needed any more
        grad_min = (grad_logvar.sum(dim=(0, 2)) - grad_b.sum(dim=(0, 2))) - 0.01
        grad_raw = torch.mul(grad_b, a.sigmoid_(), out=grad_out[:, d:])
        grad_max = (grad_b.sum(dim=(0, 2)) - grad_raw.sum(dim=(0, 2))) + 0.01
        return loss, grad_out, grad_max.view(1, 1, d), grad_min.view(1, 1, d)

    @torch.no_grad()
    def member_mse(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """Each member's MSE ``[E]`` of its mean on ``(x, y)`` (normalised target units)."""
        mean_n, _ = self._forward_normalised((x - self.in_mean) / self.in_std)
        return ((mean_n - ((y - self.out_mean) / self.out_std)) ** 2).mean(dim=(1, 2))

    @torch.no_grad()
    def select_elites(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """Make the ``num_elites`` members with the lowest MSE on ``(x, y)`` the elites; their losses."""
        losses = self.member_mse(x, y)
        self.elites.copy_(torch.argsort(losses)[: self.num_elites].sort().values)
        return losses

    def set_normaliser(self, x: torch.Tensor, y: torch.Tensor) -> None:
        for data, mean, std in ((x, self.in_mean, self.in_std), (y, self.out_mean, self.out_std)):
            mean.copy_(data.mean(0))
            s = data.std(0, unbiased=False)
            std.copy_(torch.where(s < 1e-6, torch.ones_like(s), s))

    def fit(self, x: torch.Tensor, y: torch.Tensor, *, batch_size: int = 256, holdout_ratio: float = 0.2,
            max_holdout: int = 5000, max_epochs: int | None = None, patience: int = 5,
            improvement: float = 0.01) -> dict[str, float]:
        """Train on ``x [N, in]``, ``y [N, out]`` with early stopping on a held-out split; sets
        the elites. Returns ``model_loss`` (the last epoch's mean loss per member: NLL and
        log-variance bounds; the weight decay is the optimiser's), ``reward_loss`` (the last epoch's mean of the reward output's NLL
        term per member, standardised units), ``model/holdout_loss`` (elites' mean held-out MSE)
        and ``model/epochs``."""
        n = x.shape[0]
        perm = torch.randperm(n, device=x.device)
        n_hold = min(int(n * holdout_ratio), int(max_holdout)) if n >= 2 else 0
        hold, train = perm[:n_hold], perm[n_hold:]
        if n_hold == 0:
            hold = train
        self.set_normaliser(x[train], y[train])
        xn, yn = (x - self.in_mean) / self.in_std, (y - self.out_mean) / self.out_std
        xh, yh = x[hold], y[hold]
        best = self.member_mse(xh, yh).clone()
        snapshot = [p.detach().clone() for p in self._member_params()]
        since, epoch, train_loss, reward_loss = 0, 0, float("nan"), float("nan")
        n_train = train.numel()
        batch_size = max(1, min(int(batch_size), n_train))
        while max_epochs is None or epoch < int(max_epochs):
            order = train[torch.argsort(torch.rand(self.ensemble_size, n_train, device=x.device), dim=1)]
            total, reward_total, batches = 0.0, 0.0, 0
            for start in range(0, n_train, batch_size):
                if batches and interrupt.requested():  # a stop: end the fit at the best snapshot so far
                    break
                idx = order[:, start:start + batch_size]
                total, batches = total + self.train_step(xn[idx], yn[idx]), batches + 1
                reward_total += float(self.last_reward_nll)
            train_loss = total / max(batches, 1) / self.ensemble_size
            reward_loss = reward_total / max(batches, 1)
            epoch += 1
            cur = self.member_mse(xh, yh)
            better = (best - cur) / best.clamp_min(1e-12) > improvement
            if bool(better.any()):
                since = 0
                best = torch.where(better, cur, best)
                with torch.no_grad():
                    for saved, p in zip(snapshot, self._member_params()):
                        saved[better] = p[better]
            else:
                since += 1
            progress.detail(f"model fit epoch {epoch}")
            if since > patience or interrupt.requested():
                break
        with torch.no_grad():  # the best held-out snapshot of every member
            for saved, p in zip(snapshot, self._member_params()):
                p.copy_(saved)
        losses = self.select_elites(xh, yh)
        return {MODEL_LOSS: train_loss, REWARD_LOSS: reward_loss,
                "model/holdout_loss": float(losses[self.elites].mean()), "model/epochs": float(epoch)}

    def _member_params(self) -> list[torch.Tensor]:
        """The per-member parameters (first dim ``E``); the shared log-variance bounds are not snapshotted."""
        return [p for layer in self.layers for p in (layer.weight, layer.bias)]

    # ------------------------------------------------------------------ checkpoints
    def full_state_dict(self) -> dict:
        return {"module": self.state_dict(), "optimizer": self.optimizer.state_dict()}

    def load_full_state_dict(self, state: dict) -> None:
        self.load_state_dict(state["module"])
        opt = state["optimizer"]
        if len(opt["param_groups"]) == 1 and len(self.optimizer.param_groups) > 1:
            opt = self._regroup(opt)
        self.optimizer.load_state_dict(opt)

    def _regroup(self, opt: dict) -> dict:
        """An optimiser state of the one-group layout (weight decay in the loss, params in
        ``self.parameters()`` order) mapped onto the parameter groups; the per-parameter Adam
        moments carry over unchanged."""
        old_ids = {id(p): i for i, p in enumerate(self.parameters())}
        if len(old_ids) != len(opt["param_groups"][0]["params"]):
            raise ValueError(f"model optimizer state: {len(opt['param_groups'][0]['params'])} parameters, "
                             f"this ensemble has {len(old_ids)}")
        state, groups, j = {}, [], 0
        for group in self.optimizer.param_groups:
            ids = []
            for p in group["params"]:
                if old_ids[id(p)] in opt["state"]:
                    state[j] = opt["state"][old_ids[id(p)]]
                ids.append(j)
                j += 1
            groups.append({**{k: v for k, v in group.items() if k != "params"}, "params": ids})
        return {"state": state, "param_groups": groups}
