"""benchmarks/reward_prediction.py: the rates against hand-made episodes (references written out
here, step by step), and tiny end-to-end runs on the ``spike`` env through the Hydra config."""

from __future__ import annotations

import csv
import math
import pathlib

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

import benchmark_scripts

ROOT = pathlib.Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"
CONF = BENCH / "conf"

torch.set_num_threads(1)


harness = benchmark_scripts.load("run")
rp = benchmark_scripts.load("reward_prediction")


# ------------------------------------------------------------------------------ references

def ref_hit(pred: float, target: float) -> bool:
    """The paper's rule for one step: positive target -> pred > target / 2; negative -> pred <
    target / 2; a zero target is never predicted."""
    if target > 0:
        return pred > target / 2
    if target < 0:
        return pred < target / 2
    return False


def ref_within_k(target, pred, k):
    n = len(target)
    return [any(ref_hit(pred[j], target[t]) for j in range(max(0, t - k), min(n, t + k + 1))) for t in range(n)]


# ------------------------------------------------------------------------------ rates

def test_hits_within_k_matches_reference_on_random_arrays():
    rng = np.random.default_rng(0)
    for _ in range(50):
        n = int(rng.integers(1, 30))
        target = rng.choice([0.0, 1.0, -0.5, 2.0], size=n)
        pred = rng.normal(0, 1, size=n)
        for k in (0, 1, 3, 40):
            assert rp.hits_within_k(target, pred, k).tolist() == ref_within_k(target, pred, k)


def test_hits_within_k_rejects_bad_arguments():
    with pytest.raises(ValueError, match="within_k"):
        rp.hits_within_k([1.0], [1.0], -1)
    with pytest.raises(ValueError, match="differ in length"):
        rp.hits_within_k([1.0, 0.0], [1.0], 0)


def test_episode_rates_hand_made_two_sources():
    # source names as an env with two sparse sources labels them; id 0 = no event
    names = ["none", "goal", "wall"]
    ep1 = dict(target=[0.0, 1.0, 0.0, 0.0, -0.5, 0.0],
               predicted=[0.0, 0.6, 0.0, 0.0, -0.1, -0.3],   # goal hit at step 1; wall missed at 4, -0.3 at 5
               source=[0, 1, 0, 0, 2, 0])
    ep2 = dict(target=[0.0, 0.0, 1.0, 0.0],
               predicted=[0.9, 0.0, 0.2, 0.0],               # goal at 2 missed; 0.9 two steps early
               source=[0, 0, 1, 0])
    rows = {r["source"]: r for r in rp.episode_rates([ep1, ep2], k=2, source_names=names)}
    assert set(rows) == {"goal", "wall", "all"}
    assert rows["goal"]["events"] == 2 and rows["goal"]["rate"] == 0.5
    assert rows["goal"]["rate_within_k"] == 1.0          # ep2: 0.9 at step 0 is within 2 of step 2
    assert rows["wall"]["events"] == 1 and rows["wall"]["rate"] == 0.0
    assert rows["wall"]["rate_within_k"] == 1.0          # -0.3 at step 5 < -0.25, one step after 4
    assert rows["all"]["events"] == 3 and rows["all"]["rate"] == pytest.approx(1 / 3)
    assert rows["all"]["rate_within_k"] == 1.0
    # false positives: threshold = half the median |target| over the events (median of 1, 0.5, 1 = 1)
    negative_errors = [0, 0, 0, 0.3, 0.9, 0, 0]  # ep1 steps 0, 2, 3, 5; ep2 steps 0, 1, 3
    fp = sum(e > 0.5 for e in negative_errors) / len(negative_errors)
    assert rows["all"]["false_positive_rate"] == pytest.approx(fp) == pytest.approx(1 / 7)
    assert all(r["false_positive_rate"] == rows["all"]["false_positive_rate"] for r in rows.values())
    errs = [0, 0.4, 0, 0, 0.4, 0.3, 0.9, 0, 0.8, 0]
    assert rows["all"]["reward_mse"] == pytest.approx(np.mean(np.square(errs)))
    assert rows["all"]["event_mse"] == pytest.approx(np.mean(np.square([0.4, 0.4, 0.8])))


def test_episode_rates_single_source_env_gives_all_only():
    ep = dict(target=[0.0, 0.2, 0.4, 0.2, 0.0], predicted=[0.0, 0.05, 0.3, 0.0, 0.0], source=[0, 0, 1, 0, 0])
    rows = rp.episode_rates([ep], k=0, source_names=["none", "reward_above_threshold"])
    assert [r["source"] for r in rows] == ["all"]
    assert rows[0]["events"] == 1 and rows[0]["rate"] == 1.0 and rows[0]["rate_within_k"] == 1.0
    # smoothed target: the non-event steps carry target mass; threshold 0.5 * 0.4 = 0.2
    assert rows[0]["false_positive_rate"] == pytest.approx(0.0)


