"""dreamsmooth.backends.common against hand-computed values."""

import csv
import math
import random

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from dreamsmooth.backends.common import checkpoint, diagnostics, progress
from dreamsmooth.backends.common.run_logger import RunLogger


def _read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


# ---------------------------------------------------------------- RunLogger

def test_run_logger_csv_columns_union_and_tensorboard(tmp_path):
    log = RunLogger(tmp_path, backends="csv,tensorboard")
    log.log(10, {"a": 1.0})
    log.log(20, {"a": 2.0, "b": torch.tensor(3.5)})
    log.log(30, {"b": 4.0})
    log.close()
    header, rows = _read_csv(tmp_path / "metrics.csv")
    assert header == ["step", "a", "b"]
    assert rows == [["10", "1.0", ""], ["20", "2.0", "3.5"], ["30", "", "4.0"]]

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    ea = EventAccumulator(str(tmp_path / "tensorboard"))
    ea.Reload()
    assert [(e.step, e.value) for e in ea.Scalars("a")] == [(10, 1.0), (20, 2.0)]
    assert [(e.step, e.value) for e in ea.Scalars("b")] == [(20, 3.5), (30, 4.0)]


def test_run_logger_resume_drops_rows_after_checkpoint(tmp_path):
    log = RunLogger(tmp_path, backends="csv")
    for step in (100, 200, 300):
        log.log(step, {"x": step / 100})
    log.close()
    log = RunLogger(tmp_path, backends="csv", resume=True, resume_step=200)
    assert [r["step"] for r in log.rows] == [100.0, 200.0]
    log.log(300, {"x": 30.0, "y": 1.0})
    log.close()
    header, rows = _read_csv(tmp_path / "metrics.csv")
    assert header == ["step", "x", "y"]
    assert rows == [["100", "1.0", ""], ["200", "2.0", ""], ["300", "30.0", "1.0"]]
    # without resume the file starts over
    RunLogger(tmp_path, backends="csv").close()
    assert _read_csv(tmp_path / "metrics.csv")[1] == []


def test_run_logger_rejects_unknown_backend_and_reports_progress(tmp_path):
    with pytest.raises(ValueError, match="allowed values"):
        RunLogger(tmp_path, backends=("csv", "mlflowish"))
    seen = []
    previous = progress.set_reporter(lambda step, m: seen.append((step, dict(m))))
    try:
        log = RunLogger(tmp_path, backends="csv")
        log.log(7, {"eval/return": 2.0})
        progress.report(9)
    finally:
        progress.set_reporter(previous)
    assert seen == [(7, {"eval/return": 2.0}), (9, {})]


# ---------------------------------------------------------------- diagnostics

def test_reward_prediction_rates_hand_computed():
    target = [0.0, 1.0, 0.0, 0.0, 2.0, 0.0, -1.0]
    predicted = [0.1, 0.6, 0.0, 0.3, 0.9, 0.0, -0.2]
    source = [0, 1, 0, 0, 2, 0, 1]
    r = diagnostics.reward_prediction_rates(target, predicted, source)
    # source 1: t=1 (0.6 > 0.5 hit), t=6 (penalty -1, predicted -0.2: 0.2 < 0.5 miss)
    assert r["rate/1"] == 0.5 and r["events/1"] == 2
    # source 2: t=4 (0.9 < 1.0 miss)
    assert r["rate/2"] == 0.0 and r["events/2"] == 1
    assert r["rate/all"] == pytest.approx(1 / 3)
    # default fp threshold: 0.5 * median(|1|, |2|, |-1|) = 0.5; errors at source 0 are .1 0 .3 0
    assert r["fp_threshold"] == 0.5 and r["false_positive_rate"] == 0.0 and r["negatives"] == 4
    r = diagnostics.reward_prediction_rates(torch.tensor(target), torch.tensor(predicted),
                                            torch.tensor(source), fp_threshold=0.2)
    assert r["false_positive_rate"] == 0.25


