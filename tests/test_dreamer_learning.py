"""DreamerV3 tiny learns: the world model fits a fixed dataset, and the paper's core claim in
miniature - a reward head trained on temporally ambiguous sparse spikes predicts the spikes' smoothed
mass when the rewards are smoothed, and (almost) nothing when they are not."""

import numpy as np
import pytest
import torch

from dreamsmooth import RewardSmoother
from dreamsmooth.backends.dreamer.agent import DreamerAgent
from dreamsmooth.backends.dreamer.dists import TwoHot
from dreamsmooth.backends.dreamer.networks import mlp_head
from dreamsmooth.backends.dreamer.presets import make_config


def _linear_system_batch(B=8, T=16, D=4, A=2, seed=0):
    """Fixed sequences of a stable linear system; reward = first coordinate of the next obs."""
    g = torch.Generator().manual_seed(seed)
    M = torch.linalg.qr(torch.randn(D, D, generator=g))[0] * 0.9
    N = torch.randn(D, A, generator=g) * 0.5
    x = torch.randn(B, D, generator=g)
    obs_first = x.clone()
    actions = torch.rand(B, T, A, generator=g) * 2 - 1
    nxt, root = [], []
    for t in range(T):
        root.append(x)
        x = x @ M.T + actions[:, t] @ N.T
        nxt.append(x)
    nxt, root = torch.stack(nxt, 1), torch.stack(root, 1)
    is_first = torch.zeros(B, T, dtype=torch.bool)
    is_first[:, 0] = True
    return {
        "obs": {"observation": nxt},
        "obs_first": {"observation": root},
        "action": actions,
        "reward": nxt[..., 0].clone(),
        "terminated": torch.zeros(B, T, dtype=torch.bool),
        "is_first": is_first,
    }


def test_tiny_world_model_fits_a_fixed_dataset():
    """250 world-model updates on one fixed 4 x 16 batch: the reward NLL falls >= 2x (from ln 255 =
    5.5 nats; its floor is the two-hot target's entropy, up to ln 2) and reconstruction >= 5x."""
    torch.manual_seed(0)
    torch.set_num_threads(1)
    cfg = make_config("tiny")
    agent = DreamerAgent({"observation": (4,)}, 2, False, cfg)
    batch = _linear_system_batch(B=4)
    first = last = None
    for i in range(250):
        metrics, _ = agent.train_world_model(batch)
        if i < 5:
            first = metrics if first is None else {k: first[k] + metrics[k] for k in first}
        if i >= 245:
            last = metrics if last is None else {k: last[k] + metrics[k] for k in last}
    assert first["reward_loss"] / last["reward_loss"] > 2.0, (first["reward_loss"], last["reward_loss"])
    assert first["wm/vector_loss"] / last["wm/vector_loss"] > 5.0, (first["wm/vector_loss"], last["wm/vector_loss"])


def _spike_data(n_events=50, gap=30, jitter=2, R=10.0, seed=0):
    """One long episode. Features: one-hot of the offset from each event's *nominal* time (-12..12,
    plus 'far'); the spike of R lands at the nominal time + a uniform random jitter in
    [-jitter, jitter] that the features do not reveal (temporally ambiguous, as in the paper)."""
    rng = np.random.default_rng(seed)
    T = n_events * gap + gap
    reward = np.zeros(T)
    offset = np.full(T, 99)
    spikes = []
    for k in range(n_events):
        nominal = gap // 2 + k * gap
        for o in range(-12, 13):
            offset[nominal + o] = o
        s = nominal + rng.integers(-jitter, jitter + 1)
        reward[s] = R
        spikes.append(s)
    feat = np.zeros((T, 26), np.float32)
    idx = np.where(offset == 99, 25, offset + 12)
    feat[np.arange(T), idx] = 1.0
    return torch.from_numpy(feat), reward, np.asarray(spikes)


def _fit_reward_head(feat, target, steps=150, seed=0):
    torch.manual_seed(seed)
    cfg = make_config("tiny")
    head = mlp_head(feat.shape[-1], 255, cfg, outscale=0.0)
    twohot = TwoHot(255, "symlog")
    opt = torch.optim.Adam(head.parameters(), lr=3e-3)
    y = torch.as_tensor(target, dtype=torch.float32)
    for _ in range(steps):
        loss = twohot.loss(head(feat), y).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        return twohot.mean(head(feat)).numpy()


def test_smoothing_lets_the_reward_head_predict_sparse_spikes():
    torch.set_num_threads(1)
    feat, raw, spikes = _spike_data()
    R = 10.0
    smoothed = RewardSmoother("gaussian", sigma=3.0)(raw)
    # baseline: trained on raw spikes, the symlog two-hot head predicts a small fraction of R
    pred_raw = _fit_reward_head(feat, raw)
    rate_raw = np.mean(pred_raw[spikes] > 0.5 * raw[spikes])
    assert rate_raw < 0.05
    assert np.median(pred_raw[spikes]) < 0.1 * R  # "near zero" relative to the spike
    # DreamSmooth: trained on the smoothed rewards, it predicts the spikes' smoothed mass
    pred_s = _fit_reward_head(feat, smoothed)
    rate_s = np.mean(pred_s[spikes] > 0.5 * smoothed[spikes])
    assert rate_s > 0.9
    window = np.arange(-8, 9)
    mass_pred = np.mean([pred_s[s + window].sum() for s in spikes])
    assert mass_pred == pytest.approx(R, rel=0.25)  # predicted mass around a spike ~ the spike
    mass_raw_pred = np.mean([pred_raw[s + window].sum() for s in spikes])
    assert mass_raw_pred < 0.6 * R
