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


# ---------------------------------------------------------------- aggregates (Figs. 8e/f): IQM, bootstrap, normalisation

import plot_aggregate  # noqa: E402
from scipy.stats import trim_mean  # noqa: E402


@pytest.mark.parametrize("n", [1, 3, 4, 5, 8, 11, 23])
def test_interquartile_mean_is_scipys_trim_mean(n):
    x = np.random.default_rng(n).normal(size=n) * 10
    assert plot_aggregate.interquartile_mean(x) == pytest.approx(trim_mean(x, 0.25))
    grid = x.reshape(1, -1) if n % 2 else x  # any shape: all runs x tasks scores together
    assert plot_aggregate.interquartile_mean(grid) == pytest.approx(trim_mean(x, 0.25, axis=None))


def test_interquartile_mean_hand_computed():
    # 8 scores: the 2 lowest and the 2 highest cut, mean of 3, 4, 5, 6
    assert plot_aggregate.interquartile_mean([7, 100, 1, 5, 2, 6, 3, 4]) == 4.5


def test_stratified_bootstrap_keeps_every_tasks_run_count():
    """Task A's runs all score 0, task B's single run 10: a resample stratified by task always holds
    A's three runs and B's one, so the mean of every resample is 2.5 (an unstratified resample of
    the four scores would give 0, 2.5, 5, 7.5 or 10)."""
    lo, hi = plot_aggregate.stratified_bootstrap_ci([[0, 0, 0], [10]], statistic=np.mean, reps=500)
    assert lo == hi == 2.5


def test_stratified_bootstrap_interval_of_one_task_hand_computed():
    """One task with runs 0 and 1: resample means 0, 0.5, 1 with probabilities 1/4, 1/2, 1/4, so
    the 95 % percentile interval is [0, 1] and the 40 % one [0.5, 0.5]."""
    assert plot_aggregate.stratified_bootstrap_ci([[0.0, 1.0]], statistic=np.mean, reps=4000) == (0.0, 1.0)
    assert plot_aggregate.stratified_bootstrap_ci([[0.0, 1.0]], statistic=np.mean, reps=4000,
                                                  confidence=0.4) == (0.5, 0.5)
    with pytest.raises(ValueError, match="confidence"):
        plot_aggregate.stratified_bootstrap_ci([[0.0, 1.0]], confidence=95)


def test_mean_std_over_tasks_hand_computed():
    # task means 0.3 and 0.9: mean 0.6, population std 0.3
    mean, std = plot_aggregate.mean_std_over_tasks([[0.2, 0.4], [0.9]])
    assert (mean, std) == (pytest.approx(0.6), pytest.approx(0.3))


def test_normalised_scores():
    assert plot_aggregate.normalised_score("dmc-cheetah-run", 500.0) == pytest.approx(0.5)
    assert plot_aggregate.normalised_score("dmc-cheetah-run-pixel", 1000.0) == pytest.approx(1.0)
    random, human = plot_aggregate.ATARI_RANDOM_HUMAN["pong"]
    np.testing.assert_allclose(plot_aggregate.normalised_score("atari-pong", [random, human]), [0.0, 1.0])
    with pytest.raises(ValueError, match="no random and human scores for Atari game 'tetris'"):
        plot_aggregate.normalised_score("atari-tetris", 0.0)
    with pytest.raises(ValueError, match="env: 'hand' has no normalised score"):
        plot_aggregate.normalised_score("hand", 0.0)


def test_atari_table_covers_the_atari_100k_games_and_the_configs_games():
    from dreamsmooth.envs.atari import ATARI100K_GAMES

    assert set(plot_aggregate.ATARI_RANDOM_HUMAN) == set(ATARI100K_GAMES)
    assert all(human > random for random, human in plot_aggregate.ATARI_RANDOM_HUMAN.values())


# ---------------------------------------------------------------- run outputs written by RunLogger

from dreamsmooth.backends.common.run_logger import RunLogger  # noqa: E402


