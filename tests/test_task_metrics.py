"""Task metrics (dreamsmooth.envs.task_metrics) against hand-made episodes, and through evaluate()."""

import math

import numpy as np
import pytest
import torch

from dreamsmooth import RewardSmoother
from dreamsmooth.backends.common import metrics
from dreamsmooth.backends.common.evaluate import evaluate
from dreamsmooth.envs import task_metrics
from dreamsmooth.envs.crafter import ACHIEVEMENTS
from dreamsmooth.envs.robodesk import TASKS
from dreamsmooth.envs.scoring import RESERVED, crafter_score

torch.set_num_threads(1)


def _ep(**arrays):
    return {k: np.asarray(v) for k, v in arrays.items()}


# ------------------------------------------------------------------ Hand

def test_hand_goals_completed_and_which_goal():
    m = task_metrics("hand")
    assert m.subtasks == ("goal_0", "goal_1", "goal_2", "goal_3")
    # episode 1: goal 0 at t=1, goal 1 at t=3 -> 2 goals; episode 2: nothing
    ep1 = _ep(reward=[-1, 299, -1, 299.5, -1], reward_source=[[0], [1], [0], [2], [0]],
              goals_reached=[[0], [1], [1], [2], [2]])
    ep2 = _ep(reward=[-2, -2, -2], reward_source=[0, 0, 0], goals_reached=[0, 0, 0])
    out = m.summarise([ep1, ep2])
    assert out == {"score": 1.0, "goal_0": 50.0, "goal_1": 50.0, "goal_2": 0.0, "goal_3": 0.0}


def test_hand_goals_cycle_past_four():
    # the four goals, then goal 0 again: 5 completions in one episode
    ep = _ep(reward=[300] * 5, reward_source=[1, 2, 3, 4, 1], goals_reached=[1, 2, 3, 4, 5])
    out = task_metrics("hand-pixel").summarise([ep])
    assert out["score"] == 5.0
    assert [out[f"goal_{i}"] for i in range(4)] == [100.0] * 4


# ------------------------------------------------------------------ RoboDesk

def test_robodesk_tasks_completed_is_the_episode_maximum():
    m = task_metrics("robodesk")
    assert m.subtasks == TASKS == ("flat_block_in_bin", "upright_block_off_table", "push_green")
    ep1 = _ep(reward=[0.1, 300.2, 0.3, 300.1], reward_source=[0, 1, 0, 2], tasks_completed=[0, 1, 1, 2])
    ep2 = _ep(reward=[300, 300, 300, 0.5], reward_source=[1, 2, 3, 0], tasks_completed=[1, 2, 3, 3])
    ep3 = _ep(reward=[0.0, 0.0], reward_source=[0, 0], tasks_completed=[0, 0])
    out = m.summarise([ep1, ep2, ep3])
    assert out["score"] == pytest.approx((2 + 3 + 0) / 3)
    assert out["flat_block_in_bin"] == pytest.approx(200 / 3)
    assert out["upright_block_off_table"] == pytest.approx(200 / 3)
    assert out["push_green"] == pytest.approx(100 / 3)


# ------------------------------------------------------------------ Crafter

def _crafter_episode(unlocks: dict[int, list[str]], length: int):
    """achievements [T, 22]: unlocked-so-far flags; ``unlocks`` maps step -> names unlocked there."""
    a = np.zeros((length, len(ACHIEVEMENTS)), dtype=bool)
    for t, names in unlocks.items():
        for n in names:
            a[t:, ACHIEVEMENTS.index(n)] = True
    return _ep(reward=np.zeros(length), achievements=a)


def test_crafter_score_hand_computed():
    m = task_metrics("crafter")
    ep1 = _crafter_episode({2: ["collect_wood"], 5: ["place_table"]}, 8)
    ep2 = _crafter_episode({1: ["collect_wood"]}, 4)
    out = m.summarise([ep1, ep2])
    # success rates: wood 100 %, table 50 %, the other 20 achievements 0 %:
    # score = (101 * 51 * 1^20) ** (1/22) - 1, in percent
    assert out["score"] == pytest.approx((101 * 51) ** (1 / 22) - 1, rel=1e-12)
    assert out["score"] == pytest.approx(0.47477, abs=1e-5)
    assert out["collect_wood"] == 100.0 and out["place_table"] == 50.0
    assert sum(out[a] for a in ACHIEVEMENTS) == 150.0
    assert len(out) == 1 + 22


