"""The run's one config (:class:`dreamsmooth.backends.common.config.RunConfig`), the one place that
sets seeds, threads and the device (:mod:`dreamsmooth.backends.common.runtime`), each backend's
frozen settings dataclass, and the shared update-metric names (``train/reward_loss`` ...)."""

from __future__ import annotations

import dataclasses
import json
import pathlib
import random
import types

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from dreamsmooth.backends import registry
from dreamsmooth.backends.common import metrics, runtime
from dreamsmooth.backends.common.config import ReplayConfig, RunConfig

from test_backends import make_cfg

torch.set_num_threads(1)

ROOT = pathlib.Path(__file__).resolve().parents[1]
HARNESS_YAML = ROOT / "benchmarks" / "conf" / "config.yaml"


# ---------------------------------------------------------------------------- RunConfig

def test_harness_yaml_restates_exactly_the_run_config_defaults():
    """benchmarks/conf/config.yaml repeats RunConfig's defaults for Hydra: the same keys (besides
    the config groups and Hydra's own) and the same values."""
    yaml = OmegaConf.to_container(OmegaConf.load(HARNESS_YAML), resolve=False)
    groups = {"defaults", "hydra"}
    # the env group's keys that are not the env's own: env.workers, env.overlap, env.record_state (EnvConfig)
    default_env = RunConfig.from_config({"env": "spike"}).env
    assert yaml.pop("env") == {"workers": default_env.workers, "overlap": default_env.overlap,
                               "eval_worker": default_env.eval_worker, "record_state": default_env.record_state}
    assert set(yaml) - groups == set(RunConfig.SCALAR_KEYS) | {"replay"}
    fields = {f.name: f for f in dataclasses.fields(RunConfig)}
    for key in RunConfig.SCALAR_KEYS:
        default = fields[key].default
        assert yaml[key] == default and type(yaml[key]) in (type(default), int), (key, yaml[key], default)
    assert yaml["replay"] == dataclasses.asdict(ReplayConfig())


def test_the_three_config_forms_give_one_run_config():
    values = dict(env={"name": "spike", "options": {"length": 7}}, algo={"name": "tdmpc2", "lr": 0.1},
                  smooth={"kernel": "gaussian", "sigma": 2.0}, seed=3, steps=120, eval_every=40, threads=2,
                  logger=["csv"], video=False, replay={"oversample_sparse": 0.5})
    from_dict = RunConfig.from_config(values)
    from_omegaconf = RunConfig.from_config(OmegaConf.create(values))
    obj = types.SimpleNamespace(**{**values, "env": types.SimpleNamespace(**values["env"])})
    assert from_dict == from_omegaconf == RunConfig.from_config(obj)
    assert from_dict.env.options == {"length": 7} and from_dict.logger == ("csv",) and from_dict.video == "false"
    assert from_dict.replay == ReplayConfig(oversample_sparse=0.5)
    assert from_dict.algo == {"name": "tdmpc2", "lr": 0.1} and from_dict.steps == 120 and from_dict.seed == 3


def test_missing_and_null_keys_take_the_defaults():
    run = RunConfig.from_config({"env": {"name": "spike"}, "steps": None, "replay": {"sparse_threshold": None}})
    assert (run.steps, run.eval_every, run.eval_episodes, run.log_every, run.checkpoint_minutes) == (8000, 2000, 2, 1000, 5.0)
    assert (run.seed, run.threads, run.device, run.logger, run.video) == (0, 1, "auto", "tensorboard", "auto")
    assert run.smooth == {"kernel": "none"} and run.replay == ReplayConfig() and run.sparse_threshold is None


@pytest.mark.parametrize("change,message", [
    ({"steps": 0}, r"steps: must be an integer >= 1, got 0"),
    ({"seed": -1}, r"seed: must be an integer >= 0"),
    ({"eval_every": 2.5}, r"eval_every: must be an integer >= 0, got 2.5"),
    ({"log_every": 0}, r"log_every: must be an integer >= 1"),
    ({"threads": True}, r"threads: must be an integer >= 0, got True"),
    ({"checkpoint_minutes": 0}, r"checkpoint_minutes: must be a number > 0"),
    ({"video": "sometimes"}, r"video: expected one of auto, true, false, got 'sometimes'"),
    ({"resume": "never"}, r"resume: expected one of auto, restart"),
    ({"progress": "yes"}, r"progress: expected true or false"),
    ({"logger": "paper"}, r"logger: unknown backend\(s\) \['paper'\]; allowed values: \['csv', 'tensorboard', 'wandb'\]"),
    ({"device": "tpu"}, r"device: 'tpu' is not a device; allowed values: auto, cpu, cuda"),
    ({"replay": {"oversample": 0.5}}, r"replay: unknown keys \['oversample'\]; allowed: oversample_sparse, sparse_threshold, sparse_reward"),
    ({"replay": {"oversample_sparse": 1.0}}, r"replay.oversample_sparse must be a probability in \[0, 1\)"),
    ({"env": {"options": {}}}, r"env.name: expected an environment name"),
    ({"env": {"name": "spike", "option": {}}}, r"env: unknown keys \['option'\]; allowed: name, options"),
    ({"smooth": "gaussian"}, r"smooth: expected RewardSmoother keyword arguments"),
    ({"eval_evry": 10}, r"unknown top-level keys \['eval_evry'\]; allowed: algo, checkpoint_every, .*eval_every"),
])
def test_bad_values_are_refused_naming_the_key(change, message):
    with pytest.raises(ValueError, match=message):
        RunConfig.from_config({"env": {"name": "spike"}, **change})


