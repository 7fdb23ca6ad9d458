"""Settings of the TD-MPC (2022) backend and their resolution from ``cfg.algo``.

Sources, per key: [T2] DreamSmooth (Lee et al., ICLR 2024) Table 2; [D] nicklashansen/tdmpc
``cfgs/default.yaml``; [P] its ``cfgs/pixels.yaml``; [C] its code (``src/algorithm/tdmpc.py``,
``helper.py``, ``train.py``); [ours] neither says (the reason is given). ``{state: x, pixels: y}``
values are chosen by the observation kind. Any key can be overridden from the Hydra group
(``algo.latent_dim=256``); ``null`` there means the preset's value.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from dreamsmooth.backends.common.config import Settings, preset_with_overrides

PAPER: dict[str, Any] = dict(
    # architecture
    latent_dim=128,          # [T2] (tdmpc default 50)
    enc_dim=256,             # [D] state encoder width
    mlp_dim=512,             # [D]
    num_channels=64,         # [T2] (tdmpc pixels.yaml 32)
    frame_stack={"state": 1, "pixels": 3},  # [P] frame_stack 3
    shift_pad=3,             # [C] RandomShiftsAug pad int(img_size / 21): 3 at the project's 64x64 (4 at 84)
    # planning
    horizon=5,               # [D]
    horizon_schedule=[1, 5, 25_000],   # [D] linear(1, horizon, 25000), agent steps
    std_schedule=[0.5, 0.05, 25_000],  # [D] linear(0.5, min_std, 25000): the planner's lower std bound
    min_std=0.05,            # [D] policy noise in the planner, TD targets and the policy loss
    max_std=2.0,             # [C] initial and largest planner std
    iterations={"state": 12, "pixels": 6},  # [T2] (tdmpc default 6)
    num_samples=512,         # [D] Gaussian samples
    num_elites=64,           # [D]
    num_pi_trajs=25,         # [D] int(mixture_coef 0.05 * num_samples 512)
    temperature=0.5,         # [D]
    momentum=0.1,            # [D]
    # learning
    batch_size={"state": 512, "pixels": 256},  # [D] / [P]
    lr={"state": 1e-3, "pixels": 3e-4},        # [D] / [P]
    reward_coef=0.5, value_coef=0.1, consistency_coef=2.0, rho=0.5,  # [D]
    grad_clip_norm=10.0,     # [D]
    tau=0.01, update_freq=2,  # [D] target network EMA every 2nd update
    discount=0.99,           # [D]
    per=True, per_alpha=0.6, per_beta=0.4,  # [D] prioritised replay
    per_eps=1e-6,            # [C] ReplayBuffer._eps
    buffer_size=1_000_000,   # [D] max_buffer_size
    seed_steps=5000,         # [D] random actions before learning
    pretrain_updates=None,   # [C] seed_steps updates at the end of the seed steps (null: = seed_steps)
    update_ratio=1.0,        # [C] episode_length updates per episode
    collect_steps=None,      # [C] updates after each whole episode (null: the episode length) [ours: any]
    num_envs=1,              # [C] one env
)

PRESETS: dict[str, dict[str, Any]] = {
    "paper": PAPER,
    # [ours] for a 2-core CPU: smaller networks and plans, shorter schedules, fewer seed steps and
    # updates; the algorithm (losses, coefficients, PER, momentum, target updates) is unchanged.
    "tiny": {
        **PAPER,
        "latent_dim": 64, "enc_dim": 128, "mlp_dim": 128, "num_channels": 16,
        "horizon_schedule": [1, 5, 5000], "std_schedule": [0.5, 0.05, 5000],
        "iterations": {"state": 3, "pixels": 2}, "num_samples": 64, "num_elites": 8, "num_pi_trajs": 3,
        "batch_size": {"state": 64, "pixels": 32}, "lr": {"state": 1e-3, "pixels": 3e-4},
        "seed_steps": 1000, "pretrain_updates": 500, "update_ratio": 0.5, "collect_steps": 10,
        "buffer_size": 100_000,
    },
}

#: keys whose value may be ``{state: x, pixels: y}``
BY_KIND = ("frame_stack", "iterations", "batch_size", "lr")




@dataclass(frozen=True)
class TdMpcConfig(Settings):
    """The resolved TD-MPC settings (:func:`resolve`): every key of a preset, the ``{state, pixels}``
    values (:data:`BY_KIND`) picked for the observation kind, ``pretrain_updates`` and
    ``collect_steps`` filled in, the schedules as ``[init, final, duration]`` floats; ``preset`` is
    the preset's name. The values and their sources live in :data:`PAPER` / :data:`PRESETS` only."""

    # architecture
    latent_dim: int
    enc_dim: int
    mlp_dim: int
    num_channels: int
    frame_stack: int
    shift_pad: int
    # planning
    horizon: int
    horizon_schedule: list
    std_schedule: list
    min_std: float
    max_std: float
    iterations: int
    num_samples: int
    num_elites: int
    num_pi_trajs: int
    temperature: float
    momentum: float
    # learning
    batch_size: int
    lr: float
    reward_coef: float
    value_coef: float
    consistency_coef: float
    rho: float
    grad_clip_norm: float
    tau: float
    update_freq: int
    discount: float
    per: bool
    per_alpha: float
    per_beta: float
    per_eps: float
    buffer_size: int
    seed_steps: int
    pretrain_updates: int
    update_ratio: float
    collect_steps: int
    num_envs: int
    preset: str


def resolve(algo_cfg: Any, pixels: bool, episode_length: int | None) -> TdMpcConfig:
    """The preset ``algo_cfg.preset`` with ``algo_cfg``'s non-null keys; per-kind values picked,
    derived values filled in, every value checked."""
    preset, p = preset_with_overrides(PRESETS, algo_cfg, "tdmpc")
    kind = "pixels" if pixels else "state"
    for k in BY_KIND:
        v = p[k]
        if not isinstance(v, (int, float)):
            v = dict(v)
            if kind not in v:
                raise ValueError(f"algo.{k} must be a number or {{state: ..., pixels: ...}}, got {v}")
            v = v[kind]
        p[k] = v
    for k in ("frame_stack", "iterations", "batch_size", "horizon", "num_samples", "num_elites", "num_pi_trajs",
              "seed_steps", "update_freq", "num_envs", "buffer_size", "shift_pad"):
        p[k] = int(p[k])
    if p["pretrain_updates"] is None:
        p["pretrain_updates"] = p["seed_steps"]
    if p["collect_steps"] is None:
        p["collect_steps"] = int(episode_length or 1000)
    for k in ("horizon_schedule", "std_schedule"):
        p[k] = [float(x) for x in p[k]]
        if len(p[k]) != 3:
            raise ValueError(f"algo.{k} must be [init, final, duration], got {p[k]}")
    if not pixels:
        p["frame_stack"] = 1
    if p["frame_stack"] < 1:
        raise ValueError(f"algo.frame_stack must be >= 1, got {p['frame_stack']}")
    if p["num_elites"] > p["num_samples"] + p["num_pi_trajs"]:
        raise ValueError(f"algo.num_elites ({p['num_elites']}) exceeds the candidates "
                         f"(num_samples + num_pi_trajs = {p['num_samples'] + p['num_pi_trajs']})")
    if p["per"] and p["num_envs"] != 1:
        raise ValueError(f"prioritized replay (algo.per=true) needs algo.num_envs=1, got {p['num_envs']}")
    p["preset"] = preset
    return TdMpcConfig(**p)
