"""DreamerV3 backend pieces: distributions, losses, normalisation, returns, module shapes, and the
places where we deviate from torchrl (each documented in the module it tests)."""

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.modules.models.model_based import RSSMPosteriorV3, RSSMPriorV3, RSSMRolloutV3, SymExpTwoHot
from torchrl.objectives.dreamer_v3 import categorical_kl_balanced, categorical_kl_terms

from dreamsmooth.backends.dreamer.agent import DreamerAgent
from dreamsmooth.backends.dreamer.behavior import ActorCritic, lambda_return
from dreamsmooth.backends.dreamer.dists import BoundedNormal, OneHotST, TwoHot, symexp, symlog, unimix_logits
from dreamsmooth.backends.dreamer.networks import RSSM
from dreamsmooth.backends.dreamer.presets import SIZES, make_config

torch.set_num_threads(1)


# ----------------------------------------------------------------------------- symlog / two-hot
def test_symlog_symexp_round_trip():
    x = torch.tensor([-1e6, -300.0, -1.0, -1e-3, 0.0, 1e-3, 0.5, 7.0, 1e4])
    assert torch.allclose(symexp(symlog(x)), x, rtol=1e-5, atol=1e-6)
    assert torch.allclose(symlog(torch.tensor([math.e - 1])), torch.tensor([1.0]))


@pytest.mark.parametrize("space", ["symlog", "raw"])
def test_two_hot_round_trip(space):
    th = TwoHot(255, space)
    x = torch.tensor([-2000.0, -13.5, -1.0, 0.0, 0.01, 0.3, 1.0, 4.2, 250.0, 1e5])
    enc = th.encode(x)
    assert torch.allclose(enc.sum(-1), torch.ones(len(x)))
    assert ((enc > 0).sum(-1) <= 2).all()
    dec = th.mean(torch.log(enc + 1e-30))
    assert torch.allclose(dec, x, rtol=1e-3, atol=1e-4)


def test_two_hot_symlog_interpolates_in_symlog_space():
    """2023 reference: target symlog(x) between two linspace(-20, 20) bins, linear weights there."""
    th = TwoHot(255, "symlog")
    bins = torch.linspace(-20, 20, 255)
    y = 0.25 * bins[130] + 0.75 * bins[131]  # a point 3/4 of the way from bin 130 to 131
    enc = th.encode(symexp(y).reshape(1))[0]
    assert torch.allclose(enc[130], torch.tensor(0.25), atol=1e-4)
    assert torch.allclose(enc[131], torch.tensor(0.75), atol=1e-4)


def test_two_hot_deviation_from_torchrl_on_bimodal_prediction():
    """DEVIATION (dists.TwoHot): torchrl's SymExpTwoHot decodes the raw-space mean; the 2023 symlog
    head decodes symexp(E[symlog]). For 10% mass on reward 10 and 90% on 0 they differ ~4x."""
    q, R = 0.1, 10.0
    ours = TwoHot(255, "symlog")
    target = q * ours.encode(torch.tensor([R])) + (1 - q) * ours.encode(torch.tensor([0.0]))
    pred_symlog = float(ours.mean(target.log()))
    assert pred_symlog == pytest.approx(float(symexp(torch.tensor(q * math.log1p(R)))), rel=1e-3)
    trl = SymExpTwoHot(255)
    target_raw = q * trl.encode(torch.tensor([R])) + (1 - q) * trl.encode(torch.tensor([0.0]))
    pred_raw = float(trl.decode(target_raw.log()))
    assert pred_raw == pytest.approx(q * R, rel=1e-3)
    assert pred_raw > 3.5 * pred_symlog
    # our 'raw' option reproduces torchrl's
    assert float(TwoHot(255, "raw").mean(target_raw.log())) == pytest.approx(pred_raw, rel=1e-4)


def test_two_hot_loss_is_cross_entropy():
    th = TwoHot(255, "symlog")
    logits = torch.randn(4, 255)
    x = torch.tensor([0.0, 1.0, -3.0, 40.0])
    manual = -(th.encode(x) * logits.log_softmax(-1)).sum(-1)
    assert torch.allclose(th.loss(logits, x), manual)


