"""The demonstrations pipeline at CPU scale (mbpo-hand / mbpo-robodesk, paper Table 3): a pixel
teacher that records its env's state (``env.record_state=true``), its episodes exported as state
demonstrations (``benchmarks/export_demos.py``), and MBPO pre-trained on them.

The teacher is DreamerV3 (tiny) on ``spike-pixel``, whose state ``[x, target, target - x, t / length]``
(envs/spike.py) gives independent checks of every exported observation: its last column is the
step count over the episode length, its third the difference of the first two.
"""

import csv
import pathlib

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

import benchmark_scripts
from dreamsmooth.backends import registry
from dreamsmooth.backends.common import demos, metrics
from dreamsmooth.backends.common.config import RunConfig
from dreamsmooth.backends.common.loop import make_env
from dreamsmooth.backends.common.record_state import STATE_KEY
from dreamsmooth.backends.common.replay import EPISODE_KEY, RESET_KEY, STEP_KEY

export_mod = benchmark_scripts.load("export_demos")
run_mod = benchmark_scripts.load("run")
CONF = pathlib.Path(run_mod.__file__).resolve().parent / "conf"

LENGTH = 20  # spike episode length (agent steps)
TEACHER_STEPS = 200
DREAMER = dict(batch_size=4, batch_length=16, prefill=100, collect_chunk=25, train_ratio=3.2)
TDMPC = dict(latent_dim=32, mlp_dim=32, enc_dim=32, num_channels=8, num_samples=16, num_elites=4, num_pi_trajs=2,
             iterations=1, batch_size=16, seed_steps=100, pretrain_updates=10, update_ratio=0.1, collect_steps=10)
MBPO = dict(ensemble_size=3, num_elites=2, model_hidden=16, max_model_epochs=3, model_batch_size=32, max_holdout=200,
            model_train_every=50, rollout_batch_size=16, sac_hidden=16, batch_size=16, update_ratio=0.5,
            learning_starts=100, collect_steps=10)


def cfg_of(algo, env, steps, record_state=None, **algo_keys):
    env_node = dict(name=env, options={"length": LENGTH})
    if record_state is not None:
        env_node["record_state"] = record_state
    return OmegaConf.create(dict(
        algo={"name": algo, "preset": "tiny", **{"dreamer": DREAMER, "tdmpc": TDMPC, "mbpo": MBPO}[algo], **algo_keys},
        env=env_node,
        smooth={"kernel": "none"}, seed=0, steps=steps, eval_every=steps, eval_episodes=1, checkpoint_every=steps,
        log_every=20, device="cpu", logger="csv", threads=1))


def train(cfg, run_dir):
    """Train as benchmarks/run.py does, with the config.yaml it writes beside the checkpoint."""
    run_dir.mkdir(parents=True)
    OmegaConf.save(cfg, run_dir / "config.yaml", resolve=True)
    return registry.train_fn(cfg.algo.name)(cfg, run_dir)


