"""DreamerV3 reward head for the DreamSmooth ablations: its own size (paper Fig. 11: 4x768, 5x1024,
6x1280 on top of an L model) and its loss (Fig. 12: two-hot, L1, L2 in symlog space).

References are independent of the code: parameter counts written out layer by layer from the 2023
layer definition (hidden layer = Linear without bias + LayerNorm; output = Linear with bias), loss
values computed by hand (math.log)."""

from __future__ import annotations

import math

import pytest
import torch

from dreamsmooth.backends.dreamer.dists import SymlogRegression, TwoHot, reward_dist
from dreamsmooth.backends.dreamer.networks import mlp_head
from dreamsmooth.backends.dreamer.presets import make_config
from dreamsmooth.backends.dreamer.world_model import WorldModel


def n_params(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def hand_count(in_dim: int, depth: int, width: int, out: int) -> int:
    """2023 MLP by hand: first hidden in*w + 2w (LayerNorm scale/offset), then (depth-1) x (w*w + 2w),
    output w*out + out."""
    return in_dim * width + 2 * width + (depth - 1) * (width * width + 2 * width) + width * out + out


# ----------------------------------------------------------------------------- size
@pytest.mark.parametrize("depth,width", [(4, 768), (5, 1024), (6, 1280)])
def test_paper_reward_head_sizes_on_the_L_model(depth, width):
    """Fig. 11's heads on DreamerV3-L: feat = deter 2048 + 32 x 32 stochastic = 3072, 255 bins."""
    cfg = make_config("paper", size="L", reward_layers=depth, reward_units=width)
    feat = cfg.deter + cfg.stoch * cfg.classes
    assert feat == 3072
    head = mlp_head(feat, 255, cfg, outscale=0.0, depth=cfg.reward_layers, width=cfg.reward_units)
    assert n_params(head) == hand_count(3072, depth, width, 255)
    # 4 x 768 is L's own size: 3072*768 + 1536 + 3*(768^2 + 1536) + 768*255 + 255, written out
    if (depth, width) == (4, 768):
        assert n_params(head) == 2359296 + 1536 + 3 * (589824 + 1536) + 195840 + 255 == 4331007


def test_reward_head_size_is_independent_of_the_rest_of_the_world_model():
    base = make_config("tiny", deter=16, stoch=4, classes=4, units=8, layers=1)
    big = base.replace(reward_layers=3, reward_units=24)
    obs = {"observation": (5,)}
    torch.manual_seed(0)
    wm0, wm1 = WorldModel(obs, 2, base), WorldModel(obs, 2, big)
    feat = 16 + 4 * 4
    assert n_params(wm0.reward_head) == hand_count(feat, 1, 8, 255) == 32 * 8 + 16 + 8 * 255 + 255
    assert n_params(wm1.reward_head) == hand_count(feat, 3, 24, 255) == 32 * 24 + 48 + 2 * (576 + 48) + 24 * 255 + 255
    # everything else (encoder, RSSM, decoder, continue head) is unchanged
    rest = lambda wm: n_params(wm) - n_params(wm.reward_head)  # noqa: E731
    assert rest(wm0) == rest(wm1)
    assert n_params(wm1.cont_head) == hand_count(feat, 1, 8, 1)


def test_default_reward_head_is_the_models_size():
    cfg = make_config("paper", size="S")
    assert (cfg.reward_layers, cfg.reward_units, cfg.reward_loss) == (None, None, "twohot")
    head = mlp_head(10, 255, cfg, depth=cfg.reward_layers, width=cfg.reward_units)
    assert n_params(head) == hand_count(10, 2, 512, 255)


def test_reward_head_on_torchrl_modules_has_the_requested_depth():
    cfg = make_config("tiny", arch="torchrl", reward_layers=3, reward_units=20)
    head = mlp_head(12, 255, cfg, depth=cfg.reward_layers, width=cfg.reward_units)
    linears = [m for m in head.modules() if isinstance(m, torch.nn.Linear)]
    assert [lin.out_features for lin in linears] == [20, 20, 20, 255]


@pytest.mark.parametrize("key,value,match", [
    ("reward_layers", 0, "reward_layers must be an integer >= 1 or None"),
    ("reward_units", 2.5, "reward_units must be an integer >= 1 or None"),
    ("reward_loss", "mse", r"reward_loss must be one of \['twohot', 'l1', 'l2'\], got 'mse'"),
])
def test_bad_reward_head_settings_name_the_parameter(key, value, match):
    with pytest.raises(ValueError, match=match):
        make_config("tiny", **{key: value})


# ----------------------------------------------------------------------------- loss
def test_symlog_l1_and_l2_against_hand_values():
    out = torch.tensor([[0.5], [0.5], [math.log(4.0)]])  # head outputs [3, 1]
    target = torch.tensor([3.0, -1.0, 3.0])
    # symlog(3) = ln 4 = 1.3862944, symlog(-1) = -ln 2 = -0.6931472
    l1 = SymlogRegression("l1").loss(out, target)
    l2 = SymlogRegression("l2").loss(out, target)
    assert torch.allclose(l1, torch.tensor([0.8862944, 1.1931472, 0.0]), atol=1e-6)
    assert torch.allclose(l2, torch.tensor([0.7855178, 1.4236003, 0.0]), atol=1e-6)
    # prediction symexp(y): symexp(ln 4) = 3
    assert torch.allclose(SymlogRegression("l2").mean(out), torch.tensor([math.expm1(0.5), math.expm1(0.5), 3.0]))


def test_symlog_regression_gradient():
    """d/dy (y - symlog x)^2 = 2 (y - symlog x); d/dy |y - symlog x| = sign."""
    y = torch.tensor([[0.5]], requires_grad=True)
    SymlogRegression("l2").loss(y, torch.tensor([3.0])).sum().backward()
    assert torch.allclose(y.grad, torch.tensor([[2 * (0.5 - math.log(4.0))]]))
    y.grad = None
    SymlogRegression("l1").loss(y, torch.tensor([3.0])).sum().backward()
    assert torch.allclose(y.grad, torch.tensor([[-1.0]]))


def test_twohot_loss_against_hand_value():
    """3 bins on [-20, 0, 20] (symlog space); target symlog 10 = halfway between bins 1 and 2; logits
    (0, 0, ln 3): log-softmax = (-ln 5, -ln 5, ln 3 - ln 5); NLL = ln 5 - ln(3) / 2 = 1.0601317."""
    th = TwoHot(3, "symlog")
    loss = th.loss(torch.tensor([0.0, 0.0, math.log(3.0)]), torch.tensor(math.expm1(10.0)))
    assert abs(float(loss) - (math.log(5.0) - 0.5 * math.log(3.0))) < 1e-5
    assert abs(float(loss) - 1.0601317) < 1e-5


def test_reward_dist_choice():
    assert isinstance(reward_dist("twohot", 255), TwoHot) and reward_dist("twohot", 255).outputs == 255
    assert reward_dist("l1").outputs == 1 and reward_dist("l2").kind == "l2"
    with pytest.raises(ValueError, match="reward_loss must be one of"):
        reward_dist("huber")


@pytest.mark.parametrize("loss", ["l1", "l2", "twohot"])
def test_world_model_reward_loss_at_init(loss):
    """The reward output layer is zero-initialised, so at init the world model's reward loss is the
    hand value: mean |symlog r| (L1), mean symlog(r)^2 (L2), ln(255) (two-hot: uniform logits)."""
    torch.manual_seed(0)
    cfg = make_config("tiny", deter=16, stoch=4, classes=4, units=8, layers=1, reward_loss=loss)
    wm = WorldModel({"observation": (5,)}, 2, cfg)
    B, T = 2, 3
    reward = torch.tensor([[0.0, 1.0, -3.0], [300.0, 0.5, 0.0]])
    batch = {
        "obs": {"observation": torch.randn(B, T, 5)}, "obs_first": {"observation": torch.randn(B, T, 5)},
        "action": torch.zeros(B, T, 2), "reward": reward, "terminated": torch.zeros(B, T, dtype=torch.bool),
        "is_first": torch.tensor([[True, False, False]] * B),
    }
    _, metrics, _ = wm.loss(batch)
    s = [0.0, math.log(2.0), -math.log(4.0), math.log(301.0), math.log(1.5), 0.0]  # symlog of the rewards
    expected = {"l1": sum(abs(v) for v in s) / 6, "l2": sum(v * v for v in s) / 6, "twohot": math.log(255.0)}[loss]
    assert abs(metrics["reward_loss"] - expected) < 1e-5
    with torch.no_grad():
        pred = wm.reward(torch.randn(B, T, 32))
    assert pred.shape == (B, T) and float(pred.abs().max()) < 1e-6
