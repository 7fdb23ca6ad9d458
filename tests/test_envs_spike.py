"""The simulator-free ``spike`` family: specs, hand-computed rewards, episode ends, seeding,
rendering, and that a tiny agent learns it."""

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from dreamsmooth.envs import family, make, names, reward_sources
from dreamsmooth.envs.spike import JUMP, RADIUS, STEP, column

torch.set_num_threads(1)

VARIANTS = [
    ("spike", {}),
    ("spike", {"actions": "discrete"}),
    ("spike", {"reward": "dense", "terminate": True}),
    ("spike", {"actions": "discrete", "reward": "dense", "terminate": "wall", "length": 7}),
    ("spike-pixel", {}),
    ("spike-pixel", {"actions": "discrete", "with_state": True}),
    ("spike-pixel", {"cameras": 2, "with_state": True, "reward": "dense"}),
]

LEFT, STAY, RIGHT = 0, 1, 2  # discrete action indices


def _step(env, td, action):
    """One step with ``action`` (a float for continuous envs, an index for discrete ones)."""
    td = td.clone()
    if env.actions == "discrete":
        td["action"] = torch.nn.functional.one_hot(torch.tensor(action), 3).to(torch.int64)
    else:
        td["action"] = torch.tensor([float(action)])
    out = env.step(td)
    return out["next"].exclude("reward", "done", "terminated", "truncated"), out["next"]


def _run(env, actions):
    td = env.reset()
    rows = []
    for a in actions:
        td, nxt = _step(env, td, a)
        rows.append(nxt)
    return torch.stack(rows)


def test_names_sources_and_dispatch():
    assert {"spike", "spike-pixel"} <= set(names())
    assert family("spike") == family("spike-pixel") == "spike"
    assert reward_sources("spike") == reward_sources("spike-pixel") == ["none", "target"]


@pytest.mark.parametrize("name,options", VARIANTS, ids=[f"{n}-{i}" for i, (n, _) in enumerate(VARIANTS)])
def test_specs(name, options):
    env = make(name, seed=0, **options)
    check_env_specs(env)
    assert env.dreamsmooth_name == name and env.dreamsmooth_options == {"seed": 0, **options}
    obs = env.observation_spec
    assert obs["reward_source"].dtype == torch.int64 and obs["reward_source"].shape == (1,)
    keys = set(obs.keys())
    expected = {"reward_source"}
    if name == "spike" or options.get("with_state"):
        expected.add("observation")
        assert obs["observation"].dtype == torch.float32 and obs["observation"].shape == (4,)
    if name == "spike-pixel":
        expected.add("pixels")
        if options.get("cameras") == 2:
            expected.add("pixels2")
    assert keys == expected
    for k in ("pixels", "pixels2"):
        if k in keys:
            assert obs[k].shape == (3, 64, 64) and obs[k].dtype == torch.uint8
    act = env.action_spec
    if options.get("actions") == "discrete":
        assert act.shape == (3,) and type(act).__name__ == "OneHot"
    else:
        assert act.shape == (1,) and act.dtype == torch.float32
        assert act.low.item() == -1.0 and act.high.item() == 1.0
    assert env.reward_spec.shape == (1,) and env.reward_spec.dtype == torch.float32
    assert env.max_episode_steps == options.get("length", 50)
    assert env.action_repeat == 1
    td = env.rollout(5, break_when_any_done=False)
    assert td["next", "reward_source"].shape == (5, 1)


def test_bad_options():
    with pytest.raises(ValueError):
        make("spike", actions="box")
    with pytest.raises(ValueError):
        make("spike", reward="shaped")
    with pytest.raises(ValueError):
        make("spike", terminate="edge")
    with pytest.raises(ValueError):
        make("spike", cameras=2)  # a pixel-variant option
    with pytest.raises(ValueError):
        make("spike", length=0)
    with pytest.raises(TypeError):
        make("spike", sparse=True)  # not an option of this family


