"""Adam with torch's fused kernel, stepping several parameter groups with less bookkeeping.

:class:`torch.optim.Adam` (``fused=True``) runs, per parameter group and per step, its Python
bookkeeping (collecting the state lists, grouping tensors by device and dtype) before the one
kernel call. For a model with a group per layer (a weight decay per layer) that bookkeeping costs
a noticeable share of the step. :class:`GroupedFusedAdam` is ``torch.optim.Adam(fused=True)``
with the same state (``step``, ``exp_avg``, ``exp_avg_sq`` per parameter, so that its
``state_dict`` is Adam's) and the same kernel, ``torch._fused_adam_``, called once per distinct
set of hyperparameters (groups that differ only in their parameters share a call), after one
``_foreach_add_`` of every step count; the arithmetic is the kernel's, so the updates are
``torch.optim.Adam(fused=True)``'s exactly. The lists handed to the kernel are kept from step to
step while the hyperparameters, the state dict and every parameter's gradient tensor stay the same
(a caller that writes its gradients in place, as :class:`.ensemble.GaussianEnsemble` does, skips
rebuilding them). Whatever that short path does not cover (the first
step, which creates the state; a parameter without a gradient; amsgrad, maximize, capturable,
differentiable, decoupled (AdamW) decay, a tensor learning rate, a closure, more than one device
or dtype, a torch without the kernel) goes through ``torch.optim.Adam.step``.
"""

from __future__ import annotations

import torch

_FLAGS_OFF = ("amsgrad", "maximize", "capturable", "differentiable", "decoupled_weight_decay")


class GroupedFusedAdam(torch.optim.Adam):
    """``torch.optim.Adam(params, lr, betas, eps, fused=True)`` (per-group ``weight_decay`` as
    usual) whose :meth:`step` calls the fused kernel directly; see the module docstring."""

    def __init__(self, params, lr: float = 1e-3, betas=(0.9, 0.999), eps: float = 1e-8):
        super().__init__(params, lr=lr, betas=betas, eps=eps, fused=True)
        self._cached = None  # (hyperparameters, state dict, gradients, calls) of the last short step

    @torch.no_grad()
    def step(self, closure=None):
        calls = None if closure is not None else self._cached_kernel_calls()
        if calls is None:
            return super().step(closure)
        torch._foreach_add_([s for call in calls.values() for s in call[4]], 1)
        for (lr, beta1, beta2, eps, weight_decay), (params, grads, exp_avgs, exp_avg_sqs, steps) in calls.items():
            torch._fused_adam_(params, grads, exp_avgs, exp_avg_sqs, [], steps, amsgrad=False, lr=lr, beta1=beta1,
                               beta2=beta2, weight_decay=weight_decay, eps=eps, maximize=False, grad_scale=None,
                               found_inf=None)
        return None

    def _cached_kernel_calls(self) -> dict | None:
        """:meth:`_kernel_calls`, reused while the hyperparameters, the state dict and every
        parameter's gradient tensor are the ones it was built from (gradients written in place)."""
        hyper = [(g["lr"], g["betas"], g["eps"], g["weight_decay"], len(g["params"]), g.get("fused"),
                  *(g.get(flag, False) for flag in _FLAGS_OFF)) for g in self.param_groups]
        grads = [p.grad for g in self.param_groups for p in g["params"]]
        cached = self._cached
        if (cached is not None and cached[0] == hyper and cached[1] is self.state
                and all(a is b for a, b in zip(cached[2], grads))):
            return cached[3]
        calls = self._kernel_calls()
        self._cached = None if calls is None else (hyper, self.state, grads, calls)
        return calls

    def _kernel_calls(self) -> dict | None:
        """``{(lr, beta1, beta2, eps, weight_decay): (params, grads, exp_avgs, exp_avg_sqs, steps)}``,
        or None where the short path does not apply (see the module docstring)."""
        if not hasattr(torch, "_fused_adam_"):
            return None
        calls: dict = {}
        kind = None
        for group in self.param_groups:
            if any(group.get(flag, False) for flag in _FLAGS_OFF) or not group.get("fused", False):
                return None
            lr = group["lr"]
            if isinstance(lr, torch.Tensor):
                return None
            key = (float(lr), float(group["betas"][0]), float(group["betas"][1]), float(group["eps"]),
                   float(group["weight_decay"]))
            lists = calls.setdefault(key, ([], [], [], [], []))
            for p in group["params"]:
                state = self.state.get(p)
                g = p.grad
                if g is None or g.is_sparse or not state or not isinstance(state.get("step"), torch.Tensor):
                    return None
                if kind is None:
                    kind = (p.device, p.dtype)
                if (p.device, p.dtype) != kind or (g.device, g.dtype) != kind:
                    return None
                for lst, t in zip(lists, (p, g, state["exp_avg"], state["exp_avg_sq"], state["step"])):
                    lst.append(t)
        return {key: lists for key, lists in calls.items() if lists[0]}
