"""TD-MPC 2022 (dreamsmooth.backends.tdmpc) against hand-computed values: the MSE reward and value
losses and the TD-error priorities, prioritised sampling (frequency ~ priority^alpha, importance
weights ~ P^-beta), the horizon and std schedules, frame stacking at episode boundaries, and the
settings of the presets. The whole-loop behaviour is in the parametrised tests/test_backends.py."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict

from dreamsmooth import RewardSmoother
from dreamsmooth.backends.common.agent import PRIORITY_WEIGHT, LoopClock, PrioritizedReplay, TrainSpec
from dreamsmooth.backends.common.replay import make_replay, sample_windows, transitions, write_priorities
from dreamsmooth.backends.tdmpc import presets
from dreamsmooth.backends.tdmpc.agent import TdMpc
from dreamsmooth.backends.tdmpc.frames import stack_frames, step_stack
from dreamsmooth.backends.tdmpc.learner import TdMpcLearner
from dreamsmooth.backends.tdmpc.model import TOLD
from dreamsmooth.backends.tdmpc.schedules import Linear, planning_horizon

torch.set_num_threads(1)


def small_learner(horizon=2, rho=0.5, discount=0.9):
    torch.manual_seed(0)
    model = TOLD(obs_dim=3, pixels=False, action_dim=1, latent_dim=4, enc_dim=8, mlp_dim=8, num_channels=0,
                 frame_stack=1)
    learner = TdMpcLearner(model, horizon=horizon, discount=discount, rho=rho, consistency_coef=2.0,
                           reward_coef=0.5, value_coef=0.1, lr=1e-3, grad_clip_norm=10.0, tau=0.01, update_freq=2,
                           policy_std=0.05, shift_pad=0)
    return model, learner


def window_tensors(rewards):
    r = torch.tensor(rewards, dtype=torch.float32).unsqueeze(-1)  # [B, H, 1]
    B, H = r.shape[:2]
    return torch.randn(B, H + 1, 3), torch.zeros(B, H, 1), r, torch.zeros(B, H, 1), torch.ones(B)


# ---------------------------------------------------------------- losses and priorities
def test_reward_and_value_losses_are_rho_weighted_mse_by_hand():
    """Zero-initialised reward head and Qs predict 0, so with rewards [[1, 2], [3, 0]], rho 0.5:
    reward loss per window sum_t rho^t r_t^2 = [3, 9] (mean 6); TD target = r (Q' = 0), value loss
    sum_t rho^t 2 r_t^2 = [6, 18] (mean 12); priority sum_t rho^t 2 |r_t| = [4, 6]."""
    _, learner = small_learner()
    _, _, priority, terms = learner.losses(*window_tensors([[1.0, 2.0], [3.0, 0.0]]))
    assert terms["reward_loss"] == pytest.approx(6.0)
    assert terms["critic_loss"] == pytest.approx(12.0)
    torch.testing.assert_close(priority, torch.tensor([4.0, 6.0]))
    # the model loss: 2 consistency + 0.5 reward + 0.1 value (no term reaches the 1e4 clamp)
    assert terms["model_loss"] == pytest.approx(2 * terms["loss_consistency"] + 0.5 * 6.0 + 0.1 * 12.0, rel=1e-5)


def test_reward_loss_with_a_constant_prediction_by_hand():
    """Reward head's last bias 0.5 (weights 0): per window (0.5 - 1)^2 + 0.5 (0.5 - 2)^2 = 1.375 and
    (0.5 - 3)^2 + 0.5 (0.5 - 0)^2 = 6.375; mean 3.875."""
    model, learner = small_learner()
    with torch.no_grad():
        model.reward[-1].bias.fill_(0.5)
    _, _, _, terms = learner.losses(*window_tensors([[1.0, 2.0], [3.0, 0.0]]))
    assert terms["reward_loss"] == pytest.approx(3.875)


def test_importance_weights_scale_each_window_and_the_gradient_by_one_over_horizon():
    """loss = mean_B(w * total) / H: weights [1, 0] drop window 2; with H = 2 the loss is total_1 / 4."""
    _, learner = small_learner()
    obs, act, r, term, _ = window_tensors([[1.0, 2.0], [3.0, 0.0]])
    loss, _, _, _ = learner.losses(obs, act, r, term, torch.tensor([1.0, 0.0]))
    _, _, _, only_first = learner.losses(obs[:1], act[:1], r[:1], term[:1], torch.ones(1))
    assert float(loss.detach()) == pytest.approx(only_first["model_loss"] / 4, rel=1e-5)


def test_terminations_stop_the_td_target():
    """A termination at t makes y_t = r_t; Q' is 0 here anyway, so give the target Q a bias of 1:
    y = r + 0.9 * 1 where alive, r where terminated."""
    _, learner = small_learner()
    with torch.no_grad():
        learner.target.q1[-1].bias.fill_(1.0)
        learner.target.q2[-1].bias.fill_(1.0)
    obs, act, r, term, w = window_tensors([[1.0, 2.0]])
    _, _, priority_alive, _ = learner.losses(obs, act, r, term, w)
    term[0, 0] = 1.0
    _, _, priority_term, _ = learner.losses(obs, act, r, term, w)
    # Q = 0 online: priority = 2 (|y_0| + 0.5 |y_1|)
    assert float(priority_alive) == pytest.approx(2 * ((1 + 0.9) + 0.5 * (2 + 0.9)), rel=1e-5)
    assert float(priority_term) == pytest.approx(2 * (1 + 0.5 * (2 + 0.9)), rel=1e-5)


def test_target_network_moves_by_tau_on_every_second_update():
    model, learner = small_learner()
    args = window_tensors([[1.0, 2.0], [3.0, 0.0]])
    w_target = learner.target.q1[0].weight.detach().clone()
    learner.update(*args)  # update 0: EMA
    w_online = model.q1[0].weight.detach().clone()
    torch.testing.assert_close(learner.target.q1[0].weight, 0.99 * w_target + 0.01 * w_online)
    before = learner.target.q1[0].weight.detach().clone()
    learner.update(*args)  # update 1: no EMA
    torch.testing.assert_close(learner.target.q1[0].weight, before)


# ---------------------------------------------------------------- prioritised replay
def episode_entries(ep: int, n: int, obs0: float) -> TensorDict:
    """A reset entry then ``n`` steps of episode ``ep`` in the replay's layout; observation = obs0 + index."""
    m = n + 1
    idx = torch.arange(m, dtype=torch.float32)
    done = torch.zeros(m, 1, dtype=torch.bool)
    done[0] = done[-1] = True
    reset = torch.zeros(m, 1, dtype=torch.bool)
    reset[0] = True
    is_init = torch.zeros(m, 1, dtype=torch.bool)
    is_init[1] = True
    return TensorDict({
        "action": torch.zeros(m, 1), "is_init": is_init, "reset_entry": reset,
        "stream_id": torch.zeros(m, dtype=torch.long), "stream_step": torch.arange(m),
        "episode_id": torch.full((m,), ep), "collector": {"traj_ids": torch.tensor([2**48 + ep] + [ep] * n)},
        "next": {"observation": (obs0 + idx).unsqueeze(-1), "reward": torch.zeros(m, 1), "done": done,
                 "terminated": torch.zeros(m, 1, dtype=torch.bool), "truncated": done.clone()},
    }, [m])


def per_spec(batch_size: int, length: int = 1, alpha: float = 0.6, beta: float = 0.4) -> TrainSpec:
    return TrainSpec(capacity=1000, batch_size=batch_size, length=length, across_episodes=False,
                     obs_keys=("observation",), learning_starts=0, update_ratio=1.0,
                     prioritized=PrioritizedReplay(alpha, beta))


def test_prioritized_sampling_follows_priority_to_the_alpha_with_importance_weights():
    """One episode: a reset entry + 5 steps = 6 entries, windows of 2 -> starts 0..4. Priorities
    1..5: starts drawn with P_i = p_i^0.6 / sum; in a batch, w_i / w_j = (P_i / P_j)^-0.4."""
    np.random.seed(0)
    torch.manual_seed(0)
    spec = per_spec(batch_size=50)
    rb, _ = make_replay(spec, 100, RewardSmoother("none"))
    rb.extend(episode_entries(0, 5, 0.0))
    p = torch.tensor([1.0, 2.0, 3.0, 4.0, 5.0])
    write_priorities(rb, torch.arange(5), p)
    counts = torch.zeros(6)
    for _ in range(200):
        window, starts = sample_windows(rb, spec)
        counts += torch.bincount(starts, minlength=6).float()
        first = window["next", "observation"][:, 0, 0].long()
        assert torch.equal(first, starts)  # the window begins at its start entry
        w = window[PRIORITY_WEIGHT][:, 0]
        assert float(w.max()) == pytest.approx(1.0)
        P = (p + 1e-6) ** 0.6
        expected = (P[starts] / P[starts].min()) ** -0.4  # largest weight (the least likely start) is 1
        torch.testing.assert_close(w, expected, rtol=1e-4, atol=1e-6)
    assert counts[5] == 0  # the last entry cannot start a window of 2
    freq = counts[:5] / counts.sum()
    target = p ** 0.6 / (p ** 0.6).sum()
    torch.testing.assert_close(freq, target, atol=0.01, rtol=0)


def test_priorities_from_the_td_error_go_back_to_the_sampler():
    """An agent update's priorities (hand values [4, 6] from the zero-initialised model, see above)
    written for two windows: afterwards those two starts are sampled in the ratio (4/6)^0.6, and a
    start whose priority is ~0 no more."""
    np.random.seed(1)
    _, learner = small_learner()
    _, _, priority, _ = learner.losses(*window_tensors([[1.0, 2.0], [3.0, 0.0]]))
    spec = per_spec(batch_size=40, length=1)
    rb, _ = make_replay(spec, 100, RewardSmoother("none"))
    rb.extend(episode_entries(0, 3, 0.0))  # entries 0..3, starts 0..2
    write_priorities(rb, torch.tensor([0, 1, 2]), torch.cat([priority, torch.zeros(1)]))
    counts = torch.zeros(4)
    for _ in range(300):
        _, starts = sample_windows(rb, spec)
        counts += torch.bincount(starts, minlength=4).float()
    assert counts[2] / counts.sum() < 1e-3
    assert float(counts[0] / counts[1]) == pytest.approx((4 / 6) ** 0.6, rel=0.05)


def test_prioritized_replay_refuses_several_envs():
    with pytest.raises(ValueError, match="num_envs=1"):
        make_replay(per_spec(4), 100, RewardSmoother("none"), num_envs=2)
    with pytest.raises(ValueError, match="alpha"):
        PrioritizedReplay(1.5, 0.4)


# ---------------------------------------------------------------- schedules
def test_std_schedule_at_hand_computed_steps():
    s = Linear(0.5, 0.05, 25_000)
    assert s(0) == pytest.approx(0.5)
    assert s(12_500) == pytest.approx(0.275)
    assert s(5_000) == pytest.approx(0.5 - 0.45 * 0.2)
    assert s(25_000) == pytest.approx(0.05) and s(1e6) == pytest.approx(0.05)


def test_horizon_schedule_at_hand_computed_steps():
    s = Linear(1, 5, 25_000)  # 1 + 4 t / 25000, rounded down, at most 5
    assert [planning_horizon(s, 5, t) for t in (0, 6_249, 6_250, 12_500, 18_749, 18_750, 25_000, 90_000)] == \
        [1, 1, 2, 3, 3, 4, 5, 5]
    assert planning_horizon(s, 3, 90_000) == 3  # never beyond the model's horizon


def test_agent_schedules_read_the_loops_clock():
    cfg = OmegaConf.create({"preset": "paper"})
    p = presets.resolve(cfg, pixels=False, episode_length=500)
    agent = TdMpc(p, pixels=False, obs_dim=3, action_dim=1, scale_actions=False, device="cpu")
    clock = LoopClock(agent_steps=5000)  # the seed steps done
    agent.bind_clock(clock)
    assert agent.step == 5000 and agent.plan_horizon() == 1 and agent.plan_min_std() == pytest.approx(0.41)
    obs = TensorDict({"observation": torch.zeros(1, 3), "is_init": torch.ones(1, 1, dtype=torch.bool)}, [1])
    clock.tick(1249)  # step 6249: horizon still 1
    _, (mean, _) = agent.act(obs, None, explore=True)
    assert mean.shape == (1, 1, 1) and agent.step == 6249
    clock.tick(1)
    _, (mean, _) = agent.act(obs, (mean, None), explore=False)  # the warm start grows with the horizon
    assert mean.shape == (1, 2, 1) and agent.plan_horizon() == 2 and agent.step == 6250  # acting counts nothing


def test_planner_std_never_below_the_scheduled_bound():
    cfg = OmegaConf.create({"preset": "tiny", "iterations": 3})
    p = presets.resolve(cfg, pixels=False, episode_length=500)
    agent = TdMpc(p, pixels=False, obs_dim=3, action_dim=2, scale_actions=False, device="cpu")
    obs = TensorDict({"observation": torch.randn(4, 3), "is_init": torch.ones(4, 1, dtype=torch.bool)}, [4])
    for steps, bound in ((1000, 0.5 - 0.45 * 1000 / 5000), (11_000, 0.05)):
        agent.bind_clock(LoopClock(agent_steps=steps))
        assert agent.plan_min_std() == pytest.approx(bound)
        agent.act(obs, None, explore=False)
        assert agent.stats()["plan/std_mean"] >= bound - 1e-6


# ---------------------------------------------------------------- frame stacking
def test_stack_frames_never_reaches_into_the_previous_episode():
    """Frames valued by time index; an episode starts at t = 2: the stacks (k = 3) at t = 2, 3, 4
    are [2,2,2], [2,2,3], [2,3,4]; t = 1 (previous episode) is [0,0,1] (row start clamped)."""
    frames = torch.arange(5, dtype=torch.float32).view(1, 5, 1, 1, 1).expand(1, 5, 3, 2, 2)
    is_init = torch.tensor([[True, False, True, False, False]])
    out = stack_frames(frames, is_init, 3)  # [1, 5, 9, 2, 2]
    firsts = out[0, :, ::3, 0, 0]  # the first channel of each stacked frame
    assert firsts.tolist() == [[0, 0, 0], [0, 0, 1], [2, 2, 2], [2, 2, 3], [2, 3, 4]]


def test_step_stack_restarts_at_is_init():
    frame = lambda v: torch.full((1, 3, 2, 2), float(v))  # noqa: E731
    hist, seen = None, []
    for v, init in ((1, True), (2, False), (3, False), (7, True), (8, False)):
        stack, hist = step_stack(hist, frame(v), torch.tensor([init]), 3)
        seen.append(stack[0, ::3, 0, 0].tolist())
    assert seen == [[1, 1, 1], [1, 1, 2], [1, 2, 3], [7, 7, 7], [7, 7, 8]]


def test_training_windows_of_pixel_agent_stay_in_one_episode():
    """Replay windows for a pixel agent with frame_stack 3 and horizon 2 (4 steps each): every
    stacked observation of a sampled batch holds frames of one episode only (frame value =
    100 * episode + step)."""
    torch.manual_seed(0)
    cfg = OmegaConf.create({"preset": "tiny", "horizon": 2, "batch_size": 32, "per": False})
    p = presets.resolve(cfg, pixels=True, episode_length=8)
    agent = TdMpc(p, pixels=True, obs_dim=None, action_dim=1, scale_actions=False, device="cpu")
    assert agent.spec.length == 4
    rb, _ = make_replay(agent.spec, 200, RewardSmoother("none"))
    for ep, n in ((0, 6), (1, 8), (2, 5)):
        e = episode_entries(ep, n, 100.0 * ep)
        v = e.get(("next", "observation")).view(-1, 1, 1, 1).expand(-1, 3, 64, 64).to(torch.uint8)
        e = e.exclude(("next", "observation"))
        e.set(("next", "pixels"), v.clone())
        rb.extend(e)
    for _ in range(10):
        batch = transitions(rb.sample(), ("pixels",))
        obs, action, reward, _ = agent._windows(batch)
        assert obs.shape == (32, 3, 9, 64, 64) and action.shape == (32, 2, 1) and reward.shape == (32, 2, 1)
        values = obs[:, :, ::3, 0, 0]  # [B, H + 1, 3 frames]
        episode = torch.div(values, 100, rounding_mode="floor")
        assert (episode == episode[:, :1, :1]).all()
        step = values - 100 * episode
        assert (step[:, :, 1:] - step[:, :, :-1] == 1).all()  # consecutive frames, oldest first


# ---------------------------------------------------------------- presets
def test_paper_preset_settings():
    s = presets.resolve(OmegaConf.create({"preset": "paper"}), pixels=False, episode_length=300)
    x = presets.resolve(OmegaConf.create({"preset": "paper"}), pixels=True, episode_length=300)
    assert (s.latent_dim, x.num_channels, s.iterations, x.iterations) == (128, 64, 12, 6)  # Table 2
    assert (s.batch_size, s.lr, x.batch_size, x.lr) == (512, 1e-3, 256, 3e-4)
    assert (s.frame_stack, x.frame_stack, s.horizon, s.num_pi_trajs) == (1, 3, 5, 25)
    assert (s.reward_coef, s.value_coef, s.consistency_coef, s.rho) == (0.5, 0.1, 2.0, 0.5)
    assert (s.per_alpha, s.per_beta, s.seed_steps, s.pretrain_updates) == (0.6, 0.4, 5000, 5000)
    assert (s.momentum, s.temperature, s.tau, s.update_freq, s.discount) == (0.1, 0.5, 0.01, 2, 0.99)
    assert s.collect_steps == 300  # updates after each episode
    with pytest.raises(KeyError, match="algo.latent"):
        presets.resolve(OmegaConf.create({"latent": 3}), pixels=False, episode_length=300)


# ---------------------------------------------------------------- shared MPPI
def test_mppi_momentum_moves_the_mean_toward_the_elite_by_hand():
    """One elite, always the prior's constant sequence 0.5 (it has the best value): the mean goes
    0 -> 0.1 * 0 + 0.9 * 0.5 = 0.45 -> 0.1 * 0.45 + 0.9 * 0.5 = 0.495 over two iterations."""
    from dreamsmooth.backends.common import mppi

    torch.manual_seed(0)
    s = mppi.MppiSettings(horizon=3, num_samples=16, num_elites=1, num_pi_trajs=1, iterations=2, temperature=0.5,
                          min_std=0.05, max_std=2.0, momentum=0.1)
    prior = lambda z, h: torch.full((h, z.shape[0], z.shape[1], 2), 0.5)  # noqa: E731
    value = lambda z, a: -((a - 0.5) ** 2).sum(dim=(0, 3))  # noqa: E731  [B, N]: 0 for the prior's
    _, mean, _ = mppi.plan(torch.zeros(2, 4), None, torch.ones(2, dtype=torch.bool), False, s, value, prior, 2)
    torch.testing.assert_close(mean, torch.full((2, 3, 2), 0.495))
