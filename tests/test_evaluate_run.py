"""benchmarks/evaluate.py: a finished run's newest intact checkpoint, greedy episodes, the training
evaluation's metric names, and nothing written into the run dir."""

import csv
import hashlib
import json
import pathlib

import pytest
from omegaconf import OmegaConf

import benchmark_scripts
from dreamsmooth.backends import registry
from dreamsmooth.backends.common import checkpoint, metrics

evaluate_mod = benchmark_scripts.load("evaluate")

LENGTH = 25
STEPS = 150
TDMPC = dict(latent_dim=32, mlp_dim=32, enc_dim=32, num_channels=8, num_samples=16, num_elites=4, num_pi_trajs=2,
             iterations=1, batch_size=16, seed_steps=100, pretrain_updates=10, update_ratio=0.1, collect_steps=10)


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished tiny TD-MPC run on spike, with the config.yaml benchmarks/run.py writes."""
    run_dir = tmp_path_factory.mktemp("evaluate") / "run"
    run_dir.mkdir()
    cfg = OmegaConf.create(dict(
        algo={"name": "tdmpc", "preset": "tiny", **TDMPC}, env=dict(name="spike", options={"length": LENGTH}),
        smooth={"kernel": "gaussian", "sigma": 2.0}, seed=0, steps=STEPS, eval_every=STEPS, eval_episodes=1,
        checkpoint_every=50, log_every=50, device="cpu", logger="csv", threads=1))
    OmegaConf.save(cfg, run_dir / "config.yaml", resolve=True)
    registry.train_fn("tdmpc")(cfg, run_dir)
    return run_dir


def hashes(root: pathlib.Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def training_eval_names(run_dir) -> set[str]:
    """The eval/* columns the run's last evaluation row filled in metrics.csv."""
    with open(run_dir / "metrics.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get(metrics.EVAL_RETURN)]
    return {k for k, v in rows[-1].items() if k.startswith("eval/") and v not in ("", None)}


def test_evaluate_a_finished_run_leaves_the_run_dir_unchanged(finished, tmp_path, capsys):
    before = hashes(finished)
    assert any(k.startswith("checkpoint/") for k in before) and "metrics.csv" in before
    out = tmp_path / "eval" / "result.json"
    result = evaluate_mod.main([f"run_dir={finished}", "episodes=3", f"out={out}", "video=true"])
    assert hashes(finished) == before  # checkpoints, replay log, metrics.csv, curves: byte-identical, nothing added
    # the training evaluation's names, plus the checkpoint's counters; the reward-prediction rates
    # appear (in training too) only where a reward event happened in the evaluation's episodes
    eval_names, trained = {k for k in result if k.startswith("eval/")}, training_eval_names(finished)
    assert trained <= eval_names
    rates = (metrics.EVAL_RATE_PREFIX, metrics.EVAL_EVENTS_PREFIX, metrics.EVAL_FALSE_POSITIVE_RATE,
             "eval/fp_threshold", "eval/negatives")
    assert all(k.startswith(rates) for k in eval_names - trained), eval_names - trained
    assert {metrics.EVAL_RETURN, metrics.EVAL_SCORE, metrics.EVAL_RATE_ALL} <= eval_names
    state = checkpoint.load(finished)
    assert result[metrics.AGENT_STEPS] == STEPS == state["counters"]["agent_steps"]
    assert result[metrics.UPDATES] == state["counters"]["updates"] > 0
    assert result[metrics.EVAL_LENGTH] == LENGTH  # spike episodes: `length` steps, then truncated
    assert 0 <= result[metrics.EVAL_RETURN] <= LENGTH  # reward 1 per hit at most
    assert json.loads(out.read_text())["metrics"] == result
    assert out.with_suffix(".gif").read_bytes()[:6] in (b"GIF87a", b"GIF89a")  # spike's render_rgb
    curves = sorted(p.name for p in (tmp_path / "eval" / "result_curves").rglob("*.npz"))
    assert len(curves) == 3
    printed = capsys.readouterr().out
    assert f"at agent step {STEPS}" in printed and "eval/return" in printed


def test_evaluate_without_out_writes_nothing_anywhere_in_the_run_dir(finished):
    before = hashes(finished)
    result = evaluate_mod.evaluate_run(finished, episodes=1)
    assert hashes(finished) == before and result[metrics.EVAL_LENGTH] == LENGTH


def test_evaluate_refuses_what_it_cannot_evaluate(finished, tmp_path):
    with pytest.raises(FileNotFoundError, match="config.yaml is missing"):
        evaluate_mod.evaluate_run(tmp_path)
    (tmp_path / "config.yaml").write_bytes((finished / "config.yaml").read_bytes())
    with pytest.raises(ValueError, match="holds no checkpoint"):
        evaluate_mod.evaluate_run(tmp_path)
    with pytest.raises(SystemExit, match="video=true needs out="):
        evaluate_mod.evaluate_run(finished, video=True)
    with pytest.raises(SystemExit, match="inside the run's checkpoints"):
        evaluate_mod.evaluate_run(finished, out=finished / "checkpoint" / "x.json")
    with pytest.raises(SystemExit, match="episodes: must be an integer >= 1"):
        evaluate_mod.main([f"run_dir={finished}", "episodes=0"])
    with pytest.raises(SystemExit, match="expected key=value with key in run_dir"):
        evaluate_mod.main([f"run_dir={finished}", "steps=3"])


def _as_trained_with(run_dir: pathlib.Path, tmp_path: pathlib.Path, **env) -> pathlib.Path:
    """A copy of ``run_dir`` whose config.yaml sets ``env`` keys (the stored steps do not depend on
    where the envs stepped: a run trained with env.workers has the same checkpoint)."""
    import shutil

    copy = tmp_path / "run_workers"
    shutil.copytree(run_dir, copy)
    cfg = OmegaConf.load(copy / "config.yaml")
    for key, value in env.items():
        cfg.env[key] = value
    OmegaConf.save(cfg, copy / "config.yaml")
    return copy


def test_a_run_trained_with_env_workers_is_evaluated_in_a_worker_with_the_same_episodes(finished, tmp_path):
    """env.workers >= 1: the eval env steps in a worker process of its own (as in training) and the
    greedy episodes are those of the eval env in this process; env.eval_worker=false and a video of
    the env's render_rgb() keep it here; the run dir is left unchanged."""
    from dreamsmooth.backends.common import eval_only
    from dreamsmooth.backends.common.env_pool import WorkerEnv

    ref = evaluate_mod.evaluate_run(finished, episodes=2)  # trained without workers: in this process
    run_dir = _as_trained_with(finished, tmp_path, workers=1)
    before = hashes(run_dir)
    trained = eval_only.load_trained(run_dir)
    try:
        assert isinstance(trained.env, WorkerEnv)
        steps = eval_only.greedy_episodes(trained, 1)
        procs = trained.env.worker_processes()
        assert len(procs) == 1 and procs[0].is_alive()
    finally:
        trained.close()
    assert not procs[0].is_alive()
    assert steps[0].get(("next", "observation")).shape[0] == LENGTH
    got = evaluate_mod.evaluate_run(run_dir, episodes=2)
    assert got == ref  # the same seed, the same greedy episodes: every metric equal
    assert hashes(run_dir) == before
    trained = eval_only.load_trained(run_dir, video="true")  # spike's video is its render_rgb()
    try:
        assert not isinstance(trained.env, WorkerEnv)
    finally:
        trained.close()
    no_worker = _as_trained_with(finished, tmp_path / "no", workers=1, eval_worker=False)
    trained = eval_only.load_trained(no_worker)
    try:
        assert not isinstance(trained.env, WorkerEnv)
    finally:
        trained.close()
