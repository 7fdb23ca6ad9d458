"""The figure code of benchmarks/plot.py (missed events, per-subtask curves) and
benchmarks/plot_kernels.py (Fig. 4), against independent references: scipy's Gaussian filter and
hand-written taps for the kernels, diagnostics.reward_prediction_rates for the missed events."""

from __future__ import annotations

import pathlib
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402
from scipy.ndimage import gaussian_filter1d  # noqa: E402

BENCH = pathlib.Path(__file__).resolve().parents[1] / "benchmarks"
sys.path.insert(0, str(BENCH))

import plot  # noqa: E402
import plot_kernels  # noqa: E402

from dreamsmooth.backends.common.diagnostics import reward_prediction_rates, save_reward_curves  # noqa: E402


# ---------------------------------------------------------------- Fig. 4

def test_gaussian_panel_is_scipys_gaussian_filter_of_an_impulse():
    offsets, values = plot_kernels.impulse_response({"kernel": "gaussian", "sigma": 3.0})
    impulse = np.zeros(25)
    impulse[12] = 1.0
    np.testing.assert_allclose(values, gaussian_filter1d(impulse, 3.0, mode="constant"), atol=1e-12)
    np.testing.assert_array_equal(offsets, np.arange(-12, 13))


@pytest.mark.parametrize("smooth,support", [
    ({"kernel": "uniform", "delta": 9}, range(-4, 5)),
    # Uniform[-4, 0] averages the reward with the 4 before it, so one reward spreads to the 4 steps after it
    ({"kernel": "uniform_past", "delta": 4}, range(0, 5)),
    ({"kernel": "uniform_future", "delta": 4}, range(-4, 1)),
])
def test_uniform_panels_hand_written(smooth, support):
    offsets, values = plot_kernels.impulse_response(smooth)
    expected = np.array([1.0 / len(support) if o in support else 0.0 for o in offsets])
    np.testing.assert_allclose(values, expected, atol=1e-12)


def test_ema_panel_is_the_recurrence():
    alpha = 0.33
    offsets, values = plot_kernels.impulse_response({"kernel": "ema", "alpha": alpha})
    expected = np.where(offsets >= 0, (1 - alpha) * alpha ** np.clip(offsets, 0, None), 0.0)
    np.testing.assert_allclose(values, expected, atol=1e-12)


def test_impulse_response_refuses_a_window_that_sees_a_boundary():
    with pytest.raises(ValueError, match=r"length: must be >= 4 \* radius \+ 1 = 49"):
        plot_kernels.impulse_response({"kernel": "gaussian", "sigma": 3.0}, radius=12, length=30)


def test_kernel_figure_writes(tmp_path):
    assert plot_kernels.main(["--out", str(tmp_path)]) == 0
    assert (tmp_path / "kernels.png").stat().st_size > 0 and (tmp_path / "kernels.pdf").exists()


# ---------------------------------------------------------------- missed events (Figs. 2, 6)

def test_events_predicted_matches_the_diagnostics_rate():
    rng = np.random.default_rng(0)
    target = rng.normal(size=400) * (rng.random(400) < 0.2)
    predicted = target * rng.uniform(-0.5, 1.5, size=400)
    source = (target != 0).astype(int)
    rate = reward_prediction_rates(target, predicted, source)["rate/all"]
    assert rate == pytest.approx(plot.events_predicted(target, predicted)[source > 0].mean())
    # hand-made: 1 vs 0.6 (hit), 1 vs 0.5 (miss: not above half), -2 vs -1.5 (hit), 3 vs -3 (miss)
    np.testing.assert_array_equal(plot.events_predicted([1, 1, -2, 3, 0], [0.6, 0.5, -1.5, -3, 1]),
                                  [True, False, True, False, False])


def test_missed_events_are_shaded_and_counted():
    fig, ax = plt.subplots()
    plot._shade_missed(ax, np.array([10, 40]), events=3, length=100, dense=False)
    labels = ax.get_legend_handles_labels()[1]
    assert labels == ["missed: 2 of 3 events"]
    assert len(ax.patches) == 2  # one red span per missed event
    plt.close(fig)


# ---------------------------------------------------------------- a synthetic sweep

def write_run(root: pathlib.Path, kernel: str, seed: int, goals: list[list[float]]):
    """A run dir as run.py writes it, on ``hand`` (subtasks goal_0..goal_3), with eval rows at
    steps 100, 200 and reward curves of the last evaluation."""
    run = root / f"{kernel}_{seed}"
    run.mkdir(parents=True)
    smooth = {"kernel": kernel} if kernel == "none" else {"kernel": kernel, "sigma": 3.0}
    OmegaConf.save(OmegaConf.create({"algo": {"name": "dreamer"}, "env": {"name": "hand", "options": {}},
                                     "smooth": smooth, "seed": seed}), run / "config.yaml")
    lines = ["step,env_steps,eval/return,eval/score," + ",".join(f"eval/goal_{i}" for i in range(4))]
    for step, g in zip((100, 200), goals):
        lines.append(f"{step},{step},{sum(g)},{sum(g) / 100}," + ",".join(str(v) for v in g))
    (run / "metrics.csv").write_text("\n".join(lines) + "\n")
    raw = np.zeros(60)
    raw[[10, 30, 50]] = 300.0
    pred = np.zeros(60)
    pred[30] = 250.0
    save_reward_curves(run, 200, 0, raw, raw, pred, (raw > 0).astype(int))
    return run