# ----------------------------------------------------------------------------- unimix
def test_unimix_probabilities():
    logits = torch.tensor([[50.0, 0.0, -50.0, 0.0]])
    mixed = unimix_logits(logits, 0.01).softmax(-1)
    expected = 0.99 * logits.softmax(-1) + 0.01 / 4
    assert torch.allclose(mixed, expected, atol=1e-6)
    assert float(mixed.min()) >= 0.01 / 4 - 1e-7
    dist = OneHotST(logits, unimix=0.01)
    assert torch.allclose(dist.probs, expected, atol=1e-6)
    torch.manual_seed(0)
    counts = torch.stack([dist.sample().detach() for _ in range(4000)]).sum(0)[0]
    assert counts[2] > 0  # the near-impossible class gets sampled at ~0.25%
    assert counts[0] / 4000 == pytest.approx(expected[0, 0].item(), abs=0.01)


def test_rssm_samples_use_unimix():
    cfg = make_config("tiny")
    rssm = RSSM(cfg, action_dim=2, embed_dim=4)
    logits = torch.full((20000, cfg.stoch, cfg.classes), -1e4)
    logits[..., 0] = 1e4
    sample = rssm.sample(logits).reshape(20000, cfg.stoch, cfg.classes)
    off = 1 - sample[..., 0].mean()
    assert float(off) == pytest.approx(0.01 * (cfg.classes - 1) / cfg.classes, abs=0.003)


# ----------------------------------------------------------------------------- KL, free bits
def test_free_bits_clip_the_kl_summed_over_latents():
    """Reference: max(free, sum over 32 latents of KL). A per-latent KL of 0.05 (sum 1.6 > 1) is
    not clipped; a per-latent clip (torchrl's balanced mode) would raise it to 32 nats."""
    torch.manual_seed(0)
    post = torch.zeros(8, 32, 4)
    prior = torch.zeros(8, 32, 4)
    prior[..., 0] = 0.6  # per-latent KL(uniform || prior) ~ 0.05
    p = post.softmax(-1)
    kl_per = (p * (p.log() - prior.log_softmax(-1))).sum(-1)
    assert 0.02 < float(kl_per[0, 0]) < 0.1
    dyn, rep = categorical_kl_terms(post, prior, free_nats=1.0, unimix=0.0)
    assert float(dyn) == pytest.approx(float(kl_per.sum(-1).mean()), rel=1e-5)
    assert float(rep) == pytest.approx(float(dyn), rel=1e-5)
    # identical distributions: both terms clip to exactly the free bits
    dyn0, rep0 = categorical_kl_terms(post, post.clone(), free_nats=1.0, unimix=0.01)
    assert float(dyn0) == 1.0 and float(rep0) == 1.0
    # torchrl's default balanced KL clips per latent: 1 nat * (mean over latents) = 1.0 here, and a
    # different objective overall (alpha 0.8) - the world model uses the separate terms.
    bal = categorical_kl_balanced(post, prior, alpha=0.8, free_bits=1.0)
    assert float(bal) == pytest.approx(1.0)


def test_kl_gradients_go_to_the_right_side():
    post = torch.randn(4, 8, 8, requires_grad=True)
    prior = torch.randn(4, 8, 8, requires_grad=True)
    dyn, rep = categorical_kl_terms(post, prior, free_nats=0.0, unimix=0.01)
    g_post, g_prior = torch.autograd.grad(dyn, (post, prior), allow_unused=True)
    assert g_post is None and float(g_prior.abs().max()) > 0
    g_post, g_prior = torch.autograd.grad(rep, (post, prior), allow_unused=True)
    assert float(g_post.abs().max()) > 0 and g_prior is None


def test_world_model_loss_weights_dyn_and_rep():
    torch.manual_seed(0)
    cfg = make_config("tiny", batch_length=8)
    agent = DreamerAgent({"observation": (3,)}, 2, False, cfg)
    batch = _vector_batch(4, 8, 3, 2)
    total, metrics, _ = agent.wm.loss(batch)
    expected = (
        0.5 * metrics["wm/dyn_loss"] + 0.1 * metrics["wm/rep_loss"] + metrics["wm/vector_loss"]
        + metrics["reward_loss"] + metrics["wm/cont_loss"]
    )
    assert float(total.detach()) == pytest.approx(expected, rel=1e-5)


