# MBPO on torchrl SAC + a probabilistic ensemble (dreamsmooth.backends.mbpo). Presets: tiny (CPU,
# minutes), paper (DreamSmooth Table 3 + jannerm/mbpo defaults); see backends/mbpo/presets.py.
# null = preset value. State observations only.
name: mbpo
entry: dreamsmooth.backends.mbpo:train
preset: tiny
observations: [observation]
# dynamics model
ensemble_size: null
num_elites: null
model_hidden: null        # Table 3 "prediction head size" (400 Hand/RoboDesk, 200 DMC)
model_layers: null
model_lr: null
model_weight_decay: null  # one value or one per layer (layers + 1)
model_batch_size: null
holdout_ratio: null
max_holdout: null
model_patience: null
max_model_epochs: null
model_nll_beta: null      # 0: MBPO's Gaussian NLL; (0, 1]: beta-NLL (Seitzer et al. 2022), not in the paper
model_train_every: null   # agent steps between model retrainings
# model rollouts
rollout_batch_size: null
rollout_schedule: null    # [min_epoch, max_epoch, min_length, max_length]
epoch_length: null
model_retain_epochs: null
real_ratio: null
deterministic_rollouts: null
# SAC
sac_hidden: null          # Table 3 "layer size" (512 Hand/RoboDesk, 256 DMC)
sac_layers: null
lr: null
batch_size: null
gamma: null
tau: null
target_entropy: null      # auto: -dim(A)
alpha_init: null
update_ratio: null        # SAC updates per agent step (G; paper 20)
# data and loop
learning_starts: null     # random steps before learning
buffer_size: null
collect_steps: null
num_envs: null
# demonstrations (backends/common/demos.py): a run dir of this project (any backend, state obs) or a
# .pt file of episodes; the num_demos best by raw return replace the random steps, then
# pretrain_steps SAC updates (with model refits) before online updates (Table 3: 30000 Hand/RoboDesk)
demos: null
num_demos: null           # null: 100 hand, 68 robodesk (paper); required elsewhere
pretrain_steps: null      # null: 30000 hand/robodesk, 0 dmc (paper preset); tiny: 3000
