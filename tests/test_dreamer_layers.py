"""The 2023 DreamerV3 layers (backends/dreamer/layers.py) against the reference's equations, written
out here in numpy, and the bfloat16 autocast path against float32."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import torch

from dreamsmooth.backends.dreamer import layers
from dreamsmooth.backends.dreamer.agent import Dreamer, DreamerAgent, native_bfloat16, resolve_precision
from dreamsmooth.backends.dreamer.networks import RSSM
from dreamsmooth.backends.dreamer.presets import make_config


def _np(t):
    return t.detach().double().numpy()


def _layer_norm(x, gamma, beta, eps=1e-3):
    mean = x.mean(-1, keepdims=True)
    var = x.var(-1, keepdims=True)
    return (x - mean) / np.sqrt(var + eps) * gamma + beta


def _sigmoid(x):
    return 1 / (1 + np.exp(-x))


def test_dense_is_linear_then_layer_norm_then_silu():
    torch.manual_seed(0)
    dense = layers.Dense(5, 7)
    with torch.no_grad():
        dense.norm.weight.uniform_(0.5, 1.5)
        dense.norm.bias.uniform_(-0.5, 0.5)
    x = torch.randn(3, 5)
    h = _layer_norm(_np(x) @ _np(dense.linear.weight).T, _np(dense.norm.weight), _np(dense.norm.bias))
    expected = h * _sigmoid(h)
    assert dense.linear.bias is None  # the norm's bias replaces it, as in the reference
    np.testing.assert_allclose(_np(dense(x)), expected, rtol=1e-5, atol=1e-6)


def test_layer_norm_gru_matches_reference_equations():
    torch.manual_seed(0)
    gru = layers.LayerNormGRU(in_dim=5, deter=4)
    with torch.no_grad():
        gru.gates.norm.weight.uniform_(0.5, 1.5)
        gru.gates.norm.bias.uniform_(-1, 1)
    x, h = torch.randn(3, 5), torch.randn(3, 4)
    z = np.concatenate([_np(h), _np(x)], -1) @ _np(gru.gates.linear.weight).T
    z = _layer_norm(z, _np(gru.gates.norm.weight), _np(gru.gates.norm.bias))
    reset, cand, update = np.split(z, 3, -1)
    cand = np.tanh(_sigmoid(reset) * cand)
    update = _sigmoid(update - 1)
    expected = update * cand + (1 - update) * _np(h)
    np.testing.assert_allclose(_np(gru(x, h)), expected, rtol=1e-5, atol=1e-6)


def test_inits_have_the_reference_fan_average_variance():
    torch.manual_seed(0)
    fan_in, fan_out = 1200, 800
    dense = layers.Dense(fan_in, fan_out)
    w = _np(dense.linear.weight)
    var = 1 / ((fan_in + fan_out) / 2)
    assert w.var() == pytest.approx(var, rel=0.02)  # truncated normal rescaled to the full variance
    assert np.abs(w).max() <= 2 * math.sqrt(var) / 0.87962566103423978 + 1e-7
    out = _np(layers.out_linear(fan_in, fan_out).weight)
    assert np.abs(out).max() <= math.sqrt(3 * var) and out.var() == pytest.approx(var, rel=0.02)
    assert float(layers.out_linear(10, 3, outscale=0.0).weight.detach().abs().max()) == 0.0
    # two fused outputs (actor mean + std): each block initialised as a layer of its own
    fused = _np(layers.out_linear(fan_in, 2 * 400, parts=2).weight)
    assert fused[:400].var() == pytest.approx(1 / ((fan_in + 400) / 2), rel=0.03)


def test_conv_encoder_strides_to_4x4_and_normalises_each_pixel_over_channels():
    torch.manual_seed(0)
    enc = layers.ConvEncoder(in_channels=3, image_size=64, depth=8)
    assert enc.out_dim == 8 * 8 * 4 * 4
    seen, convs = [], []
    for module in enc.net:
        if isinstance(module, torch.nn.Conv2d):
            assert module.kernel_size == (4, 4) and module.stride == (2, 2) and module.bias is None
            module.register_forward_hook(lambda m, i, o: convs.append(o))
        if isinstance(module, layers._ChannelNorm):
            module.register_forward_hook(lambda m, i, o: seen.append(o))
    image = torch.randint(0, 256, (2, 5, 3, 64, 64), dtype=torch.uint8)
    assert enc(image).shape == (2, 5, enc.out_dim)
    assert [o.shape[-1] for o in seen] == [32, 16, 8, 4]
    # LayerNorm (unit gain, zero bias at init, eps 1e-3) per pixel over the channels
    c = _np(convs[0])
    expected = (c - c.mean(1, keepdims=True)) / np.sqrt(c.var(1, keepdims=True) + 1e-3)
    np.testing.assert_allclose(_np(seen[0]), expected, rtol=1e-4, atol=1e-5)
    with pytest.raises(ValueError, match="minres"):
        layers.ConvEncoder(3, 48, 8)


def test_conv_decoder_shape_and_half_offset():
    dec = layers.ConvDecoder(feat_dim=10, image_shape=(6, 64, 64), depth=4)
    out = dec(torch.randn(2, 3, 10))
    assert out.shape == (2, 3, 6, 64, 64) and out.dtype == torch.float32
    with torch.no_grad():
        last = dec.net[-1]
        last.weight.zero_()
        last.bias.zero_()
    assert torch.equal(dec(torch.randn(4, 10)), torch.full((4, 6, 64, 64), 0.5))


def test_learned_initial_state_is_tanh_of_a_parameter_and_learns_from_episode_starts_only():
    torch.manual_seed(0)
    cfg = make_config("tiny")
    rssm = RSSM(cfg, action_dim=2, embed_dim=6)
    with torch.no_grad():
        rssm.core.initial_deter.uniform_(-2, 2)
    stoch, deter = rssm.initial((3,))
    assert torch.allclose(deter, torch.tanh(rssm.core.initial_deter).expand(3, -1))
    one_hot = stoch.reshape(3, cfg.stoch, cfg.classes)
    assert torch.equal(one_hot.sum(-1), torch.ones(3, cfg.stoch))
    logits = rssm.core.prior_logits(deter[:1]).reshape(cfg.stoch, cfg.classes)
    assert torch.equal(one_hot[0].argmax(-1), logits.argmax(-1))  # the prior's mode
    # the acting path resets to it
    z, h, _ = rssm.obs_step(torch.zeros(1, cfg.stoch * cfg.classes), torch.zeros(1, cfg.deter), torch.ones(1, 2), torch.randn(1, 6), torch.tensor([True]))
    assert torch.allclose(h, rssm._start_deter(h))
    # and the world-model loss trains it
    agent = DreamerAgent({"observation": (4,)}, 2, False, cfg)
    B, T = 2, 5
    batch = {
        "obs": {"observation": torch.randn(B, T, 4)},
        "obs_first": {"observation": torch.randn(B, T, 4)},
        "action": torch.rand(B, T, 2),
        "reward": torch.randn(B, T),
        "terminated": torch.zeros(B, T, dtype=torch.bool),
        "is_first": torch.tensor([[True] + [False] * 4, [False] * 5]),
    }
    loss, _, _ = agent.wm.loss(batch)
    (grad,) = torch.autograd.grad(loss, [agent.wm.rssm.core.initial_deter])
    assert float(grad.abs().max()) > 0
    # only through episode starts: a window that begins mid-episode starts from the initial state
    # as an input (the reference's train_initial is computed outside its loss), no gradient
    batch["is_first"] = torch.zeros(B, T, dtype=torch.bool)
    loss, _, _ = agent.wm.loss(batch)
    (grad,) = torch.autograd.grad(loss, [agent.wm.rssm.core.initial_deter], allow_unused=True)
    assert grad is None or float(grad.abs().max()) == 0.0


def _batch(B, T, D, A, seed=0):
    g = torch.Generator().manual_seed(seed)
    is_first = torch.zeros(B, T, dtype=torch.bool)
    is_first[:, 0] = True
    return {
        "obs": {"observation": torch.randn(B, T, D, generator=g), "pixels": torch.randint(0, 256, (B, T, 3, 64, 64), generator=g, dtype=torch.uint8)},
        "obs_first": {"observation": torch.randn(B, T, D, generator=g), "pixels": torch.randint(0, 256, (B, T, 3, 64, 64), generator=g, dtype=torch.uint8)},
        "action": torch.rand(B, T, A, generator=g) * 2 - 1,
        "reward": torch.randn(B, T, generator=g),
        "terminated": torch.zeros(B, T, dtype=torch.bool),
        "is_first": is_first,
    }


@pytest.mark.parametrize("arch", ["2023", "torchrl"])
def test_bfloat16_autocast_matches_float32_and_keeps_float32_state(arch):
    torch.manual_seed(0)
    cfg32 = make_config("tiny", arch=arch)
    shapes = {"observation": (5,), "pixels": (3, 64, 64)}
    a32 = DreamerAgent(shapes, 2, False, cfg32)
    a16 = DreamerAgent(shapes, 2, False, cfg32.replace(precision="bfloat16"))
    a16.load_state_dict(a32.state_dict())
    batch = _batch(4, 6, 5, 2)
    wm_before = [p.detach().clone() for p in a16.wm.parameters()]
    torch.manual_seed(1)
    m32, s32 = a32.train_world_model(batch)
    torch.manual_seed(1)
    m16, s16 = a16.train_world_model(batch)
    for key in ("wm/image_loss", "wm/vector_loss", "reward_loss", "wm/dyn_loss"):
        assert m16[key] == pytest.approx(m32[key], rel=0.05), key
    assert s16["deter"].dtype == torch.float32 and s16["stoch"].dtype == torch.float32
    # parameters and optimiser stay float32 and the update moved them
    assert all(p.dtype == torch.float32 for p in a16.parameters())
    assert any(not torch.equal(b, p) for b, p in zip(wm_before, a16.wm.parameters()))
    before = [p.detach().clone() for p in a16.ac.actor.parameters()]
    metrics = a16.train_behavior(s16)
    assert all(math.isfinite(v) for v in metrics.values())
    assert any(not torch.equal(b, p) for b, p in zip(before, a16.ac.actor.parameters()))
    action, state, pred = a16.act({k: v[:, 0] for k, v in batch["obs"].items()}, torch.ones(4, dtype=torch.bool), a16.initial_state(4))
    assert action.dtype == torch.float32 and state["deter"].dtype == torch.float32 and pred.dtype == torch.float32


def test_bad_arch_and_precision_are_refused_with_the_allowed_values():
    with pytest.raises(ValueError, match="arch must be one of"):
        make_config("tiny", arch="2024")
    with pytest.raises(ValueError, match="precision must be one of"):
        make_config("paper", precision="float16")
    assert make_config("tiny", arch=2023).arch == "2023"  # as Hydra parses algo.arch=2023
    assert make_config("paper").precision == "auto" and make_config("tiny").precision == "auto"
    assert make_config("paper", env_name="atari-pong").precision == "float32"  # reference atari100k
    with pytest.raises(ValueError, match="precision must be one of"):
        resolve_precision("float16", torch.device("cpu"))


def _cpu_flags() -> set[str] | None:
    try:
        with open("/proc/cpuinfo") as f:
            line = next(line for line in f if line.startswith("flags"))
    except (OSError, StopIteration):
        return None
    return set(line.split(":", 1)[1].split())


def test_native_bfloat16_on_this_cpu_agrees_with_its_instruction_flags():
    """AVX512-BF16 or AMX (Linux /proc/cpuinfo flags) is what makes bfloat16 matmul native on a CPU."""
    flags = _cpu_flags()
    if flags is None:
        pytest.skip("no /proc/cpuinfo flags on this OS")
    expected = bool({"avx512_bf16", "amx_bf16"} & flags)
    assert native_bfloat16(torch.device("cpu")) == expected
    assert resolve_precision("auto", "cpu") == ("bfloat16" if expected else "float32")
    assert resolve_precision("float32", "cpu") == "float32"


@pytest.mark.parametrize("native", [True, False])
def test_auto_precision_picks_bfloat16_only_where_native_and_explicit_bfloat16_warns(monkeypatch, native):
    import dreamsmooth.backends.dreamer.agent as agent_mod

    monkeypatch.setattr(agent_mod, "_native_bfloat16", lambda device_type: native)
    monkeypatch.setattr(agent_mod, "_WARNED", set())
    assert resolve_precision("auto", "cpu") == ("bfloat16" if native else "float32")
    if native:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            assert resolve_precision("bfloat16", "cpu") == "bfloat16"
    else:
        with pytest.warns(UserWarning, match="precision=float32"):
            assert resolve_precision("bfloat16", "cpu") == "bfloat16"  # kept: the user asked for it
    # the harness agent runs with the resolved precision: no autocast on a CPU without native bfloat16
    from torchrl.data import Bounded

    spec = Bounded(low=-1.0, high=1.0, shape=(2,))
    dreamer = Dreamer({"observation": (5,)}, spec, make_config("paper", size="S"), "cpu")
    assert dreamer.cfg.precision == ("bfloat16" if native else "float32")


@pytest.mark.slow
def test_compiled_update_equals_the_eager_update():
    """``compile=true`` (torch.compile of the RSSM observe step and of one imagination step) gives
    the eager update's losses; inductor's own RNG is switched to eager's for the comparison."""
    import torch._inductor.config as inductor_config

    shapes = {"observation": (5,)}
    cfg = make_config("tiny", batch_size=4, batch_length=6)
    torch.manual_seed(0)
    eager = DreamerAgent(shapes, 2, False, cfg)
    compiled = DreamerAgent(shapes, 2, False, cfg.replace(compile=True))
    compiled.load_state_dict(eager.state_dict())
    batch = _batch(4, 6, 5, 2)
    batch["obs"].pop("pixels"), batch["obs_first"].pop("pixels")
    old = inductor_config.fallback_random
    inductor_config.fallback_random = True
    try:
        results = []
        for agent in (eager, compiled):
            torch.manual_seed(1)
            metrics = {}
            for _ in range(2):
                metrics = agent.train_step(batch)
            results.append(metrics)
    finally:
        inductor_config.fallback_random = old
    for key in ("model_loss", "reward_loss", "actor_loss", "critic_loss"):
        assert results[1][key] == pytest.approx(results[0][key], rel=1e-3, abs=1e-5), key


