"""Files a run may be handed never run code when loaded: a checkpoint state, a replay segment, a
torchrl buffer dump, a demonstrations file and the reward-prediction study's cache, each crafted
to hold an object whose ``__reduce__`` calls ``os.system`` (with a checksum that matches, as a
manifest cannot tell who wrote a file), are refused with an error naming the file and the type,
and the command never runs (the marker file it would create does not exist). Every state the
project saves itself still loads (RNG states with NumPy's, PER sampler trees)."""

from __future__ import annotations

import importlib.util
import json
import os
import pathlib
import random
import re
import shlex

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

import benchmark_scripts
from dreamsmooth.backends import registry
from dreamsmooth.backends.common import checkpoint, demos, safe_load
from dreamsmooth.backends.common.checkpoint import CheckpointError, UnsafeCheckpointError
from dreamsmooth.backends.common.replay_log import ReplayLog, load_run

from test_backends import SMALL, make_cfg
from test_replay_log import _buffer, _chunk, _run

ROOT = pathlib.Path(__file__).resolve().parents[1]
torch.set_num_threads(1)


class Payload:
    """Unpickling it runs ``touch <marker>`` (what a crafted file would do with any command)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return os.system, (f"touch {shlex.quote(self.marker)}",)


def _refused(err, path) -> None:
    """The error names the file and the type the file held."""
    assert str(path) in str(err), str(err)
    assert "posix.system" in str(err) or "os.system" in str(err), str(err)
    assert "refused" in str(err)


def _relist(run_dir: pathlib.Path, gen_dir: pathlib.Path, changed: pathlib.Path) -> None:
    """Write ``changed``'s true size and sha256 into every listing that names it (its generation's
    manifest, and the replay log's ``log.json``), as whoever crafted the file would."""
    meta = checkpoint.digest(changed)
    manifest = json.loads((gen_dir / checkpoint.MANIFEST).read_text())
    rel_in = changed.relative_to(gen_dir).as_posix() if gen_dir in changed.parents else None
    if rel_in is not None:
        manifest["files"][rel_in] = meta
    else:
        manifest["external"][changed.relative_to(run_dir).as_posix()] = meta
        listing_file = gen_dir / "buffer_replay" / "log.json"
        listing = json.loads(listing_file.read_text())
        listing["files"][changed.name] = meta
        listing_file.write_text(json.dumps(listing))
        manifest["files"]["buffer_replay/log.json"] = checkpoint.digest(listing_file)
    (gen_dir / checkpoint.MANIFEST).write_text(json.dumps(manifest))


# ---------------------------------------------------------------------------- checkpoint state
def test_a_checkpoint_state_with_a_payload_is_refused_and_runs_nothing(tmp_path):
    marker = tmp_path / "ran"
    checkpoint.save(tmp_path, {"step": 1, "w": torch.ones(2)})  # an intact older generation
    checkpoint.save(tmp_path, {"step": 2, "w": torch.ones(2), "evil": Payload(marker)})  # sha256 in its manifest
    state_file = checkpoint.checkpoint_dir(tmp_path) / checkpoint.STATE
    with pytest.raises(UnsafeCheckpointError) as err:
        checkpoint.load(tmp_path)
    _refused(err.value, state_file)
    assert isinstance(err.value, CheckpointError)
    rb, _ = _buffer(64)
    with pytest.raises(UnsafeCheckpointError):  # the resume path (the loop's load_run)
        load_run(tmp_path, rb)
    assert not marker.exists()


def test_resuming_a_run_dir_with_a_payload_checkpoint_stops_before_anything_runs(tmp_path):
    marker = tmp_path / "ran"
    run_dir = tmp_path / "run"
    checkpoint.save(run_dir, {"step": 10, "agent": {}, "evil": Payload(marker)})
    with pytest.raises(UnsafeCheckpointError, match=re.escape(str(run_dir / "checkpoint" / "state.pt"))):
        registry.train_fn("tdmpc2")(make_cfg("tdmpc2", steps=50, eval_every=0), run_dir)
    assert not marker.exists()


