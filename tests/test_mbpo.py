"""MBPO backend (dreamsmooth.backends.mbpo): ensemble, elites, rollout schedule, buffers, presets."""

from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict

from dreamsmooth import RewardSmoother
from dreamsmooth.backends.common import loop
from dreamsmooth.backends.common.agent import LoopClock
from dreamsmooth.backends.common.replay import make_replay
from dreamsmooth.backends.common.replay_log import load_run
from dreamsmooth.backends.mbpo import build_agent, presets
from dreamsmooth.backends.mbpo.buffers import TransitionBuffer, model_buffer_capacity, rollout_length
from dreamsmooth.backends.mbpo.ensemble import GaussianEnsemble

torch.set_num_threads(1)

SMALL = dict(ensemble_size=3, num_elites=2, model_hidden=16, max_model_epochs=3, model_batch_size=32,
             max_holdout=200, model_train_every=50, rollout_batch_size=16, sac_hidden=16, batch_size=16,
             update_ratio=0.5, learning_starts=100, collect_steps=10)


def cfg_for(env="spike", env_options=None, steps=200, smooth=None, **algo):
    return OmegaConf.create(dict(
        algo={"name": "mbpo", "preset": "tiny", **SMALL, **algo},
        env=dict(name=env, options={"length": 50, **(env_options or {})}),
        smooth=smooth or {"kernel": "none"}, seed=0, steps=steps, eval_every=100, eval_episodes=1,
        checkpoint_every=100, device="cpu", logger="csv", threads=1))


def stored_steps(data):
    """The step entries of stored replay data (the replay's reset entries, where it has them, dropped)."""
    reset = data.get("reset_entry", None)
    return data if reset is None else data[~reset.reshape(data.shape)]


def agent_for(cfg):
    return build_agent(cfg, loop.make_env(cfg.env.name, cfg.env.options, 0), "cpu")


# ---------------------------------------------------------------------------- ensemble
def _target(x):
    return torch.cat([torch.sin(3 * x), x ** 2], -1)


def test_ensemble_fits_a_known_function_and_its_variance_grows_off_the_data():
    torch.manual_seed(0)
    x = torch.rand(1000, 1) * 2 - 1
    y = _target(x) + 0.01 * torch.randn(1000, 2)
    model = GaussianEnsemble(1, 2, ensemble_size=5, num_elites=3, hidden=32, layers=4, weight_decay=1e-5)
    out = model.fit(x, y, batch_size=64, max_epochs=150, patience=30)
    assert out["model/epochs"] >= 10 and out["model/holdout_loss"] < 0.05
    xt = torch.linspace(-0.9, 0.9, 101).unsqueeze(-1)
    mean, var_in = model.predict_elites(xt)
    assert float(((mean - _target(xt)) ** 2).mean()) < 0.01
    # per-member Gaussians: each elite's mean is close too, and its variance is bounded by the learned logvar bounds
    m, v = model.predict(xt)
    assert m.shape == (5, 101, 2) and bool((v > 0).all())
    xo = torch.tensor([[-4.0], [-3.0], [3.0], [4.0]])
    _, var_off = model.predict_elites(xo)
    assert float(var_off.mean()) > 10 * float(var_in.mean())
    assert float(var_off.min()) > float(var_in.max())


def test_elites_are_the_members_with_the_lowest_held_out_loss():
    torch.manual_seed(1)
    x = torch.rand(600, 1) * 2 - 1
    y = _target(x)
    model = GaussianEnsemble(1, 2, ensemble_size=6, num_elites=3, hidden=16, layers=2, weight_decay=1e-5)
    model.fit(x, y, batch_size=64, max_epochs=40)
    with torch.no_grad():  # ruin members 0, 2, 5
        for layer in model.layers:
            for e in (0, 2, 5):
                layer.weight[e] += 3.0 * torch.randn_like(layer.weight[e])
    losses = model.select_elites(x, y)
    assert model.elites.tolist() == sorted(torch.argsort(losses)[:3].tolist()) == [1, 3, 4]
    # fit's own selection on its held-out split (no training epochs: the ruined members stay ruined)
    model.elites.copy_(torch.tensor([0, 2, 5]))
    model.fit(x, y, max_epochs=0)
    assert model.elites.tolist() == [1, 3, 4]


def test_ensemble_checks_its_settings():
    with pytest.raises(ValueError, match="num_elites"):
        GaussianEnsemble(2, 2, ensemble_size=3, num_elites=4)
    with pytest.raises(ValueError, match="weight_decay"):
        GaussianEnsemble(2, 2, layers=4, weight_decay=[1e-5, 1e-5])
    with pytest.raises(ValueError, match="nll_beta"):
        GaussianEnsemble(2, 2, nll_beta=1.5)


@pytest.mark.parametrize("beta", [0.0, 0.5, 1.0])
def test_beta_nll_gradients_against_the_hand_written_formula(beta):
    """d loss / d mean = 2 (mu - y) var^(beta - 1) / (N D) per member (var^beta held constant), and
    d loss / d logvar = var^beta (1 - (mu - y)^2 / var) / (N D): beta 0 is the plain Gaussian NLL,
    beta 1 gives the mean the gradient of an MSE whatever the variance."""
    torch.manual_seed(0)
    model = GaussianEnsemble(3, 2, ensemble_size=2, num_elites=1, hidden=4, layers=1, weight_decay=0.0, nll_beta=beta)
    mean = torch.randn(2, 5, 2, requires_grad=True)
    logvar = (torch.randn(2, 5, 2) * 2).requires_grad_(True)
    model._forward_normalised = lambda xn: (mean, logvar)  # the network's outputs, fixed by hand
    y = torch.randn(2, 5, 2)
    model.loss(torch.zeros(2, 5, 3), y).backward()
    var, n = logvar.detach().exp(), 5 * 2
    err = mean.detach() - y
    torch.testing.assert_close(mean.grad, 2 * err * var ** (beta - 1) / n)
    torch.testing.assert_close(logvar.grad, var ** beta * (1 - err ** 2 / var) / n)


# ---------------------------------------------------------------------------- schedule and buffers
def test_rollout_length_schedule_at_hand_computed_epochs():
    assert [rollout_length([20, 150, 1, 1], e) for e in (0, 20, 100, 150, 1000)] == [1, 1, 1, 1, 1]
    hopper = [20, 150, 1, 15]  # 1 + (e - 20) / 130 * 14, truncated
    assert [rollout_length(hopper, e) for e in (0, 20, 21, 30, 85, 149, 150, 400)] == [1, 1, 1, 2, 8, 14, 15, 15]
    # the model buffer keeps model_retain_epochs epochs of rollouts (jannerm's pool size)
    assert model_buffer_capacity(100_000, 1, 1000, 250, 1) == 400_000
    assert model_buffer_capacity(400, 3, 1000, 250, 2) == 9600
    # epochs on the loop's clock: agent steps after learning starts, epoch_length each
    agent = agent_for(cfg_for(learning_starts=100, update_ratio=0.5, epoch_length=10, rollout_schedule=[2, 6, 1, 5]))
    clock = LoopClock(agent_steps=200)  # 100 agent steps after learning started
    agent.bind_clock(clock)
    assert agent.epoch == 10
    clock.set(118, 9)  # 18 steps: epoch 1
    assert agent.epoch == 1 and rollout_length(agent.p.rollout_schedule, agent.epoch) == 1
    clock.set(140, 20)  # epoch 4: 1 + (4 - 2) / 4 * 4 = 3
    assert rollout_length(agent.p.rollout_schedule, agent.epoch) == 3
    clock.set(50, 0)  # the random steps: epoch 0
    assert agent.epoch == 0