@pytest.mark.parametrize("actions", ["continuous", "discrete"])
def test_sparse_reward_fires_exactly_when_the_target_is_reached(actions):
    """Start x = 0, target 0.5. Right x3: x = 0.15, 0.30, 0.45 (|0.45 - 0.5| < 0.1: hit, the
    target jumps to 0.5 - 0.8 = -0.3); left x5: 0.30, 0.15, 0.0, -0.15 (0.15 away: no hit),
    -0.30 (hit, target -> 0.5); then one step standing still."""
    env = make("spike", start=(0.0, 0.5), actions=actions, seed=0)
    right, left, stay = (1.0, -1.0, 0.0) if actions == "continuous" else (RIGHT, LEFT, STAY)
    rows = _run(env, [right] * 3 + [left] * 5 + [stay])
    xs = [0.15, 0.30, 0.45, 0.30, 0.15, 0.0, -0.15, -0.30, -0.30]
    targets = [0.5, 0.5, -0.3, -0.3, -0.3, -0.3, -0.3, 0.5, 0.5]  # after each step
    obs = rows["observation"]
    np.testing.assert_allclose(obs[:, 0].numpy(), xs, atol=1e-6)
    np.testing.assert_allclose(obs[:, 1].numpy(), targets, atol=1e-6)
    np.testing.assert_allclose(obs[:, 2].numpy(), np.subtract(targets, xs), atol=1e-6)
    np.testing.assert_allclose(obs[:, 3].numpy(), np.arange(1, 10) / 50, atol=1e-7)
    hits = [0, 0, 1, 0, 0, 0, 0, 1, 0]
    assert rows["reward"].reshape(-1).tolist() == [float(h) for h in hits]
    assert rows["reward_source"].reshape(-1).tolist() == hits
    assert not rows["done"].any()
    assert STEP == 0.15 and RADIUS == 0.1 and JUMP == 0.8  # the constants used above


@pytest.mark.parametrize("actions", ["continuous", "discrete"])
def test_dense_reward_values(actions):
    """dense = hit (1) + progress |x - target| - |x' - target| (target before the step's jump)."""
    env = make("spike", start=(0.0, 0.5), actions=actions, reward="dense")
    right, left, stay = (1.0, -1.0, 0.0) if actions == "continuous" else (RIGHT, LEFT, STAY)
    rows = _run(env, [right] * 3 + [left] * 5 + [stay, left, right])
    # steps 1-2: 0.15 closer; 3: 0.15 closer + hit; 4-7: toward -0.3, 0.15 each; 8: + hit;
    # then target 0.5 at x = -0.3: standing still 0, left 0.15 farther, right 0.15 closer
    expected = [0.15, 0.15, 1.15, 0.15, 0.15, 0.15, 0.15, 1.15, 0.0, -0.15, 0.15]
    np.testing.assert_allclose(rows["reward"].reshape(-1).numpy(), expected, atol=1e-6)
    assert rows["reward_source"].reshape(-1).tolist() == [0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0]


def test_continuous_actions_scale_and_clip_and_the_walls_stop_the_point():
    env = make("spike", start=(0.8, -0.5), reward="dense")
    rows = _run(env, [0.5, 3.0, 1.0, -0.2, float("nan")])
    xs = [0.875, 1.0, 1.0, 0.97, 0.97]  # 0.15 * 0.5; 3.0 clipped to 1 and the wall at 1; NaN: no move
    np.testing.assert_allclose(rows["observation"][:, 0].numpy(), xs, atol=1e-6)
    np.testing.assert_allclose(
        rows["reward"].reshape(-1).numpy(), [-0.075, -0.125, 0.0, 0.03, 0.0], atol=1e-6
    )
    assert not rows["done"].any()  # the wall ends episodes only with terminate="wall"