def test_episode_rates_no_events_is_nan():
    rows = rp.episode_rates([dict(target=[0.0, 0.0], predicted=[0.1, 0.0], source=[0, 0])], k=1,
                            source_names=["none", "x"])
    assert rows[0]["events"] == 0 and math.isnan(rows[0]["rate"]) and math.isnan(rows[0]["rate_within_k"])


def test_is_reward_loss_names():
    assert rp.is_reward_loss("reward_loss") and rp.is_reward_loss("train/reward_loss")
    for other in ("wm/reward_loss", "loss_reward", "model/holdout_loss", "model_loss", "critic_loss",
                  "actor/imag_reward_mean"):
        assert not rp.is_reward_loss(other), other


# ------------------------------------------------------------------------------ end to end

SMALL_MBPO = ["algo.ensemble_size=3", "algo.num_elites=2", "algo.model_hidden=16", "algo.max_model_epochs=3",
              "algo.model_batch_size=32", "algo.max_holdout=200", "algo.model_train_every=20",
              "algo.rollout_batch_size=16", "algo.sac_hidden=16", "algo.batch_size=16"]


def make_cfg(*overrides: str):
    harness.isolate_config_store()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="reward_prediction", overrides=list(overrides))


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_end_to_end_on_spike_and_summary(tmp_path):
    dirs = []
    for smooth, extra in (("none", ()), ("gaussian", ()), ("none", ("algo.model_nll_beta=0.5",))):
        cfg = make_cfg("algo=mbpo", "env=spike", f"smooth={smooth}", "episodes=6", "heldout=2", "updates=40",
                       "+env.options.length=30", *SMALL_MBPO, *extra)
        run_dir = tmp_path / (smooth + "".join(extra))
        rows = rp.study(cfg, run_dir)
        dirs.append(run_dir)
        assert [r["source"] for r in rows] == ["all"]  # spike has one sparse source
        csv_rows = _rows(run_dir / "rates.csv")
        assert list(csv_rows[0])[:len(rp.COLUMNS)] == list(rp.COLUMNS)
        r = csv_rows[0]
        assert (r["algo"], r["env"], r["smooth"], r["seed"]) == ("mbpo", "spike", smooth, "0")
        # held-out events equal the labelled target hits of the held-out random episodes
        saved = np.load(run_dir / "heldout_rewards.npz")
        events = sum(int((saved[f"source_{i}"] > 0).sum()) for i in range(2))
        assert int(r["events"]) == events
        assert all(len(saved[f"raw_{i}"]) == 30 for i in range(2))
        if smooth == "none":
            assert all(np.array_equal(saved[f"raw_{i}"], saved[f"target_{i}"]) for i in range(2))
        else:  # the held-out target is the smoothed raw reward (the run's smoother)
            from dreamsmooth import RewardSmoother

            sm = RewardSmoother(**OmegaConf.to_container(cfg.smooth))
            for i in range(2):
                assert np.allclose(saved[f"target_{i}"], sm(saved[f"raw_{i}"]))
        assert (run_dir / "results.md").exists() and (run_dir / "plots" / "reward_prediction_rates.png").exists()
    # the same data for both kernels (data_seed), so the same held-out events
    assert _rows(dirs[0] / "rates.csv")[0]["events"] == _rows(dirs[1] / "rates.csv")[0]["events"]
    out = rp.summarize(tmp_path)
    text = out.read_text()
    # a run with another algo setting is its own row (never pooled with the default's seeds)
    assert "| mbpo | spike | random | 40 | gaussian |  | all | 1 |" in text
    assert "| mbpo | spike | random | 40 | none | algo.model_nll_beta=None | all | 1 |" in text
    assert "| mbpo | spike | random | 40 | none | algo.model_nll_beta=0.5 | all | 1 |" in text
    summary_rows = _rows(tmp_path / "rates.csv")
    assert len(summary_rows) == 3
    assert sorted(r["settings"] for r in summary_rows) == ["", "algo.model_nll_beta=0.5", "algo.model_nll_beta=None"]
    assert (tmp_path / "plots" / "reward_prediction_rates.png").exists()


