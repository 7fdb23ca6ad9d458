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
  name: dmc-ball_in_cup-catch
  options: {}
smooth:
  kernel: gaussian
  sigma: 3.0
  gamma: 1.0
  boundary: return_preserving
seed: 0
replay:
  oversample_sparse: 0.0
  sparse_threshold: 50
  sparse_reward: smoothed
steps: 8000
eval_every: 2000
eval_episodes: 10
checkpoint_every: 2000
checkpoint_minutes: 5
log_every: 1000
device: auto
logger: csv
video: auto
threads: 1
progress: false
plot: false