def test_the_loop_refuses_a_bad_value_before_building_anything(tmp_path):
    with pytest.raises(ValueError, match="eval_episodes: must be an integer >= 1"):
        registry.train_fn("tdmpc2")(make_cfg("tdmpc2", eval_episodes=0), tmp_path)
    assert not (tmp_path / "metrics.csv").exists()


def test_setup_sets_the_threads_and_seeds_every_generator():
    before = torch.get_num_threads()
    try:
        device = runtime.setup(RunConfig.from_config({"env": {"name": "spike"}, "seed": 12, "threads": 1,
                                                      "device": "cpu"}))
        assert device == torch.device("cpu") and torch.get_num_threads() == 1
        expected_torch = torch.rand(3, generator=torch.Generator().manual_seed(12))
        assert random.random() == random.Random(12).random()
        assert np.random.rand() == np.random.RandomState(12).rand()
        torch.testing.assert_close(torch.rand(3), expected_torch)
    finally:
        torch.set_num_threads(before)


def test_threads_zero_leaves_torch_default():
    torch.set_num_threads(1)
    runtime.setup(RunConfig.from_config({"env": {"name": "spike"}, "threads": 0, "device": "cpu"}))
    assert torch.get_num_threads() == 1


# ---------------------------------------------------------------------------- backend settings

def _plain(p) -> dict:
    if dataclasses.is_dataclass(p):
        p = dataclasses.asdict(p)
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dict(p).items()}


def current_preset_settings() -> dict[str, dict]:
    """Every backend's resolved settings over presets, observation kinds, episode lengths, env
    families and model sizes (the scenarios of tests/data/preset_settings.json)."""
    from dreamsmooth.backends.dreamer import presets as dreamer
    from dreamsmooth.backends.mbpo import presets as mbpo
    from dreamsmooth.backends.tdmpc import presets as tdmpc
    from dreamsmooth.backends.tdmpc2 import presets as tdmpc2

    out = {}
    for preset in ("tiny", "paper"):
        for pixels in (False, True):
            for length in (None, 8, 300, 1000):
                out[f"tdmpc/{preset}/{pixels}/{length}"] = _plain(tdmpc.resolve({"preset": preset}, pixels, length))
                out[f"tdmpc2/{preset}/{pixels}/{length}"] = _plain(tdmpc2.resolve({"preset": preset}, pixels, length))
        for env in ("", "hand", "robodesk-proprio", "dmc-walker-walk", "spike"):
            out[f"mbpo/{preset}/{env}"] = _plain(mbpo.resolve({"preset": preset}, env))
        for env in (None, "hand", "crafter", "dmc-cartpole", "atari-pong", "metaworld-x"):
            out[f"dreamer/{preset}/{env}"] = _plain(dreamer.make_config(preset, env_name=env))
    for size in ("S", "M", "L", "XL"):
        out[f"dreamer/paper-size/{size}"] = _plain(dreamer.make_config("paper", size=size))
        out[f"dreamer/tiny-size/{size}"] = _plain(dreamer.make_config("tiny", size=size))
    out["raw/tdmpc"] = {k: _plain(v) for k, v in tdmpc.PRESETS.items()}
    out["raw/tdmpc2"] = {k: _plain(v) for k, v in tdmpc2.PRESETS.items()}
    out["raw/mbpo"] = {k: _plain(v) for k, v in mbpo.PRESETS.items()}
    return json.loads(json.dumps(out, sort_keys=True, default=str))


def _same(a, b, path=""):
    """Equal values of equal types (1 is not 1.0), recursively; the first difference's path."""
    if type(a) is not type(b):
        return f"{path}: {a!r} ({type(a).__name__}) != {b!r} ({type(b).__name__})"
    if isinstance(a, dict):
        if set(a) != set(b):
            return f"{path}: keys {sorted(set(a) ^ set(b))}"
        return next((d for k in a if (d := _same(a[k], b[k], f"{path}/{k}"))), None)
    if isinstance(a, list):
        if len(a) != len(b):
            return f"{path}: lengths {len(a)} != {len(b)}"
        return next((d for i, (x, y) in enumerate(zip(a, b)) if (d := _same(x, y, f"{path}[{i}]"))), None)
    return None if a == b else f"{path}: {a!r} != {b!r}"