def logged_run(root: pathlib.Path, name: str, cfg: dict, evals: dict[int, dict[str, float]],
               repeat: int = 1, train: dict[int, dict[str, float]] | None = None) -> pathlib.Path:
    """A run dir as run.py leaves it: ``config.yaml`` and a ``metrics.csv`` written by the
    project's RunLogger, a training row and then an evaluation row at each logged step."""
    run = root / name
    run.mkdir(parents=True)
    OmegaConf.save(OmegaConf.create(cfg), run / "config.yaml")
    with RunLogger(run, backends="csv") as log:
        for step in sorted(set(evals) | set(train or {})):
            counters = {"agent_steps": step, "env_steps": step * repeat}
            log.log(step, {**counters, "train/return": 0.0, **(train or {}).get(step, {})})
            if step in evals:
                log.log(step, {**counters, **evals[step]})
    return run


def dmc_cfg(env: str, kernel: str, seed: int) -> dict:
    smooth = {"kernel": kernel} if kernel == "none" else {"kernel": kernel, "sigma": 3.0}
    return {"algo": {"name": "tdmpc2"}, "env": {"name": env, "options": {}}, "smooth": smooth, "seed": seed}


def test_dmc_aggregate_is_the_mean_over_tasks_of_the_seed_means(tmp_path):
    """Two tasks x two seeds of one method, hand-computed: at 2000 frames the task means of the
    normalised returns are (100 + 300) / 2 / 1000 = 0.2 and (500 + 700) / 2 / 1000 = 0.6, so the
    aggregate is 0.4 +- 0.2 (population std); the IQM of the four scores 0.1, 0.3, 0.5, 0.7 is
    0.4 (mean of the middle two)."""
    returns = {("dmc-cartpole-balance_sparse", 0): 100, ("dmc-cartpole-balance_sparse", 1): 300,
               ("dmc-ball_in_cup-catch", 0): 500, ("dmc-ball_in_cup-catch", 1): 700}
    for (env, seed), ret in returns.items():
        logged_run(tmp_path, f"{env}_{seed}", dmc_cfg(env, "gaussian", seed),
                   {500: {"eval/return": 0.0, "eval/score": 0.0}, 1000: {"eval/return": ret, "eval/score": ret}},
                   repeat=2)
    runs = plot.find_runs(tmp_path)
    table = plot.aggregate_table(runs, "mean")
    last = table[table.x == 2000].iloc[0]
    assert (last.family, last.tasks, last.runs) == ("dmc", 2, 4)
    assert (last.value, last.low, last.high) == (pytest.approx(0.4), pytest.approx(0.2), pytest.approx(0.6))
    iqm = plot.aggregate_table(runs, "iqm", reps=200)
    last = iqm[iqm.x == 2000].iloc[0]
    assert last.value == pytest.approx(0.4) and last.low <= 0.4 <= last.high
    figs, _ = plot.build_figures(runs)
    assert "aggregate_dmc" in figs
    ax = figs["aggregate_dmc"].axes[0]
    assert ax.get_xlabel() == "environment frames" and ax.get_ylabel() == "normalised return (return / 1000)"
    plt.close("all")


def test_atari_aggregate_is_human_normalised(tmp_path):
    """Pong at its human score (14.6) and Breakout at its random score (1.7): human-normalised 1
    and 0, aggregate 0.5 +- 0.5, against env frames (action repeat 4)."""
    for env, score in (("atari-pong", 14.6), ("atari-breakout", 1.7)):
        logged_run(tmp_path, env, {**dmc_cfg(env, "none", 0), "algo": {"name": "dreamer"}},
                   {100: {"eval/return": score, "eval/score": score}}, repeat=4)
    row = plot.aggregate_table(plot.find_runs(tmp_path)).iloc[0]
    assert (row.family, row.x, row.tasks) == ("atari", 400, 2)
    assert (row.value, row.low, row.high) == (pytest.approx(0.5), pytest.approx(0.0), pytest.approx(1.0))
    figs, _ = plot.build_figures(plot.find_runs(tmp_path))
    assert figs["aggregate_atari"].axes[0].get_ylabel() == "human-normalised score"
    plt.close("all")