def test_crafter_score_extremes_and_errors():
    assert crafter_score(np.ones(22)) == pytest.approx(100.0)
    assert crafter_score(np.zeros(22)) == 0.0
    # one achievement always, the rest never: 101 ** (1/22) - 1
    assert crafter_score(np.r_[1.0, np.zeros(21)]) == pytest.approx(math.exp(math.log(101) / 22) - 1)
    with pytest.raises(ValueError, match="fractions in \\[0, 1\\]"):
        crafter_score(np.full(22, 50.0))  # percent instead of fractions
    with pytest.raises(ValueError, match="22"):
        task_metrics("crafter").summarise([_ep(reward=[0.0], achievements=np.zeros((1, 5), bool))])


# ------------------------------------------------------------------ Crafter: train/score

def _unlocked(*names):
    """A last step's ``achievements``: bool [22], set for ``names``."""
    return {"achievements": np.array([a in names for a in ACHIEVEMENTS])}


def test_crafter_training_score_hand_computed():
    """Crafter's analysis (analysis/common.py): percent = 100 * share of episodes with the
    achievement's count >= 1; score = exp(mean_i log(1 + percent_i)) - 1 over the 22 achievements."""
    acc = task_metrics("crafter").running()
    row1 = acc.update(_unlocked("collect_wood", "place_table"))
    row2 = acc.update(_unlocked("collect_wood"))
    row3 = acc.update(_unlocked("wake_up"))
    # after 1 episode: wood 100 %, table 100 %, 20 others 0 %
    assert row1["score"] == pytest.approx(math.exp((2 * math.log(101) + 20 * math.log(1)) / 22) - 1, rel=1e-12)
    # after 2: wood 100 %, table 50 %
    assert row2["score"] == pytest.approx(math.exp((math.log(101) + math.log(51)) / 22) - 1, rel=1e-12)
    # after 3: wood 2/3 = 66.67 %, table 1/3, wake_up 1/3
    wood, third = 200 / 3, 100 / 3
    expected = math.exp((math.log(1 + wood) + 2 * math.log(1 + third)) / 22) - 1
    assert row3["score"] == pytest.approx(expected, rel=1e-12)
    assert row3["score"] == pytest.approx(0.67036, abs=1e-5)  # (67.67 * 34.33 ** 2) ** (1/22) - 1
    assert acc.score() == row3["score"]
    # per episode: 0/1 whether it unlocked each achievement, the 22 of them and the score
    assert row2["achievement/collect_wood"] == 1.0 and row2["achievement/place_table"] == 0.0
    assert sum(row3[f"achievement/{a}"] for a in ACHIEVEMENTS) == 1.0
    assert len(row3) == 22 + 1
    np.testing.assert_allclose(acc.success_rates()[[ACHIEVEMENTS.index("collect_wood"),
                                                    ACHIEVEMENTS.index("wake_up")]], [2 / 3, 1 / 3])


def test_crafter_training_score_survives_a_state_dict_round_trip(tmp_path):
    episodes = [_unlocked("collect_wood", "place_table"), _unlocked("collect_wood"), _unlocked(),
                _unlocked("wake_up", "collect_sapling")]
    straight = task_metrics("crafter").running()
    for ep in episodes:
        uninterrupted = straight.update(ep)
    first = task_metrics("crafter").running()
    for ep in episodes[:2]:
        first.update(ep)
    torch.save(first.state_dict(), tmp_path / "s.pt")  # as the checkpoint stores it, loaded safely
    resumed = task_metrics("crafter").running()
    resumed.load_state_dict(torch.load(tmp_path / "s.pt", weights_only=True))
    for ep in episodes[2:]:
        after = resumed.update(ep)
    assert after == uninterrupted and resumed.episodes == 4