def test_truncation_at_length():
    env = make("spike", start=(0.0, 0.7), length=5, seed=0)
    assert env.max_episode_steps == 5
    rows = _run(env, [0.0] * 5)
    assert rows["truncated"].reshape(-1).tolist() == [False] * 4 + [True]
    assert rows["done"].reshape(-1).tolist() == [False] * 4 + [True]
    assert not rows["terminated"].any()
    td = env.reset()
    assert td["observation"][3].item() == 0.0 and not td["done"].any()
    # rollout stops there, and a longer rollout resets and goes on in 5-step episodes
    assert env.rollout(100, policy=lambda td: td.set("action", torch.zeros(1))).shape == (5,)
    many = env.rollout(12, policy=lambda td: td.set("action", torch.zeros(1)), break_when_any_done=False)
    assert many["next", "truncated"].reshape(-1).nonzero().reshape(-1).tolist() == [4, 9]


def test_terminate_on_target():
    for terminate in (True, "target"):
        env = make("spike", start=(0.0, 0.5), terminate=terminate)
        rows = _run(env, [1.0] * 3)
        assert rows["terminated"].reshape(-1).tolist() == [False, False, True]
        assert rows["done"].reshape(-1).tolist() == [False, False, True]
        assert not rows["truncated"].any()
        assert rows["reward"].reshape(-1).tolist() == [0.0, 0.0, 1.0]
        assert rows["reward_source"][-1].item() == 1
        assert rows["observation"][-1, 1].item() == pytest.approx(0.5)  # no jump at the end
    # a hit on the last step of the time limit is a termination, not a truncation
    env = make("spike", start=(0.0, 0.5), terminate=True, length=3)
    last = _run(env, [1.0] * 3)[-1]
    assert last["terminated"].item() and not last["truncated"].item()


def test_terminate_on_wall():
    env = make("spike", start=(0.8, -0.5), terminate="wall", actions="discrete")
    rows = _run(env, [RIGHT, RIGHT])
    assert rows["terminated"].reshape(-1).tolist() == [False, True]  # 0.95, then the wall at 1
    assert rows["reward"].reshape(-1).tolist() == [0.0, 0.0]
    # without the option (or with terminate="target") the wall ends nothing
    for terminate in (False, "target"):
        env = make("spike", start=(0.8, -0.5), terminate=terminate, actions="discrete")
        assert not _run(env, [RIGHT] * 4)["done"].any()


def _first_observations(env, episodes=4):
    out = []
    for _ in range(episodes):
        td = env.reset()
        out.append(td["observation"].clone())
        for _ in range(3):  # stepping must not draw random numbers either
            td, _ = _step(env, td, 1.0)
    return torch.stack(out)


def test_reset_noise_reproducible_from_the_seed():
    a = _first_observations(make("spike", seed=3))
    b = _first_observations(make("spike", seed=3))
    c = _first_observations(make("spike", seed=4))
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert not torch.equal(a[0], a[1])  # each episode its own start
    env = make("spike", seed=4)
    _first_observations(env, 2)
    env.set_seed(3)
    assert torch.equal(_first_observations(env), a)
    # the draw: x0 ~ U[-0.2, 0.2], target 0.3 to 0.6 from it, either side
    env = make("spike", seed=0)
    starts = torch.stack([env.reset()["observation"] for _ in range(200)])
    x0, off = starts[:, 0], starts[:, 2]
    assert x0.abs().max() <= 0.2 and off.abs().min() >= 0.3 - 1e-6 and off.abs().max() <= 0.6 + 1e-6
    assert (off > 0).any() and (off < 0).any() and starts[:, 1].abs().max() <= 0.8 + 1e-6
    # a fixed start makes every episode the same
    env = make("spike", start=(0.1, -0.4), seed=0)
    assert torch.equal(env.reset()["observation"], torch.tensor([0.1, -0.4, -0.5, 0.0]))


@pytest.mark.parametrize("name,options", VARIANTS, ids=[f"{n}-{i}" for i, (n, _) in enumerate(VARIANTS)])
def test_using_the_env_leaves_the_global_rng_alone(name, options):
    before = torch.random.get_rng_state()
    np_before = np.random.get_state()[1].copy()
    for seed in (0, None):
        env = make(name, seed=seed, **options)
        zero = torch.zeros(env.action_spec.shape, dtype=env.action_spec.dtype)
        env.rollout(60, policy=lambda td: td.set("action", zero), break_when_any_done=False)
        env.set_seed(5)
        env.reset()
    assert torch.equal(torch.random.get_rng_state(), before)
    assert np.array_equal(np.random.get_state()[1], np_before)


