# danijar/dreamerv3 1.5.0 (PyPI, Feb 2023) config block matched to our `tiny` preset
# (backends/dreamer/presets.py TINY_OVERRIDES) for proprio DMC, as `tiny` was until 2026-12-15 (train ratio
# 32, carried state); today's `tiny` is this block plus `--run.train_ratio 64 --carry_state 0`. Applied by run_reference.py on top of
# the reference's `defaults` + `dmc_proprio` blocks, in this order; command-line flags
# (--run.steps 4000, --seed 1, ...) override it. Keys are the reference's (its configs.yaml).

tiny:
  # --- CPU, float32 (ours: precision float32; the reference default is float16 on a GPU)
  jax.platform: cpu
  jax.precision: float32
  jax.prealloc: False
  # --- env: 1 env in-process (ours num_envs 1), action repeat 2, 1000-frame episodes (suite default)
  envs: {amount: 1, parallel: none}
  env.dmc: {repeat: 2}
  # --- sizes (ours deter 128, units 128, layers 1, stoch 16, classes 16, cnn_depth 8)
  rssm: {deter: 128, units: 128, stoch: 16, classes: 16}
  # dmc_proprio's `.*\.layers` / `.*\.units` do not match encoder/decoder `mlp_layers` / `mlp_units`
  # (the reference's S proprio encoder and decoder stay 5 x 1024): set them explicitly, as ours
  # uses `layers` x `units` for them too.
  encoder: {mlp_layers: 1, mlp_units: 128, cnn_depth: 8}
  decoder: {mlp_layers: 1, mlp_units: 128, cnn_depth: 8}
  reward_head: {layers: 1, units: 128}
  cont_head: {layers: 1, units: 128}
  actor: {layers: 1, units: 128}
  critic: {layers: 1, units: 128}
  disag_head: {layers: 1, units: 128}   # unused (expl_behavior None)
  # --- data (ours batch 8 x 16, train_ratio 32 = 0.25 updates per policy step, replay 2e5, prefill 500)
  batch_size: 8
  batch_length: 16
  replay_size: 2e5
  run.train_ratio: 32
  # the reference prefills in 100-step driver chunks until the replay holds train_fill sequences of
  # batch_length (one per step from step batch_length on): 485 -> exactly 500 random steps, as ours
  run.train_fill: 485
  # --- optimisation (ours model 3e-4, actor 1e-4, critic 3e-4; eps and clips are the paper's in both)
  model_opt.lr: 3e-4
  actor_opt.lr: 1e-4
  critic_opt.lr: 3e-4
  # --- actor critic (ours horizon 100 = discount 0.99; lambda, entropy, slow critic, retnorm: defaults = ours)
  horizon: 100
  # --- run length / eval (ours: steps and eval_every count policy steps; 5 eval episodes)
  run.steps: 20000
  run.eval_every: 2000
  run.eval_eps: 5
  run.eval_initial: False   # ours evaluates first at eval_every
  run.log_every: 120
  data_loaders: 1