def test_reward_prediction_rates_without_labels_uses_raw_threshold():
    raw = np.array([0, 0, 1, 0, 0, 0, 0, 0])
    smoothed = np.array([0, 0.25, 0.5, 0.25, 0, 0, 0, 0])  # trained-on target
    predicted = np.array([0, 0.2, 0.3, 0.2, 0, 0.4, 0, 0])
    r = diagnostics.reward_prediction_rates(smoothed, predicted, None, sparse_threshold=0.5, raw=raw)
    assert r["events/1"] == 1 and r["rate/1"] == 1.0  # 0.3 > 0.5 * 0.5
    # fp threshold 0.25; |pred - target| at non-events: 0 .05 .05 0 .4 0 0 -> one of 7
    assert r["false_positive_rate"] == pytest.approx(1 / 7)
    with pytest.raises(ValueError, match="sparse_threshold"):
        diagnostics.reward_prediction_rates(smoothed, predicted)
    nothing = diagnostics.reward_prediction_rates(np.zeros(4), np.zeros(4), np.zeros(4))
    assert math.isnan(nothing["rate/all"]) and math.isnan(nothing["false_positive_rate"])


def test_save_reward_curves_roundtrip(tmp_path):
    path = diagnostics.save_reward_curves(tmp_path, 1500, 2, raw=[0, 1, 0], smoothed=torch.tensor([0.3, 0.4, 0.3]),
                                          predicted=np.array([[0.1], [0.5], [0.2]]), source=[0, 3, 0])
    assert path == tmp_path / "curves" / "step000001500_ep2.npz"
    c = diagnostics.load_reward_curves(path)
    assert set(c) == {"raw", "smoothed", "predicted", "source"}
    np.testing.assert_allclose(c["predicted"], [0.1, 0.5, 0.2], rtol=1e-6)
    assert c["source"].dtype == np.int64 and c["source"].tolist() == [0, 3, 0]
    with pytest.raises(ValueError, match="predicted"):
        diagnostics.save_reward_curves(tmp_path, 0, 0, [0, 1], [0, 1], [0], None)


# ---------------------------------------------------------------- checkpoint

def _buffer(values):
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    rb = ReplayBuffer(storage=LazyTensorStorage(16))
    if values is not None:
        rb.extend(TensorDict({"x": torch.tensor(values, dtype=torch.float32)}, batch_size=[len(values)]))
    return rb


def test_checkpoint_roundtrip_with_buffer(tmp_path):
    assert checkpoint.load(tmp_path) is None and not checkpoint.exists(tmp_path)
    checkpoint.save(tmp_path, {"step": 5, "w": torch.arange(3)}, buffers={"replay": _buffer([1.0, 2.0, 3.0])})
    rb = _buffer(None)
    state = checkpoint.load(tmp_path, buffers={"replay": rb})
    assert state["step"] == 5 and state["w"].tolist() == [0, 1, 2]
    assert checkpoint.saved_step(tmp_path) == 5
    assert len(rb) == 3 and sorted(rb.storage[:3]["x"].tolist()) == [1.0, 2.0, 3.0]


def test_checkpoint_crash_mid_write_keeps_previous(tmp_path, monkeypatch):
    checkpoint.save(tmp_path, {"step": 1})

    def crashing_save(obj, f):
        f.write(b"partial")
        raise KeyboardInterrupt("killed mid-write")

    monkeypatch.setattr(torch, "save", crashing_save)
    with pytest.raises(KeyboardInterrupt):
        checkpoint.save(tmp_path, {"step": 2})
    monkeypatch.undo()
    assert checkpoint.load(tmp_path)["step"] == 1
    checkpoint.save(tmp_path, {"step": 3})  # leftover tmp dir is cleaned up
    assert checkpoint.load(tmp_path)["step"] == 3
    assert not (tmp_path / "checkpoint.tmp").exists()
    # a crash between the two renames of the swap: only checkpoint.old is there
    (tmp_path / "checkpoint").rename(tmp_path / "checkpoint.old")
    assert checkpoint.exists(tmp_path) and checkpoint.load(tmp_path)["step"] == 3
    assert checkpoint.saved_step(tmp_path) == 3
    assert checkpoint.saved_step(tmp_path / "nothing") is None


def test_rng_state_restores_all_generators():
    state = checkpoint.rng_state()
    first = (random.random(), np.random.rand(), torch.rand(1).item())
    checkpoint.restore_rng(state)
    assert (random.random(), np.random.rand(), torch.rand(1).item()) == first