def test_summary_keeps_runs_of_one_config_on_other_episodes_apart(tmp_path):
    """Two runs of one config on the same episodes pool as seeds; a third whose held-out episodes
    differ (here its saved raw rewards are changed, as another draw of the data would) is its own row."""
    import shutil

    cfg = make_cfg("algo=mbpo", "env=spike", "smooth=none", "episodes=6", "heldout=2", "updates=20",
                   "+env.options.length=30", *SMALL_MBPO)
    rp.study(cfg, tmp_path / "a")
    rp.study(cfg, tmp_path / "b")
    assert rp.heldout_fingerprint(tmp_path / "a") == rp.heldout_fingerprint(tmp_path / "b") != ""
    rows = rp.rows_by_run([tmp_path / "a", tmp_path / "b"])
    assert [r["settings"] for r in rows] == ["", ""]
    shutil.copytree(tmp_path / "b", tmp_path / "c")
    saved = dict(np.load(tmp_path / "c" / "heldout_rewards.npz"))
    saved["raw_0"] = saved["raw_0"] + 1.0
    np.savez(tmp_path / "c" / "heldout_rewards.npz", **saved)
    rows = rp.rows_by_run([tmp_path / d for d in "abc"])
    tags = [r["settings"] for r in rows]
    assert tags[0] == tags[1] == f"held-out data {rp.heldout_fingerprint(tmp_path / 'a')}"
    assert tags[2] == f"held-out data {rp.heldout_fingerprint(tmp_path / 'c')}" != tags[0]
    # the controller's keys say nothing about random data: a run whose config predates them pools
    # with the others, while another value of a key that does apply still splits the rows
    shutil.rmtree(tmp_path / "c")
    old = OmegaConf.load(tmp_path / "b" / "config.yaml")
    for key in ("script_noise", "script_version"):
        old.pop(key)
    OmegaConf.save(old, tmp_path / "b" / "config.yaml")
    assert [r["settings"] for r in rp.rows_by_run([tmp_path / "a", tmp_path / "b"])] == ["", ""]
    old.data_seed = 1  # as if run on other episodes: not a seed of the same config
    OmegaConf.save(old, tmp_path / "b" / "config.yaml")
    assert [r["settings"] for r in rp.rows_by_run([tmp_path / "a", tmp_path / "b"])] != ["", ""]


def test_measure_at_gives_the_rates_of_shorter_runs_and_leaves_the_final_rows_unchanged(tmp_path):
    # DreamerV3: its reward prediction samples posteriors, so it draws from the global random state
    base = ["algo=dreamer", "algo.preset=tiny", "env=spike", "smooth=gaussian", "episodes=6", "heldout=2",
            "+env.options.length=30"]
    keep = ("source", "events", "rate", "rate_within_k", "false_positive_rate", "reward_mse", "event_mse")

    def table(path, updates=None):
        return [tuple(r[c] for c in keep) for r in _rows(path) if updates is None or r["updates"] == str(updates)]

    rp.study(make_cfg(*base, "updates=12", "measure_at=[4,8]"), tmp_path / "curve")
    rp.study(make_cfg(*base, "updates=12"), tmp_path / "plain")
    rp.study(make_cfg(*base, "updates=8"), tmp_path / "short")
    curve = tmp_path / "curve" / "rates_by_updates.csv"
    assert sorted({r["updates"] for r in _rows(curve)}, key=int) == ["4", "8", "12"]
    # measuring in the middle does not change what the run goes on to do ...
    assert table(tmp_path / "curve" / "rates.csv") == table(tmp_path / "plain" / "rates.csv")
    assert table(curve, 12) == table(tmp_path / "plain" / "rates.csv")
    # ... and the point at 8 updates is what an 8-update run measures
    assert table(curve, 8) == table(tmp_path / "short" / "rates.csv")
    assert not (tmp_path / "plain" / "rates_by_updates.csv").exists()
    mid, short = np.load(tmp_path / "curve" / "heldout_rewards_updates8.npz"), np.load(tmp_path / "short" / "heldout_rewards.npz")
    assert sorted(mid.files) == sorted(short.files) and all(np.array_equal(mid[k], short[k]) for k in mid.files)
    text = rp.summarize(tmp_path).read_text()
    assert "## Rate against updates" in text and (tmp_path / "plots" / "rate_by_updates.png").exists()
    # a run of another length pools with this one at the point both measured (its final count is the
    # curve's axis, not a setting), while the final-rate table keeps the two lengths in their own rows
    rp.study(make_cfg(*base, "updates=8", "measure_at=[4]"), tmp_path / "curve8")
    dirs = rp.find_run_dirs(tmp_path)
    at4 = [r for r in rp.rows_by_run(dirs, "rates_by_updates.csv") if r["updates"] == "4" and r["source"] == "all"]
    assert len(at4) == 2 and {r["method"] for r in at4} == {"DreamSmooth-Gaussian"}
    assert all(r["settings"] == "" for r in at4)
    finals = [r for r in rp.rows_by_run(dirs) if r["source"] == "all"]
    assert sorted((int(r["updates"]), r["settings"]) for r in finals) == [(8, ""), (8, ""), (12, ""), (12, "")]
    table_rows = [line for line in rp.summary_table(finals).splitlines() if "| all |" in line]
    assert [line.split(" | ")[3] for line in table_rows] == ["8", "12"]
    for bad in ("measure_at=[0]", "measure_at=[12]", "measure_at=5", "measure_at=[2.5]"):
        with pytest.raises(harness.ConfigError, match="measure_at"):
            rp.study(make_cfg(*base, "updates=12", bad), tmp_path / "bad")


