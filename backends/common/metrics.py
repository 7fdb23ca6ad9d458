"""The names of every metric a run logs: the one list the loop, the harness, plot.py and the tests use.

Units. ``steps=`` and the ``step`` column of ``metrics.csv`` count *agent steps* (policy decisions of
all envs together). ``env_steps`` counts *environment frames*: agent steps x the env's action repeat
(``env.action_repeat``, e.g. 2 for DMC, 8 for RoboDesk), the unit of the paper's x-axes and budgets
(RoboDesk's 24M frames are 3M agent steps).

Evaluation (every ``eval_every`` agent steps, greedy policy, ``eval_episodes`` episodes, means):

- :data:`EVAL_RETURN` the raw return; :data:`EVAL_RETURN_SMOOTHED` the return of the smoothed reward
  (what the agent was trained on); :data:`EVAL_RETURN_PREDICTED` the sum of the reward model's
  predictions along the episode; :data:`EVAL_SCORE` the env's task metric (the return where the env
  has none); :data:`EVAL_LENGTH`; :data:`EVAL_REWARD_MAE` mean |predicted - trained-on reward|.
- task metrics (:func:`dreamsmooth.envs.task_metrics`, over all the evaluation's episodes):
  :data:`EVAL_SCORE` is Hand's goals completed per episode, RoboDesk's tasks completed (0-3), the
  Crafter score (%), the raw return for DMC, Atari and Meta-World; ``eval/<subtask>``
  (:func:`subtask_key`) the percent of episodes in which a subtask happened: ``eval/goal_<i>``
  (Hand), ``eval/flat_block_in_bin`` ... (RoboDesk), ``eval/collect_coal`` ... (Crafter's 22
  achievements), ``eval/success`` (Meta-World).
- reward-prediction rates (the paper's Fig. 6, :func:`~.diagnostics.reward_prediction_rates`):
  ``eval/rate/<source id>``, ``eval/rate/all``, ``eval/events/<id>``, ``eval/events/all``,
  :data:`EVAL_FALSE_POSITIVE_RATE`.

Training: :data:`TRAIN_RETURN`, :data:`TRAIN_RETURN_SMOOTHED`, :data:`TRAIN_LENGTH` per finished
episode; where the env's task metric has a running form (:meth:`dreamsmooth.envs.scoring.TaskMetrics.running`:
Crafter), also per finished episode :data:`TRAIN_SCORE`, the benchmark's score over *all* training
episodes so far (Crafter's score in %, as crafter's own analysis computes it; checkpointed, so it
spans resumes), and ``train/achievement/<name>`` (:func:`train_achievement_key`): 1 if the episode
unlocked the achievement, else 0 (the mean of a column over episodes is its success rate); the counters :data:`AGENT_STEPS`, :data:`ENV_STEPS`, :data:`UPDATES`, :data:`EPISODES`,
:data:`FPS` (agent steps per second), :data:`WALL_TIME` (seconds, summed over resumes); each agent's
own update metrics under ``train/<name>`` (its ``update`` returns ``{name: value}``; the log row
holds their mean over the updates since the previous row).

Update metrics every backend names alike (:data:`SHARED_UPDATE_METRICS`; an agent returns the bare
name, the logs hold ``train/<name>``); the other names are each backend's own:

- :data:`REWARD_LOSS` (``train/reward_loss``, every backend): the reward model's training loss on
  the reward it is trained on (the smoothed one), without the backend's loss coefficient.
  DreamerV3: the reward head's loss (two-hot NLL, or symlog L1/L2, ``algo.reward_loss``), mean over
  the batch; TD-MPC: the reward MSE summed over the horizon with weights ``rho**t``, batch mean;
  TD-MPC2: torchrl's reward cross-entropy (``rho**t``-weighted, divided by the horizon); MBPO: the
  reward output's term of the ensemble's Gaussian NLL (standardised units, mean over members and
  samples of the last training epoch; logged at each model fit).
- :data:`MODEL_LOSS` (``train/model_loss``): the world model's total loss (DreamerV3, TD-MPC,
  TD-MPC2: with their coefficients) or MBPO's ensemble loss per member (NLL + weight decay + bounds).
- :data:`ACTOR_LOSS` (``train/actor_loss``): the policy's loss (DreamerV3's actor, the TD-MPC
  policies, MBPO's SAC actor).
- :data:`CRITIC_LOSS` (``train/critic_loss``): the value loss (DreamerV3's critic, the TD-MPC
  Q-ensembles' TD loss without coefficient, MBPO's SAC Q-functions).
"""

