"""Task metrics: what each environment family reports as ``eval/score`` and ``eval/<subtask>``.

The paper's y-axes are not all returns: Hand and RoboDesk plot "tasks completed", Crafter its
score. A :class:`TaskMetrics` turns a set of evaluation episodes into those numbers; each family
module of :mod:`dreamsmooth.envs` says which one it uses (its ``task_metrics(name)``), and
:func:`dreamsmooth.envs.task_metrics` is the one entry point.

An *episode* here is a mapping from a per-step entry name to a numpy array whose first axis is
time ``[T, ...]``: ``"reward"`` ``[T]`` (raw reward per agent step) and every name of the
metric's :attr:`TaskMetrics.keys` (the ``("next", key)`` entries the env writes, e.g.
``"reward_source"`` ``[T]`` int, ``"achievements"`` ``[T, 22]`` bool). Trailing singleton axes
(torchrl's ``[T, 1]``) are accepted.

Units: ``score`` is in the family's own unit (see each class); every subtask value is a success
rate in percent: the share of the episodes in which that subtask happened at least once.

Training episodes: a family whose benchmark scores the agent's *training* episodes (Crafter:
:class:`CrafterScore`) also gives an accumulator, :meth:`TaskMetrics.running`, that the training
loop updates with each finished episode's last step and logs as ``train/score``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

Episode = Mapping[str, np.ndarray]

#: Names a subtask may not take: they are other ``eval/<name>`` metrics
#: (:mod:`dreamsmooth.backends.common.metrics`).
RESERVED = frozenset({"score", "return", "return_smoothed", "return_predicted", "length",
                      "reward_pred_mae", "false_positive_rate", "rate", "events"})


def _steps(episode: Episode, key: str, *, trailing: int = 0) -> np.ndarray:
    """``episode[key]`` as an array ``[T, *rest]`` with ``trailing`` axes after time kept and
    singleton axes beyond them dropped; a ``KeyError`` naming the missing key."""
    if key not in episode:
        raise KeyError(f"episode has no {key!r} entry (it has {sorted(episode)}); "
                       f"evaluation must keep the env's ('next', {key!r}) entries")
    arr = np.asarray(episode[key])
    while arr.ndim > 1 + trailing and arr.shape[-1] == 1:
        arr = arr[..., 0]
    if arr.ndim != 1 + trailing:
        raise ValueError(f"episode[{key!r}] must have shape [T{', n' * trailing}], got {arr.shape}")
    return arr


def _need_episodes(episodes: Sequence[Episode]) -> None:
    if len(episodes) == 0:
        raise ValueError("task metrics need at least one episode, got none")


def success_percent(hit: np.ndarray) -> float:
    """Share in percent of the episodes whose flag in ``hit`` (bool ``[E]``) is set."""
    return 100.0 * float(np.mean(np.asarray(hit, dtype=bool)))


def crafter_score(success_rates: np.ndarray) -> float:
    """Crafter's score (Hafner 2021) in percent: ``exp(mean_i log(1 + 100 s_i)) - 1``, a geometric
    mean over achievements of the success rates ``s_i`` (fractions in [0, 1], ``[N]``)."""
    s = np.asarray(success_rates, dtype=np.float64)
    if s.ndim != 1 or s.size == 0 or np.any((s < 0) | (s > 1)) or not np.all(np.isfinite(s)):
        raise ValueError(f"success_rates must be a non-empty [N] array of fractions in [0, 1], got {s}")
    return float(np.exp(np.mean(np.log1p(100.0 * s))) - 1.0)


class TaskMetrics:
    """Summarises evaluation episodes into ``{"score": ..., <subtask>: ...}``.

    Attributes:
        keys: the per-step entries (besides ``"reward"``) :meth:`summarise` reads.
        score_label: what ``score`` counts, for plots (e.g. ``"tasks completed"``).
        subtasks: the subtask names :meth:`summarise` returns besides ``score``.
    """

    keys: tuple[str, ...] = ()
    score_label = "return"
    subtasks: tuple[str, ...] = ()

    def summarise(self, episodes: Sequence[Episode]) -> dict[str, float]:
        """The default: ``score`` = mean raw return over ``episodes``, no subtasks."""
        _need_episodes(episodes)
        return {"score": float(np.mean([_steps(ep, "reward").astype(np.float64).sum() for ep in episodes]))}

    def running(self):
        """A new accumulator of this metric over training episodes (see :class:`CrafterScore` for
        its protocol), or ``None`` where the family logs none (the default)."""
        return None


class ReturnMetrics(TaskMetrics):
    """DMC, Atari, the spike env: the task metric is the raw return (sum of rewards per episode)."""


class GoalSequenceMetrics(TaskMetrics):
    """Goals (or tasks) reached in a fixed order, one sparse bonus each: Hand and RoboDesk.

    ``score``: mean over episodes of the goals completed in the episode (a count). Per goal
    ``names[i]``: percent of episodes in which it was completed at least once, read from
    ``reward_source`` (``1 + i`` on the completing step, the convention of :mod:`dreamsmooth.envs`).

    Args:
        names: the goal names, in reward-source order (source ``1 + i`` is ``names[i]``).
        count_key: per-step running count of completions (``"goals_reached"``,
            ``"tasks_completed"``); ``score`` is its maximum over the episode, as the paper's code
            logs ``max_i_tasks_completed``.
        label: :attr:`score_label`.
    """

    def __init__(self, names: Sequence[str], count_key: str, label: str):
        self.subtasks = tuple(names)
        bad = [n for n in self.subtasks if n in RESERVED]
        if bad:
            raise ValueError(f"names: {bad} clash with other eval metrics ({sorted(RESERVED)})")
        self.count_key = count_key
        self.keys = (count_key, "reward_source")
        self.score_label = label

    def summarise(self, episodes: Sequence[Episode]) -> dict[str, float]:
        _need_episodes(episodes)
        counts = [float(_steps(ep, self.count_key).max()) if len(_steps(ep, self.count_key)) else 0.0
                  for ep in episodes]
        sources = [_steps(ep, "reward_source") for ep in episodes]
        out = {"score": float(np.mean(counts))}
        for i, name in enumerate(self.subtasks):
            out[name] = success_percent([np.any(src == i + 1) for src in sources])
        return out


class CrafterMetrics(TaskMetrics):
    """Crafter: ``score`` = :func:`crafter_score` (percent) of the achievements' success rates over
    the episodes; per achievement: its success rate in percent (episodes in which it was unlocked).

    Reads ``achievements`` bool ``[T, N]`` (unlocked so far in the episode); an achievement counts
    as unlocked in an episode if it is set at any step.
    """

    keys = ("achievements",)
    score_label = "Crafter score (%)"

    def __init__(self, achievements: Sequence[str]):
        self.subtasks = tuple(achievements)

    def summarise(self, episodes: Sequence[Episode]) -> dict[str, float]:
        _need_episodes(episodes)
        n = len(self.subtasks)
        unlocked = []
        for ep in episodes:
            a = _steps(ep, "achievements", trailing=1).astype(bool)
            if a.shape[1] != n:
                raise ValueError(f"episode['achievements'] has {a.shape[1]} columns, expected {n} "
                                 f"({', '.join(self.subtasks)})")
            unlocked.append(a.any(axis=0))
        rates = np.mean(np.stack(unlocked), axis=0)  # [N] fractions
        out = {"score": crafter_score(rates)}
        out.update({name: 100.0 * float(r) for name, r in zip(self.subtasks, rates)})
        return out

    def running(self) -> CrafterScore:
        return CrafterScore(self.subtasks)


class CrafterScore:
    """The Crafter score over every training episode so far, one finished episode at a time.

    The benchmark's score (Hafner 2021; crafter's ``analysis/common.py``): an achievement's success
    rate is the share of the episodes in which it was unlocked at least once, and the score is
    :func:`crafter_score` of those rates, over all the agent's training episodes.

    The accumulator protocol the training loop uses (:meth:`TaskMetrics.running`):

    - :attr:`keys`: the per-step entries it reads at an episode's *last* step (``("next", key)``).
    - :meth:`update`: adds one finished episode and returns that episode's log row, bare names
      (the loop prefixes ``train/``): ``"score"`` the score in percent over all episodes so far,
      ``"achievement/<name>"`` 1.0 if ``name`` was unlocked in this episode, else 0.0.
    - :meth:`state_dict` / :meth:`load_state_dict`: plain ints and strings, checkpointed so that
      a resumed run's score still covers every episode before the interruption.
    """

    keys = ("achievements",)

    def __init__(self, achievements: Sequence[str]):
        self.achievements = tuple(achievements)
        if not self.achievements:
            raise ValueError("achievements: need at least one achievement name, got none")
        self.episodes = 0
        self.unlocked_in = np.zeros(len(self.achievements), dtype=np.int64)  # [N] episodes with each

    def update(self, last_step: Mapping[str, np.ndarray]) -> dict[str, float]:
        """Adds one episode from its last step's ``"achievements"`` (bool ``[N]``, unlocked so far
        in the episode; a leading singleton axis is accepted)."""
        if "achievements" not in last_step:
            raise KeyError(f"the episode's last step has no 'achievements' entry (it has {sorted(last_step)})")
        a = np.asarray(last_step["achievements"])
        if a.size != len(self.achievements) or a.shape[-1] != len(self.achievements):
            raise ValueError(f"achievements must have shape [{len(self.achievements)}] (one flag per "
                             f"achievement), got {a.shape}")
        unlocked = a.reshape(-1).astype(bool)
        self.episodes += 1
        self.unlocked_in += unlocked
        out = {f"achievement/{name}": float(u) for name, u in zip(self.achievements, unlocked)}
        out["score"] = self.score()
        return out

    def success_rates(self) -> np.ndarray:
        """``[N]`` fractions: per achievement, the share of the episodes so far that unlocked it."""
        if self.episodes == 0:
            raise ValueError("the Crafter score needs at least one finished episode, got none")
        return self.unlocked_in / self.episodes

    def score(self) -> float:
        """:func:`crafter_score` (percent) of :meth:`success_rates`."""
        return crafter_score(self.success_rates())

    def state_dict(self) -> dict:
        return {"achievements": list(self.achievements), "episodes": int(self.episodes),
                "unlocked_in": [int(x) for x in self.unlocked_in]}

    def load_state_dict(self, state: Mapping) -> None:
        names = tuple(state.get("achievements", ()))
        if names != self.achievements:
            raise ValueError(f"the saved Crafter score counts the achievements {list(names)}, "
                             f"not {list(self.achievements)}")
        episodes, unlocked_in = int(state["episodes"]), np.asarray(state["unlocked_in"], dtype=np.int64)
        if episodes < 0 or unlocked_in.shape != self.unlocked_in.shape or np.any(unlocked_in < 0) \
                or np.any(unlocked_in > episodes):
            raise ValueError(f"the saved Crafter score is inconsistent: {episodes} episodes, "
                             f"unlocked_in {unlocked_in.tolist()}")
        self.episodes, self.unlocked_in = episodes, unlocked_in


class SuccessMetrics(TaskMetrics):
    """Meta-World: ``score`` = the raw return (as before); ``success`` = percent of episodes in
    which the task's success test held at some step (``success`` bool ``[T]``)."""

    keys = ("success",)
    subtasks = ("success",)

    def summarise(self, episodes: Sequence[Episode]) -> dict[str, float]:
        out = super().summarise(episodes)
        out["success"] = success_percent([np.any(_steps(ep, "success").astype(bool)) for ep in episodes])
        return out
