"""Non-finite guards of the training loop: a diverged update stops the run before it is saved.

A learning rate too high (or a bad input) turns the weights into NaN/inf within a few updates.
Without a guard the next checkpoint writes them over the last good one and every rerun then dies
somewhere unrelated (an index out of bounds in a two-hot encoding, a NaN reward prediction).

Policy (**stop at once**, from the loop, for every backend):

- the loop runs every ``agent.update`` through :meth:`UpdateGuard.update`, which checks each
  returned metric (a loss first) and every parameter and buffer of the agent's ``nn.Module``
  objects (found through its attributes); the first non-finite one raises
  :class:`NonFiniteError` naming it (the first non-finite *loss* when there is one), the update
  number and the agent step;
- an exception raised *inside* ``agent.update`` is re-raised as :class:`NonFiniteError` (chained)
  when the agent's state is non-finite, or finite but with values beyond :data:`DIVERGED` (huge
  weights overflow the outputs into NaN inside the update, e.g. TD-MPC2's two-hot encoding of a
  NaN target fails with an index error), since that is then its cause;
- :func:`check_state` runs on the agent's whole state (``agent.state_dict()``: also optimiser
  moments, carried states, an agent's own buffers) right before ``checkpoint.save``: a checkpoint
  never holds a non-finite tensor (the last one written stays the newest, and a rerun resumes
  from it).

The check runs after the optimiser step, so the update that diverged cannot be skipped or undone
here: the run stops (skipping would need the check inside the agent, before its optimiser step).
Cost: one ``sum`` per tensor and one device sync per update; the exact per-element test runs only when a sum is non-finite (which a huge but finite
tensor can also give: then it is not an error).
"""

from __future__ import annotations

import math
import pathlib
from collections.abc import Iterator, Mapping

import torch


class NonFiniteError(FloatingPointError):
    """A non-finite loss, metric or tensor of the agent's state: the run stopped without saving it."""


def _number(v) -> float | None:
    if isinstance(v, bool) or v is None:
        return None
    if isinstance(v, torch.Tensor):
        return float(v.detach().float().cpu()) if v.numel() == 1 else None
    try:
        return float(v)
    except (TypeError, ValueError):
        return None


def non_finite_metrics(metrics: Mapping) -> list[tuple[str, float]]:
    """The non-finite entries of an update's metrics, losses first (names containing ``loss``),
    each group in the dict's order."""
    bad = []
    for k, v in (metrics or {}).items():
        x = _number(v)
        if x is not None and not math.isfinite(x):
            bad.append((str(k), x))
    return sorted(bad, key=lambda kv: "loss" not in kv[0].lower())


def named_tensors(obj, prefix: str = "") -> Iterator[tuple[str, torch.Tensor]]:
    """``(path, tensor)`` for every floating-point tensor in nested dicts / lists / tuples."""
    if isinstance(obj, torch.Tensor):
        if obj.is_floating_point():
            yield prefix or "<tensor>", obj
    elif isinstance(obj, Mapping):
        for k, v in obj.items():
            yield from named_tensors(v, f"{prefix}/{k}" if prefix else str(k))
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            yield from named_tensors(v, f"{prefix}[{i}]")


def _describe(t: torch.Tensor) -> str:
    t = t.detach()
    nan = int(torch.isnan(t).sum())
    inf = int(torch.isinf(t).sum())
    parts = [f"{nan} NaN"] if nan else []
    if inf:
        parts.append(f"{inf} inf")
    return f"{' and '.join(parts)} of {t.numel()} values"


def first_non_finite(obj) -> tuple[str, str] | None:
    """``(path, description)`` of the first tensor of ``obj`` (nested containers) holding a NaN or
    an inf, or ``None``. One sum per tensor and one sync; exact only where a sum is non-finite."""
    tensors = [(p, t) for p, t in named_tensors(obj) if t.numel()]
    if not tensors:
        return None
    device = tensors[0][1].device
    sums = torch.stack([t.detach().sum(dtype=torch.float32).to(device) for _, t in tensors])
    if bool(torch.isfinite(sums).all()):
        return None
    for (path, t), s in zip(tensors, torch.isfinite(sums).tolist()):
        if not s and not bool(torch.isfinite(t.detach()).all()):
            return path, _describe(t)
    return None  # only huge finite values overflowed a sum


#: a value this large in an agent's state (weights, optimiser moments) means the weights diverged:
#: only used to explain an exception raised inside ``agent.update``, never to stop a run on its own
DIVERGED = 1e9


def largest(obj) -> tuple[str, float]:
    """``(path, max |value|)`` over the floating-point tensors of ``obj`` (``("", 0.0)`` if none)."""
    best = ("", 0.0)
    for path, t in named_tensors(obj):
        if t.numel():
            m = float(t.detach().abs().max())
            if not m <= best[1]:
                best = (path, m)
    return best


def _checkpoint_note(run_dir) -> str:
    if run_dir is None:
        return ""
    from . import checkpoint

    step = checkpoint.saved_step(run_dir)
    if step is None:
        return f" Nothing was saved in {run_dir}."
    return (f" The run stopped without saving: {run_dir}'s newest checkpoint (agent step {step}) "
            "still holds the last finite state.")


