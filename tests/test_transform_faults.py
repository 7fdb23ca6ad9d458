"""Faults of RewardSmoothing / RewardSmoother found in review, each pinned against an independent
reference (scipy's gaussian_filter1d, a hand-computed case, or a property), not the code's own output.

6: flush on an ndim=2 storage; 7: [B, T] input into an ndim=1 storage; 8: several envs' steps in one
stream without trajectory ids; 9: bad shapes, dtypes, grad, overflow and huge kernels or tiny gamma;
10: smooth_segments masks, trajectory ids and done flags that cannot be smoothed correctly.
"""

from __future__ import annotations

import types
import warnings

import numpy as np
import pytest
import torch
from scipy.ndimage import gaussian_filter1d
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer

from dreamsmooth import RewardSmoother, RewardSmoothing
from smoothing_reference import split_episodes

SIGMA = 2.0


def nearest():
    """Gaussian with the paper's boundary: per episode exactly scipy's gaussian_filter1d(mode="nearest")."""
    return RewardSmoother("gaussian", sigma=SIGMA, boundary="nearest")


def scipy_reference(r: np.ndarray, done: np.ndarray) -> np.ndarray:
    """Per row, per episode (a row's end ends an episode, as flush treats open ends)."""
    out = np.empty_like(r)
    for b in range(r.shape[0]):
        for a, z in split_episodes(done[b]):
            out[b, a:z] = gaussian_filter1d(r[b, a:z], SIGMA, mode="nearest")
    return out


def stream(B: int, T: int, seed: int, p_done: float = 0.04):
    """B envs x T steps, episode ends at random and none at the end (episodes left open)."""
    rng = np.random.default_rng(seed)
    r = rng.normal(size=(B, T))
    r[rng.random((B, T)) < 0.05] += 50.0
    done = rng.random((B, T)) < p_done
    done[:, -1] = False
    return r, done


def chunk(r, done, sl, ids=None, traj=False, dtype=torch.float64) -> TensorDict:
    B, n = r[:, sl].shape
    ids = np.arange(r.size).reshape(r.shape) if ids is None else ids
    td = TensorDict({"step_id": torch.tensor(ids[:, sl]),
                     "next": {"reward": torch.tensor(r[:, sl, None], dtype=dtype),
                              "done": torch.tensor(done[:, sl, None])}}, batch_size=[B, n])
    if traj:
        episode = np.cumsum(np.concatenate([np.zeros((r.shape[0], 1), bool), done[:, :-1]], 1), 1)
        td["collector", "traj_ids"] = torch.tensor((episode + 1000 * np.arange(r.shape[0])[:, None])[:, sl])
    return td


def by_step_id(data: TensorDict):
    ids = data["step_id"].reshape(-1).numpy()
    return ids, data["next", "reward"].reshape(-1).double().numpy(), data["next", "reward_raw"].reshape(-1).double().numpy()


# ---------------------------------------------------------------- 6: flush on an ndim=2 storage
def test_flush_into_an_ndim2_storage_writes_every_pending_step_once():
    B, T = 3, 70
    r, done = stream(B, T, seed=0)
    t = RewardSmoothing(nearest(), layout="rows")
    rb = ReplayBuffer(storage=LazyTensorStorage(B * T, ndim=2), transform=t)
    for t0 in range(0, T, 9):
        rb.extend(chunk(r, done, slice(t0, t0 + 9)))
    assert t.pending_steps > 0
    flushed = t.flush(rb)
    assert flushed.batch_size == (B, flushed.shape[1]) and t.pending_steps == 0
    ids, got, raw = by_step_id(rb[:])
    assert np.array_equal(np.sort(ids), np.arange(B * T)), "a step was lost or written twice"
    np.testing.assert_allclose(got, scipy_reference(r, done).reshape(-1)[ids], atol=1e-10)
    np.testing.assert_array_equal(raw, r.reshape(-1)[ids])  # raw is the env's reward: smoothed once
    # rb[:] reads [env, time]: row b holds env b's steps in time order
    np.testing.assert_array_equal(rb[:]["step_id"].numpy(), np.arange(B * T).reshape(B, T))


