"""benchmarks/run.py and benchmarks/plot.py.

End-to-end runs go through run.py's real entry point: the config is composed by Hydra from
benchmarks/conf (compose API) and handed to the same ``run(cfg, run_dir)`` that ``main`` calls.
Backends are discovered from benchmarks/conf/algo/*.yaml, so every backend that exists is tested.
"""

from __future__ import annotations

import csv
import importlib.util
import pathlib
import subprocess
import sys

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from dreamsmooth.backends.common import metrics

import benchmark_scripts

ROOT = pathlib.Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"
CONF = BENCH / "conf"


run_mod = benchmark_scripts.load("run")
plot_mod = benchmark_scripts.load("plot")

BACKENDS = sorted(p.stem for p in (CONF / "algo").glob("*.yaml"))
VECTOR_ENV = "dmc-cartpole-balance_sparse"
PIXEL_ENV = "dmc-cartpole-balance_sparse-pixel"


def make_cfg(*overrides: str):
    run_mod.isolate_config_store()  # other test modules imported torchrl.trainers (see its docstring)
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# ------------------------------------------------------------------------------ plot.py
#
# plot.py's inputs come from a real tiny computation written with the real RunLogger and
# save_reward_curves: a 1-D chain walked by a random policy (goal reward +1, wall penalty -0.5,
# labelled sources 1 and 2), with a tabular reward model fit to the (smoothed) rewards.

def _chain_episode(rng, n_states=8, length=40):
    pos, states, raw, source = n_states // 2, [], [], []
    for _ in range(length):
        pos += rng.choice((-1, 1))
        r, s = 0.0, 0
        if pos >= n_states - 1:
            r, s, pos = 1.0, 1, n_states // 2
        elif pos <= 0:
            r, s, pos = -0.5, 2, 1
        states.append(pos if s == 0 else (n_states - 1 if s == 1 else 0))
        raw.append(r)
        source.append(s)
    return np.array(states), np.array(raw, np.float32), np.array(source)


def write_chain_run(run_dir, algo, kernel, seed, iterations=4, **smooth_overrides):
    from dreamsmooth import RewardSmoother
    from dreamsmooth.backends.common import diagnostics
    from dreamsmooth.backends.common.run_logger import RunLogger

    smooth = OmegaConf.load(CONF / "smooth" / f"{kernel}.yaml")
    smooth.update(smooth_overrides)
    cfg = OmegaConf.create({"algo": {"name": algo, "preset": "tiny"}, "env": {"name": "chain", "options": {}},
                            "smooth": smooth, "seed": seed})
    run_dir.mkdir(parents=True)
    (run_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg))
    smoother = RewardSmoother(**OmegaConf.to_container(smooth))
    rng = np.random.default_rng(seed)
    sums, counts = np.zeros(8), np.zeros(8)
    log = RunLogger(run_dir, backends="csv")
    for it in range(1, iterations + 1):
        states, raw, _ = _chain_episode(rng)
        np.add.at(sums, states, smoother(raw))
        np.add.at(counts, states, 1)
        model = sums / np.maximum(counts, 1)
        states, raw, source = _chain_episode(rng)
        predicted = model[states]
        step = it * 40
        diagnostics.save_reward_curves(run_dir, step, 0, raw, smoother(raw), predicted, source)
        log.log(step, {metrics.EVAL_RETURN: float(raw.sum()), metrics.TRAIN_RETURN: float(raw.sum()),
                       metrics.ENV_STEPS: float(2 * step)})
    log.close()


@pytest.fixture
def chain_sweep(tmp_path):
    for algo in ("dreamer", "tdmpc"):
        for kernel in ("none", "gaussian"):
            for seed in (0, 1):
                write_chain_run(tmp_path / "sweep" / algo / f"smooth={kernel},seed={seed}", algo, kernel, seed)
    return tmp_path / "sweep"