def test_transition_buffer_is_circular_and_resizes_keeping_the_newest():
    buf = TransitionBuffer(5, 1, 1, "cpu")
    for i in range(7):
        t = torch.tensor([[float(i)]])
        buf.add(observation=t, action=t, reward=t, next_observation=t, terminated=torch.zeros(1, 1, dtype=torch.bool))
    assert len(buf) == 5 and buf.all()["reward"].reshape(-1).tolist() == [2, 3, 4, 5, 6]
    buf.resize(3)
    assert buf.all()["reward"].reshape(-1).tolist() == [4, 5, 6]
    other = TransitionBuffer(1, 1, 1, "cpu")
    other.load_state_dict(buf.state_dict())
    assert other.all()["reward"].reshape(-1).tolist() == [4, 5, 6] and other.capacity == 3


# ---------------------------------------------------------------------------- smoothed real data, unsmoothed model data
def _batch(n, step0, obs_dim=4):
    """Loop-like ``[n, 1]`` transitions whose smoothed reward differs from the raw one."""
    obs = torch.randn(n, 1, obs_dim)
    action = torch.rand(n, 1, 1) * 2 - 1
    nxt = obs + 0.1 * action
    raw = (torch.rand(n, 1, 1) < 0.2).float()
    smoothed = 0.3 * raw + 0.05 + 0.01 * obs[..., :1]  # distinct values, none equal to a raw one
    return TensorDict({
        "observation": obs, "action": action, "is_init": torch.zeros(n, 1, 1, dtype=torch.bool),
        "stream_id": torch.zeros(n, 1, dtype=torch.long), "stream_step": torch.arange(step0, step0 + n).reshape(n, 1),
        "next": {"observation": nxt, "reward": smoothed, "reward_raw": raw,
                 "done": torch.zeros(n, 1, 1, dtype=torch.bool), "terminated": torch.zeros(n, 1, 1, dtype=torch.bool),
                 "truncated": torch.zeros(n, 1, 1, dtype=torch.bool)}}, [n, 1])


def test_the_model_buffer_holds_model_predictions_and_the_model_learns_the_smoothed_reward():
    torch.manual_seed(0)
    agent = agent_for(cfg_for(deterministic_rollouts=True, model_train_every=10, update_ratio=1.0,
                              rollout_schedule=[0, 1, 1, 3], epoch_length=5))
    clock = LoopClock()
    agent.bind_clock(clock)
    batches = [_batch(16, 16 * i) for i in range(30)]
    rows = []
    for i, b in enumerate(batches):  # as the loop runs it: one agent step and one update each, data observed first
        clock.set(100 + i, i)
        agent.observe(b.reshape(-1))
        rows.append(agent.update(b))
    # fits at the first update and every 10 agent steps after: steps 100, 110, 120
    assert agent.counters["model_trainings"] == 3 and any("model/holdout_loss" in r for r in rows)
    assert any("sac/entropy" in r for r in rows) and all("model_buffer_size" in r for r in rows)
    # the real copy: every transition once, with the smoothed reward (never reward_raw)
    handed = torch.cat([b.reshape(-1).get(("next", "reward")) for b in batches]).reshape(-1)
    real = agent.real.all()["reward"].reshape(-1)
    torch.testing.assert_close(real, handed)
    raw = torch.cat([b.reshape(-1).get(("next", "reward_raw")) for b in batches]).reshape(-1)
    assert not torch.equal(real, raw)
    _, y = agent.model_dataset()
    torch.testing.assert_close(y[:, 0], handed)  # the model's reward targets are the smoothed rewards
    # the model buffer: each reward is an elite's (deterministic) prediction at (s, a); none is a real one
    data = agent.model_data.all()
    assert len(agent.model_data) > 0 and set(data) == {"observation", "action", "reward", "next_observation", "terminated"}
    assert agent.rollout_len == 3  # the schedule reached its maximum
    mean, _ = agent.model.predict(torch.cat([data["observation"], data["action"]], -1))
    # the buffer's newest rollout was made by the current model
    newest = slice(len(agent.model_data) - 16 * agent.rollout_len, None)
    pred = mean[agent.model.elites][:, newest, 0]  # [elites, N]
    gap = (pred - data["reward"][newest, 0]).abs().min(0).values
    assert float(gap.max()) < 1e-5
    nxt_gap = (mean[agent.model.elites][:, newest, 1:] + data["observation"][newest] - data["next_observation"][newest])
    assert float(nxt_gap.abs().amax(-1).min(0).values.max()) < 1e-5
    assert not bool(torch.isin(data["reward"].reshape(-1), torch.cat([handed, raw])).any())
    assert not bool(data["terminated"].any())


def test_the_loop_trains_the_model_on_the_replays_smoothed_rewards(tmp_path):
    seen = {}

    def spy_build(cfg, env, device):
        seen["agent"] = build_agent(cfg, env, device)
        return seen["agent"]

    gauss = {"kernel": "gaussian", "sigma": 2.0}
    cfg = cfg_for(env_options={"reward": "dense"}, smooth=gauss, steps=200)
    out = loop.train(cfg, tmp_path, spy_build)
    agent = seen["agent"]
    assert out["updates"] >= 1 and agent.counters["model_trainings"] >= 2
    rb, transform = make_replay(agent.spec, 402, RewardSmoother(**gauss))
    state, _ = load_run(tmp_path, rb)
    steps = stored_steps(rb[: len(rb)])
    actions = steps.get("action").reshape(-1)
    smoothed, raw = steps.get(("next", "reward")).reshape(-1), steps.get(("next", "reward_raw")).reshape(-1)
    real = agent.real.all()
    assert len(agent.real) >= 50
    idx = (real["action"].reshape(-1, 1) == actions.reshape(1, -1)).float().argmax(1)  # random actions: unique
    torch.testing.assert_close(real["action"].reshape(-1), actions[idx])
    torch.testing.assert_close(real["reward"].reshape(-1), smoothed[idx])
    assert float((real["reward"].reshape(-1) - raw[idx]).abs().max()) > 1e-3  # smoothing changed them


