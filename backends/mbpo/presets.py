"""Hyper-parameter presets of the MBPO backend and their resolution from ``cfg.algo``.

``paper``: DreamSmooth (Lee et al., ICLR 2024) Table 3 for MBPO, everything else jannerm/mbpo's
defaults (``examples/config/*``, ``mbpo/static``, ``softlearning`` SAC):

* Table 3 "Layer Size" 512 (Hand, RoboDesk) / 256 (DMC) and "Prediction Head Size" 400 / 200.
  The paper does not say which network each names. Read here as:
  **layer size = SAC actor and critic hidden width** (``sac_hidden``; jannerm's SAC uses M=256,
  the DMC value) and **prediction head size = dynamics-model hidden width** (``model_hidden``;
  jannerm's model default 200, 400 for Humanoid). Both are ``null`` in the preset and resolved from
  the env name's family (``hand*``, ``robodesk*``, ``dmc*``); other envs get the DMC values.
* Demonstrations (``demos``: a run dir of this project or a ``.pt`` file of episodes, see
  :mod:`dreamsmooth.backends.common.demos`): ``num_demos`` episodes with the highest raw return
  (100 Hand, 68 RoboDesk: paper Sec. 5) replace the random steps (``learning_starts`` becomes 0),
  then ``pretrain_steps`` SAC updates (Table 3: 30000 Hand/RoboDesk, 0 DMC), with the model refitted
  every ``model_train_every * update_ratio`` of them, before the updates per agent step. ``null``:
  no demonstrations.
* Model: 7 members, 5 elites, 4 hidden swish layers, Adam 1e-3, per-layer weight decay
  2.5e-5/5e-5/7.5e-5/7.5e-5/1e-4, held-out ratio 0.2 (at most 5000), batch 256, stop after 5
  epochs without a 1% held-out improvement; retrained every 250 agent steps. Gaussian NLL loss
  (``model_nll_beta`` 0; > 0 is beta-NLL, an option outside the paper: see ensemble.py).
* Rollouts: 100000 start states every 250 steps, length schedule [20, 150, 1, 1] over epochs of
  1000 steps, model buffer keeping ``model_retain_epochs`` = 1 epoch, real ratio 0.05.
* SAC: 2 hidden layers, lr 3e-4, batch 256, gamma 0.99, tau 5e-3, automatic entropy (target
  -dim(A)), 2 Qs with target networks, 20 updates per agent step, 5000 random steps (the paper
  replaces them by demonstrations on Hand/RoboDesk), replay 1e6.

``tiny``: a CPU run in minutes. Changes from ``paper``: model width 64 and at most 20 epochs per
retraining (held-out at most 1000, batch 128), 400 rollout start states, SAC width 64 and batch
128, 1 update per agent step after 1000 random steps, replay 100k, updates after every 10 agent
steps (``collect_steps``), 3000 demo pre-training steps (where ``demos`` is set). Ensemble size, elites, schedules, ratios and SAC constants unchanged.

Any key can be overridden from the Hydra group (``algo.model_hidden=128``); ``null`` means "the
preset's value".
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from dreamsmooth.backends.common.config import Settings, preset_with_overrides

#: DreamSmooth Table 3: env family -> (layer size = SAC width, prediction head size = model width)
TABLE3 = {"hand": (512, 400), "robodesk": (512, 400), "dmc": (256, 200)}
#: env family -> (demonstration episodes, demo pre-training steps): Table 3 and Sec. 5 / App. E (100
#: Hand, 68 RoboDesk episodes of trained DreamerV3 policies; 30000 steps); DMC runs use none (0 steps)
DEMOS = {"hand": (100, 30_000), "robodesk": (68, 30_000), "dmc": (None, 0)}
DEFAULT_FAMILY = "dmc"

_COMMON: dict[str, Any] = dict(
    # dynamics model
    ensemble_size=7, num_elites=5, model_hidden=None, model_layers=4, model_lr=1e-3,
    model_weight_decay=[2.5e-5, 5e-5, 7.5e-5, 7.5e-5, 1e-4], model_batch_size=256,
    holdout_ratio=0.2, max_holdout=5000, model_patience=5, max_model_epochs=None, model_nll_beta=0.0,
    model_train_every=250,
    # model rollouts
    rollout_batch_size=100_000, rollout_schedule=[20, 150, 1, 1], epoch_length=1000,
    model_retain_epochs=1, real_ratio=0.05, deterministic_rollouts=False,
    # SAC
    sac_hidden=None, sac_layers=2, lr=3e-4, batch_size=256, gamma=0.99, tau=5e-3,
    target_entropy="auto", alpha_init=1.0, update_ratio=20.0,
    # data and loop
    learning_starts=5000, buffer_size=1_000_000, collect_steps=1, num_envs=1,
    # demonstrations (Table 3; backends/common/demos.py): a run dir or .pt file; null = none
    demos=None, num_demos=None, pretrain_steps=None,
)

PRESETS: dict[str, dict[str, Any]] = {
    "paper": dict(_COMMON),
    "tiny": {
        **_COMMON,
        "model_hidden": 64, "max_model_epochs": 20, "max_holdout": 1000, "model_batch_size": 128,
        "rollout_batch_size": 400, "sac_hidden": 64, "batch_size": 128, "update_ratio": 1.0,
        "learning_starts": 1000, "buffer_size": 100_000, "collect_steps": 10, "pretrain_steps": 3000,
    },
}

def family(env_name: str) -> str:
    name = str(env_name or "").lower()
    for fam in TABLE3:
        if name.startswith(fam):
            return fam
    return DEFAULT_FAMILY


@dataclass(frozen=True)
class MbpoConfig(Settings):
    """The resolved MBPO settings (:func:`resolve`): every key of a preset, the Table 3 widths and
    the demonstration counts filled in for the env's family; ``preset`` is the preset's name. The
    values live in :data:`PRESETS` only."""

    # dynamics model
    ensemble_size: int
    num_elites: int
    model_hidden: int
    model_layers: int
    model_lr: float
    model_weight_decay: list | float  # one value, or one per layer (model_layers + 1)
    model_batch_size: int
    holdout_ratio: float
    max_holdout: int
    model_patience: int
    max_model_epochs: int | None  # None: until model_patience epochs without improvement
    model_nll_beta: float
    model_train_every: int
    # model rollouts
    rollout_batch_size: int
    rollout_schedule: list  # [min_epoch, max_epoch, min_length, max_length]
    epoch_length: int
    model_retain_epochs: int
    real_ratio: float
    deterministic_rollouts: bool
    # SAC
    sac_hidden: int
    sac_layers: int
    lr: float
    batch_size: int
    gamma: float
    tau: float
    target_entropy: float | str  # "auto": -dim(A)
    alpha_init: float
    update_ratio: float
    # data and loop
    learning_starts: int
    buffer_size: int
    collect_steps: int
    num_envs: int
    # demonstrations
    demos: str | None
    num_demos: int | None
    pretrain_steps: int
    preset: str


def resolve(algo_cfg: Any, env_name: str = "") -> MbpoConfig:
    """Preset values overridden by non-null keys of ``algo_cfg``; Table 3 widths filled in."""
    preset, p = preset_with_overrides(PRESETS, algo_cfg, "mbpo")
    sac_width, model_width = TABLE3[family(env_name)]
    if p["sac_hidden"] is None:
        p["sac_hidden"] = sac_width
    if p["model_hidden"] is None:
        p["model_hidden"] = model_width
    demo_count, demo_steps = DEMOS[family(env_name)]
    if p["num_demos"] is None:
        p["num_demos"] = demo_count
    if p["pretrain_steps"] is None:
        p["pretrain_steps"] = demo_steps
    if p["demos"]:
        if p["num_demos"] is None or int(p["num_demos"]) < 1:
            raise ValueError(f"algo.num_demos must be an int >= 1 with algo.demos (Table 3 gives it only for hand "
                             f"and robodesk), got {p['num_demos']}")
        if int(p["pretrain_steps"]) < 0:
            raise ValueError(f"algo.pretrain_steps must be >= 0, got {p['pretrain_steps']}")
    p["rollout_schedule"] = [int(v) for v in p["rollout_schedule"]]
    if len(p["rollout_schedule"]) != 4:
        raise ValueError(f"rollout_schedule is [min_epoch, max_epoch, min_length, max_length], got {p['rollout_schedule']}")
    if not 0.0 <= float(p["real_ratio"]) <= 1.0:
        raise ValueError(f"real_ratio must lie in [0, 1], got {p['real_ratio']}")
    wd = p["model_weight_decay"]
    p["model_weight_decay"] = [float(v) for v in wd] if isinstance(wd, (list, tuple)) or hasattr(wd, "__iter__") else float(wd)
    p["preset"] = preset
    return MbpoConfig(**p)
