"""Does the smoothing API refuse what it cannot smooth correctly?

144 bad or borderline inputs to the public API (RewardSmoother's constructor and call,
``smooth_segments``, RewardSmoothing's constructor, ``extend`` and ``flush``), each classified as

- ``refused``: a ValueError / KeyError / TypeError / RuntimeError whose message names the parameter
  (or key) at fault;
- ``refused-unnamed``: refused, but the message does not name it;
- ``refused-valid``: refused, although the input has a correct result (too strict, not unsafe);
- ``crashed``: another exception (an IndexError, AttributeError, ... from deep inside);
- ``correct``: accepted, and the result equals an independent reference (scipy.ndimage, a direct
  sum, a hand-computed case);
- ``wrong``: accepted with a result that differs from the reference, or accepted although no
  correct result exists (the silent failures this trial is looking for).

    python benchmarks/investigations/api_fault_trial.py [--verbose]

Prints one line per input that is not ``refused``/``correct`` (every line with --verbose) and the
counts; exits 1 if any input is ``wrong`` or ``crashed``.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import torch
from scipy.ndimage import correlate1d, gaussian_filter1d, uniform_filter1d
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer

from dreamsmooth import RewardSmoother, RewardSmoothing

REFUSALS = (ValueError, KeyError, TypeError, RuntimeError)
NO_RESULT = object()  # the reference of an input that has no correct result: it must be refused


@dataclass
class Case:
    name: str
    run: Callable[[], Any]
    names: tuple[str, ...]  # what a refusal's message must contain (any of them)
    reference: Callable[[], Any] | object = NO_RESULT
    atol: float = 1e-9


CASES: list[Case] = []


def case(name: str, run, names, reference=NO_RESULT, atol: float = 1e-9):
    CASES.append(Case(name, run, (names,) if isinstance(names, str) else tuple(names), reference, atol))


# ---------------------------------------------------------------------- references (no dreamsmooth code)
def episodes(done: np.ndarray):
    """(start, stop) of each episode of a row; the end of the row ends one."""
    ends = list(np.flatnonzero(done) + 1)
    if not ends or ends[-1] != len(done):
        ends.append(len(done))
    return list(zip([0] + ends[:-1], ends))


def gauss_nearest(r, sigma: float, done=None) -> np.ndarray:
    """Per episode, scipy's gaussian_filter1d with the paper's ``mode="nearest"``."""
    r = np.asarray(r, dtype=np.float64)
    done = np.zeros(r.shape, bool) if done is None else np.asarray(done, bool)
    out = np.empty_like(r)
    for a, z in episodes(done):
        out[a:z] = gaussian_filter1d(r[a:z], sigma, mode="nearest")
    return out


def tent_rp(r) -> np.ndarray:
    """Return-preserving f = [1/4, 1/2, 1/4], gamma 1, one episode, by the definition: r_s's share
    f_i goes to step clip(s - i, 0, T - 1)."""
    r = np.asarray(r, dtype=np.float64)
    T, out = len(r), np.zeros(len(r))
    for s in range(T):
        for i, f in ((-1, 0.25), (0, 0.5), (1, 0.25)):
            out[min(max(s - i, 0), T - 1)] += f * r[s]
    return out


def tent() -> RewardSmoother:
    return RewardSmoother("custom", offsets=[-1, 0, 1], weights=[0.25, 0.5, 0.25])


RNG = np.random.default_rng(0)
R = RNG.normal(size=40)
R[[7, 25]] += 20.0
DONE = np.zeros(40, bool)
DONE[[12, 30]] = True


def near(sigma=2.0, **kw) -> RewardSmoother:
    return RewardSmoother("gaussian", sigma=sigma, boundary="nearest", **kw)


# ---------------------------------------------------------------------- RewardSmoother(...)
def ctor(**kw):
    return lambda: RewardSmoother(**kw)


for name, kw, names in [
    ("kernel unknown", dict(kernel="gauss"), "kernel"),
    ("kernel None", dict(kernel=None), "kernel"),
    ("kernel int", dict(kernel=3), "kernel"),
    ("sigma 0", dict(kernel="gaussian", sigma=0), "sigma"),
    ("sigma negative", dict(kernel="gaussian", sigma=-1.0), "sigma"),
    ("sigma NaN", dict(kernel="gaussian", sigma=float("nan")), "sigma"),
    ("sigma inf", dict(kernel="gaussian", sigma=float("inf")), "sigma"),
    ("sigma str", dict(kernel="gaussian", sigma="3"), "sigma"),
    ("sigma bool", dict(kernel="gaussian", sigma=True), "sigma"),
    ("sigma huge", dict(kernel="gaussian", sigma=1e6), "sigma"),
    ("sigma complex", dict(kernel="gaussian", sigma=1j), "sigma"),
    ("delta 0", dict(kernel="uniform", delta=0), "delta"),
    ("delta fractional", dict(kernel="uniform", delta=2.5), "delta"),
    ("delta negative", dict(kernel="uniform_past", delta=-3), "delta"),
    ("delta huge", dict(kernel="uniform_future", delta=10**6), "delta"),
    ("delta NaN", dict(kernel="uniform", delta=float("nan")), "delta"),
    ("alpha 0", dict(kernel="ema", alpha=0.0), "alpha"),
    ("alpha 1", dict(kernel="ema", alpha=1.0), "alpha"),
    ("alpha 1.5", dict(kernel="ema", alpha=1.5), "alpha"),
    ("alpha NaN", dict(kernel="ema", alpha=float("nan")), "alpha"),
    ("alpha 'auto'", dict(kernel="ema", alpha="auto"), "alpha"),
    ("gamma 0", dict(gamma=0.0), "gamma"),
    ("gamma 1.5", dict(gamma=1.5), "gamma"),
    ("gamma NaN", dict(gamma=float("nan")), "gamma"),
    ("gamma negative", dict(gamma=-0.5), "gamma"),
    ("gamma str", dict(gamma="0.99"), "gamma"),
    ("gamma bool", dict(gamma=True), "gamma"),
    ("gamma tiny for the Gaussian's past radius", dict(kernel="gaussian", sigma=20, gamma=1e-9), "gamma"),
    ("ema gamma <= alpha (return-preserving)", dict(kernel="ema", alpha=0.5, gamma=0.4), "gamma"),
    ("boundary unknown", dict(boundary="clip"), "boundary"),
    ("boundary None", dict(boundary=None), "boundary"),
    ("gaussian given delta", dict(kernel="gaussian", delta=3), "delta"),
    ("ema given sigma", dict(kernel="ema", sigma=3), "sigma"),
    ("none given sigma", dict(kernel="none", sigma=3), "sigma"),
    ("custom without weights", dict(kernel="custom", offsets=[0, 1]), "weights"),
    ("custom weights sum 0.5", dict(kernel="custom", offsets=[0, 1], weights=[0.25, 0.25]), "weights"),
    ("custom fractional offsets", dict(kernel="custom", offsets=[0.5, 1.5], weights=[0.5, 0.5]), "offsets"),
    ("custom duplicate offsets", dict(kernel="custom", offsets=[0, 0], weights=[0.5, 0.5]), "offsets"),
    ("custom length mismatch", dict(kernel="custom", offsets=[0, 1, 2], weights=[0.5, 0.5]), "offsets"),
    ("custom NaN weight", dict(kernel="custom", offsets=[0, 1], weights=[float("nan"), 1.0]), "weights"),
    ("custom offset beyond MAX_RADIUS", dict(kernel="custom", offsets=[0, 5000], weights=[0.5, 0.5]), "offsets"),
    ("custom empty", dict(kernel="custom", offsets=[], weights=[]), "offsets"),
    ("custom 2-D offsets", dict(kernel="custom", offsets=[[0, 1]], weights=[[0.5, 0.5]]), "offsets"),
]:
    case(f"RewardSmoother({name})", ctor(**kw), names)

# borderline parameters that have a correct meaning: accepted, and the result must match
case("RewardSmoother(gamma=1 as int)", lambda: RewardSmoother("gaussian", sigma=2.0, gamma=1)(R).sum(), "gamma",
     lambda: R.sum())
case("RewardSmoother(uniform delta=9.0 float)", lambda: RewardSmoother("uniform", delta=9.0, boundary="nearest")(R), "delta",
     lambda: uniform_filter1d(R, 9, mode="nearest"))
case("RewardSmoother(sigma=np.float32(2))", lambda: near(np.float32(2.0))(R), "sigma", lambda: gauss_nearest(R, 2.0),
     atol=1e-6)


# ---------------------------------------------------------------------- RewardSmoother(...)(rewards, ...)
def call(rewards, *args, smoother=None, **kw):
    return lambda: (smoother or near())(rewards, *args, **kw)


case("rewards 3-D [2, 3, 4]", call(np.zeros((2, 3, 4))), "rewards")
case("rewards 4-D", call(np.zeros((1, 2, 3, 1))), "rewards")
case("rewards empty [0]", call(np.zeros(0)), "rewards")
case("rewards [B, 0]", call(np.zeros((3, 0))), "rewards")
case("rewards 0-D", call(np.float64(1.0)), "rewards")
case("rewards int dtype", call(np.arange(5)), "rewards")
case("rewards bool dtype", call(np.ones(5, bool)), "rewards")
case("rewards complex", call(np.ones(5, complex)), "rewards")
case("rewards strings", call(np.array(["a", "b"])), "rewards")
case("rewards a str", call("abc"), "rewards")
case("rewards None", call(None), "rewards")
case("rewards NaN", call(np.array([0.0, np.nan, 1.0])), "rewards")
case("rewards +inf", call(np.array([0.0, np.inf, 1.0])), "rewards")
case("rewards -inf torch", call(torch.tensor([0.0, -math.inf])), "rewards")
case("rewards requires grad", call(torch.randn(5, requires_grad=True)), "rewards")
case("rewards float16 overflowing at the boundary", call(np.full(30, 60000, np.float16), smoother=RewardSmoother()), "rewards")
case("rewards float64 overflowing at the boundary", call(np.full(10, 1e308), smoother=RewardSmoother()), "rewards")
case("rewards python list", lambda: near()([float(x) for x in R]), "rewards", lambda: gauss_nearest(R, 2.0))
case("rewards float32 torch", lambda: near()(torch.tensor(R, dtype=torch.float32)).double().numpy(), "rewards",
     lambda: gauss_nearest(R.astype(np.float32), 2.0), atol=1e-4)
case("rewards bfloat16 torch", lambda: near()(torch.tensor(R).to(torch.bfloat16)).double().numpy(), "rewards",
     lambda: gauss_nearest(torch.tensor(R).to(torch.bfloat16).double().numpy(), 2.0), atol=0.15)
case("rewards strided view", lambda: near()(np.repeat(R, 2)[::2]), "rewards", lambda: gauss_nearest(R, 2.0))
case("rewards [T, 1] torch", lambda: near()(torch.tensor(R)[:, None])[:, 0].numpy(), "rewards", lambda: gauss_nearest(R, 2.0))
case("rewards [B, T, 1] with done [B, T, 1]",
     lambda: near()(np.stack([R, R[::-1]])[..., None], done=np.stack([DONE, DONE[::-1]])[..., None])[..., 0], "done",
     lambda: np.stack([gauss_nearest(R, 2.0, DONE), gauss_nearest(R[::-1], 2.0, DONE[::-1])]))
case("rewards [B, T] rows are episodes (no done)", lambda: near()(np.stack([R, R[::-1]])), "rewards",
     lambda: np.stack([gauss_nearest(R, 2.0), gauss_nearest(R[::-1], 2.0)]))
case("return-preserving Gaussian keeps each episode's sum", lambda: [RewardSmoother(sigma=2.0)(R, done=DONE)[a:z].sum()
                                                                       for a, z in episodes(DONE)], "rewards",
     lambda: [R[a:z].sum() for a, z in episodes(DONE)])

# done / terminated / truncated
case("done of another shape", call(R, done=np.zeros(39, bool)), "done")
case("done [T] for rewards [T, 1]", call(R[:, None], done=DONE), "done")
case("done int 0/1", call(R, done=DONE.astype(int)), "done")
case("done float", call(R, done=DONE.astype(float)), "done")
case("done float NaN", call(R, done=np.full(40, np.nan)), "done")
case("done uint8 torch", call(torch.tensor(R), done=torch.tensor(DONE, dtype=torch.uint8)), "done")
case("done a str", call(R, done="yes"), "done")
case("terminated int", call(R, terminated=DONE.astype(np.int64)), "terminated")
case("truncated float", call(R, truncated=DONE.astype(np.float32)), "truncated")
case("terminated of another shape", call(R, terminated=np.zeros((40, 2), bool)), "terminated")
case("done as a list of bools", lambda: near()(R, done=[bool(d) for d in DONE]), "done", lambda: gauss_nearest(R, 2.0, DONE))
case("done torch bool with numpy rewards", lambda: near()(R, done=torch.tensor(DONE)), "done", lambda: gauss_nearest(R, 2.0, DONE))
case("terminated only", lambda: near()(R, terminated=DONE), "terminated", lambda: gauss_nearest(R, 2.0, DONE))
case("truncated only", lambda: near()(R, truncated=DONE), "truncated", lambda: gauss_nearest(R, 2.0, DONE))
case("done and terminated disagreeing are OR-ed", lambda: near()(R, done=DONE, terminated=np.roll(DONE, 5)), "done",
     lambda: gauss_nearest(R, 2.0, DONE | np.roll(DONE, 5)))
case("done on every step: one-step episodes keep r", lambda: RewardSmoother(sigma=2.0)(R, done=np.ones(40, bool)), "done",
     lambda: R)

# ---------------------------------------------------------------------- smooth_segments
FIRST, LAST, BRK = np.eye(1, 6, 0, dtype=bool)[0], np.eye(1, 6, 5, dtype=bool)[0], np.zeros(6, bool)
R6 = np.array([4.0, 0, 0, 0, 0, 0])


def seg(r=R6, first=FIRST, last=LAST, brk=BRK):
    return lambda: tent().smooth_segments(r, first, last, brk)


case("smooth_segments first too short", seg(first=FIRST[:3]), "first")
case("smooth_segments first too long", seg(first=np.r_[FIRST, False]), "first")
case("smooth_segments last wrong length", seg(last=LAST[:5]), "last")
case("smooth_segments brk wrong length", seg(brk=np.zeros(7, bool)), "brk")
case("smooth_segments first int", seg(first=FIRST.astype(int)), "first")
case("smooth_segments last float", seg(last=LAST.astype(float)), "last")
case("smooth_segments first a list", seg(first=list(FIRST)), "first")
case("smooth_segments r 2-D", seg(r=R6[None]), "r must be")
case("smooth_segments r int", seg(r=R6.astype(int)), "r must be")
case("smooth_segments r NaN", seg(r=np.r_[np.nan, R6[1:]]), "r must be")
case("smooth_segments r a list", seg(r=list(R6)), "r must be")
case("smooth_segments episode start inside a segment", seg(first=np.array([1, 0, 0, 1, 0, 0], bool)), "first")
case("smooth_segments one episode (hand-computed)", seg(), "r must be", lambda: tent_rp(R6))
case("smooth_segments float32 r", seg(r=R6.astype(np.float32)), "r must be", lambda: tent_rp(R6))
case("smooth_segments two episodes", seg(r=np.array([4.0, 0, 0, 4, 0, 0]), first=np.array([1, 0, 0, 1, 0, 0], bool),
                                         last=np.array([0, 0, 1, 0, 0, 1], bool)), "r",
     lambda: np.r_[tent_rp([4.0, 0, 0]), tent_rp([4.0, 0, 0])])
case("smooth_segments open cut (brk) leaks nothing", seg(r=np.array([0, 0, 4.0, 8, 0, 0]), first=np.array([1, 0, 0, 0, 0, 0], bool),
                                                        last=np.zeros(6, bool), brk=np.array([0, 0, 1, 0, 0, 0], bool)), "r",
     lambda: np.r_[correlate1d([0, 0, 4.0], [0.25, 0.5, 0.25], mode="constant"),
                   correlate1d([8.0, 0, 0], [0.25, 0.5, 0.25], mode="constant")])
case("smooth_segments empty stream", seg(r=np.zeros(0), first=np.zeros(0, bool), last=np.zeros(0, bool),
                                         brk=np.zeros(0, bool)), "r", lambda: np.zeros(0))


# ---------------------------------------------------------------------- RewardSmoothing(...)
case("RewardSmoothing(smoother a str)", lambda: RewardSmoothing("gaussian"), "smoother")
case("RewardSmoothing(smoother None)", lambda: RewardSmoothing(None), "smoother")
case("RewardSmoothing(layout unknown)", lambda: RewardSmoothing(near(), layout="grid"), "layout")


# ---------------------------------------------------------------------- rb.extend(...) through RewardSmoothing
def chunk(n=40, reward=None, done=None, ids=None, extra=None) -> TensorDict:
    reward = torch.tensor(R[:n], dtype=torch.float32)[:, None] if reward is None else reward
    done = torch.tensor(DONE[:n])[:, None] if done is None else done
    td = TensorDict({"next": {"reward": reward, "done": done}}, batch_size=[n])
    if ids is not None:
        td["collector", "traj_ids"] = ids
    for k, v in (extra or {}).items():
        td[k] = v
    return td


def buffer(layout="auto", ndim=1, capacity=500, smoother=None):
    t = RewardSmoothing(smoother or near(), layout=layout)
    return ReplayBuffer(storage=LazyTensorStorage(capacity, ndim=ndim), transform=t), t


def extend(*tds, layout="auto", ndim=1, flush=True):
    def run():
        rb, t = buffer(layout, ndim)
        for td in tds:
            rb.extend(td)
        if flush:
            t.flush(rb)
        return rb[:]["next", "reward"].reshape(-1).double().numpy()
    return run


def drop(td, key):
    td = td.clone()
    del td[key]
    return td


case("extend without the reward", extend(drop(chunk(), ("next", "reward"))), "reward")
case("extend without done/terminated/truncated", extend(drop(chunk(), ("next", "done"))), "done")
case("extend reward int", extend(chunk(reward=torch.ones(40, 1, dtype=torch.int64))), "reward")
case("extend reward NaN", extend(chunk(reward=torch.full((40, 1), float("nan")))), "reward")
case("extend reward inf", extend(chunk(reward=torch.full((40, 1), float("inf")))), "reward")
case("extend reward [N, 2]", extend(chunk(reward=torch.zeros(40, 2))), "reward")
case("extend done [N, 2]", extend(chunk(done=torch.zeros(40, 2, dtype=torch.bool))), "done")
case("extend done float", extend(chunk(done=torch.tensor(DONE, dtype=torch.float32)[:, None])), "done")
case("extend done int 0/1", extend(chunk(done=torch.tensor(DONE, dtype=torch.int64)[:, None])), "done")
case("extend terminated float (no done)", extend(TensorDict({"next": {"reward": torch.zeros(4, 1),
                                                                       "terminated": torch.zeros(4, 1)}}, [4])), "terminated")
case("extend traj ids float", extend(chunk(ids=torch.tensor(np.repeat([0.0, 0.5], 20)))), "traj_ids")
case("extend traj ids NaN", extend(chunk(ids=torch.full((40,), float("nan")))), "traj_ids")
case("extend traj ids bool", extend(chunk(ids=torch.zeros(40, dtype=torch.bool))), "traj_ids")
case("extend traj ids [N, 2]", extend(chunk(ids=torch.zeros(40, 2, dtype=torch.int64))), "traj_ids")
case("extend a single step (no time dim)", extend(chunk()[0]), ("time dimension", "rb.add"))
case("extend batch [2, 4, 5]", extend(TensorDict({"next": {"reward": torch.zeros(2, 4, 5, 1),
                                                           "done": torch.zeros(2, 4, 5, 1, dtype=torch.bool)}}, [2, 4, 5])),
     "batch shape")
case("extend [B, T] with layout='auto'", extend(chunk().reshape(2, 20)), "layout")
case("extend [T] with layout='rows'", extend(chunk(), layout="rows", ndim=2), "layout='rows'")
case("extend data smoothed already (reward_raw)", extend(chunk(extra={("next", "reward_raw"): torch.zeros(40, 1)})), "reward_raw")
case("extend traj ids, then none", extend(chunk(ids=torch.zeros(40, dtype=torch.int64)), chunk()), "traj_ids")
case("extend rows change without traj ids", extend(chunk().reshape(2, 20), chunk().reshape(4, 10), layout="flat"), "rows")
case("extend is_init mid-stream without a done",
     extend(chunk(done=torch.zeros(40, 1, dtype=torch.bool), extra={"is_init": torch.tensor(np.eye(1, 40, 17, dtype=bool)[0])[:, None]})),
     "is_init")
case("extend step_count jumping without a done",
     extend(chunk(done=torch.zeros(40, 1, dtype=torch.bool), extra={"step_count": torch.tensor(np.r_[0:20, 50:70])[:, None]})),
     "step_count")


def float16_overflow_in_the_transform():
    rb, t = buffer(smoother=RewardSmoother())
    rb.extend(chunk(reward=torch.full((40, 1), 60000.0, dtype=torch.float16)))
    t.flush(rb)


case("extend float16 reward overflowing at the boundary", float16_overflow_in_the_transform, "reward")
case("rb.add(step)", lambda: buffer()[0].add(chunk()[0]), ("time dimension", "rb.add"))

# accepted inputs: the stored rewards must equal the offline reference
INTERLEAVED = torch.tensor(np.r_[np.arange(40) % 2])
R_A, R_B = R[0::2], R[1::2]


def stored_by_traj(rb) -> list[np.ndarray]:
    data = rb[:]
    ids, r = data["collector", "traj_ids"].numpy(), data["next", "reward"].reshape(-1).double().numpy()
    return [r[ids == k] for k in (0, 1)]


def interleaved_run(chunk_len: int):
    def run():
        rb, t = buffer()
        td = chunk(reward=torch.tensor(R)[:, None], done=torch.zeros(40, 1, dtype=torch.bool), ids=INTERLEAVED)
        for a in range(0, 40, chunk_len):
            rb.extend(td[a:a + chunk_len])
        t.flush(rb)
        return np.concatenate(stored_by_traj(rb))
    return run


case("extend two interleaved trajectories, one chunk", interleaved_run(40), "traj_ids",
     lambda: np.r_[gauss_nearest(R_A, 2.0), gauss_nearest(R_B, 2.0)])
case("extend two interleaved trajectories, chunks of 1 step", interleaved_run(1), "traj_ids",
     lambda: np.r_[gauss_nearest(R_A, 2.0), gauss_nearest(R_B, 2.0)])
case("extend one env in chunks of 7 (no ids)", extend(*[chunk(reward=torch.tensor(R)[:, None])[a:a + 7] for a in range(0, 40, 7)]),
     "reward", lambda: gauss_nearest(R, 2.0, DONE))


def two_envs(layout: str, ndim: int):
    def run():
        rb, t = buffer(layout, ndim)
        rb.extend(TensorDict({"next": {"reward": torch.tensor(np.stack([R, R[::-1]]))[..., None],
                                       "done": torch.zeros(2, 40, 1, dtype=torch.bool)}}, [2, 40]))
        t.flush(rb)
        r = rb[:]["next", "reward"]
        return r[..., 0].numpy() if ndim == 2 else np.sort(r.reshape(-1).numpy())
    return run


case("extend [B, T] layout='flat' rows are envs", two_envs("flat", 1), "layout",
     lambda: np.sort(np.r_[gauss_nearest(R, 2.0), gauss_nearest(R[::-1], 2.0)]))
case("extend [B, T] layout='rows' into ndim=2", two_envs("rows", 2), "layout",
     lambda: np.stack([gauss_nearest(R, 2.0), gauss_nearest(R[::-1], 2.0)]))


# flush misuse
def flush_into(storage_ndim: int, layout="auto"):
    def run():
        rb, t = buffer(layout)
        rb.extend(chunk(done=torch.zeros(40, 1, dtype=torch.bool)))
        other = ReplayBuffer(storage=LazyTensorStorage(100, ndim=storage_ndim))
        t.flush(other)
    return run


def flush_twice():
    rb, t = buffer()
    rb.extend(chunk(done=torch.zeros(40, 1, dtype=torch.bool)))
    first, second = t.flush(rb), t.flush(rb)
    return [len(rb), second is None, first is not None]


def flushed_steps_extended_again():
    rb, t = buffer()
    rb.extend(chunk(done=torch.zeros(40, 1, dtype=torch.bool)))
    rb.extend(t.flush())


def flush_into_non_buffer():
    rb, t = buffer()
    rb.extend(chunk(done=torch.zeros(40, 1, dtype=torch.bool)))
    try:
        t.flush("a buffer")
    finally:  # whatever flush does with it, the steps must still be pending
        assert t.pending_steps > 0, "flush lost the pending steps"


def flush_then_new_rows():
    rb, t = buffer("flat")
    rb.extend(TensorDict({"next": {"reward": torch.tensor(R[:20])[None, :, None],
                                   "done": torch.zeros(1, 20, 1, dtype=torch.bool)}}, [1, 20]))
    t.flush(rb)
    rb.extend(TensorDict({"next": {"reward": torch.tensor(R[20:]).reshape(2, 10, 1),
                                   "done": torch.zeros(2, 10, 1, dtype=torch.bool)}}, [2, 10]))
    t.flush(rb)
    return np.sort(rb[:]["next", "reward"].reshape(-1).numpy())


def checkpoint_mid_stream():
    rb, t = buffer()
    td = chunk(reward=torch.tensor(R)[:, None])
    rb.extend(td[:23])
    rb2, t2 = buffer()
    t2.load_state_dict(t.state_dict())
    rb2.extend(td[23:])
    t2.flush(rb2)
    return np.r_[rb[:]["next", "reward"].reshape(-1).numpy(), rb2[:]["next", "reward"].reshape(-1).numpy()]


case("flush(rb) into an ndim=2 storage from layout='auto'", flush_into(2), "ndim")


def rows_flushed_into_ndim1():
    rb, t = buffer("rows", 2)
    rb.extend(TensorDict({"next": {"reward": torch.zeros(2, 5, 1), "done": torch.zeros(2, 5, 1, dtype=torch.bool)}}, [2, 5]))
    t.flush(ReplayBuffer(storage=LazyTensorStorage(100)))


case("flush(rb) into an ndim=1 storage from layout='rows'", rows_flushed_into_ndim1, "ndim")
case("flush twice: the second writes nothing", flush_twice, "flush", lambda: [40, True, True])
case("flush() then extend its steps", flushed_steps_extended_again, "reward_raw")
case("flush into something that is not a buffer", flush_into_non_buffer, ("rb", "extend", "buffer"))
case("flush, then another number of rows", flush_then_new_rows, "rows",
     lambda: np.sort(np.r_[gauss_nearest(R[:20], 2.0), gauss_nearest(R[20:30], 2.0), gauss_nearest(R[30:], 2.0)]))
case("state_dict mid-episode, resumed in a new transform", checkpoint_mid_stream, "state_dict", lambda: gauss_nearest(R, 2.0, DONE),
     atol=1e-5)


# ---------------------------------------------------------------------- the trial
def classify(c: Case) -> tuple[str, str]:
    try:
        out = c.run()
    except REFUSALS as e:
        msg, detail = str(e), f"{type(e).__name__}: {str(e)[:160]}"
        if c.reference is not NO_RESULT:
            return "refused-valid", detail
        return ("refused" if any(n in msg for n in c.names) else "refused-unnamed"), detail
    except AssertionError as e:
        return "wrong", f"AssertionError: {e}"
    except Exception as e:  # noqa: BLE001 - what the trial is looking for
        return "crashed", f"{type(e).__name__}: {str(e)[:160]}"
    if c.reference is NO_RESULT:
        return "wrong", f"accepted, returned {type(out).__name__}"
    ref = c.reference()
    try:
        ok = np.allclose(np.asarray(out, dtype=np.float64), np.asarray(ref, dtype=np.float64), atol=c.atol, rtol=1e-9)
    except (TypeError, ValueError) as e:
        return "wrong", f"result not comparable with the reference ({e})"
    return ("correct", "") if ok else ("wrong", f"max |diff| {np.max(np.abs(np.asarray(out, float) - np.asarray(ref, float))):.3g}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--verbose", action="store_true", help="print every input, not only the failures")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    counts: dict[str, int] = {}
    for c in CASES:
        verdict, detail = classify(c)
        counts[verdict] = counts.get(verdict, 0) + 1
        if args.verbose or verdict not in ("refused", "correct"):
            print(f"{verdict:16s} {c.name}" + (f"  [{detail}]" if detail else ""))
    order = ("refused", "correct", "refused-unnamed", "refused-valid", "crashed", "wrong")
    print(f"{len(CASES)} inputs: " + ", ".join(f"{k} {counts.get(k, 0)}" for k in order))
    return 1 if counts.get("wrong", 0) or counts.get("crashed", 0) else 0


if __name__ == "__main__":
    sys.exit(main())