def test_plot_two_seed_sweep_writes_all_files(chain_sweep):
    files = plot_mod.make_all(chain_sweep)
    names = sorted(f.name for f in files)
    for stem in ("learning_curves", "reward_curves_chain", "reward_prediction_rates"):
        assert f"{stem}.png" in names and f"{stem}.pdf" in names
        assert (chain_sweep / "plots" / f"{stem}.png").stat().st_size > 10_000
    table = (chain_sweep / "plots" / "final_scores.md").read_text()
    for method in ("DreamerV3", "DreamSmooth-Gaussian", "TD-MPC", "TD-MPC + DreamSmooth-Gaussian"):
        assert f"| chain | {method} |" in table
    assert table.count("| chain |") == 4


def test_plot_table_values_and_labels(chain_sweep, tmp_path):
    runs = plot_mod.find_runs(chain_sweep)
    assert len(runs) == 8
    finals = {}
    for r in runs:
        finals.setdefault(plot_mod.method_label(r.cfg), []).append(r.metrics["eval/return"].iloc[-1])
    table = plot_mod.final_scores_table(runs)
    for method, vals in finals.items():
        assert f"| chain | {method} | {np.median(vals):.4g} (return) | [{min(vals):.4g}, {max(vals):.4g}] | 2 | 160 |" in table
    # a non-default parameter is named; the CLI writes where asked
    write_chain_run(tmp_path / "s5", "dreamer", "gaussian", 0, sigma=5.0)
    (run,) = plot_mod.find_runs(tmp_path / "s5")
    assert plot_mod.method_label(run.cfg) == "DreamSmooth-Gaussian (sigma=5.0)"
    assert plot_mod.main([str(tmp_path / "s5"), "--out", str(tmp_path / "out")]) == 0
    assert (tmp_path / "out" / "learning_curves.pdf").exists()


def test_prediction_rates_match_diagnostics(chain_sweep):
    from dreamsmooth.backends.common import diagnostics

    run = plot_mod.find_runs(chain_sweep)[0]
    files = run.curve_files()
    c = diagnostics.load_reward_curves(files[max(files)][0])
    expected = diagnostics.reward_prediction_rates(c["smoothed"], c["predicted"], c["source"])
    got = plot_mod.prediction_rates(run)
    for sid, (rate, events) in got.items():
        assert rate == expected[f"rate/{sid}"] and events == expected[f"events/{sid}"]


def test_plot_errors_on_empty_dir(tmp_path):
    with pytest.raises(FileNotFoundError, match="no runs"):
        plot_mod.make_all(tmp_path)


# ------------------------------------------------------------------------------ validation

needs_backend = pytest.mark.skipif(not BACKENDS, reason="no backend config in benchmarks/conf/algo")
ANY_BACKEND = BACKENDS[0] if BACKENDS else None

BAD_CONFIGS = [
    (["env.name=no-such-env"], r"env\.name: unknown environment 'no-such-env'; allowed values: .*hand-pixel"),
    (["smooth.sigma=0"], r"smooth: sigma .* > 0"),
    (["smooth.sigma=-1"], r"smooth: sigma .* > 0"),
    (["smooth=ema", "smooth.alpha=1.5"], r"smooth: alpha .*\(0, 1\)"),
    (["smooth.kernel=box"], r"smooth: .*box"),
    (["smooth=uniform", "smooth.delta=0"], r"smooth: delta .* integer >= 1"),
    (["steps=0"], r"steps: must be an integer >= 1"),
    (["eval_every=-5"], r"eval_every: must be an integer >= 1"),
    (["device=tpu"], r"device: 'tpu'.*allowed values: auto, cpu, cuda"),
    (["logger=foo"], r"logger: unknown backend\(s\) \['foo'\]; allowed values"),
    (["algo.entry=no_such_module:train"], r"algo\.entry: cannot import 'no_such_module'"),
    ([f"env={VECTOR_ENV}", "++algo.observations=[pixels]"],
     r"env: .* provides observations \['observation'\], but algo .* accepts algo\.observations = \['pixels'\]"),
    ([f"env={PIXEL_ENV}", "++algo.observations=[observation]"],
     r"env: .* provides observations \['pixels'\], but algo .* accepts algo\.observations = \['observation'\]"),
    (["++algo.observations=[rgb]"], r"algo\.observations: unknown \['rgb'\]; allowed values: observation, pixels"),
]
if importlib.util.find_spec("wandb") is None:
    BAD_CONFIGS.append((["logger=[tensorboard,wandb]"], r"logger: 'wandb' needs the wandb package"))