def test_flush_that_cannot_write_keeps_the_steps_pending():
    r, done = stream(2, 40, seed=1)
    t = RewardSmoothing(nearest())
    rb = ReplayBuffer(storage=LazyTensorStorage(200), transform=t)
    rb.extend(chunk(r, done, slice(0, 40), traj=True).reshape(-1))
    pending = t.pending_steps
    assert pending > 0

    class FailingBuffer:
        storage = types.SimpleNamespace(ndim=1)

        def extend(self, data):
            raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        t.flush(FailingBuffer())
    with pytest.raises(ValueError, match="ndim=2"):  # a storage of the wrong layout: refused before writing
        t.flush(ReplayBuffer(storage=LazyTensorStorage(200, ndim=2)))
    assert t.pending_steps == pending
    t.flush(rb)
    ids, got, _ = by_step_id(rb[:])
    assert np.array_equal(np.sort(ids), np.arange(80))
    np.testing.assert_allclose(got, scipy_reference(r, done).reshape(-1)[ids], atol=1e-10)


def test_flushed_steps_sent_through_extend_again_are_refused_not_smoothed_twice():
    r, done = stream(2, 40, seed=2)
    t = RewardSmoothing(nearest(), layout="rows")
    rb = ReplayBuffer(storage=LazyTensorStorage(200, ndim=2), transform=t)
    rb.extend(chunk(r, done, slice(0, 40)))
    n = len(rb)
    out = t.flush()  # returned, not written
    with pytest.raises(ValueError, match="smoothed already"):
        rb.extend(out)
    assert len(rb) == n


# ---------------------------------------------------------------- 7: [B, T] into an ndim=1 storage
def test_bt_batch_with_the_default_layout_is_refused_at_the_first_extend():
    r, done = stream(2, 20, seed=3)
    t = RewardSmoothing(nearest())
    rb = ReplayBuffer(storage=LazyTensorStorage(100), transform=t)
    with pytest.raises(ValueError, match=r"reshape\(-1\).*traj_ids.*ndim=2.*layout='rows'"):
        rb.extend(chunk(r, done, slice(0, 20)))
    assert len(rb) == 0 and t.pending_steps == 0
    rb.extend(chunk(r, done, slice(0, 20), traj=True).reshape(-1))  # what the message says works
    t.flush(rb)
    ids, got, _ = by_step_id(rb[:])
    np.testing.assert_allclose(got, scipy_reference(r, done).reshape(-1)[ids], atol=1e-10)


def test_rows_layout_refuses_flat_input():
    t = RewardSmoothing(nearest(), layout="rows")
    r, done = stream(1, 10, seed=4)
    with pytest.raises(ValueError, match="unsqueeze"):
        t.inv(chunk(r, done, slice(0, 10))[0])


# ---------------------------------------------------------------- 8: several envs, no trajectory ids
def two_envs_flattened(key: str):
    """Two envs' 15 steps each, env-major in one flat chunk, no episode end, torchrl's tracker key."""
    r, done = stream(2, 15, seed=5, p_done=0.0)
    td = chunk(r, done, slice(0, 15))
    if key == "is_init":
        init = torch.zeros(2, 15, 1, dtype=torch.bool)
        init[:, 0] = True
        td["is_init"] = init
    else:
        td["step_count"] = torch.arange(15).expand(2, 15)[..., None]
    return td.reshape(-1)


@pytest.mark.parametrize("key", ["is_init", "step_count"])
def test_flat_chunk_of_several_envs_without_traj_ids_is_refused(key):
    t = RewardSmoothing(nearest())
    rb = ReplayBuffer(storage=LazyTensorStorage(100), transform=t)
    with pytest.raises(ValueError, match=r"step 15 .*traj_ids"):
        rb.extend(two_envs_flattened(key))
    assert len(rb) == 0 and t.pending_steps == 0


