# DreamerV3 on torchrl 0.15 pieces (dreamsmooth.backends.dreamer). Presets: tiny (2-core CPU, minutes),
# paper (the 2023 DreamerV3 settings of the DreamSmooth runs; size and train ratio per env family
# unless set here). See backends/dreamer/presets.py for every value. null = preset value.
name: dreamer
entry: dreamsmooth.backends.dreamer:train
preset: tiny
size: null              # paper: S, M, L or XL (default: the DreamSmooth run's size for this env, else S)
observations: [observation, pixels]   # vectors, 64x64 images, or both (a dict observation)
# world model
arch: null              # 2023 (the reference's LayerNorm layers, our own code) or torchrl (its 2024-style modules)
deter: null
units: null
layers: null
cnn_depth: null
stoch: null
classes: null
unimix: null
free_bits: null
dyn_scale: null
rep_scale: null
twohot_space: null      # symlog (2023 reference) or raw (torchrl SymExpTwoHot)
reward_layers: null     # reward head depth (null: layers); paper Fig. 11: 4, 5, 6
reward_units: null      # reward head width (null: units); paper Fig. 11: 768, 1024, 1280
reward_loss: null       # twohot (default), l1 or l2 (symlog-space distance; paper Fig. 12)
# actor critic
imag_horizon: null
horizon: null           # 1 / (1 - discount): 333 -> 0.997
return_lambda: null
actent: null
actor_grad_cont: null    # backprop (2023: dynamics gradient) or reinforce (the later reference's choice)
actor_minstd: null
actor_maxstd: null
slow_critic_fraction: null
# optimisation and data
optimizer: null         # adam (2023) or dreamerv3 (torchrl DreamerV3Optimizer)
model_lr: null
actor_lr: null
critic_lr: null
batch_size: null
batch_length: null
train_ratio: null       # replayed steps (batch_size * batch_length per update) per policy step
replay_size: null
carry_state: null       # true (2023 loop): a batch starts from the previous batch's last posterior; false: initial state
replay_storage: null    # memory (LazyTensorStorage, default) or memmap (LazyMemmapStorage in <run_dir>/replay_memmap)
prefill: null           # random-policy steps before training
collect_chunk: null     # policy steps of each env per replay write
num_envs: null          # envs stepped in lockstep (1); steps and train_ratio count all envs' policy steps
precision: null         # auto (both presets: bfloat16 autocast where the device has native bfloat16 matmuls, the paper's 16-bit compute; else float32), bfloat16, or float32
compile: null           # torch.compile the RSSM observe step (slow to compile on CPU)
sparse_threshold: null  # Fig. 6 rates for envs without reward-source labels: |raw| above = event