if not torch.cuda.is_available():
    BAD_CONFIGS.append((["device=cuda"], r"device: 'cuda' requested but CUDA is not available"))


@needs_backend
@pytest.mark.parametrize("overrides,match", BAD_CONFIGS, ids=[" ".join(o) for o, _ in BAD_CONFIGS])
def test_bad_config_fails_before_training(tmp_path, overrides, match):
    cfg = make_cfg(f"algo={ANY_BACKEND}", *overrides)
    with pytest.raises(run_mod.ConfigError, match=match):
        run_mod.run(cfg, tmp_path / "run")
    assert not (tmp_path / "run").exists()


@needs_backend
@pytest.mark.parametrize("group", ["algo", "env", "smooth"])
def test_unknown_group_option_lists_allowed_values(group):
    from hydra.errors import MissingConfigException

    with pytest.raises(MissingConfigException, match=f"Available options in '{group}'"):
        make_cfg(f"{group}=no-such-option")


@needs_backend
def test_every_env_name_is_a_config_option():
    from hydra.core.global_hydra import GlobalHydra

    from dreamsmooth import envs

    run_mod.isolate_config_store()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        options = set(GlobalHydra.instance().config_loader().get_group_options("env"))
    assert set(envs.names()) <= options
    assert options - set(envs.names()) == {p.stem for p in (CONF / "env").glob("*.yaml")} - set(envs.names())
    for name in ("hand-pixel", VECTOR_ENV, PIXEL_ENV):
        cfg = make_cfg(f"algo={ANY_BACKEND}", f"env={name}")
        assert cfg.env.name == name and dict(cfg.env.options) == {}


def test_smooth_defaults_are_the_papers():
    # ema's alpha is resolved per env by run.py (tests/test_paper_smoothing.py checks the taps)
    expected = {"none": {}, "gaussian": {"sigma": 3.0}, "uniform": {"delta": 9}, "uniform_past": {"delta": 4},
                "uniform_future": {"delta": 4}, "ema": {"alpha": "auto"}}
    from dreamsmooth import RewardSmoother

    for kernel, params in expected.items():
        cfg = OmegaConf.load(CONF / "smooth" / f"{kernel}.yaml")
        assert cfg.kernel == kernel and {k: cfg[k] for k in params} == params
        if kernel == "ema":
            cfg.alpha = 0.33
        RewardSmoother(**OmegaConf.to_container(cfg))


@needs_backend
def test_run_dir_holding_another_run_is_refused(tmp_path):
    run_mod.prepare_run_dir(make_cfg(f"algo={ANY_BACKEND}", "seed=1"), tmp_path)
    assert run_mod.prepare_run_dir(make_cfg(f"algo={ANY_BACKEND}", "seed=1", "steps=77"), tmp_path)
    with pytest.raises(run_mod.ConfigError, match=r"seed: 1 -> 2; smooth\.sigma: 3\.0 -> 5\b"):
        run_mod.prepare_run_dir(make_cfg(f"algo={ANY_BACKEND}", "seed=2", "smooth.sigma=5"), tmp_path)
    # the replay options change what is sampled, so they are part of a run's identity too
    with pytest.raises(run_mod.ConfigError, match=r"replay\.oversample_sparse: 0\.0 -> 0\.5"):
        run_mod.prepare_run_dir(make_cfg(f"algo={ANY_BACKEND}", "seed=1", "replay.oversample_sparse=0.5"), tmp_path)