def test_episode_restarting_without_a_done_across_chunks_is_refused():
    r, done = stream(1, 20, seed=6, p_done=0.0)
    t = RewardSmoothing(nearest())
    td = chunk(r, done, slice(0, 20))[0]
    td["is_init"] = torch.zeros(20, 1, dtype=torch.bool)
    td["is_init"][0] = True
    t.inv(td[:10])
    pending = t.pending_steps
    with pytest.raises(ValueError, match="is_init"):
        t.inv(td[10:].clone().set("is_init", torch.ones(10, 1, dtype=torch.bool)))
    assert t.pending_steps == pending > 0
    assert t.inv(td[10:]) is not None  # the consistent continuation still goes through


def test_per_step_done_with_several_entries_is_refused():
    t = RewardSmoothing(nearest())
    data = TensorDict({"next": {"reward": torch.zeros(10, 1), "done": torch.zeros(10, 2, dtype=torch.bool)}}, [10])
    with pytest.raises(ValueError, match=r"\('next', 'done'\) must have shape \[N\] or \[N, 1\]"):
        t.inv(data)


def test_changing_the_number_of_env_rows_without_traj_ids_is_refused():
    r, done = stream(2, 30, seed=7)
    t = RewardSmoothing(nearest(), layout="flat")
    t.inv(chunk(r, done, slice(0, 10)))
    with pytest.raises(ValueError, match="1 env row"):
        t.inv(chunk(r, done, slice(10, 30)).reshape(-1))  # both envs flattened: would join env 0's stream


@pytest.mark.parametrize("chunk_len", [1, 7, 50])
def test_one_env_flat_stream_without_traj_ids_still_works(chunk_len):
    """A single env's steps with consistent InitTracker/StepCounter keys, any chunking."""
    r, done = stream(1, 120, seed=8, p_done=0.06)
    first = np.r_[True, done[0, :-1]]
    count = np.zeros(120, dtype=np.int64)
    for t_ in range(1, 120):
        count[t_] = 0 if first[t_] else count[t_ - 1] + 1
    td = chunk(r, done, slice(0, 120))[0]
    td["is_init"] = torch.tensor(first[:, None])
    td["step_count"] = torch.tensor(count[:, None])
    t = RewardSmoothing(nearest())
    rb = ReplayBuffer(storage=LazyTensorStorage(200), transform=t)
    for t0 in range(0, 120, chunk_len):
        rb.extend(td[t0 : t0 + chunk_len])
    t.flush(rb)
    ids, got, _ = by_step_id(rb[:])
    assert np.array_equal(np.sort(ids), np.arange(120))
    np.testing.assert_allclose(got, scipy_reference(r, done)[0][ids], atol=1e-10)


# ---------------------------------------------------------------- 9: smoother input and parameters
def test_two_d_column_is_one_episode_and_three_d_column_is_one_step_episodes():
    r = np.random.default_rng(9).normal(size=30)
    s = nearest()
    np.testing.assert_allclose(s(r[:, None])[:, 0], gaussian_filter1d(r, SIGMA, mode="nearest"), atol=1e-12)
    np.testing.assert_allclose(s(r[:, None, None]), r[:, None, None], atol=1e-12)  # one-step episodes keep r


def test_done_of_another_shape_names_done():
    with pytest.raises(ValueError, match="done must have the same shape"):
        nearest()(np.zeros(10), done=np.zeros((10, 2), bool))


def test_requires_grad_is_refused_unless_grad_mode_is_off():
    x = torch.randn(25, dtype=torch.float64, requires_grad=True)
    with pytest.raises(ValueError, match=r"requires grad.*detach\(\)"):
        nearest()(x)
    with torch.no_grad():
        out = nearest()(x)
    np.testing.assert_allclose(out.numpy(), gaussian_filter1d(x.detach().numpy(), SIGMA, mode="nearest"), atol=1e-12)


