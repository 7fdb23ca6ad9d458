"""RewardSmoother: turn a reward sequence into its temporally smoothed version."""

from __future__ import annotations


import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numpy.lib.stride_tricks import as_strided
from scipy.ndimage import correlate1d
from scipy.signal import lfilter

from .kernels import Kernel, make_kernel

BOUNDARIES = ("return_preserving", "nearest", "reference")


class RewardSmoother:
    r"""Smooth rewards with a kernel f: :math:`\tilde r_t = \sum_i f_i\, r_{t+i}`.

    Args:
        kernel: ``"gaussian"`` (``sigma``, default 3), ``"uniform"`` (``delta`` taps,
            default 9; centred for odd ``delta``, one extra future tap for even ``delta``, as
            the paper's code), ``"uniform_past"`` (``delta + 1`` taps on offsets ``[-delta, 0]``,
            default delta 4: the paper's Uniform[-4, 0]), ``"uniform_future"`` (offsets
            ``[0, delta]``, default delta 4), ``"ema"``
            (``alpha``, default 0.33), ``"none"`` (identity), or ``"custom"`` (integer
            ``offsets`` and ``weights`` summing to 1).
        gamma: discount in (0, 1] used by the return-preserving boundary (default 1); it
            scales rewards moved ``past_radius`` steps later by ``gamma^-past_radius``, which
            must stay below 1e300 (``gamma >= 10^(-300 / past_radius)``).
        boundary: ``"return_preserving"`` (default), ``"nearest"`` or ``"reference"``.
        **params: the kernel's own parameters (``sigma``, ``delta``, ``alpha``,
            ``offsets``/``weights``); a parameter another kernel takes is an error.

    Boundaries. Kernel mass that would fall outside an episode ``[0, T-1]``:

    - ``"return_preserving"`` (discount-aware clip normalisation): a reward r_s given to
      step t with weight f_{s-t} is scaled by gamma^(s-t), and mass whose target step
      t = s - i lies before step 0 or after step T-1 is clipped onto step 0 or T-1:

      .. math::
          \tilde r_t = \sum_{s=0}^{T-1} \gamma^{s-t}\, r_s
              \sum_{i:\ \mathrm{clip}(s-i,\,0,\,T-1) = t} f_i ,

      so that :math:`\sum_t \gamma^t \tilde r_t = \sum_s \gamma^s r_s \sum_i f_i =
      \sum_t \gamma^t r_t` for every episode, kernel and gamma (up to float rounding).
      In the interior this is the kernel with weights f_i gamma^i; with gamma = 1, plain
      f_i. For EMA it is the recurrence
      y_t = (alpha / gamma) y_{t-1} + (1 - alpha) r_t with y_{-1} = 0, and
      r~_{T-1} = y_{T-1} / (1 - alpha) (the tail that would leave the episode); this
      needs gamma > alpha so that the discount-corrected weights decay.
      The clipped mass is visible with dense rewards: for a constant reward c and
      gamma = 1, r~_0 = c (sum_{i>=0} f_i + sum_{i>0} i f_i), about 1.76 c for the
      Gaussian with sigma 3, then dips below c over the next radius steps (likewise at the end).
    - ``"nearest"``: ``scipy.ndimage`` with ``mode="nearest"`` on the episode as given
      (padded with its first and last reward) for the finite kernels, and r~_0 = r_0,
      r~_t = alpha r~_{t-1} + (1 - alpha) r_t for EMA. This does not preserve the return
      at the ends; ``gamma`` is ignored.
    - ``"reference"``: what the paper's runs computed (vint-1/dreamsmooth
      ``embodied/core/smoothing.py``). There an episode is stored with its reset step, whose
      reward is 0, and smoothed as ``[0, r_0, ..., r_{T-1}]`` with ``mode="nearest"`` once it
      ends; EMA is streamed from that 0. Here, without the reset step: before step 0 the
      kernel reads 0 (the reset reward, repeated by the nearest padding), after step T-1 it
      reads r_{T-1}; EMA is y_{-1} = 0, y_t = alpha y_{t-1} + (1 - alpha) r_t, nothing added
      at the end. Equal to the reference's values at every step but the reset step, whose
      smoothed reward (kernel mass of r_0.. leaking onto it) the reference also trained its
      reward head on and which has no place here; ``gamma`` is ignored.

    Calling the smoother: ``s(rewards)`` with rewards of shape ``[T]`` or ``[T, 1]`` (one
    episode) or ``[B, T]`` / ``[B, T, 1]`` (one episode per row); a trailing dimension of
    size 1 is the reward dimension, as in torchrl. So a 2-D ``[n, 1]`` array is always one
    episode of n steps, never n one-step episodes (those are ``[n, 1, 1]``, or pass ``done``).
    ``s(rewards, done=done)``: ``done`` (bool, same shape) marks the last step of each
    episode, so a row is a stream of several episodes and no kernel mass crosses an
    episode boundary; the end of a row is an episode end too.

    numpy arrays and torch tensors of any floating dtype (float16, bfloat16, float32,
    float64) are accepted and returned with the same type, dtype, shape and device; the
    computation runs in float64 on the CPU. It is not differentiable: a tensor that
    requires grad is refused while grad mode is on (pass ``rewards.detach()``, or call under
    ``torch.no_grad()``). Finite input gives finite output or a ``ValueError``: a smoothed
    reward beyond the dtype's range (e.g. float16's 65504, reachable through the boundary
    mass) is an error, not an inf.
    """

    def __init__(self, kernel: str = "gaussian", *, gamma: float = 1.0, boundary: str = "return_preserving", **params):
        if isinstance(kernel, Kernel):
            self.kernel = kernel
        else:
            self.kernel = make_kernel(kernel, **params)
        if isinstance(gamma, bool) or not isinstance(gamma, (int, float, np.integer, np.floating)):
            raise ValueError(f"gamma must be a number in (0, 1], got {gamma!r}")
        gamma = float(gamma)
        if not 0.0 < gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {gamma}")
        if boundary not in BOUNDARIES:
            raise ValueError(f"boundary must be one of {', '.join(map(repr, BOUNDARIES))}; got {boundary!r}")
        if boundary == "return_preserving" and self.kernel.is_recursive and gamma <= self.kernel.alpha:
            raise ValueError(
                f"gamma must be greater than alpha for kernel 'ema' with boundary='return_preserving' "
                f"(got gamma={gamma}, alpha={self.kernel.alpha}): the discount-corrected EMA weights "
                f"(1 - alpha) (alpha / gamma)^k would not decay"
            )
        past = self.kernel.past_radius
        if boundary == "return_preserving" and not self.kernel.is_recursive and past > 0 and -past * np.log10(gamma) > 300:
            raise ValueError(
                f"gamma={gamma:g} is too small for kernel '{self.kernel.name}' with boundary='return_preserving': "
                f"a reward moved {int(past)} steps later is scaled by gamma^-{int(past)}, which must stay below "
                f"1e300; use gamma >= {10 ** (-300 / past):.3g} (or boundary='nearest' or 'reference', which ignore gamma)"
            )
        self.gamma = gamma
        self.boundary = boundary
        self.params = dict(params)

    # ------------------------------------------------------------------ properties
    @property
    def name(self) -> str:
        return self.kernel.name

    @property
    def future_radius(self) -> int:
        """Future steps a smoothed reward depends on: the streaming delay, in steps."""
        return self.kernel.future_radius

    @property
    def past_radius(self) -> float:
        """Past steps a smoothed reward depends on (``math.inf`` for EMA)."""
        return self.kernel.past_radius

    def __repr__(self) -> str:
        p = "".join(f", {k}={v!r}" for k, v in self.params.items())
        return f"RewardSmoother({self.kernel.name!r}{p}, gamma={self.gamma}, boundary={self.boundary!r})"

    # ------------------------------------------------------------------ public call
    def __call__(self, rewards, done=None, *, terminated=None, truncated=None):
        """Smooth ``rewards`` (see the class docstring for shapes); returns the same type.

        ``done`` (or ``terminated`` / ``truncated``, which are OR-ed with it) marks the
        last step of each episode.
        """
        r, restore = _to_numpy(rewards, "rewards")
        if r.dtype.kind != "f":
            raise ValueError(f"rewards must have a floating-point dtype, got {r.dtype}")
        shape = r.shape
        rows = _as_rows(r, shape, "rewards")
        if not _all_finite(rows):
            bad = np.argwhere(~np.isfinite(r.reshape(shape)))[0].tolist()
            raise ValueError(f"rewards must be finite; found NaN or inf at index {bad}")
        masks = [m for m in (done, terminated, truncated) if m is not None]
        if masks:
            d = np.zeros(rows.shape, dtype=bool)
            for name, m in zip(("done", "terminated", "truncated"), (done, terminated, truncated)):
                if m is None:
                    continue
                m, _ = _to_numpy(m, name)
                if m.shape != shape:
                    raise ValueError(f"{name} must have the same shape as rewards {tuple(shape)}, got {tuple(m.shape)}")
                if m.dtype != bool:
                    raise ValueError(
                        f"{name} must be a boolean mask (bool dtype, True at an episode's last step), got dtype "
                        f"{m.dtype}; 0/1 or float flags are refused, convert them with .astype(bool) / .bool()"
                    )
                d |= m.reshape(rows.shape)
            out = self._smooth_rows_with_done(rows.astype(np.float64), d)
        else:
            out = self._smooth_episode_rows(rows.astype(np.float64, copy=False))
        return restore(out.reshape(shape))

    # ------------------------------------------------------------------ internals
    def _smooth_rows_with_done(self, rows: np.ndarray, done: np.ndarray) -> np.ndarray:
        last = done.copy()
        last[:, -1] = True  # the end of a row ends its last episode
        first = np.zeros_like(last)
        first[:, 0] = True
        first[:, 1:] = last[:, :-1]
        flat = self.smooth_segments(rows.ravel(), first.ravel(), last.ravel(), np.zeros(rows.size, dtype=bool))
        return flat.reshape(rows.shape)

    def _smooth_episode_rows(self, rows: np.ndarray) -> np.ndarray:
        """Each row of ``rows`` [B, T] is one whole episode (the batched fast path)."""
        k, T = self.kernel, rows.shape[1]
        rp = self.boundary == "return_preserving"
        if k.is_recursive:
            a = k.alpha / self.gamma if rp else k.alpha
            y = lfilter([1.0 - k.alpha], [1.0, -a], rows, axis=1)  # y_{-1} = 0 ("reference")
            if rp:
                y[:, -1] /= 1.0 - k.alpha
            elif self.boundary == "nearest":
                y += np.power(k.alpha, np.arange(1, T + 1)) * rows[:, :1]
            return y
        P, F = int(k.past_radius), k.future_radius
        origin = P - len(k.weights) // 2
        if self.boundary == "nearest":
            return _correlate_rows(rows, k.weights, mode="nearest", origin=origin)
        if self.boundary == "reference":  # zeros before the start, the last reward after the end
            out = _correlate_rows(rows, k.weights, mode="constant", origin=origin)
            right = np.cumsum(k.weights[::-1])[::-1]  # right[j] = sum of weights from j on
            for d in range(min(F, T)):  # taps i > d of step T-1-d read r_{T-1}
                out[:, T - 1 - d] += rows[:, -1] * right[P + d + 1]
            return out
        out = _correlate_rows(rows, self._interior_weights(), mode="constant", origin=origin)
        cs, ce = self._clip_coefficients()
        if F:
            n = min(F, T)
            out[:, 0] += rows[:, :n] @ cs[:n]
        if P:
            n = min(P, T)
            out[:, -1] += rows[:, ::-1][:, :n] @ ce[:n]
        return out

    def _interior_weights(self) -> np.ndarray:
        k = self.kernel
        return k.weights * np.power(self.gamma, k.offsets.astype(np.float64))

    def _clip_coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """Return-preserving mass clipped onto an episode's first and last step.

        ``cs[k] = gamma^k * sum_{i > k} f_i``: share of r_{start+k} moved onto the start;
        ``ce[k] = gamma^-k * sum_{i < -k} f_i``: share of r_{end-k} moved onto the end.
        """
        k = self.kernel
        P, F = int(k.past_radius), k.future_radius
        w = k.weights
        # w[P + i] is f_i; tail sums beyond offset +k and before offset -k.
        right = np.cumsum(w[::-1])[::-1]  # right[j] = sum_{j' >= j} w[j']
        cs = np.array([right[P + j + 1] for j in range(F)]) * np.power(self.gamma, np.arange(F))
        left = np.cumsum(w)  # left[j] = sum_{j' <= j} w[j']
        ce = np.array([left[P - j - 1] for j in range(P)]) * np.power(self.gamma, -np.arange(P, dtype=np.float64))
        return cs, ce

    def smooth_segments(self, r: np.ndarray, first: np.ndarray, last: np.ndarray, brk: np.ndarray) -> np.ndarray:
        """Smooth a flat stream of steps split into segments; the engine behind every call.

        Args:
            r: finite rewards ``[N]``, a floating numpy array (computed in float64).
            first: bool ``[N]``, True where an episode starts (start-boundary handling).
            last: bool ``[N]``, True where an episode ends (end-boundary handling).
            brk: bool ``[N]``, True where the stream is cut after this step without an
                episode end: no kernel mass crosses it and no boundary handling applies
                (how the streaming transform marks the open ends of chunks).

        A segment is a maximal run of steps between cuts (``last | brk``); the end of the
        array is a cut too. Values within ``future_radius`` of an open segment end, or
        within ``past_radius`` of an open segment start, are not final (they lack data).
        Returns float64 ``[N]``.

        Raises:
            ValueError: ``r`` is not a finite 1-D floating array, a mask is not a bool
                array of ``r``'s shape, or ``first`` marks an episode start at a step
                that does not follow a cut (the step before neither ``last`` nor ``brk``).
        """
        r = _check_stream(r)
        N = r.shape[0]
        first, last, brk = (_check_stream_mask(m, name, N) for m, name in ((first, "first"), (last, "last"), (brk, "brk")))
        if N == 0:
            return r.copy()
        cut = last | brk
        inside = np.flatnonzero(first[1:] & ~cut[:-1])
        if len(inside):
            t = int(inside[0]) + 1
            raise ValueError(
                f"first[{t}] is True but step {t - 1} is not a cut (last and brk are False there): an episode can "
                f"start only at step 0 or right after a step with last or brk True"
            )
        cut[-1] = True
        seg_last = np.flatnonzero(cut)
        seg_first = np.r_[0, seg_last[:-1] + 1]
        seg_len = seg_last - seg_first + 1
        k = self.kernel
        rp = self.boundary == "return_preserving"
        if k.is_recursive:
            return self._ema_segments(r, seg_first, seg_len, first[seg_first], last)

        P, F = int(k.past_radius), k.future_radius
        w = self._interior_weights() if rp else k.weights  # w[P + i] is the weight of offset i
        y = _correlate(r, w, origin=P - len(w) // 2)
        # Remove what leaked across segment cuts: for the step d before a segment's end, the
        # taps i > d read the next segment; for the step d after its start, taps i < -d.
        if F:  # M[d, j - 1] = w[P + d + j] for d + j <= F
            M = _leak_matrix(w[P + 1 :], F)
            _scatter(y, seg_last, -1, _gather(r, seg_last, np.arange(1, F + 1)) @ M.T, seg_len, sign=-1.0)
        if P:  # M[d, j - 1] = w[P - d - j] for d + j <= P
            M = _leak_matrix(w[:P][::-1], P)
            _scatter(y, seg_first, 1, _gather(r, seg_first, -np.arange(1, P + 1)) @ M.T, seg_len, sign=-1.0)

        is_first, is_last = first[seg_first], last[seg_last]
        a, e, n = seg_first[is_first], seg_last[is_last], seg_len
        if rp:
            cs, ce = self._clip_coefficients()
            if F and len(a):
                y[a] += _gather(r, a, np.arange(F), limit=n[is_first]) @ cs
            if P and len(e):
                y[e] += _gather(r, e, -np.arange(P), limit=n[is_last]) @ ce
        else:
            right = np.cumsum(k.weights[::-1])[::-1]  # right[j] = sum of weights from j on
            left = np.cumsum(k.weights)
            if P and len(a) and self.boundary == "nearest":  # taps before the start read r_start
                # (fl[d] = sum_{i < -d} f_i); "reference": they read the reset step's 0
                fl = np.array([left[P - d - 1] for d in range(P)])
                _scatter(y, a, 1, r[a, None] * fl, n[is_first])
            if F and len(e):  # taps after the end read r_end: fr[d] = sum_{i > d} f_i
                fr = np.array([right[P + d + 1] for d in range(F)])
                _scatter(y, e, -1, r[e, None] * fr, n[is_last])
        return y

    def _ema_segments(self, r, seg_first, seg_len, is_first, last) -> np.ndarray:
        """EMA per segment: one lfilter over the whole stream, then each segment's carry-in
        from the previous segment is removed (it decays as a^k, so only its first steps)."""
        alpha = self.kernel.alpha
        rp = self.boundary == "return_preserving"
        a = alpha / self.gamma if rp else alpha
        y = lfilter([1.0 - alpha], [1.0, -a], r)
        K = int(min(seg_len.max(), np.ceil(np.log(1e-18) / np.log(a)) if a < 1 else seg_len.max()))
        powers = np.power(a, np.arange(1, K + 1))
        starts = seg_first[1:]
        if len(starts):
            carry = y[starts - 1].copy()  # read all carries before writing any
            _add_decay(y, starts, -carry, powers, seg_len[1:])
        if self.boundary == "nearest" and is_first.any():
            # "nearest" starts the recurrence at r~_{-1} = r_0 ("reference": at the reset step's 0)
            s0 = seg_first[is_first]
            _add_decay(y, s0, r[s0], np.power(alpha, np.arange(1, K + 1)), seg_len[is_first])
        if rp:
            y[last] /= 1.0 - alpha
        return y


def _check_stream(r) -> np.ndarray:
    """``smooth_segments``' rewards: a finite 1-D floating numpy array, as float64."""
    if not isinstance(r, np.ndarray) or r.ndim != 1 or r.dtype.kind != "f":
        what = type(r).__name__ if not isinstance(r, np.ndarray) else f"{r.dtype} array of shape {r.shape}"
        raise ValueError(f"r must be a 1-D floating numpy array [N], got {what}")
    if not _all_finite(r):
        raise ValueError(f"r must be finite; found NaN or inf at index {int(np.flatnonzero(~np.isfinite(r))[0])}")
    return r.astype(np.float64, copy=False)


def _check_stream_mask(m, name: str, n: int) -> np.ndarray:
    """``smooth_segments``' masks: bool numpy arrays ``[N]``, the shape of the rewards."""
    if not isinstance(m, np.ndarray) or m.dtype != bool or m.shape != (n,):
        what = type(m).__name__ if not isinstance(m, np.ndarray) else f"{m.dtype} array of shape {m.shape}"
        raise ValueError(f"{name} must be a bool numpy array of shape ({n},), the shape of r; got {what}")
    return m


def _leak_matrix(taps: np.ndarray, n: int) -> np.ndarray:
    """``M[d, j - 1] = taps[d + j - 1]`` where ``d + j <= n`` (else 0), for d in [0, n), j in [1, n]:
    the taps of the step d from a cut that reach across it (``taps[k]`` is offset k + 1 away)."""
    k = np.arange(n)[:, None] + np.arange(n)[None, :]
    return np.where(k < n, taps[np.minimum(k, n - 1)], 0.0)


_POOL: ThreadPoolExecutor | None = None


def _correlate_rows(rows: np.ndarray, w: np.ndarray, mode: str, origin: int) -> np.ndarray:
    """``correlate1d`` along the rows of ``[B, T]``; large inputs are split across threads
    (scipy.ndimage releases the GIL), one block of rows per CPU core."""
    workers = min(os.cpu_count() or 1, 8)
    if workers == 1 or rows.size < 200_000 or rows.shape[0] < 2 * workers:
        return correlate1d(rows, w, axis=1, mode=mode, origin=origin)
    global _POOL
    if _POOL is None:
        _POOL = ThreadPoolExecutor(workers, thread_name_prefix="dreamsmooth")
    out = np.empty(rows.shape, dtype=np.float64)
    bounds = np.linspace(0, rows.shape[0], workers + 1).astype(int)
    blocks = [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:])]
    list(_POOL.map(lambda b: correlate1d(rows[b], w, axis=1, mode=mode, origin=origin, output=out[b]), blocks))
    return out