def test_crafter_curves_plot_the_training_score(tmp_path):
    """The paper's Crafter y-axis is the score over the training episodes: train/score where the
    runs log it (the evaluation's eval/score otherwise)."""
    cfg = {**dmc_cfg("crafter", "none", 0), "algo": {"name": "dreamer"}}
    logged_run(tmp_path, "c", cfg, {1000: {"eval/return": 2.0, "eval/score": 1.5}},
               train={500: {"train/score": 3.0}, 1000: {"train/score": 4.0}})
    runs = plot.find_runs(tmp_path)
    assert plot.curve_key(runs) == plot.TRAIN_SCORE == "train/score"
    fig = plot.learning_curves_figure(runs)
    ax = fig.axes[0]
    assert ax.get_ylabel() == "Crafter score (%), training episodes"
    np.testing.assert_array_equal(ax.lines[0].get_ydata(), [3.0, 4.0])
    plt.close(fig)


def test_no_aggregate_for_one_task(tmp_path):
    logged_run(tmp_path, "a", dmc_cfg("dmc-cheetah-run", "none", 0), {1000: {"eval/return": 5.0}}, repeat=2)
    assert plot.aggregate_table(plot.find_runs(tmp_path)).empty


def test_an_unfinished_run_says_so_on_its_panel(tmp_path):
    """A run that has logged training rows but no evaluation: its panel says so (it was empty)."""
    run = tmp_path / "run"
    run.mkdir()
    OmegaConf.save(OmegaConf.create(dmc_cfg("dmc-cheetah-run", "none", 0)), run / "config.yaml")
    with RunLogger(run, backends="csv") as log:
        log.log(500, {"agent_steps": 500, "env_steps": 1000, "train/return": 3.0})
    fig = plot.learning_curves_figure(plot.find_runs(tmp_path))
    assert plot.NO_EVALUATION in [t.get_text() for t in fig.axes[0].texts]
    plt.close(fig)


def test_every_skipped_folder_is_named_with_its_reason(tmp_path, capsys):
    """plot.py runs/ once skipped the main job's folder (reward-prediction runs: rates.csv, no
    metrics.csv) without a word."""
    logged_run(tmp_path, "runs/ok", dmc_cfg("dmc-cheetah-run", "none", 0), {1000: {"eval/return": 5.0}}, repeat=2)
    study = tmp_path / "runs" / "main_job" / "none_seed0"
    study.mkdir(parents=True)
    (study / "config.yaml").write_text("algo:\n  name: tdmpc\nseed: 0\n")
    (study / "rates.csv").write_text("source,rate\nall,0.5\n")
    fresh = tmp_path / "runs" / "fresh"
    fresh.mkdir()
    (fresh / "config.yaml").write_text("seed: 0\n")
    other = tmp_path / "runs" / "other"
    other.mkdir()
    (other / "config.yaml").write_text("lr: 0.1\n")
    (other / "metrics.csv").write_text("step\n")
    logged_run(tmp_path, "runs/ok/archive/2026-01-01", dmc_cfg("dmc-cheetah-run", "none", 0), {1000: {"eval/return": 1.0}})
    skipped: list = []
    runs = plot.find_runs(tmp_path / "runs", skipped)
    assert [r.path.name for r in runs] == ["ok"]
    reasons = {path.name: why for path, why in skipped}
    assert "reward-prediction study run" in reasons["none_seed0"] and "main_job.py --report-only" in reasons["none_seed0"]
    assert reasons["fresh"].startswith("no metrics.csv yet")
    assert "not a benchmarks/run.py run" in reasons["other"]
    assert "resume=restart" in reasons["2026-01-01"]
    err = capsys.readouterr().err
    for path in (study, fresh, other):
        assert f"plot: skipped {path}: " in err


# ---------------------------------------------------------------- every -cpu experiment's output

import benchmark_scripts  # noqa: E402

CONF = BENCH / "conf"
CPU_EXPERIMENTS = sorted(p.stem for p in (CONF / "experiment").glob("*-cpu.yaml"))
#: action repeat per env family (Table 1), to write env frames as the loop does
REPEAT = {"dmc": 2, "atari": 4, "robodesk": 8}