def test_bfloat16_works_in_the_smoother_and_the_transform():
    x = torch.randn(40).to(torch.bfloat16)
    ref = gaussian_filter1d(x.double().numpy(), SIGMA, mode="nearest")
    out = nearest()(x)
    assert out.dtype == torch.bfloat16
    np.testing.assert_allclose(out.double().numpy(), ref, rtol=1e-2, atol=1e-2)
    t = RewardSmoothing(nearest())
    rb = ReplayBuffer(storage=LazyTensorStorage(100), transform=t)
    done = np.zeros((1, 40), bool)
    rb.extend(chunk(x.double().numpy()[None], done, slice(0, 40), dtype=torch.bfloat16)[0])
    t.flush(rb)
    stored = rb[:]
    assert stored["next", "reward"].dtype == torch.bfloat16
    ids, got, _ = by_step_id(stored)
    np.testing.assert_allclose(got, ref[ids], rtol=1e-2, atol=1e-2)


def test_float16_overflow_is_a_clear_error_not_inf_and_no_numpy_warning():
    s = RewardSmoother("gaussian", sigma=3.0)  # return-preserving: about 1.76 c at step 0 for a constant c
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match="overflow float16"):
            s(np.full(30, 60000.0, dtype=np.float16))
        with pytest.raises(ValueError, match="overflow float16"):
            s(torch.full((30,), 60000.0, dtype=torch.float16))
        small = np.full(30, 100.0, dtype=np.float16)
        out = s(small)
    assert out.dtype == np.float16 and np.all(np.isfinite(out))
    # the return is preserved (gamma = 1): the smoothed rewards sum to the raw ones
    assert float(out.astype(np.float64).sum()) == pytest.approx(3000.0, rel=1e-3)
    with pytest.raises(ValueError, match="overflow float64"):
        s(np.full(30, 1e308))


def test_float16_overflow_in_the_transform_writes_nothing_and_keeps_its_state():
    t = RewardSmoothing(RewardSmoother("gaussian", sigma=3.0))
    rb = ReplayBuffer(storage=LazyTensorStorage(100), transform=t)
    r = np.full((1, 60), 10.0)
    r[0, 30:] = 60000.0
    done = np.zeros((1, 60), bool)
    done[0, 59] = True  # the episode's end gets about 1.76 x 60000: beyond float16
    rb.extend(chunk(r, done, slice(0, 30), dtype=torch.float16)[0])
    stored, pending = len(rb), t.pending_steps
    with pytest.raises(ValueError, match="overflow torch.float16"):
        rb.extend(chunk(r, done, slice(30, 60), dtype=torch.float16)[0])
    assert (len(rb), t.pending_steps) == (stored, pending)
    t.flush(rb)  # the first 30 steps, as one episode of constant reward 10: return preserved
    assert len(rb) == 30
    assert float(rb[:]["next", "reward"].double().sum()) == pytest.approx(300.0, rel=1e-3)

    # the same at flush: the open end gets the bump only when flush truncates it
    t = RewardSmoothing(RewardSmoother("gaussian", sigma=3.0))
    rb = ReplayBuffer(storage=LazyTensorStorage(100), transform=t)
    r[0, :20], r[0, 20:] = 10.0, 60000.0
    rb.extend(chunk(r, np.zeros((1, 60), bool), slice(0, 40), dtype=torch.float16)[0])
    stored, pending = len(rb), t.pending_steps
    with pytest.raises(ValueError, match="overflow torch.float16"):
        t.flush(rb)
    assert (len(rb), t.pending_steps) == (stored, pending) and pending > 0


@pytest.mark.parametrize("kwargs, match", [
    (dict(kernel="gaussian", sigma=1e6), r"MAX_RADIUS = 1000.*sigma must be < 250.125"),
    (dict(kernel="gaussian", sigma=1e308), "MAX_RADIUS"),
    (dict(kernel="custom", offsets=[0, 1e9], weights=[0.5, 0.5]), r"offsets must lie in \[-1000, 1000\]"),
    (dict(kernel="custom", offsets=[-(2**62), 0], weights=[0.5, 0.5]), "MAX_RADIUS"),
    (dict(kernel="uniform", delta=10**9 + 1), "delta must be <= 2001"),
    (dict(kernel="uniform_past", delta=1001), "delta must be <= 1000"),
    (dict(kernel="uniform_future", delta=10**12), "delta must be <= 1000"),
])
def test_kernels_wider_than_the_documented_bound_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RewardSmoother(**kwargs)