def replay_transitions(rb):
    """Every stored step of ``rb`` as (obs, action, smoothed reward, next obs), storage order: the
    reference for the agent's real buffer, built by looking up each step's predecessor by its
    (stream, stream step) ids (not through the loop's tracker)."""
    data = rb.storage.get(torch.arange(len(rb)))
    sid, step = data.get("stream_id").reshape(-1), data.get("stream_step").reshape(-1)
    by_id = {(int(a), int(b)): i for i, (a, b) in enumerate(zip(sid, step))}
    rows = [i for i in range(len(data)) if not bool(data[i].get("reset_entry"))]
    prev = [by_id[(int(sid[i]), int(step[i]) - 1)] for i in rows]
    nxt = data.get(("next", "observation"))
    return {"observation": nxt[prev], "action": data.get("action")[rows].reshape(len(rows), -1),
            "reward": data.get(("next", "reward"))[rows].reshape(-1, 1), "next_observation": nxt[rows]}


def assert_real_buffer_is_the_replay(agent, rb):
    want = replay_transitions(rb)
    got = agent.real.all()
    assert len(agent.real) == want["reward"].shape[0]
    for k, v in want.items():  # the same transitions in the same (write) order: each once
        torch.testing.assert_close(got[k], v.float(), rtol=0, atol=0)
    keys = torch.cat([got["observation"], got["action"]], -1)
    assert torch.unique(keys, dim=0).shape[0] == keys.shape[0]  # no transition twice


def stored_replay(agent, run_dir, smooth):
    from dreamsmooth.backends.common import checkpoint

    rb, transform = make_replay(agent.spec, checkpoint.load(run_dir)["capacity"], RewardSmoother(**smooth),
                                agent.spec.num_envs)
    state, _ = load_run(run_dir, rb)
    transform.load_state_dict(state["transform"])
    return rb, transform, state


@pytest.mark.parametrize("num_envs", [1, 2])
def test_the_models_training_set_is_every_written_transition_once(tmp_path, num_envs):
    """After N written steps the model trains on exactly those N transitions, each once, with the
    smoothed rewards the replay stored (batches sample only some of them: the gap this closes)."""
    seen = {}

    def spy_build(cfg, env, device):
        seen["agent"] = build_agent(cfg, env, device)
        return seen["agent"]

    gauss = {"kernel": "gaussian", "sigma": 2.0}
    # few, small batches: most steps are never sampled, yet every one is in the training set
    cfg = cfg_for(env_options={"reward": "dense"}, smooth=gauss, steps=240, batch_size=4, update_ratio=0.1,
                  num_envs=num_envs)
    loop.train(cfg, tmp_path, spy_build)
    agent = seen["agent"]
    rb, transform, state = stored_replay(agent, tmp_path, gauss)
    assert len(agent.real) + transform.pending_steps == 240  # the rest wait in the smoothing transform
    assert_real_buffer_is_the_replay(agent, rb)
    x, _ = agent.model_dataset()
    assert x.shape[0] == len(agent.real)


@pytest.mark.slow
def test_the_models_training_set_after_sigkill_and_resume(tmp_path):
    """A real run killed with SIGKILL after a checkpoint, then resumed: the agent's training set is
    rebuilt from the restored replay plus what the resume flushed and collected, every step once."""
    from test_backends import _kill_after_checkpoint, _start

    gauss = {"kernel": "gaussian", "sigma": 2.0}
    cfg = cfg_for(env_options={"reward": "dense"}, smooth=gauss, steps=600)
    cfg.eval_every = 0
    cmd, env, proc = _start(tmp_path, cfg)
    run_dir = tmp_path / "run"
    killed = _kill_after_checkpoint(proc, run_dir, 200)
    seen = {}

    def spy_build(cfg, env, device):
        seen["agent"] = build_agent(cfg, env, device)
        return seen["agent"]

    loop.train(cfg, run_dir, spy_build)
    agent = seen["agent"]
    rb, transform, state = stored_replay(agent, run_dir, gauss)
    assert state["step"] == 600 and killed < 600
    assert len(agent.real) + transform.pending_steps == 600
    assert_real_buffer_is_the_replay(agent, rb)


# ---------------------------------------------------------------------------- refusals, presets, checkpoints
def test_a_pixel_env_is_refused_with_the_observation_keys_it_needs(tmp_path):
    cfg = cfg_for(env="spike-pixel")
    with pytest.raises(ValueError, match=r"MBPO needs state observations.*'observation'.*pixels"):
        agent_for(cfg)
    with pytest.raises(ValueError, match="MBPO needs state observations"):
        loop.train(cfg, tmp_path, build_agent)
    with pytest.raises(ValueError, match="continuous"):
        agent_for(cfg_for(env_options={"actions": "discrete"}))
    # a pixel env that also has the state vector is used through its state
    agent = agent_for(cfg_for(env="spike-pixel", env_options={"with_state": True}))
    assert agent.spec.obs_keys == ("observation",)


def test_presets_follow_table_3():
    hand = presets.resolve(OmegaConf.create({"preset": "paper"}), "hand")
    assert (hand.sac_hidden, hand.model_hidden) == (512, 400)
    assert presets.resolve(OmegaConf.create({"preset": "paper"}), "robodesk-proprio").sac_hidden == 512
    dmc = presets.resolve(OmegaConf.create({"preset": "paper"}), "dmc-walker-walk")
    assert (dmc.sac_hidden, dmc.model_hidden) == (256, 200)
    for k, v in dict(ensemble_size=7, num_elites=5, model_layers=4, model_train_every=250, rollout_batch_size=100_000,
                     rollout_schedule=[20, 150, 1, 1], model_retain_epochs=1, real_ratio=0.05, lr=3e-4,
                     batch_size=256, gamma=0.99, tau=5e-3, update_ratio=20.0, learning_starts=5000).items():
        assert getattr(hand, k) == v, k
    with pytest.raises(KeyError, match="algo.nope"):
        presets.resolve(OmegaConf.create({"preset": "tiny", "nope": 1}))
    with pytest.raises(ValueError, match="rollout_schedule"):
        presets.resolve(OmegaConf.create({"preset": "tiny", "rollout_schedule": [1, 2, 3]}))


def test_state_dict_round_trip():
    torch.manual_seed(0)
    cfg = cfg_for(model_train_every=10, update_ratio=1.0)
    agent = agent_for(cfg)
    clock = LoopClock()
    agent.bind_clock(clock)
    for i in range(12):
        clock.set(100 + i, i)
        agent.observe(_batch(16, 16 * i).reshape(-1))
        agent.update(_batch(16, 16 * i))
    state = agent.state_dict()
    torch.manual_seed(123)
    other = agent_for(cfg)
    other.load_state_dict(state)
    ep = _batch(20, 0).reshape(-1)
    torch.testing.assert_close(other.predict_rewards(ep), agent.predict_rewards(ep))
    obs = TensorDict({"observation": ep.get("observation"), "is_init": ep.get("is_init")}, [20])
    torch.testing.assert_close(other.act(obs, None, False)[0], agent.act(obs, None, False)[0])
    assert other.counters == agent.counters and len(other.model_data) == len(agent.model_data)
    assert agent.counters["model_trainings"] == 2
    # the real data is not in the checkpoint: on resume the loop hands the agent its replay again
    assert "real" not in state and len(other.real) == 0


# ---------------------------------------------------------------------------- demonstrations
import csv  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

from dreamsmooth.backends import registry  # noqa: E402
from dreamsmooth.backends.common import demos  # noqa: E402