def test_crafter_training_score_errors():
    acc = task_metrics("crafter").running()
    with pytest.raises(ValueError, match="at least one finished episode"):
        acc.score()
    with pytest.raises(ValueError, match="shape \\[22\\]"):
        acc.update({"achievements": np.zeros(5, bool)})
    with pytest.raises(KeyError, match="achievements"):
        acc.update({"reward": np.zeros(1)})
    state = acc.state_dict()
    with pytest.raises(ValueError, match="achievements"):
        acc.load_state_dict({**state, "achievements": ["collect_wood"]})
    with pytest.raises(ValueError, match="inconsistent"):
        acc.load_state_dict({**state, "episodes": 1, "unlocked_in": [2] * 22})
    # families whose benchmark scores evaluation episodes only have no running score
    assert task_metrics("hand").running() is None and task_metrics("dmc-cartpole-swingup").running() is None


def _crafter_run_cfg(steps):
    from omegaconf import OmegaConf

    # DreamerV3 (the backend with discrete actions), random actions throughout (prefill > steps):
    # the loop's logging is what is tested, not learning
    return OmegaConf.create(dict(
        algo={"name": "dreamer", "preset": "tiny", "prefill": 10_000, "batch_size": 4, "batch_length": 16,
              "collect_chunk": 25, "num_envs": 2},
        env=dict(name="crafter", options={"length": 60}), smooth={"kernel": "none"}, seed=0, steps=steps,
        eval_every=10**6, eval_episodes=1, checkpoint_every=steps, device="cpu", logger="csv", threads=1,
        progress=False))