@needs_backend
def test_cli_reports_config_error(tmp_path):
    proc = subprocess.run([sys.executable, str(BENCH / "run.py"), f"algo={ANY_BACKEND}", "smooth.sigma=0",
                           f"hydra.run.dir={tmp_path / 'run'}"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "config error: smooth: sigma" in proc.stderr
    assert not (tmp_path / "run").exists()  # no stub run dir (Hydra's .hydra/ and log) is left


# ------------------------------------------------------------------------------ end to end

TINY = ["steps=300", "eval_every=150", "checkpoint_every=150", "eval_episodes=1", "progress=false", "threads=1"]


def _e2e_cases():
    cases = []
    for algo in BACKENDS:
        accepts = OmegaConf.load(CONF / "algo" / f"{algo}.yaml").get("observations") or ["observation", "pixels"]
        envs = [VECTOR_ENV] + ([PIXEL_ENV] if "pixels" in accepts else [])  # e.g. MBPO: state only
        for env in envs:
            for smooth in ("none", "gaussian", "ema"):
                fast = env == VECTOR_ENV and smooth == "gaussian"
                cases.append(pytest.param(algo, env, smooth, id=f"{algo}-{env}-{smooth}",
                                          marks=() if fast else pytest.mark.slow))
    return cases


@pytest.mark.parametrize("algo,env,smooth", _e2e_cases())
def test_tiny_run_writes_results_and_resumes(tmp_path, algo, env, smooth):
    from dreamsmooth.backends.common import checkpoint

    run_dir = tmp_path / "run"
    overrides = [f"algo={algo}", f"env={env}", f"smooth={smooth}", *TINY]
    final = run_mod.run(make_cfg(*overrides), run_dir)
    assert final and all(isinstance(v, float) for v in final.values())
    saved = OmegaConf.load(run_dir / "config.yaml")
    assert saved.env.name == env and saved.smooth.kernel == smooth and saved.algo.name == algo
    rows = _rows(run_dir / "metrics.csv")
    assert rows and max(int(r["step"]) for r in rows) == 300
    evals = [r for r in rows if r.get(metrics.EVAL_RETURN)]
    assert len(evals) >= 2
    curves = sorted((run_dir / "curves").glob("*.npz"))
    assert curves
    c = np.load(curves[-1])
    assert set(c.files) >= {"raw", "smoothed", "predicted", "source"} and len(c["raw"]) > 0
    assert checkpoint.load(run_dir)["step"] == 300
    assert (run_dir / "results.md").exists() and (run_dir / "plots" / "learning_curves.png").exists()

    # second start, same budget: resumes from the checkpoint at 300, nothing before it changes
    run_mod.run(make_cfg(*overrides), run_dir)
    starts = (run_dir / "starts.log").read_text().splitlines()
    assert len(starts) == 2 and "resumed=True" in starts[1]
    first = starts[1].split("first_step=")[1].split()[0]
    assert first == "None" or int(first) >= 300, starts[1]  # a restart would report early steps
    assert checkpoint.load(run_dir)["step"] == 300
    _same_rows_before(rows, _rows(run_dir / "metrics.csv"), 300)

    # third start, larger budget: continues from 300 to 450
    run_mod.run(make_cfg(f"algo={algo}", f"env={env}", f"smooth={smooth}", "steps=450", *TINY[1:]), run_dir)
    starts = (run_dir / "starts.log").read_text().splitlines()
    assert len(starts) == 3 and "resumed=True" in starts[2]
    assert int(starts[2].split("first_step=")[1].split()[0]) >= 300, starts[2]
    rows3 = _rows(run_dir / "metrics.csv")
    _same_rows_before(rows, rows3, 300)
    assert max(int(r["step"]) for r in rows3) == 450
    assert checkpoint.load(run_dir)["step"] == 450


def _same_rows_before(old, new, step):
    """Rows logged before ``step`` are kept as they were (new columns may have been added)."""
    header = list(new[0])
    assert [r for r in new if int(r["step"]) < step] == [
        {k: r.get(k, "") for k in header} for r in old if int(r["step"]) < step]


@pytest.mark.slow
@needs_backend
def test_cli_sweep_through_joblib_then_plot(tmp_path):
    """`run.py -m` over two seeds and two smoothings (joblib launcher), then plot.py on the sweep."""
    sweep = tmp_path / "sweep"
    cmd = [sys.executable, str(BENCH / "run.py"), "-m", f"algo={ANY_BACKEND}", f"env={VECTOR_ENV}",
           "smooth=none,gaussian", "seed=0,1", *TINY, f"hydra.sweep.dir={sweep}", "hydra.launcher.n_jobs=2"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=3000)
    assert proc.returncode == 0, proc.stderr[-3000:]
    runs = plot_mod.find_runs(sweep)
    assert len(runs) == 4 and {(r.kernel, r.seed) for r in runs} == {(k, s) for k in ("none", "gaussian") for s in (0, 1)}
    assert all(r.path.is_relative_to(sweep / ANY_BACKEND / VECTOR_ENV) for r in runs)
    proc = subprocess.run([sys.executable, str(BENCH / "plot.py"), str(sweep)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for stem in ("learning_curves", f"reward_curves_{VECTOR_ENV}", "reward_prediction_rates"):
        assert (sweep / "plots" / f"{stem}.png").exists() and (sweep / "plots" / f"{stem}.pdf").exists()
    assert (sweep / "plots" / "final_scores.md").read_text().count(f"| {VECTOR_ENV} |") == 2


@pytest.mark.slow
@needs_backend
def test_cli_submitit_local_sweep_and_resume(tmp_path):
    """The submitit launcher (as on SLURM, but local): a job runs in a fresh process; running
    the same sweep again with a larger budget resumes it."""
    sweep = tmp_path / "sweep"
    base = [sys.executable, str(BENCH / "run.py"), "-m", "hydra/launcher=submitit_local", "hydra.launcher.timeout_min=30",
            f"algo={ANY_BACKEND}", f"env={VECTOR_ENV}", "seed=0", *TINY[1:], f"hydra.sweep.dir={sweep}"]
    for steps in (300, 450):
        proc = subprocess.run([*base, f"steps={steps}"], capture_output=True, text=True, timeout=3000)
        assert proc.returncode == 0, proc.stderr[-3000:]
    (run,) = plot_mod.find_runs(sweep)
    starts = (run.path / "starts.log").read_text().splitlines()
    assert len(starts) == 2 and "resumed=True" in starts[1] and int(starts[1].split("first_step=")[1].split()[0]) >= 300
    assert (run.path / "plots" / "learning_curves.png").exists()


# ------------------------------------------------------------------------------ harness UX

def test_unknown_group_option_is_one_line_with_the_closest_names():
    line = run_mod.unknown_choice(["algo=dreamer", "env=dmc-walker-wlak", "seed=1"])
    assert "\n" not in line and line.startswith("config error: env=dmc-walker-wlak is not an option")
    assert "closest dmc-* tasks: dmc-walker-walk" in line and "python benchmarks/run.py --list env" in line
    # sweep lists check every item; known choices and other keys pass
    assert "smooth=gausian" in run_mod.unknown_choice(["-m", "smooth=none,gausian"])
    assert "closest: gaussian" in run_mod.unknown_choice(["smooth=gausian"])
    assert run_mod.unknown_choice(["env=hand", "smooth=ema,none", "env.name=dmc-fish-swim", "steps=5"]) is None
    assert set(run_mod.group_options("smooth")) == {p.stem for p in (CONF / "smooth").glob("*.yaml")}


def test_cli_unknown_env_and_help(tmp_path):
    proc = subprocess.run([sys.executable, str(BENCH / "run.py"), "env=nonexistent",
                           f"hydra.run.dir={tmp_path / 'run'}"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "env=nonexistent is not an option (closest: " in lines[0], proc.stderr[-2000:]
    assert not (tmp_path / "run").exists()
    proc = subprocess.run([sys.executable, str(BENCH / "run.py"), "--help"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    head = proc.stdout.split("== Configuration groups ==")[0]
    for key in ("algo=", "env=", "smooth=", "steps=", "seed=", "device="):
        assert key in head, key
    assert len(head.splitlines()) < 20
    proc = subprocess.run([sys.executable, str(BENCH / "run.py"), "--list", "smooth"], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0 and "gaussian" in proc.stdout.split()


def test_stub_run_dir_is_removed_but_runs_are_kept(tmp_path):
    stub = tmp_path / "runs" / "algo" / "env" / "default"
    (stub / ".hydra").mkdir(parents=True)
    (stub / ".hydra" / "config.yaml").write_text("a: 1\n")
    (stub / "run.log").write_text("")
    (tmp_path / "runs" / "algo" / "other").mkdir()
    assert run_mod.remove_stub_run_dir(stub, stop_at=tmp_path)
    assert not (tmp_path / "runs" / "algo" / "env").exists() and (tmp_path / "runs" / "algo" / "other").exists()
    real = tmp_path / "real"
    (real / ".hydra").mkdir(parents=True)
    (real / "config.yaml").write_text("seed: 0\n")
    assert not run_mod.remove_stub_run_dir(real, stop_at=tmp_path) and real.exists()
    other = tmp_path / "notes"
    other.mkdir()
    (other / "todo.txt").write_text("x")
    assert not run_mod.remove_stub_run_dir(other, stop_at=tmp_path) and (other / "todo.txt").exists()


def _set_preset(run_dir, preset):
    cfg = OmegaConf.load(run_dir / "config.yaml")
    cfg.algo.preset = preset
    (run_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg))


def test_final_scores_table_gives_the_last_evaluations_prediction_rate(tmp_path):
    from dreamsmooth.backends.common.run_logger import RunLogger

    # three seeds whose last evaluation predicted 20%, 90% and 50% of the events (an earlier
    # evaluation had other rates; a later training row logs none), and one method that logs no rates
    for seed, (early, last) in enumerate(((0.7, 0.2), (0.1, 0.9), (0.0, 0.5))):
        write_chain_run(tmp_path / "runs" / f"g{seed}", "dreamer", "gaussian", seed)
        log = RunLogger(tmp_path / "runs" / f"g{seed}", backends="csv")
        log.log(200, {metrics.EVAL_RETURN: 1.0, metrics.rate_key("all"): early})
        log.log(240, {metrics.EVAL_RETURN: 2.0, metrics.rate_key("all"): last})
        log.log(260, {metrics.TRAIN_RETURN: 3.0})
        log.close()
    write_chain_run(tmp_path / "runs" / "n0", "dreamer", "none", 0)
    table = plot_mod.final_scores_table(plot_mod.find_runs(tmp_path / "runs"))
    rows = {ln.split("|")[2].strip(): ln.split("|")[7].strip() for ln in table.splitlines()[2:]}
    assert rows == {"DreamSmooth-Gaussian": "0.50 [0.20, 0.90]", "DreamerV3": "n/a"}


def test_plot_groups_by_every_differing_key_except_the_seed(tmp_path):
    root = tmp_path / "runs"
    # two seed-0 runs that differ in the preset: two lines of n=1, not "2 seeds"
    write_chain_run(root / "a", "dreamer", "gaussian", 0)
    write_chain_run(root / "b", "dreamer", "gaussian", 0)
    _set_preset(root / "b", "paper")
    # seeds 0 and 1 of one config (differing only in the ignored device key): one line of n=2
    write_chain_run(root / "c0", "tdmpc", "none", 0)
    write_chain_run(root / "c1", "tdmpc", "none", 1)
    for name, device in (("c0", "cpu"), ("c1", "cuda")):
        cfg = OmegaConf.load(root / name / "config.yaml")
        cfg.device = device
        (root / name / "config.yaml").write_text(OmegaConf.to_yaml(cfg))
    methods = plot_mod._methods(plot_mod.find_runs(root))
    assert {k: len(v) for k, v in methods.items()} == {
        # the default preset (conf/algo/dreamer.yaml: tiny) is not named, the other one is
        "DreamSmooth-Gaussian [algo.preset=paper]": 1, "DreamSmooth-Gaussian": 1, "TD-MPC": 2}
    table = plot_mod.final_scores_table(plot_mod.find_runs(root))
    assert "| chain | DreamSmooth-Gaussian [algo.preset=paper] |" in table and "| chain | TD-MPC |" in table
    assert [ln.split("|")[5].strip() for ln in table.splitlines()[2:]] == ["1", "1", "2"]


def test_plot_cli_empty_or_missing_dir_is_one_line(tmp_path, capsys):
    for root in (tmp_path, tmp_path / "missing"):
        assert plot_mod.main([str(root)]) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("plot.py: no runs"), err


def test_learning_curves_title_promises_shading_only_with_seeds():
    assert "min-max" not in plot_mod.learning_curves_title([1, 1])
    assert "n=1" in plot_mod.learning_curves_title([1])
    assert "where n > 1" in plot_mod.learning_curves_title([1, 3])
    assert plot_mod.learning_curves_title([2, 3]) == "Learning curves (median over seeds, min-max shaded)"


def test_prediction_rate_labels_do_not_overlap_the_legend():
    data = {"chain": {f"method {i}": [{1: (1.0, 3), 2: (0.95, 4), 3: (0.5, 2)}] * 2 for i in range(4)}}
    fig = plot_mod.prediction_rates_figure(data, {f"method {i}": f"C{i}" for i in range(4)})
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    (ax,) = [a for a in fig.axes if a.get_visible()]
    legend = ax.get_legend().get_window_extent(renderer)
    texts = [t.get_window_extent(renderer) for t in ax.texts]
    bars = [p.get_window_extent(renderer) for p in ax.patches]
    assert len(texts) == 12 and len(bars) >= 12
    assert not any(legend.overlaps(b) for b in texts + bars)
    assert all("(n=2)" in t.get_text() for t in ax.get_legend().get_texts())
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_dense_events_are_ticks_not_markers(tmp_path, monkeypatch):
    from matplotlib.collections import PathCollection

    from dreamsmooth.backends.common import diagnostics

    assert not plot_mod.events_are_dense(np.r_[np.zeros(297), [1, 2, 1]])
    assert plot_mod.events_are_dense(np.tile([0, 1], 150))
    figures = []
    monkeypatch.setattr(plot_mod, "_save", lambda fig, out, stem: figures.append(fig) or [])
    for name, source in (("dense", np.tile([0, 1], 100)), ("sparse", np.r_[np.zeros(197), [1, 0, 1]])):
        run_dir = tmp_path / name
        write_chain_run(run_dir, "dreamer", "none", 0, iterations=1)
        raw = source.astype(np.float32)
        diagnostics.save_reward_curves(run_dir, 10_000, 0, raw, raw, raw * 0.5, source.astype(np.int64))
        plot_mod.plot_reward_curves(plot_mod.find_runs(run_dir), tmp_path)
    dense_ax, sparse_ax = (f.axes[0] for f in figures)
    assert not [c for c in dense_ax.collections if isinstance(c, PathCollection)]
    ticks = [ln for ln in dense_ax.lines if ln.get_marker() == "|"]
    # drawn in axes coordinates along the bottom (events at 0.015, missed events in red at 0.05),
    # not at the reward values on the curves
    assert ticks and all(ln.get_transform() != dense_ax.transData for ln in ticks)
    assert any(np.allclose(ln.get_ydata(), 0.015) for ln in ticks)
    assert all(np.allclose(ln.get_ydata(), 0.015) or np.allclose(ln.get_ydata(), 0.05) for ln in ticks)
    assert [c for c in sparse_ax.collections if isinstance(c, PathCollection)]


def test_score_axis_names_the_env_task_metric():
    assert plot_mod.score_label("robodesk-pixel") == "tasks completed"
    assert plot_mod.score_label("hand") == "goals completed"
    assert plot_mod.score_label("crafter") == "Crafter score (%)"
    assert plot_mod.score_label("chain") == "task score"  # not a dreamsmooth env