def experiment_output(root: pathlib.Path, name: str) -> None:
    """The run dirs an experiment's sweep would leave, at its first and last value of each axis
    (each env, each seed): its composed configs, and metrics.csv (RunLogger) with the metrics its
    figures read: the returns and the env's task metrics (eval/score, eval/<subtask>), Crafter's
    train/score, the prediction rates, and each evaluation episode's reward curves."""
    from hydra import compose, initialize_config_dir

    from dreamsmooth import envs
    from dreamsmooth.backends.common.metrics import subtask_key

    benchmark_scripts.load("run").isolate_config_store()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        def composed(*overrides):
            cfg = compose(config_name="config", overrides=[f"+experiment={name}", *overrides], return_hydra_config=True)
            params = cfg.hydra.sweeper.get("params") or {}
            axes = {str(k): [v.strip() for v in str(val).split(",")] for k, val in params.items()}
            return OmegaConf.masked_copy(cfg, [k for k in cfg if k != "hydra"]), axes

        _, axes = composed()
        env_axis = [f"env={e}" for e in axes.pop("env", [])] or [None]
        seeds = axes.pop("seed", ["0"])
        configs = [composed(*([env] if env else []), *(f"{k}={v[pick]}" for k, v in axes.items()))[0]
                   for env in env_axis for pick in (0, -1)]
    for i, cfg in enumerate(configs):
        for seed in seeds:
            cfg.seed = int(seed)
            if str(cfg.smooth.get("alpha")) == "auto":  # run.py writes the paper's value (Table 1)
                cfg.smooth.alpha = 0.3
            env_name = str(cfg.env.name)
            metrics = envs.task_metrics(env_name)
            task_score = metrics.score_label != "return"
            steps, every = int(cfg.steps), int(cfg.eval_every)
            evals = {}
            for k, step in enumerate(range(every, steps + 1, every)):
                ret = 10.0 * (k + 1) * (i + 2)
                row = {"eval/return": ret, "eval/score": 0.5 * k if task_score else ret}
                row.update({subtask_key(s): 25.0 * k for s in metrics.subtasks})
                row.update({"eval/rate/all": 0.5, "eval/rate/1": 0.5})
                evals[step] = row
            train = {s: {"train/score": 1.0 + s / steps} for s in evals} if env_name == "crafter" else None
            run_dir = logged_run(root, f"{i}_{seed}_{env_name}", OmegaConf.to_container(cfg, resolve=True), evals,
                                 repeat=REPEAT.get(env_name.split("-")[0], 1), train=train)
            raw = np.zeros(40)
            raw[[5, 25]] = 1.0
            src = np.zeros(40, dtype=int)
            src[[5, 25]] = 1 if len(envs.reward_sources(env_name)) > 1 else 0
            for ep in range(int(cfg.eval_episodes)):
                save_reward_curves(run_dir, max(evals), ep, raw, raw, raw * 0.7, src)


def axes_with_lines(fig):
    return [ax for ax in fig.axes if ax.get_visible() and ax.axison and ax.lines]


#: the y-axes the paper's figures use, as plot.py names them
PAPER_Y = {"goals completed", "tasks completed", "Crafter score (%), training episodes", "episode return (raw reward)",
           "normalised return (return / 1000)", "human-normalised score", "success rate (%)", "reward"}


#: the -cpu configs checked in the default suite (the DMC aggregate, Fig. 3 for Hand, Figs. 7 and
#: 20-21); the others in the slow suite (composing a config takes seconds; the Atari aggregate and
#: Crafter's train/score have their own fast tests)
FAST_CPU_EXPERIMENTS = ("main-dmc-cpu", "main-hand-cpu", "crafter-prediction-cpu")


@pytest.mark.parametrize("name", [n if n in FAST_CPU_EXPERIMENTS else pytest.param(n, marks=pytest.mark.slow)
                                  for n in CPU_EXPERIMENTS])