# ----------------------------------------------------------------------------- return normalisation
def test_percentile_return_normalisation_matches_reference_perc_ema():
    cfg = make_config("tiny")
    ac = ActorCritic(8, 2, True, cfg)
    rng = np.random.default_rng(0)
    low = high = 0.0
    for _ in range(5):
        ret = rng.normal(3.0, 4.0, size=(15, 64)).astype(np.float32)
        ac.retnorm.update(torch.from_numpy(ret).reshape(-1, 1))
        low = 0.99 * low + 0.01 * np.percentile(ret, 5)
        high = 0.99 * high + 0.01 * np.percentile(ret, 95)
    assert float(ac.retnorm.low) == pytest.approx(low, rel=1e-5)
    assert float(ac.retnorm.high) == pytest.approx(high, rel=1e-5)
    assert float(ac.retnorm.scale()) == pytest.approx(max(1.0, high - low))  # small span: scale 1
    for _ in range(2000):
        ac.retnorm.update(torch.from_numpy(rng.normal(0, 50, size=(512, 1)).astype(np.float32)))
    assert float(ac.retnorm.scale()) == pytest.approx(2 * 1.6449 * 50, rel=0.05)


# ----------------------------------------------------------------------------- lambda returns
def test_lambda_return_hand_computed():
    g, lam = 0.9, 0.5
    reward = torch.tensor([9.0, 1.0, 2.0, 3.0])  # reward[0] belongs to the start state: unused
    value = torch.tensor([9.0, 10.0, 20.0, 30.0])
    cont = torch.tensor([1.0, 1.0, 0.0, 1.0])  # state 2 is terminal
    R2 = 3.0 + g * 0.0 * ((1 - lam) * 30.0 + lam * 30.0)  # cont[3] = 1 but... see below
    R2 = 3.0 + g * 1.0 * ((1 - lam) * 30.0 + lam * 30.0)
    R1 = 2.0 + g * 0.0 * ((1 - lam) * 20.0 + lam * R2)
    R0 = 1.0 + g * 1.0 * ((1 - lam) * 10.0 + lam * R1)
    out = lambda_return(reward, value, cont, g, lam)
    assert torch.allclose(out, torch.tensor([R0, R1, R2]))
    assert float(out[1]) == 2.0  # after a terminal, only the reward
    # lambda = 1 -> discounted Monte-Carlo return bootstrapped with v_H; lambda = 0 -> TD(0)
    r, v, c = torch.rand(6), torch.rand(6), torch.ones(6)
    mc = lambda_return(r, v, c, g, 1.0)
    assert float(mc[0]) == pytest.approx(sum(g**i * float(r[i + 1]) for i in range(5)) + g**5 * float(v[5]), rel=1e-5)
    td0 = lambda_return(r, v, c, g, 0.0)
    assert torch.allclose(td0, r[1:] + g * v[1:])


# ----------------------------------------------------------------------------- presets and shapes
def test_paper_preset_values():
    cfg = make_config("paper")
    assert (cfg.stoch, cfg.classes, cfg.unimix, cfg.free_bits) == (32, 32, 0.01, 1.0)
    assert (cfg.dyn_scale, cfg.rep_scale, cfg.bins, cfg.twohot_space) == (0.5, 0.1, 255, "symlog")
    assert cfg.retnorm_percentiles == (5.0, 95.0) and cfg.retnorm_decay == 0.99 and cfg.retnorm_min_scale == 1.0
    assert (cfg.slow_critic_fraction, cfg.imag_horizon, cfg.return_lambda, cfg.actent) == (0.02, 15, 0.95, 3e-4)
    assert cfg.discount == pytest.approx(0.997, abs=1e-5)
    assert (cfg.batch_size, cfg.batch_length) == (16, 64)
    assert cfg.updates_per_policy_step == pytest.approx(512 / 1024)
    assert make_config("paper", env_name="hand-pixel").deter == 2048
    assert make_config("paper", env_name="hand-pixel").train_ratio == 64
    assert make_config("paper", size="XL").units == 1024
    with pytest.raises(ValueError, match="not_a_setting"):
        make_config("paper", not_a_setting=1)
    for preset in ("paper", "tiny"):
        with pytest.raises(ValueError, match="size must be one of .*'XL'.*got 'XXL'"):
            make_config(preset, size="XXL")