def _correlate(x: np.ndarray, w: np.ndarray, origin: int, line: int = 2048) -> np.ndarray:
    """``y[t] = sum_j w[j] x[t + j - P]`` with zeros outside ``x``, as
    ``scipy.ndimage.correlate1d(mode="constant")``, on a long 1-D stream folded into
    overlapping lines of ``line`` steps (several times faster than one very long line)."""
    N, H = len(x), len(w)
    if N <= 4 * line:
        return correlate1d(x, w, mode="constant", origin=origin)
    n = -(-N // line)
    xp = np.zeros(n * line + 2 * H)
    xp[H : H + N] = x
    lines = as_strided(xp, shape=(n, line + 2 * H), strides=(line * xp.itemsize, xp.itemsize), writeable=False)
    return _correlate_rows(lines, w, mode="constant", origin=origin)[:, H : H + line].reshape(-1)[:N]


def _gather(r: np.ndarray, base: np.ndarray, offsets: np.ndarray, limit: np.ndarray | None = None) -> np.ndarray:
    """``r[base + offset]`` as ``[len(base), len(offsets)]``; zero outside ``r``, or where
    ``|offset| >= limit`` (the segment's length) when ``limit`` is given."""
    idx = base[:, None] + offsets[None, :]
    ok = (idx >= 0) & (idx < len(r))
    if limit is not None:
        ok &= np.abs(offsets)[None, :] < limit[:, None]
    return np.where(ok, r[np.clip(idx, 0, len(r) - 1)], 0.0)


def _scatter(y: np.ndarray, base: np.ndarray, direction: int, values: np.ndarray, seg_len: np.ndarray, sign: float = 1.0):
    """``y[base + direction * d] += sign * values[:, d]`` for ``d < seg_len`` (stays in the segment)."""
    d = np.arange(values.shape[1])
    ok = d[None, :] < seg_len[:, None]
    idx = (base[:, None] + direction * d[None, :])[ok]
    y[idx] += sign * values[ok]


def _all_finite(x: np.ndarray) -> bool:
    """All entries finite: a finite float64 sum proves it in one fast pass (float16 input is
    summed in float64, without overflow warnings); only an inf/NaN sum needs a closer look."""
    with np.errstate(over="ignore", invalid="ignore"):
        total = np.add.reduce(x, axis=None, dtype=np.float64)
    return bool(np.isfinite(total)) or bool(np.all(np.isfinite(x)))


def _add_decay(y: np.ndarray, base: np.ndarray, coef: np.ndarray, powers: np.ndarray, seg_len: np.ndarray):
    """``y[base[i] + d] += coef[i] * powers[d]`` for ``d < min(seg_len[i], len(powers))``, in
    O(total steps) memory (a dense [segments, len(powers)] array can be huge for alpha near 1)."""
    n = np.minimum(seg_len, len(powers))
    seg = np.repeat(np.arange(len(base)), n)
    d = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
    y[base[seg] + d] += coef[seg] * powers[d]


def _to_numpy(x, name: str):
    """Return ``(array, restore)``, where ``restore`` maps a float64 numpy result back to x's
    type and dtype, raising ``ValueError`` if a value overflows that dtype (e.g. float16)."""
    try:
        import torch
    except ImportError:  # pragma: no cover - torch is a core dependency
        torch = None
    if torch is not None and isinstance(x, torch.Tensor):
        dtype, device = x.dtype, x.device
        if x.requires_grad and torch.is_grad_enabled():
            raise ValueError(
                f"{name} requires grad, but RewardSmoother computes in numpy and cannot keep the autograd "
                f"graph; pass {name}.detach() (or call it under torch.no_grad())"
            )
        t = x.detach().cpu()
        if t.is_floating_point() and dtype not in (torch.float16, torch.float32, torch.float64):
            t = t.to(torch.float32)  # bfloat16 / float8: numpy has no such dtype; float32 holds them exactly
        arr = t.numpy()

        def restore(a):
            out = torch.from_numpy(np.ascontiguousarray(a)).to(dtype=dtype)
            _check_range(a, bool(torch.isfinite(out).all()), str(dtype).replace("torch.", ""), name)
            return out.to(device=device)

        return arr, restore
    if isinstance(x, (np.ndarray, list, tuple)):
        arr = np.asarray(x)

        def restore(a):
            with np.errstate(over="ignore", invalid="ignore"):
                out = a.astype(arr.dtype, copy=False)
            _check_range(a, _all_finite(out), str(arr.dtype), name)
            return out

        return arr, restore
    raise ValueError(f"{name} must be a numpy array or a torch tensor, got {type(x).__name__}")


def _check_range(result: np.ndarray, finite: bool, dtype: str, name: str) -> None:
    """Smoothing finite input must give finite output: refuse what the dtype cannot hold."""
    if not finite:
        peak = np.max(np.abs(result))
        fix = "rescale them" if dtype == "float64" else f"pass {name} as float32 or float64, or rescale them"
        raise ValueError(
            f"smoothed {name} overflow {dtype}: a smoothed value reaches {peak:.6g} (the kernel mass clipped "
            f"onto an episode's first or last step can exceed the largest input); {fix}"
        )


def _as_rows(r: np.ndarray, shape: tuple, name: str) -> np.ndarray:
    """View ``[T]``, ``[T, 1]``, ``[B, T]`` or ``[B, T, 1]`` as ``[B, T]`` rows."""
    nd = len(shape)
    if nd == 3 and shape[-1] == 1:
        rows = r.reshape(shape[0], shape[1])
    elif nd == 2 and shape[-1] == 1:
        rows = r.reshape(1, shape[0])
    elif nd == 2:
        rows = r
    elif nd == 1:
        rows = r.reshape(1, -1)
    else:
        raise ValueError(f"{name} must have shape [T], [T, 1], [B, T] or [B, T, 1]; got {tuple(shape)}")
    if rows.shape[1] == 0:
        raise ValueError(f"{name} must hold at least one step per episode; got shape {tuple(shape)}")
    return rows


__all__ = ["RewardSmoother", "BOUNDARIES"]
