"""The smoothing configs (benchmarks/conf/smooth) against the paper's kernels written out by hand,
the per-env paper settings (Table 1) the harness applies, and the paper code's uniform windows."""

from __future__ import annotations

import math
import pathlib

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from dreamsmooth import RewardSmoother, envs
from dreamsmooth.kernels import make_kernel

import benchmark_scripts

ROOT = pathlib.Path(__file__).resolve().parents[1]
CONF = ROOT / "benchmarks" / "conf"


def _run_module():
    return benchmark_scripts.load("run")


def _cfg(*overrides):
    run_mod = _run_module()
    run_mod.isolate_config_store()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


# The paper's kernels, by hand: offset -> weight (Table 1 and the Crafter appendix).
_Z = sum(math.exp(-(i * i) / 18) for i in range(-12, 13))
PAPER_TAPS = {
    "gaussian": {i: math.exp(-(i * i) / 18) / _Z for i in range(-12, 13)},  # sigma 3, truncate 4 sigma
    "uniform": {i: 1 / 9 for i in range(-4, 5)},                              # delta 9
    "uniform_past": {-4: 0.2, -3: 0.2, -2: 0.2, -1: 0.2, 0: 0.2},             # Uniform[-4, 0]
    "uniform_future": {0: 0.2, 1: 0.2, 2: 0.2, 3: 0.2, 4: 0.2},               # Uniform[0, 4]
    "none": {0: 1.0},
}
PAPER_ALPHA = {"hand": 0.3, "hand-pixel": 0.3, "robodesk-pixel": 0.3, "crafter": 0.3, "atari-pong": 0.3,
               "dmc-walker-walk": 0.33, "dmc-cartpole-swingup_sparse-pixel": 0.33}


def _taps(kernel) -> dict[int, float]:
    return {j - int(kernel.past_radius): float(w) for j, w in enumerate(kernel.weights) if w != 0}


def _params(smooth) -> dict:
    return {k: v for k, v in OmegaConf.to_container(smooth).items() if k not in ("kernel", "gamma", "boundary")}


@pytest.mark.parametrize("kernel", sorted(PAPER_TAPS))
@pytest.mark.parametrize("env", ["hand", "crafter", "dmc-walker-walk"])
def test_kernel_config_taps_are_the_papers(kernel, env):
    cfg = _cfg(f"smooth={kernel}", f"env={env}")
    _run_module().apply_paper_smoothing(cfg)
    taps = _taps(make_kernel(kernel, **_params(cfg.smooth)))
    assert taps.keys() == PAPER_TAPS[kernel].keys()
    for i, w in PAPER_TAPS[kernel].items():
        assert taps[i] == pytest.approx(w, abs=1e-15), (kernel, i)


@pytest.mark.parametrize("env, alpha", sorted(PAPER_ALPHA.items()))
def test_ema_alpha_is_table_1_per_env(env, alpha):
    cfg = _cfg("smooth=ema", f"env={env}")
    assert cfg.smooth.alpha == "auto"
    assert _run_module().apply_paper_smoothing(cfg) == {"alpha": alpha}
    assert cfg.smooth.alpha == alpha and make_kernel("ema", alpha=cfg.smooth.alpha).alpha == alpha
    assert envs.paper_smoothing(env, "ema") == {"alpha": alpha}


def test_user_alpha_wins_and_resolved_value_reaches_config_yaml(tmp_path, capsys):
    run_mod = _run_module()
    cfg = _cfg("smooth=ema", "env=dmc-walker-walk", "smooth.alpha=0.5")
    assert run_mod.apply_paper_smoothing(cfg) == {} and cfg.smooth.alpha == 0.5
    cfg = _cfg("smooth=ema", "env=atari-pong")
    run_mod.validate(cfg, build_env=False)
    assert "smooth.alpha=0.3: the paper's setting for atari-pong" in capsys.readouterr().out
    run_mod.prepare_run_dir(cfg, tmp_path)
    assert OmegaConf.load(tmp_path / "config.yaml").smooth.alpha == 0.3


def test_auto_errors_name_the_parameter():
    run_mod = _run_module()
    with pytest.raises(run_mod.ConfigError, match=r"smooth\.sigma: 'auto' but kernel 'ema' has no such parameter"):
        run_mod.apply_paper_smoothing(_cfg("smooth=ema", "+smooth.sigma=auto"))
    with pytest.raises(run_mod.ConfigError, match=r"env\.name: unknown environment 'no-such'"):
        run_mod.apply_paper_smoothing(_cfg("smooth=ema", "env.name=no-such"))
    with pytest.raises(ValueError, match="allowed values: gaussian"):
        envs.paper_smoothing("hand", "box")


# ------------------------------------------------------------ the paper code's windows (scipy)

def _reference_uniform(r, delta, kind):
    """vint-1/dreamsmooth embodied/core/smoothing.py uniform_rewards, re-derived: a filter of
    ``delta`` (plus ``delta - 1`` zero) taps through scipy's convolve with mode="nearest"."""
    from scipy.ndimage import convolve

    ones, zeros = [1.0] * delta, [0.0] * (delta - 1)
    f = {"uniform": ones, "uniform_before": ones + zeros, "uniform_after": zeros + ones}[kind]
    return convolve(r, np.array(f) / delta, mode="nearest")


@pytest.mark.parametrize("delta", [2, 4, 6, 9])
def test_uniform_even_and_odd_delta_match_the_paper_code(delta):
    pytest.importorskip("scipy")
    r = np.random.default_rng(delta).normal(size=40)
    r[[3, 17, 36]] += 30.0
    ours = RewardSmoother("uniform", delta=delta, boundary="nearest")(r)
    np.testing.assert_allclose(ours, _reference_uniform(r, delta, "uniform"), atol=1e-12)
    k = make_kernel("uniform", delta=delta)
    assert (k.past_radius, k.future_radius) == ((delta - 1) // 2, delta // 2)


def test_one_sided_configs_match_the_paper_code_amt_5():
    pytest.importorskip("scipy")
    r = np.random.default_rng(0).normal(size=50)
    r[[0, 20, 49]] += 10.0
    past = RewardSmoother("uniform_past", delta=4, boundary="nearest")(r)
    future = RewardSmoother("uniform_future", delta=4, boundary="nearest")(r)
    # scipy flips the filter: the code's "uniform_before" averages the current and next 4 steps
    np.testing.assert_allclose(future, _reference_uniform(r, 5, "uniform_before"), atol=1e-12)
    np.testing.assert_allclose(past, _reference_uniform(r, 5, "uniform_after"), atol=1e-12)