def _vector_batch(B, T, D, A, pixels=None):
    batch = {
        "obs": {"observation": torch.randn(B, T, D)},
        "obs_first": {"observation": torch.randn(B, T, D)},
        "action": torch.rand(B, T, A) * 2 - 1,
        "reward": torch.randn(B, T),
        "terminated": torch.zeros(B, T, dtype=torch.bool),
        "is_first": torch.zeros(B, T, dtype=torch.bool),
    }
    batch["is_first"][:, 0] = True
    if pixels:
        for k in pixels:
            batch["obs"][k] = torch.randint(0, 256, (B, T, 3, 64, 64), dtype=torch.uint8)
            batch["obs_first"][k] = torch.randint(0, 256, (B, T, 3, 64, 64), dtype=torch.uint8)
    return batch


SIZE_CASES = [
    ("tiny", "2023"),
    ("tiny", "torchrl"),
    ("S", "2023"),
    ("S", "torchrl"),
    ("M", "2023"),
    pytest.param("L", "2023", marks=pytest.mark.slow),
    pytest.param("XL", "2023", marks=pytest.mark.slow),
]


@pytest.mark.parametrize("size,arch", SIZE_CASES)
def test_module_shapes_per_size(size, arch):
    torch.manual_seed(0)
    if size == "tiny":
        cfg = make_config("tiny", arch=arch)
    else:
        cfg = make_config("paper", size=size, arch=arch)
        assert (cfg.deter, cfg.units, cfg.layers, cfg.cnn_depth) == tuple(SIZES[size].values())
    shapes = {"observation": (7,), "pixels": (3, 64, 64)}
    with torch.no_grad():
        agent = DreamerAgent(shapes, 3, True, cfg)
        wm = agent.wm
        B, T = 2, 3
        batch = _vector_batch(B, T, 7, 3, pixels=["pixels"])
        embed = wm.encoder(batch["obs"])
        cnn_out = cfg.cnn_depth * cfg.cnn_mults[-1] * 4 * 4
        assert embed.shape == (B, T, cnn_out + cfg.units)
        post = wm.rssm.observe(embed, batch["action"], batch["is_first"], embed)
        S = cfg.stoch * cfg.classes
        assert post["stoch"].shape == (B, T, S) and post["deter"].shape == (B, T, cfg.deter)
        assert post["prior_logits"].shape == (B, T, cfg.stoch, cfg.classes)
        feat = wm.rssm.feat(post["stoch"], post["deter"])
        assert feat.shape == (B, T, S + cfg.deter)
        rec = wm.decoder(feat)
        assert rec["pixels"].shape == (B, T, 3, 64, 64) and rec["observation"].shape == (B, T, 7)
        assert wm.reward_head(feat).shape == (B, T, 255) and wm.cont_head(feat).shape == (B, T, 1)
        assert agent.ac.critic(feat).shape == (B, T, 255)
        assert agent.ac.actor(feat).shape == (B, T, 3)
        # zero-initialised reward and critic outputs: predictions start at exactly 0
        assert float(wm.reward(feat).abs().max()) < 1e-6
        assert float(agent.ac.value(feat).abs().max()) < 1e-6
        assert float(wm.reward_head(feat).abs().max()) == 0.0
        traj = agent.ac.imagine(wm, {"stoch": post["stoch"], "deter": post["deter"], "cont": torch.ones(B, T)}, 4)
        assert traj["feat"].shape == (5, B * T, S + cfg.deter) and traj["action"].shape == (4, B * T, 3)
        action, state, pred = agent.act({k: v[:, 0] for k, v in batch["obs"].items()}, torch.tensor([True, False]), agent.initial_state(2))
        assert action.shape == (2, 3) and pred.shape == (2,)


def test_continuous_actor_distribution():
    out = torch.tensor([[0.0, 100.0, -100.0, -100.0]])  # mean (0, 100) -> tanh; std logits
    d = BoundedNormal(out, 0.1, 1.0)
    assert torch.allclose(d.mode(), torch.tensor([[0.0, 1.0]]))
    assert torch.allclose(d.scale, torch.tensor([[0.1, 0.1]]), atol=1e-4)
    assert d.sample().shape == (1, 2)


