"""DreamerV3 settings: the ``paper`` preset (the 2023 DreamerV3 the DreamSmooth authors ran) and ``tiny``.

Sources, read not copied: the DreamerV3 paper (Hafner et al. 2023, arXiv 2301.04104, Table of model
sizes and hyperparameters) and the DreamerV3 copy inside the DreamSmooth code release
(vint-1/dreamsmooth, ``embodied/agents/dreamerv3/configs.yaml`` and ``scripts/d3_*_train.sh``), which is
the 2023 version of danijar/dreamerv3.

Where the 2023 reference and the current one (2024/2025 danijar/dreamerv3, which torchrl 0.15 follows)
differ, ``paper`` takes the 2023 value:

- two-hot reward/critic heads interpolate in *symlog* space with bins ``linspace(-20, 20, 255)`` and
  decode as ``symexp(E[bin])`` (2023 ``symlog_and_twohot``); torchrl's :class:`SymExpTwoHot`
  interpolates between ``symexp`` bins in raw space and decodes as ``E[symexp(bin)]`` (the later
  ``symexp_twohot``). The two decode a multi-modal prediction very differently (see
  ``twohot_space`` and ``tests/test_dreamer_pieces.py``), which matters for sparse rewards.
- Adam with global-norm clipping (model lr 1e-4 eps 1e-8 clip 1000; actor/critic lr 3e-5 eps 1e-5
  clip 100) rather than torchrl's :class:`DreamerV3Optimizer` (LaProp + adaptive clipping, 2024).
- continuous actors use the backprop (dynamics) gradient, discrete ones REINFORCE (2023
  ``actor_grad_cont: backprop``); the later reference uses REINFORCE for both.
- horizon 333 (discount 0.997), lambda 0.95, imagination horizon 15, entropy 3e-4, slow critic
  fraction 0.02 updated every step with a log-prob regulariser of scale 1, percentile (5, 95) return
  normalisation with decay 0.99 and scale at least 1 (no bias correction, 2023 ``perc_ema``).
- model sizes S/M/L/XL (deter, units, layers, cnn_depth) = (512, 512, 2, 32), (1024, 640, 3, 48),
  (2048, 768, 4, 64), (4096, 1024, 5, 96); 32 x 32 latents with 1% unimix; free bits 1 nat on the
  KL summed over the 32 latents; dyn 0.5 / rep 0.1.

- the 2023 networks (``arch='2023'``, our own ``layers.py``): LayerNorm (eps 1e-3) dense layers, the
  LayerNorm GRU, 4x4 stride-2 convolutions, truncated-normal / uniform fan-average inits, learned
  initial state; ``arch='torchrl'`` gives torchrl's 2024-style modules (RMSNorm, ``block_gru``,
  5x5 convolutions) instead.
- each training batch starts from the previous batch's last posterior state, row by row (2023
  ``train(data, state)`` carry; ``carry_state``); the later reference replays stored latents instead.
- 16-bit compute: the reference trains in float16 with loss scaling on a GPU (``jax.precision:
  float16``; float32 only for atari100k). ``precision='bfloat16'`` is the CPU/GPU analogue here:
  autocast of every forward pass with float32 parameters, norms, logits and losses, no loss scaling
  needed. It is fast only where the device computes bfloat16 natively and emulated (far slower)
  elsewhere (docs/backends.md), so the ``paper`` default ``precision='auto'`` picks it only there.

``train_ratio`` is danijar's definition: replayed steps (batch_size * batch_length per update) per
policy step. One policy step is one agent decision; with action repeat it is several env frames.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

#: DreamerV3 paper model sizes: deter (GRU units), units (MLP width), layers (MLP depth), cnn_depth.
SIZES: dict[str, dict[str, int]] = {
    "S": dict(deter=512, units=512, layers=2, cnn_depth=32),
    "M": dict(deter=1024, units=640, layers=3, cnn_depth=48),
    "L": dict(deter=2048, units=768, layers=4, cnn_depth=64),
    "XL": dict(deter=4096, units=1024, layers=5, cnn_depth=96),
}

#: Per-environment settings of the DreamSmooth runs (its ``scripts/d3_*_train.sh`` + configs.yaml):
#: model size, train ratio and ``num_envs`` (the reference's ``envs.amount``: 4 by default, which
#: the hand, robodesk, agx and dmc_vision configs keep; 1 in the crafter and atari100k configs).
#: Action repeat and episode length belong to the environments (dreamsmooth.envs), which take them
#: from the DreamSmooth paper's Table 1.
PAPER_ENV_SETTINGS: dict[str, dict] = {
    "hand": dict(size="L", train_ratio=64, num_envs=4),
    "robodesk": dict(size="L", train_ratio=64, num_envs=4),
    "earthmoving": dict(size="L", train_ratio=64, num_envs=4),
    "crafter": dict(size="XL", train_ratio=64, num_envs=1),
    "dmc": dict(size="S", train_ratio=512, num_envs=4),
    # the atari100k config: S-like size, ratio 1024, float32, 1 env
    "atari": dict(size="S", train_ratio=1024, precision="float32", num_envs=1),
    "metaworld": dict(size="S", train_ratio=512),  # not in the release; DMC-like default, 1 env
}


#: ``auto``: bfloat16 where the device has native bfloat16 matmul (agent.native_bfloat16), else float32
PRECISIONS = ("auto", "float32", "bfloat16")
#: reward-head losses (``reward_loss``, dists.reward_dist): symlog two-hot NLL, symlog L1, symlog L2 (Fig. 12)
REWARD_LOSSES = ("twohot", "l1", "l2")
ARCHS = ("2023", "torchrl")


@dataclass(frozen=True)
class DreamerConfig:
    # --- world model sizes
    deter: int = 512
    units: int = 512
    layers: int = 2
    cnn_depth: int = 32
    stoch: int = 32
    classes: int = 32
    arch: str = "2023"  # "2023": the reference's layers (layers.py); "torchrl": torchrl's 2024-style modules
    gru_blocks: int = 1  # arch=torchrl: blocks of torchrl's block GRU (1 == a dense GRU)
    cnn_mults: tuple = (1, 2, 4, 8)  # arch=torchrl: 64 -> 4x4, as the 2023 encoder (2023 arch: always doubling)
    cnn_kernel: int = 5  # arch=torchrl: its encoder needs odd kernels (2023 arch: 4x4)
    unimix: float = 0.01
    action_clip: float = 1.0  # RSSM inputs: a * sg(clip / max(clip, |a|)) (reference; 0 = off)
    # --- world model loss
    free_bits: float = 1.0
    dyn_scale: float = 0.5
    rep_scale: float = 0.1
    image_scale: float = 1.0
    vector_scale: float = 1.0
    reward_scale: float = 1.0
    cont_scale: float = 1.0
    bins: int = 255
    twohot_space: str = "symlog"  # "symlog" (2023 reference) or "raw" (torchrl SymExpTwoHot)
    # --- reward head (the DreamSmooth ablations, paper Figs. 11-12; reference configs.yaml reward_head.*)
    reward_layers: int | None = None  # hidden layers of the reward MLP (None: ``layers``); Fig. 11: 4, 5, 6
    reward_units: int | None = None  # its width (None: ``units``); Fig. 11: 768, 1024, 1280
    reward_loss: str = "twohot"  # "twohot" (symlog two-hot NLL), "l1" or "l2" (|.| or (.)^2 in symlog space, Fig. 12)
    # --- actor critic
    imag_horizon: int = 15
    horizon: float = 333.0  # discount = 1 - 1 / horizon = 0.997
    return_lambda: float = 0.95
    actent: float = 3e-4
    actor_grad_disc: str = "reinforce"
    actor_grad_cont: str = "backprop"
    actor_unimix: float = 0.01
    actor_minstd: float = 0.1
    actor_maxstd: float = 1.0
    slow_critic_fraction: float = 0.02
    slow_critic_update: int = 1
    slowreg: float = 1.0
    retnorm_decay: float = 0.99
    retnorm_percentiles: tuple = (5.0, 95.0)
    retnorm_min_scale: float = 1.0
    # --- optimisation
    optimizer: str = "adam"  # "adam" (2023) or "dreamerv3" (torchrl DreamerV3Optimizer, 2024)
    model_lr: float = 1e-4
    model_eps: float = 1e-8
    model_clip: float = 1000.0
    actor_lr: float = 3e-5
    actor_eps: float = 1e-5
    actor_clip: float = 100.0
    critic_lr: float = 3e-5
    critic_eps: float = 1e-5
    critic_clip: float = 100.0
    # --- data
    batch_size: int = 16
    batch_length: int = 64
    train_ratio: float = 512.0
    replay_size: int = 1_000_000
    carry_state: bool = True  # 2023 loop: a batch starts from the previous batch's last posterior (row by row)
    replay_storage: str = "memory"  # "memory" (LazyTensorStorage) or "memmap" (LazyMemmapStorage in run_dir/replay_memmap)
    prefill: int = 1024  # random-policy steps first: one batch worth (the 2023 loop trains once a batch fits, train_fill 0)
    num_envs: int = 1
    collect_chunk: int = 16  # env steps collected between updates bursts (written to replay at once)
    # --- speed
    precision: str = "auto"  # "bfloat16": autocast of forward passes (reference: 16-bit compute); "float32"; "auto": bfloat16 only on a device with native bfloat16 matmul
    compile: bool = False  # torch.compile the RSSM observe step and the imagination step (CPU: slow to compile)

    @property
    def discount(self) -> float:
        return 1.0 - 1.0 / self.horizon

    @property
    def updates_per_policy_step(self) -> float:
        return self.train_ratio / (self.batch_size * self.batch_length)

    def replace(self, **kw) -> "DreamerConfig":
        return dataclasses.replace(self, **kw)


#: Values that ``tiny`` changes from ``paper`` (so that DreamerV3 learns on a 2-core CPU in minutes):
#: a much smaller model (deter 128, MLPs 1 x 128, 16 x 16 latents, CNN depth 8), small batches of
#: short sequences (8 x 16, so 128 imagination starts per update), train ratio 128 (128 replayed steps
#: per policy step, one update per policy step), larger learning rates (model 3e-4, actor 1e-4,
#: critic 3e-4), a shorter horizon (100, discount 0.99) so that the critic's value reaches its fixed
#: point within the few thousand updates a CPU affords, and no carried training state
#: (``carry_state=False``: with 16-step windows the 2023 carry starts each one from the last state of
#: an unrelated window, and with it cartpole-balance did not learn at this budget). Train ratio 128
#: because at this size the return follows the number of updates more than the data. Precision
#: ``auto`` as ``paper``. Everything else (losses, unimix, free bits, KL scales, two-hot heads,
#: return normalisation, slow critic, lambda, entropy) is the paper's; the runs behind these
#: choices: backends/dreamer/README.md.
TINY_OVERRIDES = dict(
    precision="auto",
    deter=128,
    units=128,
    layers=1,
    cnn_depth=8,
    stoch=16,
    classes=16,
    batch_size=8,
    batch_length=16,
    train_ratio=128.0,
    carry_state=False,
    model_lr=3e-4,
    actor_lr=1e-4,
    critic_lr=3e-4,
    horizon=100.0,
    replay_size=200_000,
    prefill=500,
)


def env_family(env_name: str | None) -> str | None:
    if not env_name:
        return None
    head = str(env_name).split("-")[0]
    return head if head in PAPER_ENV_SETTINGS else None


def make_config(preset: str = "tiny", size: str | None = None, env_name: str | None = None, **overrides) -> DreamerConfig:
    """Build a :class:`DreamerConfig`.

    ``preset='paper'``: the 2023 DreamerV3 settings; ``size`` (S/M/L/XL) defaults to the DreamSmooth
    run's size for ``env_name`` (or S), and so do ``train_ratio`` and ``num_envs``
    (:data:`PAPER_ENV_SETTINGS`). ``preset='tiny'``: the CPU preset
    (``size`` must be None or ``'tiny'``). ``overrides`` replace any field.
    """
    cfg = DreamerConfig()
    family = env_family(env_name)
    if preset == "paper":
        env_settings = PAPER_ENV_SETTINGS.get(family, {}) if family else {}
        size = size or env_settings.get("size", "S")
        if size not in SIZES:
            raise ValueError(f"size must be one of {list(SIZES)}, got {size!r}")
        cfg = cfg.replace(**SIZES[size])
        if "train_ratio" in env_settings:
            cfg = cfg.replace(train_ratio=float(env_settings["train_ratio"]))
        if "precision" in env_settings:
            cfg = cfg.replace(precision=env_settings["precision"])
        if "num_envs" in env_settings:
            cfg = cfg.replace(num_envs=int(env_settings["num_envs"]))
    elif preset == "tiny":
        if size not in (None, "tiny"):
            if size not in SIZES:
                raise ValueError(f"size must be one of {['tiny', *SIZES]}, got {size!r}")
            cfg = cfg.replace(**SIZES[size])  # tiny training settings at a paper size (benchmarks)
            cfg = cfg.replace(**{k: v for k, v in TINY_OVERRIDES.items() if k not in SIZES[size] and k not in ("stoch", "classes")})
        else:
            cfg = cfg.replace(**TINY_OVERRIDES)
    else:
        raise ValueError(f"unknown preset {preset!r}; use 'paper' or 'tiny'")
    fields = {f.name for f in dataclasses.fields(DreamerConfig)}
    unknown = set(overrides) - fields
    if unknown:
        raise ValueError(f"unknown DreamerV3 settings {sorted(f'algo.{k}' for k in unknown)}; "
                         f"the DreamerV3 settings are {sorted(fields)} (and preset, size)")
    conv = {}
    for k, v in overrides.items():
        if k in ("cnn_mults", "retnorm_percentiles"):
            v = tuple(v)
        elif k == "arch" and isinstance(v, int) and not isinstance(v, bool):
            v = str(v)  # Hydra/YAML read `arch=2023` as an int
        conv[k] = v
    cfg = cfg.replace(**conv)
    for name, allowed in (("arch", ARCHS), ("precision", PRECISIONS), ("reward_loss", REWARD_LOSSES)):
        if getattr(cfg, name) not in allowed:
            raise ValueError(f"{name} must be one of {list(allowed)}, got {getattr(cfg, name)!r}")
    for name in ("reward_layers", "reward_units"):
        value = getattr(cfg, name)
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise ValueError(f"{name} must be an integer >= 1 or None (the model's {name[7:]}), got {value!r}")
    return cfg