def test_the_widest_allowed_gaussian_still_equals_scipy():
    s = RewardSmoother("gaussian", sigma=250.0, boundary="nearest")
    assert s.future_radius == 1000
    r = np.random.default_rng(10).normal(size=(2, 2500))
    done = np.zeros_like(r, dtype=bool)
    done[0, 1199] = True
    got = s(r, done=done)
    np.testing.assert_allclose(got[0, :1200], gaussian_filter1d(r[0, :1200], 250.0, mode="nearest"), atol=1e-10)
    np.testing.assert_allclose(got[1], gaussian_filter1d(r[1], 250.0, mode="nearest"), atol=1e-10)


def test_gamma_too_small_is_a_clear_error_and_the_bound_itself_is_finite():
    with pytest.raises(ValueError, match=r"gamma=1e-300 is too small.*gamma >= 1e-25"):
        RewardSmoother("gaussian", sigma=3.0, gamma=1e-300)  # past radius 12: gamma^-12 overflows
    out = RewardSmoother("gaussian", sigma=3.0, gamma=1.01e-25)(np.ones(40))
    assert np.all(np.isfinite(out))
    # no past taps: gamma only shrinks weights. Hand-computed, uniform_future delta=2 (f = 1/3 on 0, 1, 2):
    # each r_s keeps 1/3 and gives gamma/3, gamma^2/3 to s-1, s-2; step 0 also gets the clipped 2/3 of r_0.
    np.testing.assert_allclose(RewardSmoother("uniform_future", delta=2, gamma=1e-300)(np.ones(5)),
                               [1.0, 1 / 3, 1 / 3, 1 / 3, 1 / 3], rtol=1e-12)


def test_ema_near_one_with_many_short_segments_equals_the_recurrence():
    """alpha close to 1 used to allocate [segments, longest segment] floats; the result must stay exact."""
    alpha = 0.999
    rng = np.random.default_rng(11)
    r = rng.normal(size=3000)
    done = np.zeros(3000, bool)
    done[:500] = done[2499:] = True  # 500 one-step episodes, one of 2000 steps, 500 one-step episodes
    got = RewardSmoother("ema", alpha=alpha)(r, done=done)
    short = np.r_[0:500, 2500:3000]
    np.testing.assert_allclose(got[short], r[short], atol=1e-12)  # a one-step episode keeps its reward
    # the docstring's recurrence (gamma = 1): y_t = alpha y_{t-1} + (1 - alpha) r_t, the tail on the last step
    y, ref = 0.0, np.empty(2000)
    for i, x in enumerate(r[500:2500]):
        y = alpha * y + (1 - alpha) * x
        ref[i] = y
    ref[-1] /= 1 - alpha
    np.testing.assert_allclose(got[500:2500], ref, rtol=1e-9, atol=1e-9)


# ---------------------------------------------------------------- 10: segments, trajectory ids, done flags
def tent():
    """f_{-1} = f_1 = 1/4, f_0 = 1/2; gamma 1, return-preserving: small enough to compute by hand."""
    return RewardSmoother("custom", offsets=[-1, 0, 1], weights=[0.25, 0.5, 0.25])


def one_episode(n: int):
    first, last = np.zeros(n, bool), np.zeros(n, bool)
    first[0], last[-1] = True, True
    return first, last, np.zeros(n, bool)


def test_smooth_segments_matches_hand_computed_values():
    # r_0 = 4 at the start: f_0 stays, f_{-1} moves to step 1, f_1 (target step -1) is clipped onto step 0.
    np.testing.assert_allclose(tent().smooth_segments(np.array([4.0, 0, 0, 0]), *one_episode(4)), [3, 1, 0, 0])
    np.testing.assert_allclose(tent().smooth_segments(np.array([0, 0, 4.0, 0]), *one_episode(4)), [0, 1, 2, 1])