# ----------------------------------------------------------------------------- RSSM deviation
@pytest.mark.parametrize("arch", ["2023", "torchrl"])
def test_rssm_encodes_first_observation_and_keeps_first_action(arch):
    """DEVIATION (networks.RSSM.observe): at an episode start we encode obs_0 and keep a_0;
    torchrl's RSSMRolloutV3 zeroes a_0 on a reset step and never sees obs_0."""
    torch.manual_seed(0)
    cfg = make_config("tiny", arch=arch)
    rssm = RSSM(cfg, action_dim=2, embed_dim=6)
    B, T = 1, 3
    embed = torch.randn(B, T, 6)
    first = torch.tensor([[True, False, False]])
    a1 = torch.randn(B, T, 2)
    a2 = a1.clone()
    a2[:, 0] += 1.0
    e_first1 = torch.randn(B, T, 6)
    e_first2 = e_first1 + 1.0
    torch.manual_seed(1)
    o1 = rssm.observe(embed, a1, first, e_first1)
    torch.manual_seed(1)
    o2 = rssm.observe(embed, a2, first, e_first1)
    torch.manual_seed(1)
    o3 = rssm.observe(embed, a1, first, e_first2)
    assert not torch.allclose(o1["deter"][:, 0], o2["deter"][:, 0])  # a_0 matters
    assert not torch.allclose(o1["deter"][:, 0], o3["deter"][:, 0])  # obs_0 matters
    # acting path at a reset gives the same start belief as training
    z0, h0, _ = rssm.obs_step(torch.zeros(1, cfg.stoch * cfg.classes), torch.zeros(1, cfg.deter), torch.zeros(1, 2), e_first1[:, 0], torch.tensor([True]))
    assert torch.allclose(h0, rssm._start_deter(h0))
    if arch != "torchrl":
        return

    # torchrl's rollout: a_0 at the reset step is ignored
    prior = TensorDictModule(rssm.core.prior, in_keys=["state", "belief", "action"], out_keys=[("next", "prior_logits"), ("next", "state"), ("next", "belief")])
    post = TensorDictModule(rssm.core.posterior, in_keys=[("next", "belief"), ("next", "encoded_latents")], out_keys=[("next", "posterior_logits"), ("next", "state")])
    rollout = RSSMRolloutV3(prior, post)

    def run(action):
        td = TensorDict(
            {
                "state": torch.zeros(B, T, cfg.stoch * cfg.classes),
                "belief": torch.zeros(B, T, cfg.deter),
                "action": action,
                "is_init": first.unsqueeze(-1),
                "next": {"encoded_latents": embed},
            },
            [B, T],
        )
        return rollout(td)["next", "belief"][:, 0]

    assert torch.allclose(run(a1), run(a2))


@pytest.mark.parametrize("arch", ["2023", "torchrl"])
def test_observe_equals_the_step_by_step_filter(arch):
    """RSSM.observe computes the prior logits after its loop, batched; the filter written out step
    by step as the reference's scan (belief update, prior and posterior at every step, posterior
    sample fed back) gives the same states, logits and gradients."""
    torch.manual_seed(0)
    cfg = make_config("tiny", arch=arch)
    rssm = RSSM(cfg, action_dim=2, embed_dim=6)
    B, T = 3, 7
    embed, embed_first = torch.randn(B, T, 6, requires_grad=True), torch.randn(B, T, 6)
    action = torch.rand(B, T, 2) * 2 - 1
    first = torch.zeros(B, T, dtype=torch.bool)
    first[:, 0] = True
    first[1, 4] = True

    def reference():
        stoch, deter = rssm.initial((B,))
        h0 = rssm._start_deter(deter).expand(B, -1)
        out = {"stoch": [], "deter": [], "prior_logits": [], "post_logits": []}
        for t in range(T):
            z0 = rssm.sample(rssm._logits(rssm.core.post_logits(h0, embed_first[:, t])))
            m = first[:, t, None]
            stoch, deter = torch.where(m, z0, stoch), torch.where(m, h0, deter)
            deter = rssm._update_belief(stoch, deter, action[:, t])
            out["prior_logits"].append(rssm._logits(rssm.core.prior_logits(deter)))
            out["post_logits"].append(rssm._logits(rssm.core.post_logits(deter, embed[:, t])))
            stoch = rssm.sample(out["post_logits"][-1])
            out["stoch"].append(stoch)
            out["deter"].append(deter)
        return {k: torch.stack(v, 1) for k, v in out.items()}

    # the reference draws a z0 sample at every step, observe only where a step is first: same
    # samples only if the RNG is not consumed by the z0 draws, so compare on straight-through modes
    def straight_through_mode(logits):
        probs = logits.softmax(-1)
        hard = torch.nn.functional.one_hot(logits.argmax(-1), logits.shape[-1]).float()
        return (hard + probs - probs.detach()).flatten(-2)

    sample, rssm.sample = rssm.sample, straight_through_mode
    try:
        got, want = rssm.observe(embed, action, first, embed_first), reference()
        for k in want:
            torch.testing.assert_close(got[k], want[k], rtol=1e-5, atol=1e-5)
        g_got = torch.autograd.grad(got["prior_logits"].square().sum(), embed)[0]
        g_want = torch.autograd.grad(want["prior_logits"].square().sum(), embed)[0]
        # float32 sums in another order (one batched prior vs one per step): on an AVX2-only CPU
        # (AMD EPYC, MKL) one gradient element of 126 differed by 3.4e-6 (relative 5e-5)
        torch.testing.assert_close(g_got, g_want, rtol=1e-4, atol=1e-5)
        assert g_got.abs().sum() > 0
    finally:
        rssm.sample = sample