@pytest.mark.parametrize("arch", ["2023", "torchrl"])
def test_rssm_clips_action_inputs_like_the_reference(arch):
    """Reference img_step: a *= sg(clip / max(clip, |a|)) per element: an imagined action component
    of 3 enters the GRU as 1 (the model never saw actions beyond [-1, 1]), its gradient scaled by
    1/3; components within the clip pass unchanged."""
    torch.manual_seed(0)
    cfg = make_config("tiny", arch=arch)
    rssm = RSSM(cfg, action_dim=2, embed_dim=6)
    stoch, deter = (x.clone() for x in rssm.initial((1,)))
    big = torch.tensor([[3.0, -0.5]], requires_grad=True)
    clipped = torch.tensor([[1.0, -0.5]], requires_grad=True)
    h_big = rssm._update_belief(stoch, deter, big)
    h_clip = rssm._update_belief(stoch, deter, clipped)
    assert torch.allclose(h_big, h_clip, atol=1e-6)
    (g_big,) = torch.autograd.grad(h_big.sum(), big)
    (g_clip,) = torch.autograd.grad(h_clip.sum(), clipped)
    assert torch.allclose(g_big, g_clip * torch.tensor([[1 / 3.0, 1.0]]), atol=1e-6)
    inside = torch.tensor([[0.7, -0.2]])
    off = RSSM(cfg.replace(action_clip=0.0), action_dim=2, embed_dim=6)
    off.load_state_dict(rssm.state_dict())
    assert torch.allclose(rssm._update_belief(stoch, deter, inside), off._update_belief(stoch, deter, inside))