def test_crafter_run_logs_train_score_over_all_episodes_across_a_resume(tmp_path):
    """A short real Crafter run, 2 envs, stopped and resumed: every finished episode's row has
    train/achievement/<name> (0/1) and train/score = the score of all episode rows so far."""
    pytest.importorskip("crafter")
    import csv
    import warnings

    from dreamsmooth.backends import registry

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # no update in a random-action run: the loop warns
        registry.train_fn("dreamer")(_crafter_run_cfg(240), tmp_path)
        registry.train_fn("dreamer")(_crafter_run_cfg(480), tmp_path)  # resumes from step 240
    with open(tmp_path / "metrics.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get(metrics.TRAIN_SCORE)]
    keys = [metrics.train_achievement_key(a) for a in ACHIEVEMENTS]
    unlocked = np.array([[float(r[k]) for k in keys] for r in rows])  # [episodes, 22]
    assert set(np.unique(unlocked)) <= {0.0, 1.0} and unlocked.any()
    # both envs' episodes (length <= 60, 240 steps per env): at least 4 per env
    assert len(rows) >= 8 and sum(float(r[metrics.TRAIN_LENGTH]) for r in rows) <= 480
    steps = np.array([int(r["step"]) for r in rows])
    assert (steps <= 240).any() and (steps > 240).any()
    # each episode row carries its x-axis, env frames (Crafter: action repeat 1)
    assert [float(r[metrics.ENV_STEPS]) for r in rows] == steps.astype(float).tolist()
    for i, r in enumerate(rows):
        percent = 100.0 * unlocked[: i + 1].mean(axis=0)
        assert float(r[metrics.TRAIN_SCORE]) == pytest.approx(np.exp(np.mean(np.log(1 + percent))) - 1, abs=1e-5)
    # a score restarted at the resume would count only the later episodes, and differ
    later = steps > 240
    restarted = np.exp(np.mean(np.log(1 + 100.0 * unlocked[later].mean(axis=0)))) - 1
    assert float(rows[-1][metrics.TRAIN_SCORE]) != pytest.approx(restarted, abs=1e-5)


# ------------------------------------------------------------------ return families, errors

@pytest.mark.parametrize("name", ["dmc-cartpole-swingup", "atari-pong", "spike"])
def test_return_families_score_is_the_raw_return(name):
    m = task_metrics(name)
    assert m.keys == () and m.subtasks == ()
    out = m.summarise([_ep(reward=[1.0, 2.5, 0.0]), _ep(reward=[-1.0])])
    assert out == {"score": pytest.approx((3.5 - 1.0) / 2)}


def test_metaworld_success_rate():
    m = task_metrics("metaworld-pick-place")
    out = m.summarise([_ep(reward=[1.0, 2.0], success=[[False], [True]]), _ep(reward=[0.5], success=[False])])
    assert out == {"score": pytest.approx(1.75), "success": 50.0}


def test_errors_name_what_is_missing():
    with pytest.raises(KeyError, match="goals_reached"):
        task_metrics("hand").summarise([_ep(reward=[0.0], reward_source=[0])])
    with pytest.raises(ValueError, match="at least one episode"):
        task_metrics("robodesk").summarise([])


def test_subtask_names_do_not_clash_with_other_eval_metrics():
    taken = {k.split("/", 1)[1] for k in vars(metrics).values() if isinstance(k, str) and k.startswith("eval/")}
    assert taken <= RESERVED | {"rate/", "events/", "rate/all"}
    for name in ("hand", "robodesk", "crafter", "metaworld-pick-place", "dmc-walker-walk"):
        assert not set(task_metrics(name).subtasks) & RESERVED


# ------------------------------------------------------------------ through evaluate()

class _RandomAgent:
    """act: uniformly random one-hot actions; predict_rewards: zeros."""

    device = torch.device("cpu")

    def __init__(self, n_actions: int, seed: int = 0):
        self.n, self.gen = n_actions, torch.Generator().manual_seed(seed)

    def initial_state(self, batch):
        return None

    def act(self, obs, state, explore):
        idx = torch.randint(self.n, (1,), generator=self.gen)
        return torch.nn.functional.one_hot(idx, self.n).to(torch.int64), state

    def predict_rewards(self, episode):
        return torch.zeros(episode.batch_size[0])


def test_evaluate_logs_the_env_task_metrics(tmp_path):
    pytest.importorskip("crafter")
    from dreamsmooth.envs import make

    env = make("crafter", length=25, seed=0)
    env.set_seed(0)
    out = evaluate(env, _RandomAgent(17), RewardSmoother("none"), episodes=2, obs_keys=["pixels"],
                   run_dir=tmp_path, step=0)
    env.close()
    for a in ACHIEVEMENTS:
        assert metrics.subtask_key(a) in out and out[metrics.subtask_key(a)] in (0.0, 50.0, 100.0)
    rates = np.array([out[metrics.subtask_key(a)] for a in ACHIEVEMENTS]) / 100
    assert out[metrics.EVAL_SCORE] == pytest.approx(crafter_score(rates))
    # without the env's metrics the score is the return
    env = make("crafter", length=25, seed=0)
    env.set_seed(0)
    plain = evaluate(env, _RandomAgent(17), RewardSmoother("none"), episodes=1, obs_keys=["pixels"],
                     run_dir=tmp_path, step=1, task_metrics=None)
    env.close()
    assert plain[metrics.EVAL_SCORE] == plain[metrics.EVAL_RETURN]
    assert metrics.subtask_key("collect_wood") not in plain


class _RandomContinuousAgent(_RandomAgent):
    """act: uniform actions in [-1, 1]^n."""

    def act(self, obs, state, explore):
        return torch.rand((1, self.n), generator=self.gen) * 2 - 1, state


@pytest.mark.parametrize("name, n_actions, subtasks", [
    ("hand", 20, ["goal_0", "goal_1", "goal_2", "goal_3"]),
    ("robodesk", 5, list(TASKS)),
])
def test_evaluate_on_goal_sequence_envs_keeps_their_entries(tmp_path, name, n_actions, subtasks):
    from dreamsmooth.envs import MissingDependencyError, make

    try:
        env = make(name, seed=0)
    except MissingDependencyError as e:
        pytest.skip(str(e))
    env.set_seed(0)
    out = evaluate(env, _RandomContinuousAgent(n_actions), RewardSmoother("none"), episodes=1,
                   obs_keys=["observation"], run_dir=tmp_path, step=0, max_steps=4)
    env.close()
    assert out[metrics.EVAL_LENGTH] == 4
    # no goal in 4 random steps: score 0, while the return is the (non-zero) dense reward
    assert out[metrics.EVAL_SCORE] == 0.0 and out[metrics.EVAL_RETURN] != 0.0
    assert [k for k in out if k in {metrics.subtask_key(s) for s in subtasks}] == [metrics.subtask_key(s) for s in subtasks]
