"""The paper's experiments as Hydra configs (benchmarks/conf/experiment/<name>.yaml, ``+experiment=<name>``).

Default suite (fast): every config composes with each value of each of its sweep axes, resolves, and
passes the harness's validation (without building the env), and its settings are the paper's where a
test can state them independently (budgets = env frames / action repeat, seeds, factors). Slow suite:
every ``-cpu`` variant runs a few agent steps end to end through run.py's ``run`` at the last value of
each sweep axis (the non-baseline one: Gaussian, oversampling on, L2, the largest reward head, ...).

Configs naming an algorithm whose group (benchmarks/conf/algo/<name>.yaml) is not registered yet
(``tdmpc``: TD-MPC 2022, being added) are skipped with that reason.
"""

from __future__ import annotations

import pathlib

import pytest
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

import benchmark_scripts

ROOT = pathlib.Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"
CONF = BENCH / "conf"
EXPERIMENTS = sorted(p.stem for p in (CONF / "experiment").glob("*.yaml"))
PAPER = [n for n in EXPERIMENTS if not n.endswith("-cpu")]
CPU = [n for n in EXPERIMENTS if n.endswith("-cpu")]
ALGOS = {p.stem for p in (CONF / "algo").glob("*.yaml")}


def _run_module():
    return benchmark_scripts.load("run")


run_mod = _run_module()


def compose_experiment(name: str, *overrides: str):
    run_mod.isolate_config_store()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="config", overrides=[f"+experiment={name}", *overrides], return_hydra_config=True)


def sweep_axes(cfg) -> dict[str, list[str]]:
    params = cfg.hydra.sweeper.get("params") or {}
    return {str(k): [v.strip() for v in str(val).split(",")] for k, val in params.items()}


def algo_of(name: str) -> str:
    """The algo an experiment file (or its parent, for a -cpu variant) overrides, read from the yaml."""
    data = yaml.safe_load((CONF / "experiment" / f"{name}.yaml").read_text())
    for entry in data.get("defaults", []):
        if isinstance(entry, dict) and "override /algo" in entry:
            return entry["override /algo"]
        if isinstance(entry, str) and entry != "_self_" and not entry.startswith(("override", "/")):
            return algo_of(entry)
    raise AssertionError(f"{name}: no algo override")


def skip_unregistered(name: str) -> None:
    algo = algo_of(name)
    if algo not in ALGOS:
        pytest.skip(f"algo {algo!r} is not registered yet (no benchmarks/conf/algo/{algo}.yaml)")


def job(cfg):
    """The job config without Hydra's node, resolved as run.py writes it."""
    out = OmegaConf.masked_copy(cfg, [k for k in cfg if k != "hydra"])
    OmegaConf.to_container(out, resolve=True)
    return out


def test_every_paper_config_has_a_cpu_variant():
    assert PAPER and sorted(f"{n}-cpu" for n in PAPER) == CPU


def check(c) -> None:
    """run.py's validation (algo, env name, smoothing kwargs, run keys; no env built), the DreamerV3
    settings and the replay options, as a run would meet them."""
    from dreamsmooth.backends.common.sparse_sampler import from_config

    run_mod.validate(c, build_env=False)
    if c.algo.name == "dreamer":
        from dreamsmooth.backends.dreamer.agent import model_config

        model_config(c)  # reward_layers/units/loss and every other DreamerV3 override
    from_config(c.get("replay"))


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_experiment_composes_and_validates_at_every_sweep_value(name):
    """Each value of each sweep axis: group axes (smooth=, env=, reward_head=) are composed, value
    axes (smooth.sigma=, algo.reward_loss=, seed=, ...) set on the composed config."""
    skip_unregistered(name)
    cfg = compose_experiment(name)
    axes = sweep_axes(cfg)
    assert "seed" in axes, f"{name}: no seed axis"
    groups = {k: v for k, v in axes.items() if k == "env" or (CONF / k).is_dir()}  # env: generated group
    base = job(cfg)
    check(base)
    for key, values in groups.items():
        for value in values:
            check(job(compose_experiment(name, f"{key}={value}")))
    for key, values in axes.items():
        if key in groups:
            continue
        for value in values:
            c = OmegaConf.create(OmegaConf.to_container(base))
            OmegaConf.update(c, key, yaml.safe_load(value), merge=False)
            check(c)


