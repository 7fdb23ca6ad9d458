"""TD-MPC2 networks (dreamsmooth.backends.tdmpc2.model) against the reference architecture."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn as nn
from tensordict import TensorDict
from torchrl.modules.models.tdmpc2 import SimplicialNormalization, symlog_two_hot_decode
from torchrl.objectives.tdmpc2 import symlog_two_hot

from dreamsmooth.backends.common.augment import ShiftAug
from dreamsmooth.backends.tdmpc2.model import PixelEncoder, build_networks, discount_from_episode_length
from dreamsmooth.backends.tdmpc2.presets import PRESETS, resolve

import benchmark_scripts

torch.set_num_threads(1)


def small(pixels=False, **kw):
    opts = dict(pixels=pixels, obs_dim=6, action_dim=3, latent_dim=32, mlp_dim=24, enc_dim=20,
                num_enc_layers=2, num_channels=8, num_q=3, num_bins=101, vmin=-10, vmax=10,
                dropout=0.01, simnorm_dim=8, log_std_min=-10, log_std_max=2)
    opts.update(kw)
    return build_networks(**opts)


def kinds(seq):
    return [type(m).__name__ for m in seq]


def test_layers_match_reference_mlps():
    nets = small()
    wm = nets.world_model
    # encoder: one hidden layer (num_enc_layers - 1), SimNorm after a LayerNorm on the output
    assert kinds(wm.encoder.module) == ["Linear", "LayerNorm", "Mish", "Linear", "LayerNorm",
                                        "SimplicialNormalization"]
    assert kinds(wm.dynamics.module) == ["Linear", "LayerNorm", "Mish", "Linear", "LayerNorm",
                                         "Mish", "Linear", "LayerNorm", "SimplicialNormalization"]
    assert kinds(wm.reward_head.module) == ["Linear", "LayerNorm", "Mish", "Linear", "LayerNorm",
                                            "Mish", "Linear"]
    assert wm.reward_head.module[-1].out_features == 101
    # reward and Q output layers start at zero (reference init.zero_)
    assert wm.reward_head.module[-1].weight.abs().sum() == 0
    last = max(int(k[0]) for k in nets.q_ensemble.q_params.keys(True, True))
    assert nets.q_ensemble.q_params[str(last), "weight"].abs().sum() == 0
    # dropout only after the first Q layer (p=0.01), none elsewhere
    drops = [m.p for m in nets.q_ensemble._q_template.modules() if isinstance(m, nn.Dropout)]
    assert drops[0] == 0.01 and all(p == 0 for p in drops[1:])
    # trunc-normal(std 0.02) weights (truncated at +-2 absolute, as torch.nn.init and the reference)
    w = wm.dynamics.module[0].weight
    assert abs(w.std().item() - 0.02) < 0.005 and wm.dynamics.module[0].bias.abs().sum() == 0
    # policy prior: two hidden layers, 2 * action_dim outputs
    assert nets.policy_prior.module.network[-1].out_features == 6


def test_simnorm_groups_sum_to_one():
    nets = small()
    z = nets.world_model.encoder(TensorDict({"observation": torch.randn(5, 6)}, [5]))["latent"]
    torch.testing.assert_close(z.view(5, -1, 8).sum(-1), torch.ones(5, 4))


def test_pixel_encoder_shapes_projection_and_flat_input():
    enc = PixelEncoder(latent_dim=128, num_channels=64, simnorm_dim=8)
    assert isinstance(enc.proj, nn.Sequential)  # 64 * 4 * 4 = 1024 != 128 -> projection
    x = torch.randint(0, 256, (2, 5, 3 * 64 * 64), dtype=torch.uint8)
    z = enc(x)
    assert z.shape == (2, 5, 128)
    torch.testing.assert_close(z.view(2, 5, 16, 8).sum(-1), torch.ones(2, 5, 16))
    same = PixelEncoder(latent_dim=512, num_channels=32, simnorm_dim=8)  # reference 5M sizes
    assert isinstance(same.proj, nn.Identity)
    assert same(x[0]).shape == (5, 512)


def test_pixel_encoder_augments_in_eval_mode_too():
    """As in the reference (ShiftAug is a layer of its encoder), the shift applies whenever the
    encoder runs: in updates, TD targets and planning alike."""
    enc = PixelEncoder(latent_dim=32, num_channels=8, simnorm_dim=8).eval()
    x = torch.randint(0, 256, (4, 3 * 64 * 64), dtype=torch.uint8)
    torch.manual_seed(0)
    a = enc(x)
    torch.manual_seed(1)
    b = enc(x)
    assert not torch.allclose(a, b)


def test_shift_aug_shifts_by_at_most_pad():
    torch.manual_seed(0)
    img = torch.zeros(8, 3, 64, 64)
    img[:, :, 30:34, 30:34] = 1.0
    out = ShiftAug(3)(img)
    for i in range(8):
        ys, xs = torch.nonzero(out[i, 0] > 0.5, as_tuple=True)
        assert ys.min() >= 27 and ys.max() <= 36 and xs.min() >= 27 and xs.max() <= 36
    assert not all(torch.equal(out[0], out[i]) for i in range(1, 8))
    torch.testing.assert_close(ShiftAug(0)(img), img)
    # integer shifts of a replicate-padded image: values are copied, not blurred
    vals = torch.unique(out.round(decimals=4))
    assert set(vals.tolist()) <= {0.0, 1.0}


def test_symlog_two_hot_roundtrip_and_reference_formula():
    x = torch.tensor([[-50.0], [-1.3], [0.0], [0.2], [7.0], [1e6]])
    enc = symlog_two_hot(x, -10.0, 10.0, 101)
    assert torch.allclose(enc.sum(-1), torch.ones(6))
    dec = symlog_two_hot_decode(torch.log(enc + 1e-12), -10.0, 10.0, 101).squeeze(-1)
    clipped = torch.sign(x) * torch.expm1(torch.log1p(x.abs()).clamp(max=10.0))
    torch.testing.assert_close(dec, clipped.squeeze(-1), rtol=1e-3, atol=1e-3)


def test_policy_prior_matches_reference_formulas():
    nets = small()
    prior = nets.policy_prior
    z = torch.randn(7, 32).softmax(-1)
    torch.manual_seed(3)
    out = prior(TensorDict({"latent": z}, [7]))
    torch.manual_seed(3)
    mean, raw = prior.module.network(z).chunk(2, -1)
    log_std = -10 + 0.5 * 12 * (torch.tanh(raw) + 1)
    eps = torch.randn_like(mean)
    lp = (-0.5 * eps ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1, keepdim=True)
    a = torch.tanh(mean + eps * log_std.exp())
    lp_sq = lp - torch.log(torch.relu(1 - a ** 2) + 1e-6).sum(-1, keepdim=True)
    torch.testing.assert_close(out["action"], a)
    torch.testing.assert_close(out["mean"], torch.tanh(mean))
    torch.testing.assert_close(out["entropy"], -lp_sq)
    # reference: scaled_entropy = -log_prob * (scaled_log_prob / (log_prob + 1e-8)) with
    # log_prob the squashed one: numerically -(action_dim * unsquashed log prob), as torchrl
    ref_scaled = -lp_sq * ((lp * 3) / (lp_sq + 1e-8))
    torch.testing.assert_close(out["scaled_entropy"], ref_scaled, rtol=1e-4, atol=1e-4)


def test_discount_heuristic():
    assert discount_from_episode_length(1000) == pytest.approx(0.995)
    assert discount_from_episode_length(200) == pytest.approx(0.975)
    assert discount_from_episode_length(20) == pytest.approx(0.95)
    assert discount_from_episode_length(None) == pytest.approx(0.995)


def test_presets():
    paper_state = resolve({"preset": "paper"}, pixels=False, episode_length=1000)
    paper_pix = resolve({"preset": "paper"}, pixels=True, episode_length=1000)
    assert paper_state.latent_dim == 128 and paper_pix.num_channels == 64
    assert paper_state.iterations == 12 and paper_pix.iterations == 6
    assert paper_state.num_samples == 512 and paper_state.seed_steps == 5000
    assert paper_state.discount == pytest.approx(0.995)
    # reference cadence: one update after every env step, pretraining burst = seed steps
    assert paper_state.collect_steps == 1 and paper_state.update_ratio == 1.0
    assert paper_state.pretrain_updates == paper_state.seed_steps
    tiny = resolve({"preset": "tiny", "latent_dim": 32, "horizon": None}, pixels=False,
                   episode_length=200)
    assert tiny.latent_dim == 32 and tiny.horizon == 3 and tiny.update_ratio < 1
    with pytest.raises(KeyError):
        resolve({"preset": "tiny", "no_such_key": 1}, pixels=False, episode_length=None)
    assert set(PRESETS) == {"paper", "tiny"}


@pytest.mark.parametrize("preset,pixels,action_dim,runs", [
    ("paper", False, 20, 12), ("paper", True, 20, 6), ("paper", False, 6, 12),
    ("tiny", False, 20, 4), ("tiny", False, 6, 2)])
def test_planner_iterations_table2_for_hand(preset, pixels, action_dim, runs):
    """torchrl's planner adds 2 iterations for action_dim >= 20 (TD-MPC2 heuristic); the paper
    preset cancels it so Hand (20-dim actions) plans with DreamSmooth Table 2's 12 / 6."""
    from torchrl.modules import TdMpc2Planner
    from dreamsmooth.backends.tdmpc2.presets import planner_iterations_arg
    p = resolve({"preset": preset}, pixels=pixels, episode_length=100)
    nets = small(action_dim=action_dim)
    planner = TdMpc2Planner(nets.world_model, nets.policy_prior, nets.q_ensemble,
                            iterations=planner_iterations_arg(p, action_dim), action_dim=action_dim)
    assert planner.iterations == runs


def test_termination_head_optional():
    assert small().termination is None
    nets = small(episodic=True)
    out = nets.termination(TensorDict({"latent": torch.randn(4, 32)}, [4]))["termination_logit"]
    assert out.shape == (4, 1)


def test_simplicial_normalization_is_torchrl_s():
    nets = small(pixels=True)
    assert isinstance(nets.world_model.encoder.module.simnorm, SimplicialNormalization)
    assert nets.observation_key == "pixels_flat"


@pytest.mark.slow
@pytest.mark.parametrize("pixels", [False, True])
def test_paper_size_update_and_plan_run(pixels):
    """The paper preset's networks, update and planner run (one of each, timed by the benchmark)."""
    r = _load_speed_module().run_tdmpc2("paper", "pixels" if pixels else "state", reps=1)
    assert r["iterations"] == (6 if pixels else 12) and r["samples"] == 512
    assert r["update_s"] > 0 and r["plan_s"] > 0


def _load_speed_module():
    return benchmark_scripts.load("tdmpc_speed")