def test_checkpoint_buffer_with_reward_smoothing_transform(tmp_path):
    # ReplayBuffer.loads restores the transform's state (RewardSmoothing's pending steps)
    # with torch.load's weights_only default: that state must be plain tensors.
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    from dreamsmooth import RewardSmoother, RewardSmoothing

    def make():
        return ReplayBuffer(storage=LazyTensorStorage(64), transform=RewardSmoothing(RewardSmoother("gaussian", sigma=1.0)))

    rb = make()
    r = torch.zeros(10, 1)
    r[4] = 1.0
    done = torch.zeros(10, 1, dtype=torch.bool)
    rb.extend(TensorDict({"obs": torch.arange(10.0)[:, None],
                          "next": {"reward": r, "done": done, "terminated": done, "truncated": done}}, batch_size=[10]))
    checkpoint.save(tmp_path, {"step": 10}, buffers={"replay": rb})
    restored = make()
    assert checkpoint.load(tmp_path, buffers={"replay": restored})["step"] == 10
    assert len(restored) == len(rb)
    n = len(rb)
    torch.testing.assert_close(restored.storage[:n]["next", "reward"], rb.storage[:n]["next", "reward"])
    assert restored._transform[0].pending_steps == rb._transform[0].pending_steps > 0


# ---------------------------------------------------------------- the loop's observe hook: written entries -> transitions
def _entries(stream, steps, reset, obs):
    n = len(steps)
    return TensorDict({"stream_id": torch.full((n,), stream), "stream_step": torch.tensor(steps),
                       "reset_entry": torch.tensor(reset).reshape(n, 1), "action": torch.arange(n).float().reshape(n, 1),
                       "is_init": torch.zeros(n, 1, dtype=torch.bool),
                       "next": {"observation": torch.tensor(obs, dtype=torch.float32).reshape(n, 1)}}, [n])


def test_transition_tracker_rebuilds_root_observations_across_writes_and_streams():
    from dreamsmooth.backends.common.replay import TransitionTracker

    tracker = TransitionTracker(["observation"])
    # stream 0: reset (obs 10), steps to 11, 12; stream 1: reset (obs 20), step to 21; interleaved writes
    first = torch.cat([_entries(0, [0, 1], [True, False], [10, 11]), _entries(1, [0], [True], [20])])
    out = tracker(first)
    assert out.get("observation").reshape(-1).tolist() == [10.0]  # reset entries are no transitions
    assert out.get(("next", "observation")).reshape(-1).tolist() == [11.0]
    out = tracker(torch.cat([_entries(1, [1], [False], [21]), _entries(0, [2], [False], [12])]))
    # each root observation is its stream's previous next observation, written in an earlier call
    assert out.get("observation").reshape(-1).tolist() == [20.0, 11.0]
    assert out.get(("next", "observation")).reshape(-1).tolist() == [21.0, 12.0]
    assert out.get("stream_id").tolist() == [1, 0]  # write order kept
    assert tracker(None) is None and tracker(first[:0]) is None
    # a step whose predecessor was never seen (overwritten in a full replay) is dropped ...
    fresh = TransitionTracker(["observation"])
    assert fresh(_entries(0, [5], [False], [15])) is None
    assert fresh(_entries(0, [6], [False], [16])).get("observation").reshape(-1).tolist() == [15.0]
    # ... and one that does not follow its stream's last entry is refused
    with pytest.raises(RuntimeError, match="stream 0: entries written out of order"):
        tracker(_entries(0, [4], [False], [14]))


def test_clock_is_read_only_and_counts_frames():
    from dreamsmooth.backends.common.agent import Clock, LoopClock

    clock = LoopClock(action_repeat=4)
    clock.tick(3)
    clock.tick(2)
    assert (clock.agent_steps, clock.env_steps, clock.updates) == (5, 20, 0)
    clock.set(100, 7)
    assert (clock.agent_steps, clock.env_steps, clock.updates) == (100, 400, 7)
    view: Clock = clock
    for name in ("agent_steps", "env_steps", "updates"):
        with pytest.raises(AttributeError):
            setattr(view, name, 0)
    with pytest.raises(ValueError, match="action_repeat must be >= 1"):
        Clock(action_repeat=0)