def test_data_from_a_run_dir_uses_its_raw_rewards(tmp_path):
    from dreamsmooth.backends import registry

    small = OmegaConf.from_dotlist(SMALL_MBPO).algo
    train_cfg = OmegaConf.create(dict(
        algo={"name": "mbpo", "preset": "tiny", "learning_starts": 100, "collect_steps": 10, "update_ratio": 0.5,
              **OmegaConf.to_container(small)},
        env={"name": "spike", "options": {"length": 30}}, smooth={"kernel": "gaussian", "sigma": 2.0}, seed=0,
        steps=200, eval_every=200, eval_episodes=1, checkpoint_every=200, device="cpu", logger="csv", threads=1))
    registry.train_fn("mbpo")(train_cfg, tmp_path / "src")
    cfg = make_cfg("algo=mbpo", "env=spike", "smooth=none", f"data={tmp_path / 'src'}", "episodes=5", "heldout=2",
                   "updates=20", "+env.options.length=30", *SMALL_MBPO)
    rp.study(cfg, tmp_path / "study")
    saved = np.load(tmp_path / "study" / "heldout_rewards.npz")
    for i in range(2):  # raw 0/1 rewards (not the source run's Gaussian-smoothed ones), 30 steps
        assert set(np.unique(saved[f"raw_{i}"])) <= {0.0, 1.0} and len(saved[f"raw_{i}"]) == 30
        assert np.array_equal(saved[f"raw_{i}"] > 0, saved[f"source_{i}"] > 0)
    with pytest.raises(ValueError, match="complete episodes"):
        rp.study(make_cfg("algo=mbpo", "env=spike", f"data={tmp_path / 'src'}", "episodes=500", "heldout=2",
                          "updates=1", "+env.options.length=30", *SMALL_MBPO), tmp_path / "too_many")


@pytest.fixture(scope="module")
def spike30_run(tmp_path_factory):
    """A tiny MBPO run on spike with env option length=30 (its checkpoint records its identity)."""
    from dreamsmooth.backends import registry

    src = tmp_path_factory.mktemp("spike30") / "src"
    small = OmegaConf.to_container(OmegaConf.from_dotlist(SMALL_MBPO).algo)
    registry.train_fn("mbpo")(OmegaConf.create(dict(
        algo={"name": "mbpo", "preset": "tiny", "learning_starts": 100, "collect_steps": 10, "update_ratio": 0.5,
              **small},
        env={"name": "spike", "options": {"length": 30}}, smooth={"kernel": "none"}, seed=0, steps=150,
        eval_every=150, eval_episodes=1, checkpoint_every=150, device="cpu", logger="csv", threads=1)), src)
    return src


def test_data_from_a_run_of_another_env_or_env_options_is_refused_before_training(tmp_path, spike30_run):
    """The study's env and env.options must be those the source run was trained on: a run on
    spike(length=30) is not measured as spike(length=50) (rows labelled with the wrong env) nor
    as another env (a shape error deep in the model); the error names both, nothing is trained."""
    base = [f"data={spike30_run}", "episodes=3", "heldout=1", "updates=5", *SMALL_MBPO]
    cases = [(["algo=mbpo", "env=spike", "+env.options.length=50"], ["'length': 30", "'length': 50"]),
             (["algo=mbpo", "env=spike"], ["'length': 30", "env.options {}"]),
             (["algo=mbpo", "env=dmc-cartpole-balance"], ["env spike", "env dmc-cartpole-balance"])]
    for i, (over, named) in enumerate(cases):
        out = tmp_path / str(i)
        with pytest.raises(harness.ConfigError) as err:
            rp.study(make_cfg(*over, *base), out)
        assert str(spike30_run) in str(err.value) and all(n in str(err.value) for n in named), str(err.value)
        assert not (out / "rates.csv").exists() and not (out / "config.yaml").exists()
    rp.study(make_cfg("algo=mbpo", "env=spike", "+env.options.length=30", *base), tmp_path / "same")  # the same env
    assert (tmp_path / "same" / "rates.csv").exists()


def test_the_source_env_is_read_from_config_yaml_without_a_recorded_identity(tmp_path):
    from dreamsmooth.backends.common import checkpoint

    src = tmp_path / "src"
    checkpoint.save(src, {"step": 1})  # a checkpoint that records no identity
    base = ["algo=mbpo", "env=spike", "+env.options.length=50", f"data={src}", *SMALL_MBPO]
    with pytest.raises(harness.ConfigError, match="neither its checkpoint nor a config.yaml"):
        rp.study(make_cfg(*base), tmp_path / "a")
    OmegaConf.save(OmegaConf.create({"env": {"name": "spike", "options": {"length": 30}}}), src / "config.yaml")
    with pytest.raises(harness.ConfigError) as err:
        rp.study(make_cfg(*base), tmp_path / "b")
    assert str(src / "config.yaml") in str(err.value) and "'length': 30" in str(err.value)


def test_cli_refuses_data_of_another_env_with_a_config_error(tmp_path, spike30_run):
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, str(BENCH / "reward_prediction.py"), "algo=mbpo", "env=spike",
                           f"data={spike30_run}", f"hydra.run.dir={tmp_path / 'study'}"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert f"config error: data={spike30_run}" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "study" / "rates.csv").exists()