# ---------------------------------------------------------------------------- replay segments
def test_a_replay_segment_with_a_payload_is_refused_and_runs_nothing(tmp_path):
    marker = tmp_path / "ran"
    _run(tmp_path, capacity=200, chunks=2)
    gen = checkpoint.checkpoint_dir(tmp_path)
    listing = json.loads((gen / "buffer_replay" / "log.json").read_text())
    first, end = listing["segments"][-1]
    seg = tmp_path / "replay_log" / f"seg_{first:015d}_{end:015d}.pt"
    torch.save({"steps": _chunk(first, end - first), "evil": Payload(marker)}, seg)
    _relist(tmp_path, gen, seg)
    rb, _ = _buffer(200)
    with pytest.raises(UnsafeCheckpointError) as err:
        checkpoint.load(tmp_path, buffers={"replay": ReplayLog(rb, tmp_path / "replay_log")})
    _refused(err.value, seg)
    assert not marker.exists()


def test_a_torchrl_buffer_dump_with_a_pickle_is_refused_and_runs_nothing(tmp_path):
    """A whole-buffer dump of torchrl (a checkpoint of a plain ReplayBuffer, or one written before
    the replay log): torchrl would unpickle its ``prefetch.pkl`` with plain pickle."""
    import pickle

    from torchrl.data import LazyTensorStorage, ReplayBuffer

    marker = tmp_path / "ran"
    rb = ReplayBuffer(storage=LazyTensorStorage(64))
    rb.extend(_chunk(0, 10))
    checkpoint.save(tmp_path, {"step": 10}, buffers={"replay": rb})
    gen = checkpoint.checkpoint_dir(tmp_path)
    evil = gen / "buffer_replay" / "prefetch.pkl"
    evil.write_bytes(pickle.dumps(Payload(marker)))
    _relist(tmp_path, gen, evil)
    for target in (ReplayBuffer(storage=LazyTensorStorage(64)), ReplayLog(_buffer(64)[0], tmp_path / "replay_log")):
        with pytest.raises(UnsafeCheckpointError, match=re.escape(str(evil))):
            checkpoint.load(tmp_path, buffers={"replay": target})
    assert not marker.exists()


# ---------------------------------------------------------------------------- demonstrations
def _episode(T=5):
    return {"observation": torch.randn(T + 1, 3), "action": torch.rand(T, 1) * 2 - 1, "reward": torch.zeros(T)}


def test_a_demonstrations_file_with_a_payload_is_refused_and_runs_nothing(tmp_path):
    marker = tmp_path / "ran"
    path = tmp_path / "evil.pt"
    torch.save([{**_episode(), "evil": Payload(marker)}], path)
    with pytest.raises(safe_load.UnsafeFileError) as err:
        demos.load(demos.DemoSource(str(path), 1), ["observation"])
    _refused(err.value, path)
    assert isinstance(err.value, ValueError)
    # through the loop: algo=mbpo algo.demos=evil.pt algo.num_demos=1
    cfg = make_cfg("mbpo", steps=50, eval_every=0, algo_overrides={"demos": str(path), "num_demos": 1})
    with pytest.raises(safe_load.UnsafeFileError, match=re.escape(str(path))):
        registry.train_fn("mbpo")(cfg, tmp_path / "run")
    assert not marker.exists()


def test_a_demonstrations_file_of_numpy_arrays_still_loads(tmp_path):
    """The file format allows numpy arrays (module docstring of demos.py)."""
    ep = {k: v.numpy() for k, v in _episode(4).items()}
    ep["reward"] = np.array([0.0, 1.0, 0.0, 2.0], dtype=np.float64)
    path = tmp_path / "demos.pt"
    torch.save([ep], path)
    (got,) = demos.load(demos.DemoSource(str(path), 1), ["observation"])
    assert np.array_equal(got["observation"].numpy(), ep["observation"])
    assert got["reward"].tolist() == [0.0, 1.0, 0.0, 2.0]