from __future__ import annotations

EVAL_RETURN = "eval/return"
EVAL_RETURN_SMOOTHED = "eval/return_smoothed"
EVAL_RETURN_PREDICTED = "eval/return_predicted"
EVAL_SCORE = "eval/score"
EVAL_LENGTH = "eval/length"
EVAL_REWARD_MAE = "eval/reward_pred_mae"
EVAL_RATE_PREFIX = "eval/rate/"
EVAL_EVENTS_PREFIX = "eval/events/"
EVAL_RATE_ALL = EVAL_RATE_PREFIX + "all"
EVAL_FALSE_POSITIVE_RATE = "eval/false_positive_rate"

TRAIN_PREFIX = "train/"
TRAIN_RETURN = "train/return"
TRAIN_RETURN_SMOOTHED = "train/return_smoothed"
TRAIN_LENGTH = "train/length"
TRAIN_SCORE = "train/score"
TRAIN_ACHIEVEMENT_PREFIX = "train/achievement/"

#: update metrics every backend names alike (an agent's ``update`` returns these bare names)
REWARD_LOSS = "reward_loss"
MODEL_LOSS = "model_loss"
ACTOR_LOSS = "actor_loss"
CRITIC_LOSS = "critic_loss"
SHARED_UPDATE_METRICS = (REWARD_LOSS, MODEL_LOSS, ACTOR_LOSS, CRITIC_LOSS)
#: their logged names
TRAIN_REWARD_LOSS = TRAIN_PREFIX + REWARD_LOSS
TRAIN_MODEL_LOSS = TRAIN_PREFIX + MODEL_LOSS
TRAIN_ACTOR_LOSS = TRAIN_PREFIX + ACTOR_LOSS
TRAIN_CRITIC_LOSS = TRAIN_PREFIX + CRITIC_LOSS

AGENT_STEPS = "agent_steps"
ENV_STEPS = "env_steps"
UPDATES = "updates"
EPISODES = "episodes"
FPS = "fps"
WALL_TIME = "wall_time_s"
REPLAY_SIZE = "replay_size"

#: Keys every run's metrics.csv has (besides ``step``) once it has evaluated and logged.
REQUIRED = (EVAL_RETURN, EVAL_RETURN_SMOOTHED, EVAL_SCORE, EVAL_LENGTH, AGENT_STEPS, ENV_STEPS,
            UPDATES, FPS, WALL_TIME)


def rate_key(source: int | str) -> str:
    """``eval/rate/<source>`` for a reward-source id (or ``"all"``)."""
    return f"{EVAL_RATE_PREFIX}{source}"


def subtask_key(name: str) -> str:
    """``eval/<name>`` for a task metric's subtask (a goal, task or achievement)."""
    return f"eval/{name}"


def train_achievement_key(name: str) -> str:
    """``train/achievement/<name>``: whether a training episode unlocked achievement ``name`` (0/1)."""
    return f"{TRAIN_ACHIEVEMENT_PREFIX}{name}"


def eval_metrics_from_rates(rates: dict[str, float]) -> dict[str, float]:
    """:func:`~.diagnostics.reward_prediction_rates` output -> logged names (``rate/1`` ->
    ``eval/rate/1``, ``false_positive_rate`` -> ``eval/false_positive_rate``, ...)."""
    return {f"eval/{k}": float(v) for k, v in rates.items()}