def test_bad_config_names_the_key(tmp_path):
    with pytest.raises(harness.ConfigError, match="heldout"):
        rp.study(make_cfg("algo=mbpo", "env=spike", "episodes=3", "heldout=3"), tmp_path)
    with pytest.raises(ValueError, match="data="):
        rp.study(make_cfg("algo=mbpo", "env=spike", f"data={tmp_path / 'nothing'}", *SMALL_MBPO), tmp_path / "x")


def test_tdmpc_study_samples_prioritized_windows_and_writes_priorities_back(tmp_path, monkeypatch):
    """TD-MPC (2022) trains on prioritized windows (PER): the study samples them as the loop does
    and writes each update's priorities back, so its reward head sees the online sampling."""
    from dreamsmooth.backends.common import replay

    calls = []
    original = replay.write_priorities

    def spy(rb, starts, priorities):
        calls.append(int(starts.numel()))
        original(rb, starts, priorities)

    monkeypatch.setattr(replay, "write_priorities", spy)
    small = ["algo.latent_dim=32", "algo.mlp_dim=32", "algo.enc_dim=32", "algo.num_samples=16", "algo.num_elites=4",
             "algo.num_pi_trajs=2", "algo.iterations=1", "algo.batch_size=16"]
    cfg = make_cfg("algo=tdmpc", "env=spike", "smooth=gaussian", "episodes=6", "heldout=2", "updates=12",
                   "+env.options.length=30", *small)
    rows = rp.study(cfg, tmp_path)
    assert calls == [16] * 12  # one write of batch_size priorities per update
    assert [r["source"] for r in rows] == ["all"] and (tmp_path / "rates.csv").exists()


def test_ema_alpha_auto_is_the_papers_value_for_the_env(tmp_path):
    """smooth=ema ships alpha: auto; the study resolves it as run.py does (0.33 outside the paper's
    Hand/RoboDesk/Crafter/Atari settings) and records the number in config.yaml."""
    cfg = make_cfg("algo=mbpo", "env=spike", "smooth=ema", "episodes=4", "heldout=2", "updates=5",
                   "+env.options.length=30", *SMALL_MBPO)
    assert cfg.smooth.alpha == "auto"
    rp.study(cfg, tmp_path)
    assert OmegaConf.load(tmp_path / "config.yaml").smooth.alpha == 0.33


def test_scripted_data_comes_from_the_envs_controller_and_has_its_own_cache_entry(tmp_path):
    pytest.importorskip("robodesk")
    from dreamsmooth import RewardSmoother
    from dreamsmooth.backends import registry
    from dreamsmooth.backends.common.loop import make_env
    from dreamsmooth.backends.common.replay import RESET_KEY
    from dreamsmooth.envs.robodesk_scripted import ScriptedDeskPolicy

    cfg = make_cfg("algo=mbpo", "env=robodesk", "data=scripted", "script_noise=0.0", "episodes=1", *SMALL_MBPO)
    policy = rp.behaviour_policy(cfg)
    assert isinstance(policy, ScriptedDeskPolicy) and policy.noise == 0.0 and policy.version == 2  # the newest
    assert rp.behaviour_policy(make_cfg("algo=mbpo", "env=robodesk", "data=scripted", "script_version=1")).version == 1
    assert rp.behaviour_policy(make_cfg("algo=mbpo", "env=robodesk", "episodes=1")) is None  # data=random
    env = make_env("robodesk", {}, 0)
    agent = registry.build_agent("mbpo", cfg, env, torch.device("cpu"))
    (ep,) = rp.cached_episodes(tmp_path, env, agent, ["observation"], RewardSmoother("none"), cfg)
    assert len(ep) == 301 and bool(ep.get(RESET_KEY)[0]) and bool(ep.get(("next", "truncated"))[-1])
    # the controller's noise-free actions, replayed on the stored observations (an independent replay of
    # the same deterministic policy), are the stored actions
    obs = ep.get(("next", "observation"))
    state, first = policy.initial_state(1), True
    for t in range(1, 20):
        want, state = policy.act({"observation": obs[t - 1][None], "is_init": torch.tensor([first])}, state, False)
        first = False
        assert torch.allclose(ep.get("action")[t], want[0])
    # random data for the same env and seed is another cache file
    files = sorted(tmp_path.glob("robodesk_*.pt"))
    assert len(files) == 1
    rp.cached_episodes(tmp_path, env, agent, ["observation"], RewardSmoother("none"),
                       make_cfg("algo=mbpo", "env=robodesk", "episodes=1", *SMALL_MBPO))
    assert len(sorted(tmp_path.glob("robodesk_*.pt"))) == 2
    # and so are the version-1 controller's episodes
    rp.cached_episodes(tmp_path, env, agent, ["observation"], RewardSmoother("none"),
                       make_cfg("algo=mbpo", "env=robodesk", "data=scripted", "script_noise=0.0", "script_version=1",
                                "episodes=1", *SMALL_MBPO))
    assert len(sorted(tmp_path.glob("robodesk_*.pt"))) == 3
    with pytest.raises(ValueError, match="no scripted policy for 'spike'"):
        rp.behaviour_policy(make_cfg("algo=mbpo", "env=spike", "data=scripted"))