# ---------------------------------------------------------------------------- the study's cache
def test_a_reward_prediction_cache_with_a_payload_is_refused_and_runs_nothing(tmp_path):
    from test_reward_prediction import SMALL_MBPO, make_cfg as rp_cfg

    rp = benchmark_scripts.load("reward_prediction")
    cache = tmp_path / "cache"
    base = ["algo=mbpo", "env=spike", "+env.options.length=20", "episodes=3", "heldout=1", "updates=1", "plot=false",
            f"data_cache={cache}", *SMALL_MBPO]
    rp.study(rp_cfg(*base), tmp_path / "first")
    (cached,) = cache.iterdir()
    marker = tmp_path / "ran"
    torch.save([Payload(marker)], cached)
    with pytest.raises(safe_load.UnsafeFileError) as err:
        rp.study(rp_cfg(*base), tmp_path / "second")
    _refused(err.value, cached)
    assert not marker.exists()


def test_the_nll_diagnosis_script_reads_the_cache_safely(tmp_path, monkeypatch):
    script = ROOT / "benchmarks/investigations/mbpo_nll_diagnosis.py"
    spec = importlib.util.spec_from_file_location("mbpo_nll_diagnose", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    marker = tmp_path / "ran"
    (tmp_path / "runs/rp_cache").mkdir(parents=True)
    path = tmp_path / "runs/rp_cache/dmc-cartpole-balance_sparse_0123456789abcdef.pt"
    torch.save([Payload(marker)], path)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(safe_load.UnsafeFileError):
        module.split()
    assert not marker.exists()


# ---------------------------------------------------------------------------- what the project saves
def test_rng_and_prioritized_sampler_states_round_trip_through_a_checkpoint(tmp_path):
    """The states the loop saves that are not tensors (Python's and NumPy's RNG states, torchrl's
    PER trees) load under weights_only=True and restore what was saved."""
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.data.replay_buffers import PrioritizedSliceSampler

    def per_buffer():
        return ReplayBuffer(storage=LazyTensorStorage(100), batch_size=8,
                            sampler=PrioritizedSliceSampler(100, alpha=0.6, beta=0.4, slice_len=4, traj_key="stream_id"))

    rb = per_buffer()
    rb.extend(_chunk(0, 100))
    priorities = torch.linspace(0.1, 3.0, 100)
    rb.sampler.update_priority(torch.arange(100), priorities)
    random.seed(3), np.random.seed(3), torch.manual_seed(3)
    checkpoint.save(tmp_path, {"step": 1, "rng": checkpoint.rng_state(), "sampler": rb.sampler.state_dict()})
    expected = (random.random(), np.random.rand(), torch.rand(1).item())
    state = checkpoint.load(tmp_path)
    checkpoint.restore_rng(state["rng"])
    assert (random.random(), np.random.rand(), torch.rand(1).item()) == expected
    rb2 = per_buffer()
    rb2.extend(_chunk(0, 100))
    rb2.sampler.load_state_dict(state["sampler"])
    want = priorities ** 0.6  # torchrl stores priority ** alpha in its trees
    got = torch.tensor([rb2.sampler._sum_tree[i] for i in range(100)])
    assert torch.allclose(got, want, rtol=1e-5)


@pytest.mark.parametrize("algo", registry.names())
def test_every_backends_checkpoint_loads_without_unpickling_code(tmp_path, algo):
    """A tiny run of each backend (TD-MPC 2022 with its prioritized replay) saves a checkpoint
    whose state and replay segments load with weights_only=True, and resumes from it."""
    cfg = make_cfg(algo, steps=100, eval_every=0, checkpoint_every=50)
    registry.train_fn(algo)(cfg, tmp_path)
    state = safe_load.load(tmp_path / "checkpoint" / "state.pt")
    assert state["step"] == 100 and state["agent"]
    segments = sorted((tmp_path / "replay_log").glob("seg_*.pt"))
    assert segments and all(len(safe_load.load(s)) > 0 for s in segments)
    cfg.steps = 100 + int(SMALL.get(algo, {}).get("collect_chunk", SMALL.get(algo, {}).get("collect_steps", 10)))
    registry.train_fn(algo)(cfg, tmp_path)  # the resume loads every part of it
    assert checkpoint.saved_step(tmp_path) == cfg.steps