_ADVICE = (" A learning rate too high (or a non-finite observation/reward) usually causes this: lower the "
           "learning rates (in a new run dir: a resumed run takes them from the checkpoint's optimiser "
           "state) or check the env.")


def find_modules(obj, depth: int = 4) -> list[tuple[str, torch.nn.Module]]:
    """``(attribute path, module)`` of the ``torch.nn.Module`` objects reachable from ``obj``'s
    attributes (through plain objects, dicts, lists and tuples, ``depth`` levels deep; a module's
    own submodules are covered by its ``named_parameters``), each once."""
    found, seen = [], set()

    def visit(x, path, d):
        if id(x) in seen or d < 0:
            return
        seen.add(id(x))
        if isinstance(x, torch.nn.Module):
            found.append((path, x))
            return
        if isinstance(x, (torch.Tensor, str, bytes, int, float, bool, type(None))):
            return
        if isinstance(x, Mapping):
            items = [(str(k), v) for k, v in x.items()]
        elif isinstance(x, (list, tuple)):
            items = [(f"[{i}]", v) for i, v in enumerate(x)]
        elif hasattr(x, "__dict__") and not isinstance(x, type):
            items = list(vars(x).items())
        else:
            return
        for k, v in items:
            visit(v, f"{path}.{k}" if path and not k.startswith("[") else f"{path}{k}", d - 1)

    visit(obj, "", depth)
    return found


class UpdateGuard:
    """Calls ``agent.update`` and stops the run at the first non-finite metric or parameter
    (see the module docstring). ``run_dir`` is only named in the error.

    After each update it checks the parameters and buffers of the ``nn.Module`` objects reachable
    from the agent's attributes (found once, :func:`find_modules`), not ``agent.state_dict()``:
    an agent's state may hold copies of whole buffers (MBPO's), too large to walk at every update.
    The whole state is checked before every save (:func:`check_state`)."""

    def __init__(self, agent, run_dir=None):
        self.agent = agent
        self.run_dir = None if run_dir is None else pathlib.Path(run_dir)
        self.updates = 0
        self._modules: list[tuple[str, torch.nn.Module]] | None = None

    def parameters(self) -> dict[str, torch.Tensor]:
        """``{path: tensor}`` of the agent's parameters and buffers (each tensor once)."""
        if self._modules is None:
            self._modules = find_modules(self.agent)
        out, seen = {}, set()
        for path, m in self._modules:
            for name, t in [*m.named_parameters(), *m.named_buffers()]:
                if id(t) not in seen:
                    seen.add(id(t))
                    out[f"{path}.{name}" if path else name] = t
        return out

    def _where(self, step) -> str:
        return f"update {self.updates}" + ("" if step is None else f" (agent step {step})")

    def update(self, batch, step: int | None = None) -> dict:
        self.updates += 1
        try:
            out = self.agent.update(batch)
        except Exception as e:
            state = self.agent.state_dict()
            bad = first_non_finite(state)
            if bad is not None:
                cause = f"the agent's state is non-finite ({bad[0]}: {bad[1]})"
            else:
                path, big = largest(state)
                if big < DIVERGED:
                    raise
                cause = (f"the agent's state is finite but its largest value is {big:.3g} ({path}), which "
                         "overflows the networks' outputs into inf/NaN")
            raise NonFiniteError(
                f"agent.update failed at {self._where(step)} with {type(e).__name__}: {e}; {cause}: the "
                "weights have most likely diverged." + _checkpoint_note(self.run_dir) + _ADVICE) from e
        self.check(out, step)
        return out

    def check(self, metrics: Mapping, step: int | None = None) -> None:
        bad = non_finite_metrics(metrics)
        if bad:
            name, value = bad[0]
            kind = "loss" if "loss" in name.lower() else "metric"
            others = "" if len(bad) == 1 else " (also non-finite: " + ", ".join(f"{k}={v}" for k, v in bad[1:6]) + \
                (", ..." if len(bad) > 6 else "") + ")"
            raise NonFiniteError(f"agent.update returned a non-finite {kind} at {self._where(step)}: "
                                 f"{name} = {value}{others}." + _checkpoint_note(self.run_dir) + _ADVICE)
        tensor = first_non_finite(self.parameters())
        if tensor is not None:
            raise NonFiniteError(f"the agent's parameters are non-finite after {self._where(step)}: {tensor[0]} "
                                 f"holds {tensor[1]}." + _checkpoint_note(self.run_dir) + _ADVICE)


def check_state(state, what: str = "the agent's state", run_dir=None) -> None:
    """Raise :class:`NonFiniteError` if ``state`` (nested containers of tensors) holds a NaN or an
    inf: called before every ``checkpoint.save`` so that no checkpoint holds one."""
    bad = first_non_finite(state)
    if bad is not None:
        raise NonFiniteError(f"refusing to checkpoint {what}: {bad[0]} holds {bad[1]}."
                             + _checkpoint_note(run_dir) + _ADVICE)
