"""TD-MPC2 losses (torchrl's TdMpc2Loss as used by dreamsmooth.backends.tdmpc2) vs hand computation."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict

from dreamsmooth.backends.tdmpc2.learner import EpisodicTdMpc2Loss, TdMpc2Learner
from dreamsmooth.backends.tdmpc2.model import build_networks

torch.set_num_threads(1)
B, H, OBS, ACT = 5, 3, 4, 2
VMIN, VMAX, BINS = -10.0, 10.0, 101


def nets_for_test(episodic=False, seed=0):
    torch.manual_seed(seed)
    nets = build_networks(pixels=False, obs_dim=OBS, action_dim=ACT, latent_dim=16, mlp_dim=16,
                          enc_dim=16, num_enc_layers=2, num_channels=8, num_q=2, num_bins=BINS,
                          vmin=VMIN, vmax=VMAX, dropout=0.0, simnorm_dim=8,
                          # a (numerically) deterministic prior: std = e^-30
                          log_std_min=-30.0, log_std_max=-29.9, episodic=episodic)
    with torch.no_grad():  # non-trivial reward and Q heads (torchrl zero-inits their last layer)
        nets.world_model.reward_head.module[-1].weight.normal_(0, 0.3)
        for k, v in nets.q_ensemble.q_params.items(True, True):
            v.add_(0.3 * torch.randn_like(v))
        for k, v in nets.q_ensemble.target_q_params.items(True, True):
            v.add_(0.3 * torch.randn_like(v))
    return nets


def hand_batch(seed=1, terminated_at=None):
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(B, H + 1, OBS, generator=g)
    term = torch.zeros(B, H, 1, dtype=torch.bool)
    if terminated_at is not None:
        term[terminated_at] = True
    return TensorDict({
        "observation": obs[:, :-1],
        "action": torch.rand(B, H, ACT, generator=g) * 2 - 1,
        "next": {"observation": obs[:, 1:],
                 "reward": torch.randn(B, H, 1, generator=g) * 3,
                 "terminated": term},
    }, batch_size=[B, H])


def two_hot(x):
    """Symlog two-hot by the paper's definition, one scalar at a time."""
    out = torch.zeros(*x.shape, BINS)
    flat_x, flat_o = x.reshape(-1), out.reshape(-1, BINS)
    width = (VMAX - VMIN) / (BINS - 1)
    for i, v in enumerate(flat_x.tolist()):
        s = min(max(math.copysign(math.log1p(abs(v)), v), VMIN), VMAX)
        pos = (s - VMIN) / width
        lo = min(int(math.floor(pos)), BINS - 1)
        frac = pos - lo
        flat_o[i, lo] += 1 - frac
        if frac > 0:
            flat_o[i, lo + 1] += frac
    return out


def soft_ce(logits, target):
    target = target.reshape(logits.shape[:-1])  # [..., 1] scalars -> one per logit row
    return -(two_hot(target) * F.log_softmax(logits, -1)).sum(-1)


def by_hand(nets, batch, rho, discount):
    """The TD-MPC2 paper's / reference's model losses, written out with the raw modules."""
    wm, q = nets.world_model, nets.q_ensemble
    enc = wm.encoder.module
    dyn, rew = wm.dynamics.module, wm.reward_head.module
    pi_net = nets.policy_prior.module.network
    qp, qt = q.q_params, q.target_q_params
    template = q._q_template

    def q_all(params, z, a):
        outs = []
        for i in range(q.num_q):
            with params[i].to_module(template):
                outs.append(template(torch.cat([z, a], -1)))
        return torch.stack(outs)  # [num_q, ..., bins]

    def decode(logits):
        support = torch.linspace(VMIN, VMAX, BINS)
        s = (torch.softmax(logits, -1) * support).sum(-1, keepdim=True)
        return torch.sign(s) * (torch.exp(s.abs()) - 1)

    obs, act = batch["observation"], batch["action"]
    nobs, r, term = batch["next", "observation"], batch["next", "reward"], batch["next", "terminated"].float()
    with torch.no_grad():
        next_z = enc(nobs)
        next_a = torch.tanh(pi_net(next_z).chunk(2, -1)[0])  # deterministic prior
        q_next = decode(q_all(qt, next_z, next_a)).min(0).values  # num_q=2: min of both
        td = r + discount * (1 - term) * q_next
    z = enc(obs[:, 0])
    cons = rew_l = val_l = 0.0
    by_hand.reward_per_step = []
    for t in range(H):
        a = act[:, t]
        zc = z
        z = dyn(torch.cat([zc, a], -1))
        w = rho ** t
        cons = cons + w * ((z - next_z[:, t]) ** 2).mean()
        l_t = soft_ce(rew(torch.cat([zc, a], -1)), r[:, t]).mean()
        by_hand.reward_per_step.append(l_t.item())
        rew_l = rew_l + w * l_t
        qs = q_all(qp, zc, a)
        val_l = val_l + w * sum(soft_ce(qs[i], td[:, t]).mean() for i in range(q.num_q))
    return cons / H, rew_l / H, val_l / (H * q.num_q)