from smoothing_reference import kernel_taps, return_preserving  # noqa: E402

SOURCE_SMOOTH = {"kernel": "uniform", "delta": 5}  # the source run's smoothing: not the one re-applied
DEMO_SMOOTH = {"kernel": "gaussian", "sigma": 2.0}


@pytest.fixture(scope="module")
def tdmpc2_run(tmp_path_factory):
    """A TD-MPC2 run on the state `spike` env (6 episodes of 50 steps, all random: seed steps not
    reached), with another smoothing than the MBPO runs use; its run dir and its episodes' raw
    returns from its own metrics.csv (the stepper's sums, not read from the replay)."""
    run_dir = tmp_path_factory.mktemp("tdmpc2_source")
    cfg = OmegaConf.create(dict(
        algo={"name": "tdmpc2", "preset": "tiny", "latent_dim": 16, "mlp_dim": 16, "enc_dim": 16, "num_q": 2,
              "num_samples": 8, "num_elites": 2, "num_pi_trajs": 1, "iterations": 1, "batch_size": 8,
              "seed_steps": 1000, "collect_steps": 10},
        env=dict(name="spike", options={"length": 50, "reward": "dense"}), smooth=SOURCE_SMOOTH, seed=3, steps=300,
        eval_every=0, eval_episodes=1, checkpoint_every=0, device="cpu", logger="csv", threads=1))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "trained nothing": this run only collects
        registry.train_fn("tdmpc2")(cfg, run_dir)
    with open(run_dir / "metrics.csv", newline="") as f:
        returns = [float(r["train/return"]) for r in csv.DictReader(f) if r.get("train/return")]
    assert len(returns) == 6 and len(set(returns)) == 6
    return run_dir, returns


def demo_cfg(demos_path, steps, **algo):
    return cfg_for(env_options={"reward": "dense"}, smooth=DEMO_SMOOTH, steps=steps,
                   demos=str(demos_path), **algo)


def reference_smoothed(raw):
    return return_preserving(np.asarray(raw, dtype=np.float64), kernel_taps("gaussian", sigma=2.0), 1.0)


def demo_stream(run_dir, agent):
    """The MBPO run's stored demonstration entries (stream 1: after the env's stream 0), in order."""
    rb, _ = make_replay(agent.spec, 5000, RewardSmoother(**DEMO_SMOOTH))
    load_run(run_dir, rb)
    data = rb[: len(rb)]
    data = data[data.get("stream_id").reshape(-1) == 1]
    return data[torch.argsort(data.get("stream_step").reshape(-1))]


def test_demonstrations_from_a_tdmpc2_run_are_its_best_episodes_resmoothed_and_pretrained_on(tmp_path, tdmpc2_run):
    source, returns = tdmpc2_run
    seen = {}

    def spy_build(cfg, env, device):
        seen["agent"] = build_agent(cfg, env, device)
        return seen["agent"]

    # steps = one collection chunk: the run is the pre-training burst and nothing else
    cfg = demo_cfg(source, steps=10, num_demos=3, pretrain_steps=40, update_ratio=0.5, model_train_every=20)
    out = loop.train(cfg, tmp_path, spy_build)
    agent = seen["agent"]
    assert agent.spec.learning_starts == 0 and agent.spec.pretrain_updates == 40
    # 40 pre-training updates and none for the chunk's 10 steps (the burst owes nothing for them)
    assert out["updates"] == 40
    # model fits during the burst (agent steps stand still at 10): at the first update, then every
    # model_train_every * update_ratio = 10 updates -> before updates 0, 10, 20, 30
    assert agent.counters["model_trainings"] == 4
    assert agent.epoch == 0  # pre-training is not online time
    # the best 3 of the source's 6 episodes by raw return, in the source's order
    best = sorted(returns, reverse=True)[:3]
    data = demo_stream(tmp_path, agent)
    assert len(data) == 3 * 51  # 3 episodes of a reset entry and 50 steps
    eps = [data[i * 51:(i + 1) * 51] for i in range(3)]
    raw_returns = [float(e[1:].get(("next", "reward_raw")).double().sum()) for e in eps]
    np.testing.assert_allclose(sorted(raw_returns, reverse=True), best, rtol=1e-5)
    order = [min(range(6), key=lambda j: abs(returns[j] - r)) for r in raw_returns]  # in the source order
    assert order == sorted(order)
    for e in eps:
        assert bool(e[0].get("reset_entry")) and not bool(e[1:].get("reset_entry").any())
        assert bool(e[-1].get(("next", "done"))) and bool(e[-1].get(("next", "truncated")))
        assert not bool(e[1:-1].get(("next", "done")).any())
        raw = e[1:].get(("next", "reward_raw")).reshape(-1).double().numpy()
        np.testing.assert_allclose(e[1:].get(("next", "reward")).reshape(-1).double().numpy(),
                                   reference_smoothed(raw), rtol=1e-5, atol=1e-6)
        assert float(np.abs(reference_smoothed(raw) - raw).max()) > 1e-3
    # the agent's real buffer: every demonstration step, then the chunk's 10 steps
    real = agent.real.all()
    demo_obs = torch.cat([e[1:].get(("next", "observation")) for e in eps])
    assert len(agent.real) >= 150
    rb, _, _ = stored_replay(agent, tmp_path, DEMO_SMOOTH)
    assert_real_buffer_is_the_replay(agent, rb)  # the demonstrations, then the chunk's written steps
    for e in eps:
        idx = (real["next_observation"].unsqueeze(1) == e[1:].get(("next", "observation")).unsqueeze(0)).all(-1)
        hit = idx.float().argmax(0)
        assert bool(idx.any(0).all())
        torch.testing.assert_close(real["reward"][hit].reshape(-1), e[1:].get(("next", "reward")).reshape(-1))
    assert demo_obs.shape == (150, 4)


def test_a_demonstration_run_resumes_without_inserting_them_again(tmp_path, tdmpc2_run):
    source, _ = tdmpc2_run
    cfg = demo_cfg(source, steps=20, num_demos=2, pretrain_steps=30, update_ratio=0.5, model_train_every=20)
    loop.train(cfg, tmp_path, build_agent)
    cfg.steps = 40  # extend the run: it resumes from its checkpoint at step 20
    out = loop.train(cfg, tmp_path, build_agent)
    assert out["updates"] == 30 + 0.5 * (40 - 10)  # the burst once, then 0.5 per step after the first chunk
    assert len(demo_stream(tmp_path, agent_for(cfg))) == 2 * 51