def test_observe_starts_from_the_given_state_unless_the_episode_starts():
    torch.manual_seed(0)
    cfg = make_config("tiny")
    rssm = RSSM(cfg, action_dim=2, embed_dim=6)
    B, T = 4, 5
    embed, embed_first, action = torch.randn(B, T, 6), torch.randn(B, T, 6), torch.rand(B, T, 2) * 2 - 1
    first = torch.zeros(B, T, dtype=torch.bool)
    first[0, 0] = True  # row 0 starts an episode at position 0, rows 1-3 are mid-episode windows
    carried = (rssm.sample(torch.randn(B, cfg.stoch, cfg.classes)), torch.randn(B, cfg.deter))

    def run(start):
        torch.manual_seed(1)
        return rssm.observe(embed, action, first, embed_first, start)

    default, initial, other = run(None), run(rssm.initial((B,))), run(carried)
    torch.testing.assert_close(default["deter"], initial["deter"])
    # position 0's belief is f(start, a_0): the carried state where the window is mid-episode ...
    want = rssm._update_belief(carried[0][1:], carried[1][1:], action[1:, 0])
    torch.testing.assert_close(other["deter"][1:, 0], want)
    assert not torch.allclose(other["deter"][1:, 0], default["deter"][1:, 0])
    # ... and the episode's start state where position 0 is a reset
    torch.testing.assert_close(other["deter"][0], default["deter"][0])


def test_carry_state_feeds_each_batch_the_previous_batch_last_posterior():
    """carry_state (2023 training loop): row b of a batch starts from the last posterior of row b
    of the previous batch; off, every batch starts from the initial state."""
    B, T = 3, 4
    for carry in (True, False):
        torch.manual_seed(0)
        cfg = make_config("tiny", carry_state=carry, batch_size=B, batch_length=T)
        agent = DreamerAgent({"observation": (3,)}, 2, False, cfg)
        seen = []
        observe = agent.wm.rssm.observe

        def spy(*args, **kwargs):
            out = observe(*args, **kwargs)
            seen.append((args[4] if len(args) > 4 else kwargs.get("start"), out))
            return out

        agent.wm.rssm.observe = spy
        batch = _vector_batch(B, T, 3, 2)
        batch["is_first"][:] = False
        agent.train_world_model(batch)
        agent.train_world_model(batch)
        agent.train_world_model(_vector_batch(B + 1, T, 3, 2))  # another batch size: no carry
        assert seen[0][0] is None and seen[2][0] is None
        if carry:
            stoch, deter = seen[1][0]
            assert torch.equal(stoch, seen[0][1]["stoch"][:, -1].detach())
            assert torch.equal(deter, seen[0][1]["deter"][:, -1].detach())
            assert not deter.requires_grad
        else:
            assert seen[1][0] is None
    # the 2023 loop carries the state (paper); tiny's 16-step windows do not (presets.TINY_OVERRIDES)
    assert make_config("paper").carry_state and not make_config("tiny").carry_state


