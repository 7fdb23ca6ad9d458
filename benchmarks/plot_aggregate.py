"""Scores aggregated over the tasks of a benchmark (the paper's Figs. 8e and 8f).

- :func:`normalised_score`: a task's score on the scale the tasks share: DMC return / 1000 (every
  DMC task pays at most 1 per env frame over 1000 frames), Atari human-normalised score
  ``(score - random) / (human - random)`` with the per-game scores of :data:`ATARI_RANDOM_HUMAN`.
- :func:`mean_std_over_tasks`: per task the mean over its runs, then mean and standard deviation
  (``ddof=0``) over tasks.
- :func:`interquartile_mean` and :func:`stratified_bootstrap_ci`: the interquartile mean of all
  runs x tasks scores and its percentile confidence interval from resampling the runs of each task
  (with replacement, the task's run count kept), the definitions of rliable (Agarwal et al., 2021,
  "Deep Reinforcement Learning at the Edge of the Statistical Precipice").
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

#: Atari (random-policy score, human score) per game, undiscounted episode returns: the pair the Atari
#: 100k literature normalises with (e.g. Schwarzer et al. 2021, "Data-Efficient Reinforcement Learning
#: with Self-Predictive Representations", its per-game table), the random scores of Mnih et al. 2015
#: (Nature, Extended Data Table 2) and the human scores of the later DQN evaluations as Badia et al.
#: 2020 (Agent57, appendix) list them (Nature's own human column differs: Pong 9.3, Breakout 31.8).
#: The 26 Atari 100k games, keyed by ALE ROM id as in ``atari-<game>``.
ATARI_RANDOM_HUMAN: dict[str, tuple[float, float]] = {
    "alien": (227.8, 7127.7),
    "amidar": (5.8, 1719.5),
    "assault": (222.4, 742.0),
    "asterix": (210.0, 8503.3),
    "bank_heist": (14.2, 753.1),
    "battle_zone": (2360.0, 37187.5),
    "boxing": (0.1, 12.1),
    "breakout": (1.7, 30.5),
    "chopper_command": (811.0, 7387.8),
    "crazy_climber": (10780.5, 35829.4),
    "demon_attack": (152.1, 1971.0),
    "freeway": (0.0, 29.6),
    "frostbite": (65.2, 4334.7),
    "gopher": (257.6, 2412.5),
    "hero": (1027.0, 30826.4),
    "jamesbond": (29.0, 302.8),
    "kangaroo": (52.0, 3035.0),
    "krull": (1598.0, 2665.5),
    "kung_fu_master": (258.5, 22736.3),
    "ms_pacman": (307.3, 6951.6),
    "pong": (-20.7, 14.6),
    "private_eye": (24.9, 69571.3),
    "qbert": (163.9, 13455.0),
    "road_runner": (11.5, 7845.0),
    "seaquest": (68.4, 42054.7),
    "up_n_down": (533.4, 11693.2),
}

#: DMC tasks pay a reward in [0, 1] per env frame over 1000 frames
DMC_MAX_RETURN = 1000.0

FAMILIES = ("dmc", "atari")
#: the y-axis of each family's aggregate
NORMALISED_LABEL = {"dmc": "normalised return (return / 1000)",
                    "atari": "human-normalised score"}


def family(env: str) -> str | None:
    """``"dmc"`` for ``dmc-<domain>-<task>[-pixel]``, ``"atari"`` for ``atari-<game>``, else None."""
    head = env.split("-", 1)[0]
    return head if head in FAMILIES else None


def atari_game(env: str) -> str:
    """``atari-ms_pacman`` -> ``ms_pacman``."""
    return env.split("-", 1)[1] if env.startswith("atari-") else env


def normalised_score(env: str, score):
    """``score`` (a number or array of episode returns on ``env``) on the family's shared scale.

    Raises ``ValueError`` naming ``env`` for an env outside DMC and Atari, and for an Atari game
    without random and human scores in :data:`ATARI_RANDOM_HUMAN` (listing those it has)."""
    kind = family(env)
    score = np.asarray(score, dtype=np.float64)
    if kind == "dmc":
        return score / DMC_MAX_RETURN
    if kind == "atari":
        game = atari_game(env)
        if game not in ATARI_RANDOM_HUMAN:
            raise ValueError(f"env: no random and human scores for Atari game {game!r}; games with scores: "
                             f"{', '.join(sorted(ATARI_RANDOM_HUMAN))}")
        random, human = ATARI_RANDOM_HUMAN[game]
        return (score - random) / (human - random)
    raise ValueError(f"env: {env!r} has no normalised score; allowed: dmc-<domain>-<task>[-pixel], atari-<game>")


def mean_std_over_tasks(per_task: Sequence[Sequence[float]]) -> tuple[float, float]:
    """``per_task[i]``: the (normalised) scores of task i's runs. Returns the mean over tasks of
    each task's mean over its runs, and the standard deviation (ddof=0) of those task means."""
    means = np.array([np.mean(np.asarray(s, dtype=np.float64)) for s in _nonempty(per_task)])
    return float(means.mean()), float(means.std())


def interquartile_mean(scores) -> float:
    """Mean of the middle 50 % of ``scores`` (all values, any shape): ``floor(n / 4)`` values cut
    from each end of the sorted scores, as ``scipy.stats.trim_mean(scores, 0.25, axis=None)``."""
    x = np.sort(np.asarray(scores, dtype=np.float64).reshape(-1))
    if x.size == 0:
        raise ValueError("scores: empty")
    cut = int(0.25 * x.size)
    return float(x[cut:x.size - cut].mean())


def stratified_bootstrap_ci(per_task: Sequence[Sequence[float]], statistic: Callable = interquartile_mean,
                            reps: int = 2000, confidence: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Percentile confidence interval of ``statistic`` (of all runs x tasks scores together) from
    ``reps`` stratified bootstrap resamples: each resample draws, for every task independently,
    as many of its runs as it has, with replacement (rliable's ``StratifiedBootstrap``).
    ``per_task[i]``: task i's run scores (tasks may differ in run count)."""
    if not 0 < confidence < 1:
        raise ValueError(f"confidence: must be in (0, 1), got {confidence!r}")
    if reps < 1:
        raise ValueError(f"reps: must be >= 1, got {reps!r}")
    tasks = [np.asarray(s, dtype=np.float64).reshape(-1) for s in _nonempty(per_task)]
    rng = np.random.default_rng(seed)
    stats = np.empty(reps)
    for b in range(reps):
        stats[b] = statistic(np.concatenate([t[rng.integers(0, t.size, t.size)] for t in tasks]))
    tail = 100 * (1 - confidence) / 2
    lo, hi = np.percentile(stats, [tail, 100 - tail])
    return float(lo), float(hi)


def _nonempty(per_task: Sequence[Sequence[float]]) -> list:
    tasks = [s for s in per_task if np.asarray(s).size]
    if not tasks:
        raise ValueError("per_task: no task has a score")
    return tasks