@pytest.mark.parametrize("which", ["first", "last", "brk"])
@pytest.mark.parametrize("bad", [np.zeros(5, bool), np.zeros(11, bool), np.zeros((10, 1), bool), np.zeros(10, np.int64)],
                         ids=["short", "long", "column", "int"])
def test_smooth_segments_refuses_a_mask_of_the_wrong_length_or_dtype(which, bad):
    masks = dict(zip(("first", "last", "brk"), one_episode(10)))
    masks[which] = bad
    with pytest.raises(ValueError, match=rf"{which} must be a bool numpy array of shape \(10,\)"):
        tent().smooth_segments(np.full(10, 1.0), **masks)


def test_smooth_segments_refuses_an_episode_start_that_does_not_follow_a_cut():
    first, last, brk = one_episode(6)
    first[3] = True  # steps 2 and 3 are in one segment: no boundary could be applied there
    with pytest.raises(ValueError, match=r"first\[3\] is True but step 2 is not a cut"):
        tent().smooth_segments(np.array([0, 0, 4.0, 0, 0, 0]), first, last, brk)
    last[2] = True  # with the episode end before it, it is two episodes: [0, 0, 4] and [0, 0, 0]
    np.testing.assert_allclose(tent().smooth_segments(np.array([0, 0, 4.0, 0, 0, 0]), first, last, brk),
                               [0, 1, 3, 0, 0, 0])


@pytest.mark.parametrize("r", [np.array([0.0, np.nan, 1.0]), np.array([0.0, np.inf, 1.0]), np.zeros((3, 1)), np.arange(3)],
                         ids=["nan", "inf", "2-D", "int"])
def test_smooth_segments_refuses_rewards_it_cannot_smooth(r):
    with pytest.raises(ValueError, match=r"^r must be"):
        tent().smooth_segments(r, *one_episode(3))


def traj_chunk(ids, done=None) -> TensorDict:
    """Two trajectories interleaved: rewards 4 at step 0 of each, episodes of two steps."""
    n = len(ids)
    done = torch.tensor([False, False, True, True][:n])[:, None] if done is None else done
    return TensorDict({"next": {"reward": torch.tensor([4.0, 4.0, 0.0, 0.0])[:, None], "done": done},
                       "collector": {"traj_ids": ids}}, batch_size=[n])


def test_integer_trajectory_ids_keep_interleaved_episodes_apart():
    rb = ReplayBuffer(storage=LazyTensorStorage(10), transform=RewardSmoothing(tent()))
    rb.extend(traj_chunk(torch.tensor([0, 1, 0, 1])))
    got = rb[:]
    # each trajectory is [4, 0]: step 0 keeps f_0 + f_1 (clipped) = 3, step 1 gets f_{-1} = 1
    assert got["collector", "traj_ids"].tolist() == [0, 0, 1, 1]
    np.testing.assert_allclose(got["next", "reward"].reshape(-1).numpy(), [3, 1, 3, 1])


@pytest.mark.parametrize("ids", [torch.tensor([0.0, 0.5, 0.0, 0.5]), torch.tensor([0.0, float("nan"), 0.0, float("nan")]),
                                 torch.tensor([False, True, False, True])], ids=["float", "nan", "bool"])
def test_non_integer_trajectory_ids_are_refused(ids):
    t = RewardSmoothing(tent())
    rb = ReplayBuffer(storage=LazyTensorStorage(10), transform=t)
    with pytest.raises(ValueError, match=r"traj_ids.*must be integer trajectory ids.*got dtype"):
        rb.extend(traj_chunk(ids))
    assert len(rb) == 0 and t.pending_steps == 0


NOT_BOOL = [np.int64, np.float32, np.uint8]