def test_hand_scripted_data_is_planned_on_the_env_and_replays_exactly():
    """data=scripted on hand: the collector binds the planner to the env it steps; the planner's
    rollouts leave that env's simulation alone, so the stored actions replayed on a fresh env of
    the same seed give the stored observations and rewards."""
    pytest.importorskip("gymnasium_robotics")
    from dreamsmooth import RewardSmoother
    from dreamsmooth.backends.common.loop import make_env
    from dreamsmooth.envs.hand_scripted import ScriptedHandPolicy

    assert isinstance(rp.behaviour_policy(make_cfg("algo=mbpo", "env=hand", "data=scripted")), ScriptedHandPolicy)
    policy = ScriptedHandPolicy(noise=0.3, seed=0, samples=2, horizon=2)  # small: the test is about the plumbing
    (ep,) = rp.collected_episodes(make_env("hand", {}, 5), None, ["observation"], RewardSmoother("none"), 1, policy)
    assert len(ep) == 301
    replay = make_env("hand", {}, 5)
    td = replay.reset()
    obs = ep.get(("next", "observation"))
    assert torch.equal(td["observation"], obs[0])  # entry 0 is the reset entry: the first observation
    for t in range(1, 40):
        td["action"] = ep.get("action")[t]
        nxt = replay.step(td)["next"]
        assert torch.allclose(nxt["observation"], obs[t], atol=1e-6)
        assert nxt["reward"].item() == pytest.approx(ep.get(("next", "reward"))[t].item(), abs=1e-5)
        td = nxt


def test_export_demos_writes_the_episodes_as_a_demonstration_file_that_replays_on_the_env(tmp_path):
    """export_demos=<file>: the study's episodes in the loop's demonstration file format; loaded back
    by demos.load, their actions replayed on a fresh env of the data seed (one env, reset after each
    episode, as the collector steps it) give the stored observations and raw rewards."""
    from dreamsmooth.backends.common import demos
    from dreamsmooth.backends.common.loop import make_env

    path = tmp_path / "demos" / "spike.pt"
    cfg = make_cfg("algo=mbpo", "env=spike", "smooth=gaussian", "episodes=3", "heldout=1", "updates=2", "plot=false",
                   "+env.options.length=30", f"export_demos={path}", *SMALL_MBPO)
    rp.study(cfg, tmp_path / "run")
    eps = demos.load(demos.DemoSource(str(path), 10), ["observation"])
    assert len(eps) == 3 and demos.entries_needed(eps) == 3 * 31
    env = make_env("spike", {"length": 30}, 0)
    hits = 0
    for ep in eps:
        td = env.reset()
        assert torch.equal(td["observation"], ep["observation"][0])
        for t in range(30):
            td["action"] = ep["action"][t]
            nxt = env.step(td)["next"]
            assert torch.equal(nxt["observation"], ep["observation"][t + 1])
            assert nxt["reward"].item() == ep["reward"][t].item()  # raw, though the study smoothed
            hits += int(nxt["reward"].item() > 0)
            td = nxt
        assert bool(nxt["done"].item())
    assert hits > 0  # the check covers reward steps, not only zeros
    with pytest.raises(ValueError, match="must end in .pt"):
        demos.save(tmp_path / "demos.npz", eps)


def test_event_ratio_is_the_median_over_event_steps_of_predicted_over_target(tmp_path):
    import importlib.util

    path = BENCH / "investigations" / "event_ratio.py"
    spec = importlib.util.spec_from_file_location("event_ratio", path)
    event_ratio = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(event_ratio)
    # Two episodes; events (source > 0) at targets 4, 10 and 2 with predictions 1, 5 and 2:
    # ratios 0.25, 0.5, 1.0 -> median 0.5. Non-event steps (and their large errors) must not count.
    np.savez(tmp_path / "heldout_rewards.npz",
             target_0=np.array([0.0, 4.0, 0.0]), predicted_0=np.array([9.0, 1.0, -3.0]),
             source_0=np.array([0, 1, 0]),
             target_1=np.array([10.0, 2.0]), predicted_1=np.array([5.0, 2.0]), source_1=np.array([1, 2]))
    assert event_ratio.run_ratio(tmp_path / "heldout_rewards.npz") == pytest.approx(0.5)
    assert event_ratio.run_ratio(tmp_path / "heldout_rewards.npz", source=1) == pytest.approx(0.375)  # 0.25, 0.5
    assert event_ratio.run_ratio(tmp_path / "heldout_rewards.npz", source=2) == pytest.approx(1.0)
    assert event_ratio.run_sources(tmp_path / "heldout_rewards.npz") == [1, 2]
    np.savez(tmp_path / "none.npz", target_0=np.zeros(3), predicted_0=np.ones(3), source_0=np.zeros(3, int))
    assert math.isnan(event_ratio.run_ratio(tmp_path / "none.npz"))


# ------------------------------------------------------------------------------ collection: progress, cache