def test_demonstrations_from_a_file_of_episodes(tmp_path):
    rng = np.random.default_rng(0)

    def episode(T, base):
        r = np.zeros(T, dtype=np.float32)
        r[T // 2] = base  # one sparse reward: smoothing spreads it
        return {"observation": rng.standard_normal((T + 1, 4)).astype(np.float32),
                "action": rng.uniform(-1, 1, (T, 1)).astype(np.float32), "reward": r}

    eps = [episode(30, 1.0), episode(40, 5.0), episode(20, 3.0), episode(30, 2.0)]
    eps[2]["terminated"] = np.arange(20) == 19
    path = tmp_path / "demos.pt"
    torch.save(eps, path)
    loaded = demos.load(demos.DemoSource(str(path), 2), ["observation"])
    assert [float(e["reward"].sum()) for e in loaded] == [5.0, 3.0]  # the best two, in file order
    seen = {}

    def spy_build(cfg, env, device):
        seen["agent"] = build_agent(cfg, env, device)
        return seen["agent"]

    loop.train(demo_cfg(path, steps=10, num_demos=2, pretrain_steps=4), tmp_path / "run", spy_build)
    data = demo_stream(tmp_path / "run", seen["agent"])
    assert len(data) == 41 + 21
    first, second = data[:41], data[41:]
    torch.testing.assert_close(first[0].get(("next", "observation")), torch.from_numpy(eps[1]["observation"][0]))
    torch.testing.assert_close(first[1:].get(("next", "observation")), torch.from_numpy(eps[1]["observation"][1:]))
    torch.testing.assert_close(first[1:].get("action"), torch.from_numpy(eps[1]["action"]))
    for e, src in ((first, eps[1]), (second, eps[2])):
        np.testing.assert_allclose(e[1:].get(("next", "reward_raw")).reshape(-1).numpy(), src["reward"])
        np.testing.assert_allclose(e[1:].get(("next", "reward")).reshape(-1).double().numpy(),
                                   reference_smoothed(src["reward"]), rtol=1e-5, atol=1e-6)
    assert bool(second[-1].get(("next", "terminated"))) and not bool(second[-1].get(("next", "truncated")))
    assert bool(first[-1].get(("next", "truncated"))) and not bool(first[-1].get(("next", "terminated")))
    # a file without the keys it needs, and a source that is neither a file nor a run dir
    torch.save([{"observation": eps[0]["observation"], "reward": eps[0]["reward"]}], tmp_path / "bad.pt")
    with pytest.raises(ValueError, match=r"needs the keys \['observation', 'action', 'reward'\]"):
        demos.load(demos.DemoSource(str(tmp_path / "bad.pt"), 1), ["observation"])
    with pytest.raises(ValueError, match="neither a run directory nor a .pt file"):
        demos.load(demos.DemoSource(str(tmp_path / "nope"), 1), ["observation"])
    with pytest.raises(ValueError, match="num_demos"):
        presets.resolve(OmegaConf.create({"preset": "paper", "demos": str(path)}), "dmc-walker-walk")
    hand = presets.resolve(OmegaConf.create({"preset": "paper", "demos": str(path)}), "hand")
    assert (hand.num_demos, hand.pretrain_steps) == (100, 30000)
    assert presets.resolve(OmegaConf.create({"preset": "paper"}), "robodesk").num_demos == 68


# ---------------------------------------------------------------------------- the fast paths' math
import copy  # noqa: E402

from torch.nn import functional as F  # noqa: E402

from dreamsmooth.backends.mbpo.adam import GroupedFusedAdam  # noqa: E402
from dreamsmooth.backends.mbpo.ensemble import EnsembleLinear  # noqa: E402
from dreamsmooth.backends.mbpo.sac import QEnsemble, Sac  # noqa: E402


def test_ensemble_layer_is_each_members_own_linear_layer():
    """The batched [E, B, in] layer against a per-member loop of F.linear with the same weights:
    outputs and every gradient."""
    torch.manual_seed(0)
    layer = EnsembleLinear(3, 5, 4)
    with torch.no_grad():
        layer.bias.normal_()
    x = torch.randn(3, 6, 5, requires_grad=True)
    g = torch.randn(3, 6, 4)
    (layer(x) * g).sum().backward()
    w = layer.weight.detach().clone().requires_grad_(True)
    b = layer.bias.detach().clone().requires_grad_(True)
    xr = x.detach().clone().requires_grad_(True)
    ref = torch.stack([F.linear(xr[e], w[e].T, b[e, 0]) for e in range(3)])
    (ref * g).sum().backward()
    torch.testing.assert_close(layer(x), ref)
    for mine, theirs in ((x.grad, xr.grad), (layer.weight.grad, w.grad), (layer.bias.grad, b.grad)):
        torch.testing.assert_close(mine, theirs)


def _adam_by_hand(params, grads, moments, step, lr, b1=0.9, b2=0.999, eps=1e-8):
    """Kingma & Ba's Adam update, in place; ``moments`` a list of [m, v] per parameter."""
    for p, g, mv in zip(params, grads, moments):
        mv[0].mul_(b1).add_(g, alpha=1 - b1)
        mv[1].mul_(b2).addcmul_(g, g, value=1 - b2)
        m_hat, v_hat = mv[0] / (1 - b1 ** step), mv[1] / (1 - b2 ** step)
        p.sub_(lr * m_hat / (v_hat.sqrt() + eps))


def _decay_in_the_loss(model, x, y):
    """The loss with the per-layer weight decay as the loss term d/2 * sum(W^2) (jannerm's form)."""
    return model.loss(x, y) + sum(d * 0.5 * (layer.weight ** 2).sum()
                                  for d, layer in zip(model.weight_decay, model.layers))


def test_weight_decay_by_parameter_groups_is_the_loss_terms_update():
    """train_step (decay in the optimiser's parameter groups, fused Adam) takes the steps of a
    hand-written Adam on the gradient of the loss with the decay term d/2 * sum(W^2) added: the
    decay's gradient d * W on the weights, none on the biases and log-variance bounds."""
    torch.manual_seed(0)
    decay = [0.3, 0.1, 0.2]  # large, so that a missing or misplaced decay shows
    model = GaussianEnsemble(3, 2, ensemble_size=2, num_elites=1, hidden=8, layers=2, weight_decay=decay, lr=1e-2)
    ref = GaussianEnsemble(3, 2, ensemble_size=2, num_elites=1, hidden=8, layers=2, weight_decay=decay, lr=1e-2)
    ref.load_state_dict(model.state_dict())
    params = list(ref.parameters())
    moments = [[torch.zeros_like(p), torch.zeros_like(p)] for p in params]
    for step in range(1, 6):
        x, y = torch.randn(2, 10, 3), torch.randn(2, 10, 2)
        loss = model.train_step(x, y)
        assert loss == pytest.approx(float(ref.loss(x, y).detach()), rel=1e-5)  # NLL and bounds, before the step
        grads = torch.autograd.grad(_decay_in_the_loss(ref, x, y), params)
        with torch.no_grad():
            _adam_by_hand(params, grads, moments, step, lr=1e-2)
    for (name, mine), theirs in zip(model.named_parameters(), ref.parameters()):
        torch.testing.assert_close(mine, theirs, rtol=1e-5, atol=1e-6, msg=name)


def test_an_optimizer_state_of_the_one_group_layout_resumes_with_its_moments():
    """A checkpoint whose model optimiser is one Adam over ``parameters()`` (the decay in the loss)
    loads into the parameter groups and goes on with the same moments: the next step equals that
    one-group Adam's next step on the loss with the decay term."""
    torch.manual_seed(0)
    decay = [0.3, 0.1, 0.2]
    old = GaussianEnsemble(3, 2, ensemble_size=2, num_elites=1, hidden=8, layers=2, weight_decay=decay, lr=1e-2)
    old_opt = torch.optim.Adam(old.parameters(), lr=1e-2)
    data = [(torch.randn(2, 10, 3), torch.randn(2, 10, 2)) for _ in range(4)]
    for x, y in data[:3]:
        old_opt.zero_grad()
        _decay_in_the_loss(old, x, y).backward()
        old_opt.step()
    new = GaussianEnsemble(3, 2, ensemble_size=2, num_elites=1, hidden=8, layers=2, weight_decay=decay, lr=1e-2)
    saved = copy.deepcopy({"module": old.state_dict(), "optimizer": old_opt.state_dict()})  # as from a file
    new.load_full_state_dict(saved)
    x, y = data[3]
    old_opt.zero_grad()
    _decay_in_the_loss(old, x, y).backward()
    old_opt.step()
    new.train_step(x, y)
    for mine, theirs in zip(new.parameters(), old.parameters()):
        torch.testing.assert_close(mine, theirs, rtol=1e-5, atol=1e-6)


def _decayed_groups(params, decays):
    """One Adam group per tensor with its weight_decay (two sharing a value: one kernel call)."""
    return [{"params": [p], "weight_decay": d} for p, d in zip(params, decays)]


def test_grouped_fused_adam_takes_torch_fused_adams_steps_exactly():
    """GroupedFusedAdam (the fused kernel called once per distinct hyperparameters, groups of equal
    hyperparameters merged, its lists reused while the gradients are written in place) against
    torch.optim.Adam(fused=True) on the same groups and gradients: bitwise equal parameters and
    moments after every step, with a learning-rate change on the way and a step where one
    parameter has no gradient (which both skip); and against Kingma & Ba's
    Adam by hand with the decay d * p in the gradient."""
    torch.manual_seed(0)
    decays = [0.3, 0.1, 0.1, 0.0]
    init = [torch.randn(3, 4), torch.randn(5), torch.randn(2, 2), torch.randn(4)]
    ours_p = [t.clone().requires_grad_(True) for t in init]
    torch_p = [t.clone().requires_grad_(True) for t in init]
    hand_p = [t.clone() for t in init]
    ours = GroupedFusedAdam(_decayed_groups(ours_p, decays), lr=1e-2)
    ref = torch.optim.Adam(_decayed_groups(torch_p, decays), lr=1e-2, fused=True)
    moments = [[torch.zeros_like(t), torch.zeros_like(t)] for t in init]
    hand_steps = [0] * len(init)
    for step in range(1, 8):
        if step == 6:
            for opt in (ours, ref):
                for group in opt.param_groups:
                    group["lr"] = 3e-3
        grads = [torch.randn_like(t) for t in init]
        with_grad = [i for i in range(len(init)) if not (step == 4 and i == 2)]
        for params in (ours_p, torch_p):  # written in place where there is one, as the ensemble does
            for i, p in enumerate(params):
                if i not in with_grad:
                    p.grad = None
                elif p.grad is None:
                    p.grad = grads[i].clone()
                else:
                    p.grad.copy_(grads[i])
        ours.step()
        ref.step()
        if step in (2, 3, 5, 6, 7):  # the short path, three calls for four groups, rebuilt after the
            calls = ours._cached[3]  # step without one gradient (5) and at the lr change (6)
            assert len(calls) == 3 and (step in (2, 5, 6) or calls is last_calls)
            last_calls = calls
        for i in with_grad:  # the hand-written Adam, one step count per parameter
            hand_steps[i] += 1
            _adam_by_hand([hand_p[i]], [grads[i] + decays[i] * hand_p[i]], [moments[i]], hand_steps[i],
                          lr=1e-2 if step < 6 else 3e-3)
        for a, b, h in zip(ours_p, torch_p, hand_p):
            assert torch.equal(a, b)
            torch.testing.assert_close(a.detach(), h, rtol=1e-5, atol=1e-6)
        for a, b in zip(ours_p, torch_p):
            for key in ("step", "exp_avg", "exp_avg_sq"):
                assert torch.equal(ours.state[a][key], ref.state[b][key])


def test_grouped_fused_adam_hands_a_flag_it_does_not_cover_to_torch_adam():
    """maximize switched on after GroupedFusedAdam's short path has run (its lists kept): the next
    steps are torch.optim.Adam(fused=True)'s with maximize, bitwise."""
    torch.manual_seed(0)
    ours_p = torch.randn(4).requires_grad_(True)
    torch_p = ours_p.detach().clone().requires_grad_(True)
    ours, ref = GroupedFusedAdam([ours_p], lr=1e-2), torch.optim.Adam([torch_p], lr=1e-2, fused=True)
    for step in range(6):
        g = torch.randn(4)
        for p in (ours_p, torch_p):
            if p.grad is None:
                p.grad = g.clone()
            else:
                p.grad.copy_(g)
        if step == 3:
            for opt in (ours, ref):
                opt.param_groups[0]["maximize"] = True
        ours.step()
        ref.step()
        assert torch.equal(ours_p, torch_p), step


def test_grouped_fused_adams_state_is_torch_adams():
    """A state saved by torch.optim.Adam(fused=True) loads into GroupedFusedAdam (one that has
    stepped already) and the next steps are torch's (and the other way round): the optimiser state
    layout is Adam's."""
    torch.manual_seed(0)
    decays = [0.2, 0.0]
    init = [torch.randn(3, 3), torch.randn(3)]
    a_p = [t.clone().requires_grad_(True) for t in init]
    a = torch.optim.Adam(_decayed_groups(a_p, decays), lr=1e-2, fused=True)
    grads = [[torch.randn_like(t) for t in init] for _ in range(6)]
    for g in grads[:3]:
        for p, gi in zip(a_p, g):
            p.grad = gi.clone()
        a.step()
    b_p = [torch.zeros_like(p).requires_grad_(True) for p in a_p]
    b = GroupedFusedAdam(_decayed_groups(b_p, decays), lr=1e-2)
    for _ in range(2):  # steps of its own first (its short path's lists built), then the loaded state
        for p in b_p:
            p.grad = torch.ones_like(p)
        b.step()
    with torch.no_grad():
        for p, q in zip(b_p, a_p):
            p.copy_(q)
    b.load_state_dict(copy.deepcopy(a.state_dict()))
    for g in grads[3:]:
        for params, opt in ((a_p, a), (b_p, b)):
            for p, gi in zip(params, g):
                p.grad.copy_(gi)
            opt.step()
    for x, y in zip(a_p, b_p):
        assert torch.equal(x, y)
    back = torch.optim.Adam(_decayed_groups([p.detach().clone().requires_grad_(True) for p in b_p], decays),
                            lr=1e-2, fused=True)
    back.load_state_dict(copy.deepcopy(b.state_dict()))
    assert all(torch.equal(back.state_dict()["state"][i][k], b.state_dict()["state"][i][k])
               for i in range(2) for k in ("step", "exp_avg", "exp_avg_sq"))


def _tiny_sac(obs_dim=3, action_dim=2, hidden=8, gamma=0.9, tau=0.1):
    from tensordict.nn import NormalParamExtractor
    from torchrl.modules import MLP
    actor = torch.nn.Sequential(MLP(in_features=obs_dim, out_features=2 * action_dim, num_cells=[hidden] * 2,
                                    activation_class=torch.nn.ReLU), NormalParamExtractor())
    return Sac(actor, obs_dim=obs_dim, action_dim=action_dim, hidden=hidden, depth=2, gamma=gamma, tau=tau,
               lr=1e-3, alpha_init=0.5, target_entropy="auto")


def _q_by_hand(q: QEnsemble, obs, action):
    """Each member's MLP as a loop of F.linear with its weights: ``[num_q, N]``."""
    x = torch.cat([obs, action], -1)
    out = []
    for e in range(q.num_q):
        h = x
        for i, layer in enumerate(q.layers):
            h = F.linear(h, layer.weight[e].T, layer.bias[e, 0])
            h = torch.relu(h) if i < len(q.layers) - 1 else h
        out.append(h[:, 0])
    return torch.stack(out)


def _tanh_gaussian_by_hand(actor, obs, eps):
    """Action tanh(u), u = loc + scale * eps, and log pi = sum(log N(u; loc, scale) - log(1 - tanh(u)^2))."""
    loc, scale = actor(obs)
    u = loc + scale * eps
    logp = torch.distributions.Normal(loc, scale).log_prob(u) - torch.log1p(-torch.tanh(u) ** 2)
    return torch.tanh(u), logp.sum(-1)


def test_sac_losses_against_the_hand_written_formulas():
    """Sac.losses on a tiny batch against SAC's formulas written out (Q by a per-member loop, the
    tanh Gaussian's density by hand, the same normal draws): values, and that each loss's gradient
    reaches only its own parameters (the actor's Q weights held constant, the target's none)."""
    torch.manual_seed(0)
    sac = _tiny_sac()
    with torch.no_grad():
        for p in sac.q_target.parameters():
            p.add_(0.1 * torch.randn_like(p))  # a target that differs from the Qs
    n = 7
    obs, action, next_obs = torch.randn(n, 3), torch.rand(n, 2) * 2 - 1, torch.randn(n, 3)
    reward, terminated = torch.randn(n, 1), torch.tensor([[False], [True]] * 3 + [[False]])
    torch.manual_seed(5)
    out = sac.losses(obs, action, reward, next_obs, terminated)
    torch.manual_seed(5)
    eps_next, eps = torch.randn(n, 2), torch.randn(n, 2)
    alpha = 0.5
    with torch.no_grad():
        a2, logp2 = _tanh_gaussian_by_hand(sac.actor_net, next_obs, eps_next)
        v2 = (_q_by_hand(sac.q_target, next_obs, a2) - alpha * logp2).min(0).values
        y = reward[:, 0] + 0.9 * (1 - terminated[:, 0].float()) * v2
        q = _q_by_hand(sac.q, obs, action)
        a1, logp1 = _tanh_gaussian_by_hand(sac.actor_net, obs, eps)
        q_pi = _q_by_hand(sac.q, obs, a1).min(0).values
    torch.testing.assert_close(out["loss_qvalue"], ((q - y) ** 2).sum(0).mean())
    torch.testing.assert_close(out["loss_actor"], (alpha * logp1 - q_pi).mean())
    torch.testing.assert_close(out["loss_alpha"], (-torch.tensor(alpha).log() * (logp1 - 2.0)).mean())
    torch.testing.assert_close(out["entropy"], -logp1.mean())
    actor, qs = list(sac.actor_net.parameters()), list(sac.q.parameters())
    g_actor = torch.autograd.grad(out["loss_actor"], actor + qs + [sac.log_alpha], retain_graph=True,
                                  allow_unused=True)
    assert all(g is None for g in g_actor[len(actor):]) and all(g is not None for g in g_actor[:len(actor)])
    g_q = torch.autograd.grad(out["loss_qvalue"], actor + qs + [sac.log_alpha], retain_graph=True,
                              allow_unused=True)
    assert all(g is None for g in g_q[:len(actor)]) and g_q[-1] is None
    assert all(g is not None for g in g_q[len(actor):-1])
    assert torch.autograd.grad(out["loss_alpha"], [sac.log_alpha])[0] is not None
    assert not any(p.requires_grad for p in sac.q_target.parameters())


def test_sac_step_moves_the_targets_a_tau_of_the_way():
    """After a step, target = (1 - tau) * target_before + tau * Q_after (Polyak averaging)."""
    torch.manual_seed(0)
    sac = _tiny_sac(tau=0.1)
    before = [p.clone() for p in sac.q_target.parameters()]
    n = 5
    sac.step(torch.randn(n, 3), torch.rand(n, 2) * 2 - 1, torch.randn(n, 1), torch.randn(n, 3),
             torch.zeros(n, 1, dtype=torch.bool))
    for t0, t1, q in zip(before, sac.q_target.parameters(), sac.q.parameters()):
        torch.testing.assert_close(t1, 0.9 * t0 + 0.1 * q)
        assert not torch.equal(t1, t0)


def test_sac_matches_torchrls_sac_loss_on_the_same_weights():
    """The losses equal torchrl's SACLoss (2 Qs, l2, delayed Qs, TD(0)) with the same actor, Q and
    target weights and the same normal draws."""
    from tensordict.nn import TensorDictModule
    from torchrl.data import Bounded
    from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
    from torchrl.objectives import SACLoss
    torch.manual_seed(0)
    sac = _tiny_sac()
    with torch.no_grad():
        for p in sac.q_target.parameters():
            p.add_(0.1 * torch.randn_like(p))
    actor = ProbabilisticActor(TensorDictModule(sac.actor_net, in_keys=["observation"], out_keys=["loc", "scale"]),
                               in_keys=["loc", "scale"], distribution_class=TanhNormal,
                               distribution_kwargs={"low": -torch.ones(2), "high": torch.ones(2)})
    qnet = ValueOperator(MLP(in_features=5, out_features=1, num_cells=[8, 8], activation_class=torch.nn.ReLU),
                         in_keys=["observation", "action"])
    loss = SACLoss(actor, qnet, num_qvalue_nets=2, loss_function="l2", alpha_init=0.5, target_entropy="auto",
                   action_spec=Bounded(-1.0, 1.0, shape=(2,)), delay_qvalue=True)
    loss.make_value_estimator(gamma=0.9)
    with torch.no_grad():
        for name, mine in (("qvalue_network_params", sac.q), ("target_qvalue_network_params", sac.q_target)):
            params = getattr(loss, name)
            linears = [k for k in params.keys(True, True) if k[-1] == "weight"]
            biases = [k for k in params.keys(True, True) if k[-1] == "bias"]
            for wk, bk, layer in zip(linears, biases, mine.layers):
                params.get(wk).copy_(layer.weight.transpose(1, 2))
                params.get(bk).copy_(layer.bias[:, 0])
    n = 7
    obs, action, next_obs = torch.randn(n, 3), torch.rand(n, 2) * 2 - 1, torch.randn(n, 3)
    reward, terminated = torch.randn(n, 1), torch.tensor([[False], [True]] * 3 + [[False]])
    td = TensorDict({"observation": obs, "action": action,
                     "next": {"observation": next_obs, "reward": reward, "done": terminated,
                              "terminated": terminated}}, [n])
    torch.manual_seed(5)
    theirs = loss(td)
    torch.manual_seed(5)
    mine = sac.losses(obs, action, reward, next_obs, terminated)
    for k in ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy"):
        torch.testing.assert_close(mine[k], theirs[k].detach() if k in ("alpha", "entropy") else theirs[k], msg=k)


def test_a_checkpoint_of_the_torchrl_loss_layout_is_refused_clearly():
    agent = agent_for(cfg_for())
    state = agent.state_dict()
    state["loss"] = state.pop("sac")
    with pytest.raises(ValueError, match="'sac'.*start a new run"):
        agent.load_state_dict(state)


# ---------------------------------------------------------------------------- hand-written passes
@pytest.mark.parametrize("beta", [0.0, 0.5])
def test_the_hand_written_backward_is_autograds_gradient_of_the_loss(beta):
    """GaussianEnsemble.backward (the hidden layers' written-out passes into reused buffers, the
    loss's gradient at the last layer's transposed output by hand) sets every .grad to plain
    autograd's gradient of ``loss`` (float64, so that the comparison is tight); calling it again
    overwrites the gradients (no accumulation), and a batch of another size gets buffers of its own."""
    torch.manual_seed(0)
    model = GaussianEnsemble(5, 4, ensemble_size=3, num_elites=2, hidden=16, layers=3, weight_decay=1e-4,
                             nll_beta=beta).double()
    with torch.no_grad():
        model.max_logvar.uniform_(-1.0, 1.0)  # bounds that clip: both softplus terms carry gradient
        model.min_logvar.uniform_(-2.0, -1.0)
    params = list(model.parameters())
    for n in (11, 11, 4):
        x, y = torch.randn(3, n, 5, dtype=torch.float64), 3 * torch.randn(3, n, 4, dtype=torch.float64)
        expected = torch.autograd.grad(model.loss(x, y), params)
        reward_nll = float(model.last_reward_nll)
        loss = model.backward(x, y)
        assert loss == pytest.approx(float(model.loss(x, y)), rel=1e-12)
        assert float(model.last_reward_nll) == pytest.approx(reward_nll, rel=1e-12)
        for (name, p), g in zip(model.named_parameters(), expected):
            torch.testing.assert_close(p.grad, g, rtol=1e-10, atol=1e-12, msg=name)


def test_tanh_normal_rsample_is_torchrls_tanh_normal_draw():
    """tanh_normal_rsample against torchrl's TanhNormal.rsample_and_log_prob on the same normal
    draws: actions, log-probabilities and their gradients in loc and scale, also where tanh
    saturates (loc +-12: the clamp at 1 - resolution is active)."""
    from torchrl.modules import TanhNormal
    from dreamsmooth.backends.mbpo.sac import tanh_normal_rsample
    torch.manual_seed(0)
    loc = torch.cat([torch.randn(6, 3), torch.tensor([[12.0, -12.0, 0.0]])]).requires_grad_(True)
    scale = (torch.rand(7, 3) + 0.1).requires_grad_(True)
    w = torch.randn(7, 3)
    results = []
    for draw in (lambda: tanh_normal_rsample(loc, scale),
                 lambda: TanhNormal(loc, scale, low=-torch.ones(3), high=torch.ones(3)).rsample_and_log_prob()):
        torch.manual_seed(3)
        action, logp = draw()
        grads = torch.autograd.grad((action * w).sum() + logp.sum(), [loc, scale], retain_graph=True)
        # through the clamp too: d action / d loc = 1 - action^2 there (about 2e-6), not 0
        saturated = torch.autograd.grad(action[6, :2].sum(), loc)[0][6, :2]
        results.append((action, logp, *grads, saturated))
    clamped = torch.tensor(1.0 - torch.finfo(torch.float32).resolution)  # tanh(+-12 + noise) rounds to +-1
    assert torch.equal(results[0][0].detach()[6, :2].abs(), clamped.expand(2))
    for name, mine, theirs in zip(("action", "log_prob", "d/d loc", "d/d scale"), *results):
        torch.testing.assert_close(mine, theirs, msg=name)
    assert bool((results[1][4] > 0).all())
    torch.testing.assert_close(results[0][4], results[1][4], rtol=1e-4, atol=0.0)


def test_sac_gradients_against_the_hand_written_losses():
    """The gradient of the summed SAC losses (Q's first layer split into the observations' share,
    used by both Q passes, and the actions' part) in every actor, Q and alpha parameter equals
    autograd's on SAC's formulas written out (per-member F.linear on [obs, action], the tanh
    Gaussian's density by hand, the same normal draws), the actor's Q weights held constant."""
    torch.manual_seed(0)
    sac = _tiny_sac()
    with torch.no_grad():
        for p in sac.q_target.parameters():
            p.add_(0.1 * torch.randn_like(p))
    n = 9
    obs, action, next_obs = torch.randn(n, 3), torch.rand(n, 2) * 2 - 1, torch.randn(n, 3)
    reward, terminated = torch.randn(n, 1), torch.tensor([[False], [True]] * 4 + [[False]])
    params = [*sac.actor_net.parameters(), *sac.q.parameters(), sac.log_alpha]
    torch.manual_seed(5)
    out = sac.losses(obs, action, reward, next_obs, terminated)
    mine = torch.autograd.grad(out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"], params)
    torch.manual_seed(5)
    eps_next, eps = torch.randn(n, 2), torch.randn(n, 2)
    alpha = sac.log_alpha.detach().exp()
    with torch.no_grad():
        a2, logp2 = _tanh_gaussian_by_hand(sac.actor_net, next_obs, eps_next)
        v2 = (_q_by_hand(sac.q_target, next_obs, a2) - alpha * logp2).min(0).values
        y = reward[:, 0] + 0.9 * (1 - terminated[:, 0].float()) * v2
    loss_q = ((_q_by_hand(sac.q, obs, action) - y) ** 2).sum(0).mean()
    a1, logp1 = _tanh_gaussian_by_hand(sac.actor_net, obs, eps)
    frozen = copy.deepcopy(sac.q).requires_grad_(False)
    loss_actor = (alpha * logp1 - _q_by_hand(frozen, obs, a1).min(0).values).mean()
    loss_alpha = (-sac.log_alpha * (logp1.detach() - 2.0)).mean()
    theirs = torch.autograd.grad(loss_actor + loss_q + loss_alpha, params)
    for i, (g_mine, g_theirs) in enumerate(zip(mine, theirs)):
        torch.testing.assert_close(g_mine, g_theirs, rtol=1e-5, atol=1e-6, msg=f"parameter {i}")