def make_learner(nets, rho=0.5, discount=0.9, **kw):
    opts = dict(horizon=H, discount=discount, rho=rho, consistency_coef=20.0, reward_coef=0.1,
                value_coef=0.1, entropy_coef=1e-4, lr=3e-4, enc_lr_scale=0.3,
                grad_clip_norm=20.0, tau=0.01)
    opts.update(kw)
    return TdMpc2Learner(nets, **opts)


@pytest.mark.parametrize("rho", [0.5, 0.0, 1.0])
@pytest.mark.parametrize("terminated_at", [None, (1, 2)])
def test_model_losses_match_hand_computation(rho, terminated_at):
    nets = nets_for_test()
    learner = make_learner(nets, rho=rho)
    batch = hand_batch(terminated_at=terminated_at)
    total, meta = learner.loss.model_loss(batch.clone())
    cons, rew_l, val_l = by_hand(nets, batch, rho, 0.9)
    torch.testing.assert_close(meta["loss_consistency"], cons.detach(), rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(meta["loss_reward"], rew_l.detach(), rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(meta["loss_value"], val_l.detach(), rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(total.detach(), (20 * cons + 0.1 * rew_l + 0.1 * val_l).detach(),
                               rtol=1e-4, atol=1e-6)


def test_rho_weighting_over_the_horizon():
    """Per-step losses l_t are weighted by rho**t and the sum divided by H."""
    nets = nets_for_test()
    batch = hand_batch()
    by_hand(nets, batch, 1.0, 0.9)
    l = by_hand.reward_per_step
    assert len(l) == H and len(set(round(x, 6) for x in l)) == H
    for rho in (0.0, 0.5, 1.0):
        _, meta = make_learner(nets, rho=rho).loss.model_loss(batch.clone())
        expected = sum(rho ** t * l[t] for t in range(H)) / H
        assert meta["loss_reward"].item() == pytest.approx(expected, rel=1e-4)


def test_terminated_transitions_do_not_bootstrap():
    nets = nets_for_test()
    learner = make_learner(nets, discount=0.9)
    batch = hand_batch()
    nz = learner.loss._encode(batch["next", "observation"])
    term = torch.ones(B, H, 1)
    td = learner.loss._td_targets(nz, batch["next", "reward"], term)
    torch.testing.assert_close(td, batch["next", "reward"])
    td_alive = learner.loss._td_targets(nz, batch["next", "reward"], torch.zeros(B, H, 1))
    assert not torch.allclose(td_alive, batch["next", "reward"])


def test_actor_loss_rho_weighted_over_horizon_plus_one():
    nets = nets_for_test()
    learner = make_learner(nets, rho=0.5)
    z = torch.randn(B, H + 1, 16).softmax(-1)
    torch.manual_seed(7)  # same prior noise in the loss and below
    loss, meta = learner.loss.actor_loss_from_latents(z)
    torch.manual_seed(7)
    # by hand: deterministic prior; both Qs averaged (num_q=2); scale from the first step
    pi_out = nets.policy_prior(TensorDict({"latent": z}, batch_size=[B, H + 1]))
    a = pi_out["action"]
    logits = nets.q_ensemble(TensorDict({"latent": z, "action": a}, [B, H + 1]))["q_logits"]
    support = torch.linspace(VMIN, VMAX, BINS)
    s = (torch.softmax(logits, -1) * support).sum(-1)
    qv = (torch.sign(s) * (torch.exp(s.abs()) - 1)).mean(-1, keepdim=True)  # [B, H+1, 1]
    first = qv[:, 0, 0].detach().sort().values
    def pct(p):
        pos = p * (B - 1) / 100
        lo, hi = math.floor(pos), math.ceil(pos)
        return first[lo] * (1 - (pos - lo)) + first[hi] * (pos - lo)
    scale = 1 + 0.01 * (max(float(pct(95) - pct(5)), 1.0) - 1)
    rho = 0.5 ** torch.arange(H + 1).view(1, -1, 1)
    expected = (-(1e-4 * pi_out["scaled_entropy"] + qv / scale) * rho).mean()
    torch.testing.assert_close(loss, expected, rtol=1e-4, atol=1e-5)
    assert meta["pi_scale"].item() == pytest.approx(scale, rel=1e-5)


def test_episodic_termination_loss_is_bce_on_rolled_out_latents():
    nets = nets_for_test(episodic=True)
    learner = make_learner(nets)
    assert isinstance(learner.loss, EpisodicTdMpc2Loss)
    batch = hand_batch(terminated_at=(0, 2))
    total, meta = learner.loss.model_loss(batch.clone())
    plain = make_learner(nets).loss  # same nets -> rebuild a plain TdMpc2Loss for comparison
    from torchrl.objectives import TdMpc2Loss
    plain = TdMpc2Loss(nets.world_model, nets.policy_prior, nets.q_ensemble, horizon=H,
                       discount=0.9)
    base, _ = plain.model_loss(batch.clone())
    enc, dyn = nets.world_model.encoder.module, nets.world_model.dynamics.module
    z = enc(batch["observation"][:, 0])
    zs = []
    for t in range(H):
        z = dyn(torch.cat([z, batch["action"][:, t]], -1))
        zs.append(z)
    logits = nets.termination.module(torch.stack(zs, 1))
    bce = F.binary_cross_entropy_with_logits(logits, batch["next", "terminated"].float())
    torch.testing.assert_close(meta["loss_termination"], bce.detach(), rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(total.detach(), (base + bce).detach(), rtol=1e-4, atol=1e-5)
    total.backward()
    assert nets.termination.module[0].weight.grad.abs().sum() > 0


def test_optimizers_clipping_and_target_update_follow_the_reference():
    nets = nets_for_test()
    learner = make_learner(nets, tau=0.01, grad_clip_norm=1e-3)
    groups = learner.optim_model.param_groups
    assert groups[0]["lr"] == pytest.approx(3e-4 * 0.3)  # encoder
    assert all(g["lr"] == pytest.approx(3e-4) for g in groups[1:])
    enc_ids = {id(p) for p in nets.world_model.encoder.parameters()}
    assert {id(p) for p in groups[0]["params"]} == enc_ids
    assert learner.optim_pi.param_groups[0]["eps"] == 1e-5
    pi_ids = {id(p) for p in nets.policy_prior.parameters()}
    model_ids = {id(p) for g in groups for p in g["params"]}
    assert not pi_ids & model_ids
    target_before = nets.q_ensemble.target_q_params.data.clone()
    m = learner.update(hand_batch())
    online = nets.q_ensemble.q_params.data
    expected = target_before.apply(lambda t, o: t + 0.01 * (o - t), online)
    for k, v in nets.q_ensemble.target_q_params.data.items(True, True):
        torch.testing.assert_close(v, expected.get(k))
    assert learner.updates == 1
    assert {"loss_consistency", "reward_loss", "critic_loss", "actor_loss", "model_loss",
            "model_grad_norm"} <= set(m)
    # clip at 1e-3: Adam's first step is lr-sized regardless, so check the stepper's clipping
    # by its effect on the gradients directly
    learner.optim_model.zero_grad()
    total, _ = learner.loss.model_loss(hand_batch())
    total.backward()
    norm = learner.stepper._clip_gradients(learner.optim_model, learner._trainer_view)
    params = [p for g in groups for p in g["params"] if p.grad is not None]
    clipped = torch.sqrt(sum((p.grad ** 2).sum() for p in params))
    assert norm > 1e-3 and clipped.item() == pytest.approx(1e-3, rel=1e-3)


def test_learner_state_dict_roundtrip():
    nets = nets_for_test()
    learner = make_learner(nets)
    learner.update(hand_batch())
    state = learner.state_dict()
    other = make_learner(nets_for_test(seed=5))
    other.load_state_dict(state)
    assert other.updates == 1
    assert other.loss.scale.value.item() == pytest.approx(learner.loss.scale.value.item())