class _Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def test_progress_lines_give_the_rate_of_the_last_window_and_its_eta():
    """10 episodes: 4 in the first 40 s (0.1 ep/s), then one every 2 s. The line at 50 s has the
    rate of its last 10 s (4 episodes since 40 s: 0.4 ep/s, 2 left: 5 s), not the average since the
    start (8 in 50 s: 12.5 s left)."""
    clock, lines = _Clock(), []
    p = rp.ProgressLines("collecting spike", 10, "episodes", "ep", every_s=10, window_s=10, clock=clock,
                         out=lines.append)
    for t, done in [(10, 1), (20, 2), (30, 3), (40, 4), (42, 5), (44, 6), (46, 7), (48, 8), (50, 8)]:
        clock.now = t
        p.update(done)
    assert lines == [f"collecting spike: {d}/10 episodes, 0.1 ep/s (last 10 s), ETA {eta}"
                     for d, eta in [(1, "1:30"), (2, "1:20"), (3, "1:10"), (4, "1:00")]] + [
        "collecting spike: 8/10 episodes, 0.4 ep/s (last 10 s), ETA 0:05"]
    clock.now = 52
    p.update(9)  # 2 s after the last line: none
    assert len(lines) == 5
    clock.now = 53
    p.update(10)  # the total: always a line; from the last sample at or before 43 s (5 at 42 s): 5 in 11 s
    assert lines[5] == "collecting spike: 10/10 episodes, 0.455 ep/s (last 11 s), ETA 0:00"


def test_progress_lines_reach_back_to_the_growth_when_the_window_has_none():
    """Episodes slower than the window, and no sample in between: at 46 s nothing finished in the
    last 10 s (the second episode ended by 35 s), so the rate reaches back to the sample before
    that growth (1 episode in the 16 s since 30 s), never a rate of 0 with an ETA of '?'."""
    clock, lines = _Clock(), []
    p = rp.ProgressLines("collecting robodesk", 4, "episodes", "ep", every_s=10, window_s=10, clock=clock,
                         out=lines.append)
    for t, done in [(5, 0), (10, 0), (15, 0), (20, 0), (25, 0), (30, 1), (35, 2), (46, 2)]:
        clock.now = t
        p.update(done)
    assert lines == ["collecting robodesk: 1/4 episodes, 0.1 ep/s (last 10 s), ETA 0:30",
                     "collecting robodesk: 2/4 episodes, 0.0625 ep/s (last 16 s), ETA 0:32"]


def _spike_entry(cache_dir, *overrides):
    """The cache file of the spike study config ``overrides`` (as the study computes it)."""
    from dreamsmooth.backends import registry
    from dreamsmooth.backends.common.loop import make_env

    cfg = make_cfg(*overrides)
    env = make_env("spike", dict(cfg.env.options), int(cfg.data_seed))
    agent = registry.build_agent("mbpo", cfg, env, torch.device("cpu"))
    env = getattr(agent, "wrap_env", lambda e: e)(env)
    return cfg, rp.cache_entry(cache_dir, env, agent.spec.obs_keys, cfg, rp.behaviour_policy(cfg))


def _lines_until(proc, want: str, timeout: float, seen: list[str]) -> None:
    """Read ``proc``'s stdout lines into ``seen`` until one contains ``want`` (or fail after ``timeout``)."""
    import threading

    done = threading.Event()

    def read():
        for line in proc.stdout:
            seen.append(line.rstrip("\n"))
            if want in line:
                done.set()
                return
        done.set()

    threading.Thread(target=read, daemon=True).start()
    assert done.wait(timeout) and any(want in s for s in seen), f"no {want!r} in:\n" + "\n".join(seen)


