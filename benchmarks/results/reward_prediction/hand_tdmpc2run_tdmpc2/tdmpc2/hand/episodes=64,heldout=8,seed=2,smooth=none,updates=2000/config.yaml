algo:
  name: tdmpc2
  entry: dreamsmooth.backends.tdmpc2:train
  preset: tiny
  observations:
  - observation
  - pixels
  latent_dim: null
  mlp_dim: null
  enc_dim: null
  num_channels: null
  num_q: null
  horizon: null
  num_samples: null
  num_elites: null
  num_pi_trajs: null
  iterations: null
  temperature: null
  batch_size: null
  lr: null
  update_ratio: null
  seed_steps: null
  pretrain_updates: null
  collect_steps: null
  buffer_size: null
  discount: null
  episodic: null
  num_envs: null
env:
  name: hand
  options: {}
smooth:
  kernel: none
  gamma: 1.0
  boundary: return_preserving
seed: 2
data: runs/tdmpc2_hand
data_seed: 0
data_cache: null
episodes: 64
heldout: 8
updates: 2000
within_k: 3
device: cpu
threads: 1
plot: true