@pytest.mark.parametrize("dtype", NOT_BOOL, ids=lambda d: d.__name__)
def test_smoother_and_transform_refuse_the_same_non_bool_done(dtype):
    flags = np.array([0, 1, 0, 0], dtype=dtype)[:, None]
    with pytest.raises(ValueError, match=r"done must be a boolean mask"):
        tent()(np.array([4.0, 0, 4, 0])[:, None], done=flags)
    rb = ReplayBuffer(storage=LazyTensorStorage(10), transform=RewardSmoothing(tent()))
    td = TensorDict({"next": {"reward": torch.tensor([4.0, 0, 4, 0])[:, None], "done": torch.from_numpy(flags)}}, batch_size=[4])
    with pytest.raises(ValueError, match=r"\('next', 'done'\) must be a bool tensor.*done.bool\(\)"):
        rb.extend(td)
    assert len(rb) == 0


@pytest.mark.parametrize("key", ["terminated", "truncated"])
def test_transform_refuses_non_bool_terminated_or_truncated(key):
    rb = ReplayBuffer(storage=LazyTensorStorage(10), transform=RewardSmoothing(tent()))
    td = TensorDict({"next": {"reward": torch.tensor([4.0, 0, 4, 0])[:, None],
                              key: torch.tensor([0.0, 0.5, 0.0, 0.0])[:, None]}}, batch_size=[4])
    with pytest.raises(ValueError, match=rf"\('next', '{key}'\) must be a bool tensor"):
        rb.extend(td)


def test_bool_done_in_both_gives_the_hand_computed_episodes():
    done = np.array([False, True, False, False])
    # episodes [4, 0] and [4, 0]: 3, 1 each (the end of the data ends the second one)
    np.testing.assert_allclose(tent()(np.array([4.0, 0, 4, 0]), done=done), [3, 1, 3, 1])
    t = RewardSmoothing(tent())
    rb = ReplayBuffer(storage=LazyTensorStorage(10), transform=t)
    rb.extend(TensorDict({"next": {"reward": torch.tensor([4.0, 0, 4, 0])[:, None],
                                   "done": torch.from_numpy(done)[:, None]}}, batch_size=[4]))
    t.flush(rb)
    np.testing.assert_allclose(rb[:]["next", "reward"].reshape(-1).numpy(), [3, 1, 3, 1])


def test_rb_add_is_refused_before_it_can_store_several_steps_as_one_item():
    """torchrl's add() unsqueezes the step to [1] and stores what the transform returns as ONE item:
    at an episode end (three steps released here) the storage got a broken entry and the steps were lost."""
    t = RewardSmoothing(RewardSmoother("uniform_future", delta=2))
    rb = ReplayBuffer(storage=LazyTensorStorage(20), transform=t)
    step = TensorDict({"next": {"reward": torch.tensor([1.0]), "done": torch.tensor([False])}}, [])
    with pytest.raises(ValueError, match=r"rb\.add.*rb\.extend\(step\.unsqueeze\(0\)\)"):
        rb.add(step)
    assert len(rb) == 0 and t.pending_steps == 0
    # the same kind of steps through extend: [0, 3, 0, 0] with Uniform[0, 2] (each reward spread over itself
    # and the two steps before it; return-preserving: the third that would fall before step 0 is clipped onto it)
    for i, x in enumerate([0.0, 3.0, 0.0, 0.0]):
        rb.extend(TensorDict({"next": {"reward": torch.tensor([[x]]), "done": torch.tensor([[i == 3]])}}, [1]))
    np.testing.assert_allclose(rb[:]["next", "reward"].reshape(-1).numpy(), [2, 1, 0, 0], atol=1e-6)


def test_flush_into_something_that_is_not_a_buffer_is_refused_and_keeps_the_steps():
    t = RewardSmoothing(RewardSmoother("gaussian", sigma=1.0))
    rb = ReplayBuffer(storage=LazyTensorStorage(20), transform=t)
    rb.extend(TensorDict({"next": {"reward": torch.ones(6, 1), "done": torch.zeros(6, 1, dtype=torch.bool)}}, [6]))
    pending = t.pending_steps
    with pytest.raises(ValueError, match=r"flush\(rb\): rb must be the replay buffer.*got str"):
        t.flush("rb")
    assert pending > 0 and t.pending_steps == pending
    t.flush(rb)
    assert len(rb) == 6