# ----------------------------------------------------------------------------- behaviour
def test_backprop_actor_update_changes_only_the_actor():
    torch.manual_seed(0)
    cfg = make_config("tiny", batch_length=8)
    agent = DreamerAgent({"observation": (3,)}, 2, False, cfg)
    assert agent.ac.grad == "backprop"
    _, starts = agent.train_world_model(_vector_batch(4, 8, 3, 2))
    wm_before = [p.detach().clone() for p in agent.wm.parameters()]
    actor_before = [p.detach().clone() for p in agent.ac.actor.parameters()]
    agent.train_behavior(starts)
    assert all(torch.equal(a, b) for a, b in zip(wm_before, agent.wm.parameters()))
    assert any(not torch.equal(a, b) for a, b in zip(actor_before, agent.ac.actor.parameters()))


def test_discrete_actor_uses_reinforce():
    cfg = make_config("tiny")
    assert ActorCritic(8, 3, True, cfg).grad == "reinforce"
    assert ActorCritic(8, 3, False, cfg).grad == "backprop"


def test_slow_critic_copies_then_moves_two_percent():
    torch.manual_seed(0)
    ac = ActorCritic(8, 2, True, make_config("tiny"))
    with torch.no_grad():
        for p in ac.critic.parameters():
            p.add_(torch.randn_like(p))
    ac.update_slow()  # first update: copy
    assert all(torch.equal(s, p) for s, p in zip(ac.slow_critic.parameters(), ac.critic.parameters()))
    slow0 = [p.clone() for p in ac.slow_critic.parameters()]
    with torch.no_grad():
        for p in ac.critic.parameters():
            p.add_(1.0)
    ac.update_slow()
    for s0, s, p in zip(slow0, ac.slow_critic.parameters(), ac.critic.parameters()):
        assert torch.allclose(s, 0.98 * s0 + 0.02 * p, atol=1e-6)


def test_hydra_algo_config_gives_the_presets():
    """benchmarks/conf/algo/dreamer.yaml (all keys null = preset value) maps onto the presets."""
    import pathlib

    from omegaconf import OmegaConf

    from dreamsmooth.backends.dreamer.agent import model_config

    algo = OmegaConf.load(pathlib.Path(__file__).parents[1] / "benchmarks" / "conf" / "algo" / "dreamer.yaml")
    assert algo.name == "dreamer" and algo.entry == "dreamsmooth.backends.dreamer:train" and algo.preset == "tiny"
    cfg = OmegaConf.create({"algo": algo, "env": {"name": "dmc-cartpole-balance", "options": {}}})
    assert model_config(cfg) == make_config("tiny")
    cfg.algo.preset = "paper"
    # the env decides the paper's per-env settings (size, train ratio, parallel envs)
    assert model_config(cfg) == make_config("paper", size="S", env_name="dmc-cartpole-balance")
    assert model_config(cfg).num_envs == 4
    cfg.env.name = "hand-pixel"
    cfg.algo.units = 100
    assert model_config(cfg) == make_config("paper", size="L", train_ratio=64.0, units=100, env_name="hand-pixel")


@pytest.mark.parametrize("discrete", [False, True])
def test_imagination_entropy_and_logp_equal_a_second_actor_pass(discrete):
    """The entropy / log-prob kept from imagination equal the reference's re-evaluation of the actor
    on the stopped trajectory; the actor loss has finite, non-zero actor gradients."""
    torch.manual_seed(0)
    cfg = make_config("tiny", batch_length=8)
    agent = DreamerAgent({"observation": (3,)}, 2, discrete, cfg)
    _, starts = agent.train_world_model(_vector_batch(4, 8, 3, 2))
    ac = agent.ac
    traj = ac.imagine(agent.wm, starts, cfg.imag_horizon)
    pol = ac.policy(traj["feat"][:-1].detach())
    assert torch.allclose(pol.entropy(), traj["entropy"], atol=1e-5)
    assert torch.allclose(pol.log_prob(traj["action"].detach()), traj["logp"], atol=1e-4)
    loss, _, _ = ac.actor_loss(agent.wm, starts)
    grads = [g for g in torch.autograd.grad(loss, list(ac.actor.parameters()), allow_unused=True) if g is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)
    assert sum(float(g.abs().sum()) for g in grads) > 0