def test_make_all_draws_subtask_and_reward_curves(tmp_path):
    write_run(tmp_path, "none", 0, [[0, 0, 0, 0], [50, 0, 0, 0]])
    write_run(tmp_path, "none", 1, [[0, 0, 0, 0], [100, 50, 0, 0]])
    write_run(tmp_path, "gaussian", 0, [[50, 0, 0, 0], [100, 100, 50, 0]])
    runs = plot.find_runs(tmp_path)
    assert plot.subtask_names("hand", runs) == ["goal_0", "goal_1", "goal_2", "goal_3"]
    files = {p.name for p in plot.make_all(tmp_path, tmp_path / "plots")}
    assert {"subtask_curves_hand.png", "reward_curves_hand.png", "learning_curves.png"} <= files


def test_no_subtask_figure_without_subtask_columns(tmp_path):
    run = write_run(tmp_path, "none", 0, [[0, 0, 0, 0], [0, 0, 0, 0]])
    (run / "metrics.csv").write_text("step,env_steps,eval/return\n100,100,0.0\n")
    assert plot.plot_subtask_curves(plot.find_runs(tmp_path), tmp_path) == []


def test_a_sweep_over_two_envs_gets_the_same_labels_per_panel_and_overall(tmp_path):
    """env.name differs across the panels of one sweep: it must not enter the labels (it did, and
    make_all raised KeyError on a multi-env sweep)."""
    for env in ("hand", "robodesk"):
        for kernel in ("none", "gaussian"):
            run = write_run(tmp_path / env, kernel, 0, [[0, 0, 0, 0], [50, 0, 0, 0]])
            cfg = OmegaConf.load(run / "config.yaml")
            cfg.env.name = env
            OmegaConf.save(cfg, run / "config.yaml")
    runs = plot.find_runs(tmp_path)
    overall = plot._methods(runs)
    assert len(overall) == 2 and not any("env.name" in label for label in overall)
    hand = plot._methods([r for r in runs if r.cfg.env.name == "hand"])
    assert set(hand) == set(overall)
    assert "learning_curves.png" in {p.name for p in plot.make_all(tmp_path, tmp_path / "plots")}


def test_an_algo_setting_off_its_conf_default_is_named_even_without_a_run_beside_it(tmp_path):
    """plot.py once named a setting only where runs of one env differed in it, so a sweep whose
    every MBPO run on an env used beta-NLL was labelled plain "MBPO" in that env's rows."""
    for env, beta in (("hand", 0.5), ("robodesk", 0.5), ("robodesk", None)):
        run = write_run(tmp_path / f"{env}_{beta}", "none", 0, [[0, 0, 0, 0], [50, 0, 0, 0]])
        cfg = OmegaConf.load(run / "config.yaml")
        cfg.algo = OmegaConf.create({"name": "mbpo", "preset": "tiny", "model_nll_beta": beta})
        cfg.env.name = env
        OmegaConf.save(cfg, run / "config.yaml")
    runs = plot.find_runs(tmp_path)
    hand = plot._methods([r for r in runs if r.cfg.env.name == "hand"])
    assert list(hand) == ["MBPO [algo.model_nll_beta=0.5]"]
    robodesk = plot._methods([r for r in runs if r.cfg.env.name == "robodesk"])
    assert set(robodesk) == {"MBPO", "MBPO [algo.model_nll_beta=0.5]"}  # null is the conf default


def test_ball_in_cup_starts_tells_a_start_in_the_cup_from_a_catch(tmp_path, capsys):
    """Hand-made curves: episode 0 rewarded from step 0 (started in the cup), episode 1 from step
    12 (a catch), episode 2 from step 3 (in the cup before --early 10), episode 3 never."""
    import importlib.util

    path = BENCH / "investigations" / "ball_in_cup_starts.py"
    spec = importlib.util.spec_from_file_location("ball_in_cup_starts", path)
    starts = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(starts)
    run = tmp_path / "run"
    (run / "curves").mkdir(parents=True)
    (run / "config.yaml").write_text("env:\n  name: dmc-ball_in_cup-catch\n")
    raw = np.zeros((4, 20))
    raw[0, :] = 2.0
    raw[1, 12:] = 2.0
    raw[2, 3:] = 1.0
    for ep in range(4):
        np.savez(run / "curves" / f"step000008000_ep{ep}.npz", raw=raw[ep], predicted=raw[ep])
    other = tmp_path / "other"  # a run of another env is not read
    (other / "curves").mkdir(parents=True)
    (other / "config.yaml").write_text("env:\n  name: dmc-cartpole-balance\n")
    np.savez(other / "curves" / "step000008000_ep0.npz", raw=np.ones(5))

    assert [e[3] for e in starts.episodes(run)] == [0, 12, 3, None]
    assert starts.main([str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "40@0, 16@12, 17@3, 0@-" in out
    assert "1 of 4 episodes caught at step >= 10, mean return over all 18.25" in out
    assert "'starts in cup': 1" in out and "'caught': 1" in out and "'in cup before step 10': 1" in out
    assert "other" not in out
    with pytest.raises(SystemExit, match="--early"):
        starts.main(["--early", "x", str(tmp_path)])
