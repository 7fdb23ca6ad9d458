"""Forward and backward of an ensemble MLP of batched matmuls, written out, into reused buffers.

Used by :meth:`.ensemble.GaussianEnsemble.train_step` instead of autograd for the hidden layers,
because at the model's sizes the time outside the matmuls counts: autograd allocates every
activation and gradient afresh at each step (multi-MB tensors that the allocator hands back to
the system and faults in again) and SiLU's backward recomputes the sigmoid (an ``exp`` per
element). Here the activations, their gradients and the weight gradients live in buffers kept
from step to step (the weight gradients are the parameters' own ``.grad``), and SiLU's backward
reuses the sigmoid of the forward. The arithmetic is autograd's: ``z = b + h W``,
``h' = z * sigmoid(z)``; ``dW = h^T dz``, ``db = sum_n dz``, ``dh = dz W^T``,
``dz = dh' * (s + h' (1 - s))`` with ``s = sigmoid(z)`` (the derivative of ``z * s``; one
``lerp(s, 1, h')`` pass).

Shapes: ``layers`` are :class:`.ensemble.EnsembleLinear` (weight ``[E, in, out]``, bias
``[E, 1, out]``); inputs ``[E, N, in]``; SiLU after every layer but the last. The last layer's
output and its gradient are transposed, ``[E, out, N]``: each output row is then contiguous, which
makes the loss's elementwise work on its halves (mean, log-variance) faster than on
``[E, N, out]`` column slices, and its matmul is faster in this orientation too.
"""

from __future__ import annotations

import torch


class SiluMlpBackprop:
    """Buffers for one input shape ``[E, N, in]`` of ``layers`` (each layer's output ``h``, which
    first holds its pre-activation ``z``, and sigmoid ``s``; one gradient buffer per hidden width)
    and the two passes.
    :meth:`forward` keeps what :meth:`backward` needs; the last layer's output, transposed
    (``[E, out, N]``), is returned as a buffer that the next :meth:`forward` overwrites."""

    def __init__(self, layers, x_shape: torch.Size, dtype: torch.dtype, device: torch.device):
        e, n, _ = x_shape
        self.layers = list(layers)
        widths = [layer.weight.shape[2] for layer in self.layers]
        new = lambda *shape: torch.empty(e, *shape, dtype=dtype, device=device)  # noqa: E731
        # each layer's z, then (hidden layers) its output z * s in place; the last one [E, out, N]
        self.h = [new(n, w) for w in widths[:-1]] + [new(widths[-1], n)]
        self.s = [new(n, w) for w in widths[:-1]]
        self.dh = {w: new(n, w) for w in widths[:-1]}  # d loss / d h of a hidden layer, by width
        self.one = torch.ones((), dtype=dtype, device=device)
        self.x = None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The MLP's output, transposed, ``[E, out, N]`` for ``x [E, N, in]`` (no autograd graph)."""
        self.x = x
        h = x
        last = len(self.layers) - 1
        with torch.no_grad():
            for i, layer in enumerate(self.layers):
                if i == last:  # out^T = b^T + W^T h^T
                    return torch.baddbmm(layer.bias.mT, layer.weight.mT, h.mT, out=self.h[i])
                h = torch.baddbmm(layer.bias, h, layer.weight, out=self.h[i])
                torch.sigmoid(h, out=self.s[i])
                h.mul_(self.s[i])  # z is not needed any more: the backward uses s and h only

    def backward(self, grad_out: torch.Tensor) -> None:
        """Write the gradients of every weight and bias for ``d loss / d output = grad_out``
        (transposed, ``[E, out, N]``) of the last :meth:`forward` into their ``.grad`` (created
        where missing; overwritten, not accumulated). The hidden outputs and sigmoids are used up."""
        with torch.no_grad():
            dz = grad_out.mT  # [E, N, out]
            for i in range(len(self.layers) - 1, -1, -1):
                layer = self.layers[i]
                h_in = self.x if i == 0 else self.h[i - 1]
                torch.bmm(h_in.mT, dz, out=_grad_buffer(layer.weight))
                if i == len(self.layers) - 1:  # a row sum of the contiguous [E, out, N]
                    db = _grad_buffer(layer.bias)
                    torch.sum(grad_out, dim=2, keepdim=True, out=db.view(db.shape[0], db.shape[2], 1))
                else:
                    torch.sum(dz, dim=1, keepdim=True, out=_grad_buffer(layer.bias))
                if i == 0:
                    break
                dh = self.dh[h_in.shape[2]]
                torch.bmm(dz, layer.weight.mT, out=dh)
                h, s = self.h[i - 1], self.s[i - 1]
                torch.lerp(s, self.one, h, out=h)  # SiLU's derivative s + h (1 - s), into h's buffer
                dz = torch.mul(dh, h, out=s)  # the sigmoid is used up: its buffer takes dz


def _grad_buffer(p: torch.Tensor) -> torch.Tensor:
    if p.grad is None:
        p.grad = torch.empty_like(p)
    return p.grad