def _frames_to_steps(env_name: str) -> int:
    from dreamsmooth import envs

    env = envs.make(env_name)
    try:
        return int(getattr(env, "action_repeat", 1) or 1)
    finally:
        env.close()


# the paper's budgets in env frames (Fig. 8 x-axes, Fig. 9 site SVGs), independent of the configs
FRAMES = {"main-robodesk": 24_000_000, "main-hand": 20_000_000, "main-crafter": 6_000_000,
          "oversample": 24_000_000, "loss": 24_000_000, "rewmodel-size-robodesk": 24_000_000,
          "rewmodel-size-hand": 20_000_000, "tdmpc-hand-pixel": 1_200_000, "tdmpc-hand-state": 4_000_000}


@pytest.mark.parametrize("name", sorted(FRAMES))
def test_paper_budget_is_env_frames_over_action_repeat(name):
    skip_unregistered(name)
    cfg = job(compose_experiment(name))
    repeat = {"robodesk": 8}.get(str(cfg.env.name).split("-")[0], 1)  # Table 1: RoboDesk 8, Hand/Crafter 1
    assert cfg.steps * repeat == FRAMES[name]
    if str(cfg.env.name).startswith(("robodesk", "hand")):
        assert _frames_to_steps(str(cfg.env.name)) == repeat


def test_ablation_factors_are_the_papers():
    over = compose_experiment("oversample")
    assert sweep_axes(over)["replay.oversample_sparse"] == ["0.0", "0.5"] and job(over).replay.sparse_threshold == 50
    assert sweep_axes(compose_experiment("loss"))["algo.reward_loss"] == ["twohot", "l1", "l2"]
    sizes = {}
    for head in sweep_axes(compose_experiment("rewmodel-size-robodesk"))["reward_head"]:
        c = job(compose_experiment("rewmodel-size-robodesk", f"reward_head={head}"))
        sizes[head] = (c.algo.reward_layers, c.algo.reward_units)
    assert sizes == {"4x768": (4, 768), "5x1024": (5, 1024), "6x1280": (6, 1280)}
    onesided = job(compose_experiment("crafter-onesided", "smooth=uniform_past"))
    from dreamsmooth import RewardSmoother

    taps = RewardSmoother(**OmegaConf.to_container(onesided.smooth, resolve=True)).kernel
    assert sorted(int(o) for o in taps.offsets) == [-4, -3, -2, -1, 0]  # Uniform[-4, 0]: 5 taps of 1/5


@pytest.mark.parametrize("name", PAPER)
def test_paper_configs_use_three_seeds_paper_preset_and_reference_boundary(name):
    skip_unregistered(name)
    cfg = compose_experiment(name)
    assert sweep_axes(cfg)["seed"] == ["0", "1", "2"]
    c = job(cfg)
    assert c.algo.preset == "paper" and c.smooth.boundary == "reference"


def test_bad_replay_option_is_a_config_error_before_training():
    run_mod.isolate_config_store()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["replay.oversample_sparse=1.5"])
    with pytest.raises(run_mod.ConfigError, match=r"replay.oversample_sparse must be a probability in \[0, 1\), got 1.5"):
        run_mod.validate(cfg, build_env=False)


# ------------------------------------------------------------------------------ slow: cpu variants run
#: per algo: overrides that make a few agent steps reach the update path
FEW_STEPS = {"dreamer": ["algo.prefill=100", "steps=160"], "mbpo": ["algo.learning_starts=100", "steps=160"],
             "tdmpc2": ["algo.seed_steps=100", "steps=160"], "tdmpc": ["algo.seed_steps=100", "steps=160"]}


@pytest.mark.slow
@pytest.mark.parametrize("name", CPU)
def test_cpu_variant_runs_a_few_steps(name, tmp_path):
    skip_unregistered(name)
    cfg = compose_experiment(name)
    point = [f"{k}={v[-1]}" for k, v in sweep_axes(cfg).items()]
    algo = algo_of(name)
    c = job(compose_experiment(name, *point, *FEW_STEPS[algo], "eval_every=160", "eval_episodes=1",
                               "checkpoint_every=160", "progress=false", "plot=false", "logger=csv"))
    final = run_mod.run(c, tmp_path / "run")
    assert final["agent_steps"] >= 160 and final["updates"] > 0