def test_every_preset_resolves_to_its_recorded_settings():
    """tests/data/preset_settings.json holds every preset's settings as resolved when the backends
    still used plain dicts; the typed settings must give the same values, of the same types."""
    recorded = json.loads((pathlib.Path(__file__).parent / "data" / "preset_settings.json").read_text())
    assert _same(current_preset_settings(), recorded) is None


@pytest.mark.parametrize("algo", ["tdmpc", "tdmpc2", "mbpo"])
def test_backend_settings_are_a_frozen_dataclass_of_the_preset_keys(algo):
    presets = registry.module(algo).presets
    args = ({"preset": "paper"}, False, 500) if algo != "mbpo" else ({"preset": "paper"}, "dmc-cheetah-run")
    p = presets.resolve(*args)
    assert dataclasses.is_dataclass(p)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.batch_size = 1
    for table in presets.PRESETS.values():  # one field per preset key, plus the preset's name
        assert set(p.names()) == set(table) | {"preset"}
    assert p.replace(batch_size=7).batch_size == 7 and p.batch_size != 7
    with pytest.raises(KeyError, match=rf"unknown {algo} key algo.nope; the {algo} settings are \[.*'batch_size'"):
        presets.resolve({"preset": "tiny", "nope": 1}, *args[1:])


def test_dreamer_settings_are_frozen_and_unknown_keys_name_the_allowed_ones():
    from dreamsmooth.backends.dreamer.presets import make_config

    cfg = make_config("tiny")
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.deter = 1
    with pytest.raises(ValueError, match=r"unknown DreamerV3 settings \['algo.threads'\]; the DreamerV3 settings "
                                         r"are \[.*'batch_size'"):
        make_config("tiny", threads=2)  # threads are the run's (RunConfig.threads), not the agent's


# ---------------------------------------------------------------------------- shared metric names
# (that every backend's tiny run logs them, finite: tests/test_backends.py::test_train_loop)

def test_tdmpc2_reward_and_critic_losses_are_the_unweighted_terms():
    """The learner's reward_loss / critic_loss are the reward and value losses computed by hand
    (tests/test_tdmpc2_loss.py's reference), not multiplied by reward_coef / value_coef."""
    from test_tdmpc2_loss import by_hand, hand_batch, make_learner, nets_for_test

    nets = nets_for_test()
    batch = hand_batch()
    _, rew_l, val_l = by_hand(nets, batch, 0.5, 0.9)  # before the update moves the weights
    learner = make_learner(nets, rho=0.5, reward_coef=0.3, value_coef=0.2)
    out = learner.update(batch.clone())
    assert out[metrics.REWARD_LOSS] == pytest.approx(float(rew_l.detach()), rel=1e-4)
    assert out[metrics.CRITIC_LOSS] == pytest.approx(float(val_l.detach()), rel=1e-4)
    assert "loss_reward" not in out and "loss_value" not in out and metrics.MODEL_LOSS in out


def test_mbpo_reward_loss_is_the_reward_outputs_nll_term():
    """With a zero learning rate the fit leaves the ensemble as it is, so its reward_loss is the
    Gaussian NLL term of output 0 at the initial weights: mean over members and samples of
    ``(mu - y)^2 / var + log var`` in standardised units, computed here from ``predict``."""
    from dreamsmooth.backends.mbpo.ensemble import GaussianEnsemble

    torch.manual_seed(0)
    x, y = torch.randn(64, 3), torch.randn(64, 2) * torch.tensor([3.0, 0.5]) + torch.tensor([1.0, -2.0])
    model = GaussianEnsemble(3, 2, ensemble_size=3, num_elites=2, hidden=8, layers=2, weight_decay=0.0, lr=0.0)
    out = model.fit(x, y, batch_size=64, holdout_ratio=0.0, max_epochs=1)
    mean, var = model.predict(x)  # [E, N, 2], original units
    y_mean, y_std = y.mean(0), y.std(0, unbiased=False)
    mu_n, y_n, var_n = (mean - y_mean) / y_std, (y - y_mean) / y_std, var / y_std ** 2
    nll = (mu_n - y_n) ** 2 / var_n + var_n.log()
    assert out[metrics.REWARD_LOSS] == pytest.approx(float(nll[..., 0].mean()), rel=1e-4)
    # the whole loss per member: its NLL (mean over samples and outputs) + 0.01 (sum max - sum min
    # log-variance bound) / members, the bounds at their initial 0.5 and -10 for both outputs
    assert out[metrics.MODEL_LOSS] == pytest.approx(float(nll.mean()) + 0.01 * (2 * 0.5 + 2 * 10.0) / 3, rel=1e-4)