def _bands(img):
    """(red band centre, green band centre) columns of a rendered frame."""
    red = (img[0, 0] == 255).nonzero().reshape(-1).float().mean().item()
    green = (img[1, 0] == 255).nonzero().reshape(-1).float().mean().item()
    return red, green


def test_pixels_render_the_state():
    env = make("spike-pixel", with_state=True, cameras=2, start=(0.0, 0.5))
    td = env.reset()
    frames, frames2, states = [td["pixels"]], [td["pixels2"]], [td["observation"]]
    for a in [1.0, 1.0, 1.0, -1.0, -0.5, 0.0]:
        td, _ = _step(env, td, a)
        frames.append(td["pixels"])
        frames2.append(td["pixels2"])
        states.append(td["observation"])
    for img, img2, s in zip(frames, frames2, states):
        x, target = s[0].item(), s[1].item()
        assert img.dtype == torch.uint8 and img.shape == (3, 64, 64)
        assert _bands(img) == (column(x), column(target))  # both read back from the image
        assert (img[:, :, :] == img[:, :1, :]).all()  # full-height bands
        assert _bands(img2) == (32, column(target - x, -2.0, 2.0))  # egocentric camera
    # a different state always gives a different frame (the last step stood still)
    for i in range(len(frames) - 1):
        for j in range(i + 1, len(frames)):
            same_state = torch.allclose(states[i][:3], states[j][:3])
            assert torch.equal(frames[i], frames[j]) == same_state
    assert torch.equal(frames[-1], frames[-2])
    # the same offset to the target gives the same egocentric view, not the same scene
    a = make("spike-pixel", cameras=2, start=(0.0, 0.5)).reset()
    b = make("spike-pixel", cameras=2, start=(-0.3, 0.2)).reset()
    assert torch.equal(a["pixels2"], b["pixels2"]) and not torch.equal(a["pixels"], b["pixels"])
    # the pixel-only variant carries no state vector
    assert "observation" not in make("spike-pixel").reset().keys()


@pytest.mark.parametrize("reward", ["sparse", "dense"])
def test_a_tiny_agent_learns_it(reward):
    """Tabular Q-learning on the bucketed offset (target - x), 2000 steps, discrete actions:
    the greedy policy reaches the target several times per episode, a random one about once."""
    rng = np.random.default_rng(0)
    buckets = 41

    def bucket(td):
        offset = td["observation"][2].item()
        return int(np.clip(round((offset + 2) / 4 * (buckets - 1)), 0, buckets - 1))

    def hits_per_episode(policy, episodes=5):
        env = make("spike", seed=123, actions="discrete", reward=reward)
        total = 0
        for _ in range(episodes):
            td, done = env.reset(), False
            while not done:
                td, nxt = _step(env, td, policy(bucket(td)))
                total += nxt["reward_source"].item()
                done = nxt["done"].item()
        return total / episodes

    env = make("spike", seed=0, actions="discrete", reward=reward)
    q = np.zeros((buckets, 3))
    td = env.reset()
    for _ in range(2000):
        s = bucket(td)
        a = int(rng.integers(3)) if rng.random() < 0.2 else int(np.argmax(q[s] + 1e-6 * rng.random(3)))
        td, nxt = _step(env, td, a)
        target = nxt["reward"].item() + (0.0 if nxt["terminated"].item() else 0.9 * q[bucket(nxt)].max())
        q[s, a] += 0.3 * (target - q[s, a])
        if nxt["done"].item():
            td = env.reset()
    learned = hits_per_episode(lambda s: int(np.argmax(q[s])))
    random = hits_per_episode(lambda s: int(rng.integers(3)))
    assert learned >= 8 and random <= 3, (learned, random)