def rows_of(run_dir):
    with open(run_dir / "metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


def check_spike_states(obs: torch.Tensor, T: int) -> None:
    """A spike episode's states [T + 1, 4]: t / length in the last column, target - x in the third."""
    assert obs.shape == (T + 1, 4)
    np.testing.assert_allclose(obs[:, 3].numpy(), np.arange(T + 1) / LENGTH, atol=1e-6)
    np.testing.assert_allclose(obs[:, 2].numpy(), (obs[:, 1] - obs[:, 0]).numpy(), atol=1e-5)


@pytest.fixture(scope="module")
def teacher(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("teacher") / "run"
    train(cfg_of("dreamer", "spike-pixel", TEACHER_STEPS, record_state=True), run_dir)
    return run_dir


# ---------------------------------------------------------------------------- env.record_state
def test_record_state_adds_the_state_variants_observation_under_a_key_no_agent_reads():
    pixel = make_env("spike-pixel", {"length": LENGTH, "record_state": True}, seed=3)
    state = make_env("spike", {"length": LENGTH}, seed=3)
    keys = set(pixel.observation_spec.keys())
    assert {"pixels", STATE_KEY} <= keys and "observation" not in keys
    a, b = pixel.reset(), state.reset()
    for t in range(5):  # the same dynamics, the same seed: the recorded state is the state variant's observation
        torch.testing.assert_close(a.get(STATE_KEY), b.get("observation"))
        action = torch.tensor([0.7 if t % 2 else -0.4])
        a = pixel.step(a.set("action", action)).get("next")
        b = state.step(b.set("action", action)).get("next")
    from dreamsmooth.backends.dreamer.agent import obs_shapes_of

    assert set(obs_shapes_of(pixel)) == {"pixels"}  # DreamerV3 reads every vector it finds, but not this one
    dreamer = registry.build_agent("dreamer", cfg_of("dreamer", "spike-pixel", 10), pixel, "cpu")
    assert list(dreamer.spec.obs_keys) == ["pixels"]
    tdmpc = registry.build_agent("tdmpc", cfg_of("tdmpc", "spike-pixel", 10), pixel, "cpu")
    assert list(tdmpc.spec.obs_keys) == ["pixels"]


def test_record_state_is_checked():
    with pytest.raises(ValueError, match="env.record_state: expected true or false, got 'yes'"):
        RunConfig.from_config(dict(env=dict(name="spike-pixel", record_state="yes")))
    assert RunConfig.from_config(dict(env=dict(name="spike-pixel", record_state=True))).env.make_options() == \
        {"record_state": True}
    with pytest.raises(ValueError, match="env.record_state=true is for pixel envs"):
        make_env("spike", {"record_state": True})


def test_teacher_replay_holds_every_steps_state_unseen_by_the_agent(teacher):
    data = demos.stored_replay(teacher)
    assert set(data["next"].keys()) >= {"pixels", STATE_KEY} and "observation" not in data["next"].keys()
    resets = data[data.get(RESET_KEY).reshape(-1)]
    np.testing.assert_allclose(resets.get(("next", STATE_KEY))[:, 3].numpy(), 0.0)  # the reset entry's state: t = 0


# ---------------------------------------------------------------------------- export
def test_export_from_the_replay_gives_the_teachers_episodes_as_states(teacher, tmp_path):
    out = tmp_path / "demos.pt"
    eps = export_mod.main([f"run_dir={teacher}", f"out={out}"])
    # every episode the teacher finished (200 steps / 20), with the returns its metrics.csv recorded
    recorded = sorted(float(r[metrics.TRAIN_RETURN]) for r in rows_of(teacher) if r.get(metrics.TRAIN_RETURN))
    assert len(recorded) == TEACHER_STEPS // LENGTH
    assert sorted(demos.raw_return(ep) for ep in eps) == pytest.approx(recorded)
    loaded = demos.load(demos.DemoSource(str(out), 100), ["observation"])  # what algo.demos reads
    assert len(loaded) == len(recorded)
    for ep in loaded:
        check_spike_states(ep["observation"], LENGTH)
        assert ep["action"].shape == (LENGTH, 1) and not bool(ep["terminated"].any())
        assert torch.equal(ep["reward"] > 0.5, ep["reward_source"] == 1)  # spike: reward 1 exactly at a hit
    best = export_mod.export(teacher, tmp_path / "best.pt", episodes=2)
    assert sorted(demos.raw_return(ep) for ep in best) == pytest.approx(recorded[-2:])


def test_export_of_greedy_episodes(teacher, tmp_path):
    eps = export_mod.export(teacher, tmp_path / "greedy.pt", source="greedy", episodes=2)
    assert len(eps) == 2
    for ep in eps:
        check_spike_states(ep["observation"], LENGTH)
        assert torch.equal(ep["reward"] > 0.5, ep["reward_source"] == 1)
        assert float(ep["action"].abs().max()) <= 1.0


def test_export_refuses_a_pixel_run_without_recorded_state(tmp_path):
    run_dir = tmp_path / "run"
    train(cfg_of("tdmpc", "spike-pixel", 2 * LENGTH), run_dir)
    for source in ("replay", "greedy"):
        with pytest.raises(ValueError, match=r"no observation \['observation'\].*env.record_state=true"):
            export_mod.export(run_dir, tmp_path / "d.pt", source=source, episodes=1)
    assert not (tmp_path / "d.pt").exists()
    with pytest.raises(SystemExit, match="source: expected one of replay, greedy"):
        export_mod.export(run_dir, tmp_path / "d.pt", source="best")
    with pytest.raises(SystemExit, match="out: expected a .pt file"):
        export_mod.export(run_dir, tmp_path / "d.json")


# ---------------------------------------------------------------------------- MBPO on the demonstrations
def test_mbpo_pretrains_on_the_exported_demonstrations(teacher, tmp_path):
    out = tmp_path / "demos.pt"
    eps = export_mod.export(teacher, out)
    count, pretrain, steps = 3, 100, 40
    run_dir = tmp_path / "mbpo"
    train(cfg_of("mbpo", "spike", steps, demos=str(out), num_demos=count, pretrain_steps=pretrain), run_dir)
    # the demonstrations in MBPO's replay: the best `count` teacher episodes, raw rewards as recorded
    data = demos.stored_replay(run_dir)
    ids = data.get(EPISODE_KEY).reshape(-1)
    demo = data[(ids >= demos.DEMO_EPISODE_OFFSET) & ~data.get(RESET_KEY).reshape(-1)]
    demo = demo[torch.argsort(demo.get(STEP_KEY).reshape(-1))]
    stored = sorted(float(demo[demo.get(EPISODE_KEY).reshape(-1) == i].get(("next", "reward")).sum())
                    for i in demo.get(EPISODE_KEY).unique().tolist())
    assert stored == pytest.approx(sorted(demos.raw_return(ep) for ep in eps)[-count:])
    assert len(demo) == count * LENGTH
    # the pre-training burst: the first row with updates has the `pretrain` updates on top of the
    # ratio's, which could give at most update_ratio x steps = 20 by the end of the run
    rows = [r for r in rows_of(run_dir) if r.get(metrics.UPDATES)]
    first = next(r for r in rows if float(r[metrics.UPDATES]) > 0)
    assert float(first[metrics.UPDATES]) >= pretrain
    assert float(rows[-1][metrics.UPDATES]) <= pretrain + MBPO["update_ratio"] * steps + 1


# ---------------------------------------------------------------------------- the experiment configs
@pytest.mark.parametrize("name,count", [("mbpo-hand", 100), ("mbpo-robodesk", 68)])
def test_mbpo_experiments_compose_with_the_exported_demonstrations(name, count):
    run_mod.isolate_config_store()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="config", overrides=[f"+experiment={name}"])
    job = OmegaConf.to_container(OmegaConf.masked_copy(cfg, [k for k in cfg if k != "hydra"]), resolve=True,
                                 throw_on_missing=True)  # no ??? left
    env = name.removeprefix("mbpo-")
    assert job["algo"]["demos"] == f"demos/{env}.pt"
    from dreamsmooth.backends.mbpo import presets

    p = presets.resolve(job["algo"], job["env"]["name"])
    assert p.demos == f"demos/{env}.pt" and p.num_demos == count and p.pretrain_steps == 30000  # Table 3
    # the header's three commands: the teacher, the export (writing that file), the MBPO sweep
    header = (CONF / "experiment" / f"{name}.yaml").read_text()
    assert "env.record_state=true" in header
    assert f"export_demos.py run_dir=runs/teachers/dreamer-{env} out=demos/{env}.pt source=greedy episodes={count}" \
        in header
    assert f"-m +experiment={name}" in header


def test_the_teacher_command_composes_and_records_state():
    run_mod.isolate_config_store()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["+experiment=main-hand-cpu", "env.record_state=true"])
    job = OmegaConf.masked_copy(cfg, [k for k in cfg if k != "hydra"])
    run_mod.validate(job, build_env=False)
    assert RunConfig.from_config(job).env.record_state is True


def test_a_recording_run_is_resumed_only_with_record_state(teacher):
    from dreamsmooth.backends.common import checkpoint
    from dreamsmooth.backends.common.run_identity import RunIdentityError, check_resume

    state = checkpoint.load(teacher)
    check_resume(state, cfg_of("dreamer", "spike-pixel", TEACHER_STEPS, record_state=True), teacher)
    with pytest.raises(RunIdentityError, match=r"env.record_state: True \(its checkpoint\) vs None \(this run\)"):
        check_resume(state, cfg_of("dreamer", "spike-pixel", TEACHER_STEPS), teacher)
