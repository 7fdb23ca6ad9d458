"""DreamerV3's own options on the common loop: the paper preset end to end, a memmap replay."""

import dataclasses

import pytest
import torch
from omegaconf import OmegaConf

from dreamsmooth import RewardSmoother
from dreamsmooth.backends import dreamer
from dreamsmooth.backends.common import metrics
from dreamsmooth.backends.common.replay import STEP_KEY, make_replay, stored_steps
from dreamsmooth.backends.common.replay_log import load_run
from dreamsmooth.backends.dreamer.agent import model_config
from dreamsmooth.envs import make

torch.set_num_threads(1)


def _cfg(steps, smooth, options, **algo):
    return OmegaConf.create(dict(
        algo={"name": "dreamer", "preset": "tiny", "batch_size": 4, "batch_length": 16, "prefill": 100,
              "collect_chunk": 25, "train_ratio": 3.2, **algo},
        env={"name": "spike", "options": options}, smooth=smooth, seed=0, steps=steps, eval_every=0,
        eval_episodes=1, checkpoint_every=100, device="cpu", logger="csv", threads=1))


def test_paper_preset_runs(tmp_path):
    """The paper preset (S size, 32 x 32 latents, 255-bin heads) through the whole loop, with a
    batch small enough for a test."""
    cfg = _cfg(90, {"kernel": "gaussian", "sigma": 3.0}, {"actions": "discrete", "length": 30}, preset="paper",
               size="S", batch_size=2, batch_length=8, prefill=40, collect_chunk=10, train_ratio=1.6)
    out = dreamer.train(cfg, tmp_path)
    assert out[metrics.AGENT_STEPS] == 90 and out[metrics.UPDATES] >= 3
    state = torch.load(tmp_path / "checkpoint" / "state.pt", weights_only=False)
    deter = [v for k, v in state["agent"]["model"].items() if k.endswith("initial_deter")]
    assert deter and deter[0].shape == (512,)
    dcfg = model_config(cfg)
    assert (dcfg.deter, dcfg.classes, dcfg.horizon) == (512, 32, 333.0)


def test_memmap_replay_runs_and_resumes_from_its_checkpoint(tmp_path):
    """replay_storage=memmap: the buffer lives in run_dir/replay_memmap (torchrl LazyMemmapStorage);
    a run extended from 120 to 240 steps restores it from the checkpoint, no step lost or doubled."""
    smooth = {"kernel": "gaussian", "sigma": 2.0}
    cfg = _cfg(120, smooth, {"actions": "discrete", "length": 40}, replay_storage="memmap")
    dreamer.train(cfg, tmp_path)
    assert any((tmp_path / "replay_memmap").rglob("*.memmap"))
    cfg.steps = 240
    assert dreamer.train(cfg, tmp_path)[metrics.AGENT_STEPS] == 240
    spec = dreamer.Dreamer({"observation": (4,)}, make("spike").action_spec, model_config(cfg), "cpu").spec
    capacity = torch.load(tmp_path / "checkpoint" / "state.pt", weights_only=False)["capacity"]
    rb, transform = make_replay(spec, capacity, RewardSmoother(**smooth), scratch_dir=tmp_path / "check")
    state, _ = load_run(tmp_path, rb)
    transform.load_state_dict(state["transform"])
    assert len(stored_steps(rb[: len(rb)])) + transform.pending_steps == 240
    assert torch.equal(rb[: len(rb)][STEP_KEY].sort().values, torch.arange(len(rb)))
    with pytest.raises(ValueError, match="replay storage must be one of"):
        make_replay(dataclasses.replace(spec, storage="disk"), 10, RewardSmoother("none"))