def test_two_processes_asking_for_one_cache_entry_collect_it_once(tmp_path):
    """Two study processes start while the entry's lock is held (here by the test): both say they
    wait for its holder; once it is released, one collects the entry and the other reads it (one
    'collecting' line in all), and both train on the same episodes."""
    import os
    import subprocess
    import sys

    base = ["algo=mbpo", "env=spike", "+env.options.length=30", "episodes=6", "heldout=2", "updates=3", "plot=false",
            f"data_cache={tmp_path / 'cache'}", *SMALL_MBPO]
    _, entry = _spike_entry(tmp_path / "cache", *base)
    lock = rp.CacheLock(entry).acquire()
    procs, outs = [], []
    try:
        for i in range(2):
            procs.append(subprocess.Popen(
                [sys.executable, str(BENCH / "reward_prediction.py"), *base, f"seed={i}",
                 f"hydra.run.dir={tmp_path / f'run{i}'}"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                text=True, env={**os.environ, "OMP_NUM_THREADS": "1"}))
            outs.append([])
        for proc, seen in zip(procs, outs):
            _lines_until(proc, f"waiting for {entry} being collected by pid {os.getpid()}", 240, seen)
        assert not entry.exists()
    finally:
        lock.release()
    for proc, seen in zip(procs, outs):
        rest, _ = proc.communicate(timeout=240)
        seen += rest.splitlines()
        assert proc.returncode == 0, "\n".join(seen)
    collected = [i for i, seen in enumerate(outs) if any(s.startswith("collecting spike (data=random") for s in seen)]
    assert len(collected) == 1, outs
    other = outs[1 - collected[0]]
    assert any(s.startswith(f"loaded 6 episodes from {entry}") for s in other), other
    first, second = (np.load(tmp_path / f"run{i}" / "heldout_rewards.npz") for i in range(2))
    assert all(np.array_equal(first[f"raw_{j}"], second[f"raw_{j}"]) for j in range(2))
    assert [p.name for p in (tmp_path / "cache").iterdir()] == [entry.name]  # no lock or temporary file left


def test_a_killed_collectors_lock_does_not_block_the_next(tmp_path):
    """A collector killed (SIGKILL) in the middle of its collection leaves its lock file behind; the
    kernel released the lock with the process, so the next process takes it at once, and no entry
    (nor half of one) was written."""
    import os
    import signal
    import subprocess
    import sys
    import threading

    base = ["algo=mbpo", "env=spike", "+env.options.length=30", "episodes=100000", "heldout=2", "updates=1",
            "plot=false", f"data_cache={tmp_path / 'cache'}", *SMALL_MBPO]
    _, entry = _spike_entry(tmp_path / "cache", *base)
    proc = subprocess.Popen([sys.executable, str(BENCH / "reward_prediction.py"), *base,
                             f"hydra.run.dir={tmp_path / 'run'}"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    seen: list[str] = []
    try:
        _lines_until(proc, f"collecting spike (data=random, data_seed=0): 100000 episodes into {entry}", 240, seen)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(60)
    lock_file = entry.with_name(entry.name + ".lock")
    assert lock_file.read_text().strip() == str(proc.pid)  # the dead collector's
    said, got = [], threading.Event()
    lock = rp.CacheLock(entry, log=said.append, poll_s=0.05)
    threading.Thread(target=lambda: (lock.acquire(), got.set()), daemon=True).start()
    assert got.wait(10), said
    assert said == [] and lock_file.read_text().strip() == str(os.getpid())
    lock.release()
    assert not entry.exists() and not lock_file.exists()


def test_a_damaged_cache_entry_is_collected_again_with_a_message(tmp_path, capsys):
    """A truncated entry, or one holding something else than the episodes, is said to be damaged and
    collected again (the run then measures what it measured on the intact entry); one holding
    other types is refused (tests/test_safe_loading.py)."""
    base = ["algo=mbpo", "env=spike", "+env.options.length=20", "episodes=4", "heldout=1", "updates=2", "plot=false",
            f"data_cache={tmp_path / 'cache'}", *SMALL_MBPO]
    want = rp.study(make_cfg(*base), tmp_path / "intact")
    (entry,) = (tmp_path / "cache").iterdir()
    assert "collecting spike (data=random, data_seed=0): 4 episodes into" in capsys.readouterr().out
    episodes = torch.load(entry, weights_only=False)
    data = entry.read_bytes()
    damages = {"truncated": lambda: entry.write_bytes(data[: len(data) // 2]),
               "a dict": lambda: torch.save({"episodes": torch.zeros(3)}, entry),
               "3 episodes": lambda: torch.save(episodes[:3], entry)}
    for what, damage in damages.items():
        damage()
        got = rp.study(make_cfg(*base), tmp_path / what)
        out = capsys.readouterr().out
        assert f"cache entry {entry} is damaged: " in out and "; collecting it again" in out, (what, out)
        assert {"truncated": "unreadable (", "a dict": "holds a dict, not a list of episodes=4 TensorDicts",
                "3 episodes": "holds a list of 3, not a list of episodes=4 TensorDicts"}[what] in out, out
        assert out.count("collecting spike (data=random") == 1
        assert got == want, what
        assert len(rp.load_cache_entry(entry, 4)) == 4  # the entry is whole again
    rp.study(make_cfg(*base), tmp_path / "again")
    out = capsys.readouterr().out
    assert "damaged" not in out and "collecting" not in out  # read, not collected


def test_rate_by_updates_legends_beside_the_panels():
    """The rate-against-updates figure with several panels and methods: each legend sits beside
    its panel, over no data area, tick or title (before, it sat inside the axes, on the points)."""
    import matplotlib.pyplot as plt
    from test_plots import layout_problems

    rows = [{"env": env, "algo": "dreamer", "source": "all", "method": method, "updates": str(u), "rate": rate,
             "smooth": "none" if method == "DreamerV3" else "gaussian"}
            for env in ("robodesk", "hand", "spike-pixel")
            for method, rate in (("DreamerV3", 0.1), ("DreamSmooth-Gaussian (a long label)", 0.7))
            for u in (100, 200, 400)]
    fig = rp.rate_by_updates_figure(rows)
    try:
        assert len([ax for ax in fig.axes if ax.axison]) == 3
        assert layout_problems(fig) == []
    finally:
        plt.close(fig)
    assert rp.rate_by_updates_figure([]) is None