def test_every_cpu_experiments_figures_draw_with_the_papers_axes_and_the_footnote(name, tmp_path):
    """plot.py on the output of each -cpu experiment config (its run dirs, metrics written by
    RunLogger): every figure draws, names the config and the settings not from the paper in its
    footnote, and puts env frames on x and the paper's metric on y."""
    experiment_output(tmp_path, name)
    runs = plot.find_runs(tmp_path)
    assert runs, name
    figs, table = plot.build_figures(runs)
    assert "learning_curves" in figs
    for stem, fig in figs.items():
        notes = [t.get_text().replace("\n", " ") for t in fig.texts]
        assert any(f"conf/experiment/{name}.yaml" in n and "settings not from the paper: " in n and "CPU size" in n
                   for n in notes), (name, stem, notes)
        if stem.startswith(("learning_curves", "aggregate_", "subtask_curves_")):
            for ax in axes_with_lines(fig):
                assert ax.get_xlabel() == "environment frames", (name, stem)
                assert ax.get_ylabel() in PAPER_Y, (name, stem, ax.get_ylabel())
    if name in ("main-dmc-cpu", "main-atari-cpu"):
        assert {"aggregate_dmc" if "dmc" in name else "aggregate_atari"} <= set(figs)
        assert set(table.tasks) == {2}
    if name == "main-crafter-cpu":
        assert figs["learning_curves"].axes[0].get_ylabel() == "Crafter score (%), training episodes"
    if name == "main-hand-cpu":  # Fig. 3 for Hand: per-goal success against env frames
        panels = [ax.get_title() for ax in axes_with_lines(figs["subtask_curves_hand"])]
        assert panels == ["goal_0", "goal_1", "goal_2", "goal_3"]
    if name == "crafter-prediction-cpu":  # Figs. 20-21: 5 episodes
        assert len([ax for ax in figs["reward_episodes_crafter"].axes if ax.axison]) == 2 * 4  # 4 saved x 2 methods
    plt.close("all")


# ---------------------------------------------------------------- layout: titles fit, legends cover nothing

def layout_problems(fig) -> list[str]:
    """What does not fit: a title or footnote wider than the figure, a legend over an axis label,
    a tick label, a panel title, a panel's data area or the footnote."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    width = fig.bbox.width
    problems = []
    texts = [t for t in fig.texts if t.get_text()] + ([fig._suptitle] if fig._suptitle is not None else [])
    for t in texts:
        box = t.get_window_extent(renderer)
        if box.x0 < -1 or box.x1 > width + 1:
            problems.append(f"text wider than the figure: {t.get_text()[:40]!r}")
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    for legend in legends:
        lbox = legend.get_window_extent(renderer)
        for ax in fig.axes:
            if not ax.get_visible() or not ax.axison:
                continue
            parts = [ax.xaxis.label, ax.yaxis.label, ax.title, *ax.get_xticklabels(), *ax.get_yticklabels()]
            for part in parts:
                if part.get_text() and part.get_visible() and lbox.overlaps(part.get_window_extent(renderer)):
                    problems.append(f"legend over {part.get_text()[:30]!r}")
            if legend.axes is not ax and lbox.overlaps(ax.patch.get_window_extent(renderer)):
                problems.append(f"legend over the panel {ax.get_title()!r}")
            if legend.axes is ax and lbox.overlaps(ax.patch.get_window_extent(renderer)):
                problems.append(f"legend inside its panel {ax.get_title()!r}")
        for t in fig.texts:
            if t.get_text() and lbox.overlaps(t.get_window_extent(renderer)):
                problems.append("legend over the footnote")
    return problems


FIGURE_BLOCK = {"config": "main-hand-cpu", "paper": "Fig. 8b", "cpu_size": "the tiny preset, 3000 agent steps",
                "not_from_paper": ["a setting that takes a long line to say, " * 4, "another one"]}


def test_titles_fit_and_no_legend_covers_anything(tmp_path):
    """The figures of a Hand sweep (learning curves, Fig. 3's per-goal panels, Figs. 20-21, the
    rates) and of a two-task DMC sweep (the aggregate), with a long footnote: before, the legends
    sat inside the panels (on the curves) and a long title ran past the figure's edges."""
    for kernel, seed in (("none", 0), ("none", 1), ("gaussian", 0)):
        run = write_run(tmp_path / "hand", kernel, seed, [[0, 0, 0, 0], [50, 0, 0, 0]])
        cfg = OmegaConf.load(run / "config.yaml")
        cfg.figure = FIGURE_BLOCK
        OmegaConf.save(cfg, run / "config.yaml")
    for env in ("dmc-cartpole-balance_sparse", "dmc-ball_in_cup-catch"):
        for kernel in ("none", "gaussian"):
            logged_run(tmp_path / "dmc", f"{env}_{kernel}", {**dmc_cfg(env, kernel, 0), "figure": FIGURE_BLOCK},
                       {500: {"eval/return": 10.0}, 1000: {"eval/return": 20.0}}, repeat=2)
    hand, _ = plot.build_figures(plot.find_runs(tmp_path / "hand"))
    dmc, _ = plot.build_figures(plot.find_runs(tmp_path / "dmc"))
    checked = {**{k: hand[k] for k in ("learning_curves", "subtask_curves_hand", "reward_episodes_hand",
                                       "reward_prediction_rates")}, "aggregate_dmc": dmc["aggregate_dmc"]}
    for stem, fig in checked.items():
        fig.set_dpi(50)
        assert layout_problems(fig) == [], stem
    plt.close("all")


def test_the_main_jobs_bar_plot_title_is_not_clipped(tmp_path):
    """benchmarks/reward_prediction.py's Fig. 7 bars (the main job's): the saved image holds the
    whole title, so its outermost pixel columns are background (the title ran off both edges)."""
    from PIL import Image

    rp = benchmark_scripts.load("reward_prediction")
    rows = [{"env": "robodesk", "algo": "tdmpc", "updates": 1000, "source": s, "method": m, "smooth": k, "rate": r}
            for s in ("flat_block_in_bin", "all") for m, k, r in (("TD-MPC", "none", 0.0),
                                                                   ("TD-MPC + DreamSmooth-Gaussian", "gaussian", 1.0))]
    png = [f for f in rp.plot_rates(rows, tmp_path) if f.suffix == ".png"][0]
    pixels = np.asarray(Image.open(png).convert("L"))
    assert pixels[:, 0].min() > 250 and pixels[:, -1].min() > 250


@pytest.mark.parametrize("statistic", plot.AGGREGATES)
def test_the_stored_dmc_aggregate_regenerates_from_its_runs(statistic):
    """benchmarks/results/dmc_aggregate_cpu/<statistic>/aggregate_dmc.csv is what plot.py computes
    from the stored TD-MPC2 runs it names (the command in its README)."""
    import pandas as pd

    results = BENCH / "results"
    stored = pd.read_csv(results / "dmc_aggregate_cpu" / ("mean" if statistic == "mean" else "iqm") / "aggregate_dmc.csv")
    table = plot.aggregate_table(plot.find_runs(results / "cpu_learning_sweeps" / "tdmpc2"), statistic)
    assert list(table.method) == list(stored.method) and list(table.x) == list(stored.x)
    for col in ("value", "low", "high"):
        np.testing.assert_allclose(table[col].to_numpy(), stored[col].to_numpy(), rtol=1e-9)


def test_run_config_carries_an_experiments_figure_block():
    """The experiment configs' top-level ``figure`` block passes RunConfig (which refuses unknown
    top-level keys); a block that is not a mapping is refused by name."""
    from dreamsmooth.backends.common.config import RunConfig

    block = {"config": "main-dmc", "not_from_paper": ["the task list"]}
    assert RunConfig.from_config({"env": {"name": "spike"}, "figure": block}).figure == block
    assert RunConfig.from_config({"env": {"name": "spike"}}).figure == {}
    with pytest.raises(ValueError, match="figure: expected a mapping"):
        RunConfig.from_config({"env": {"name": "spike"}, "figure": "Fig. 8"})
