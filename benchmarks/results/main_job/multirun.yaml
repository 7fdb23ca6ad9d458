hydra:
  run:
    dir: runs/reward_prediction/${algo.name}/${env.name}/${ds_run_name:${hydra:job.override_dirname}}
  sweep:
    dir: /work/main/benchmarks/results/main_job
    subdir: ${smooth.kernel}_seed${seed}
  launcher:
    _target_: hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher
    n_jobs: 1
    backend: null
    prefer: processes
    require: null
    verbose: 0
    timeout: null
    pre_dispatch: 2*n_jobs
    batch_size: auto
    temp_folder: null
    max_nbytes: null
    mmap_mode: r
  sweeper:
    _target_: hydra._internal.core_plugins.basic_sweeper.BasicSweeper
    max_batch_size: null
    params: null
  help:
    app_name: ${hydra.job.name}
    header: '${hydra.help.app_name} is powered by Hydra.

      '
    footer: 'Powered by Hydra (https://hydra.cc)

      Use --hydra-help to view Hydra specific help

      '
    template: '${hydra.help.header}

      == Configuration groups ==

      Compose your configuration from those groups (group=option)


      $APP_CONFIG_GROUPS


      == Config ==

      Override anything in the config (foo.bar=value)


      $CONFIG


      ${hydra.help.footer}

      '
  hydra_help:
    template: 'Hydra (${hydra.runtime.version})

      See https://hydra.cc for more info.


      == Flags ==

      $FLAGS_HELP


      == Configuration groups ==

      Compose your configuration from those groups (For example, append hydra/job_logging=disabled
      to command line)


      $HYDRA_CONFIG_GROUPS


      Use ''--cfg hydra'' to Show the Hydra config.

      '
    hydra_help: ???
  hydra_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][HYDRA] %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
    root:
      level: INFO
      handlers:
      - console
    loggers:
      logging_example:
        level: DEBUG
    disable_existing_loggers: false
  job_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
      file:
        class: logging.FileHandler
        formatter: simple
        filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
    root:
      level: INFO
      handlers:
      - console
      - file
    disable_existing_loggers: false
  env: {}
  mode: MULTIRUN
  searchpath: []
  callbacks: {}
  output_subdir: .hydra
  overrides:
    hydra:
    - hydra.sweep.dir=/work/main/benchmarks/results/main_job
    - hydra.sweep.subdir=${smooth.kernel}_seed${seed}
    - hydra.launcher.n_jobs=1
    - hydra.mode=MULTIRUN
    task:
    - algo=tdmpc
    - env=robodesk
    - data=scripted
    - script_version=2
    - episodes=60
    - heldout=20
    - seed=0,1,2
    - updates=1000
    - measure_at=[100,300]
    - smooth=none,gaussian
    - data_cache=runs/main_job_cache
    - plot=false
  job:
    name: reward_prediction
    chdir: false
    override_dirname: data=scripted,episodes=60,heldout=20,measure_at=[100,300],script_version=2,seed=0,1,2,smooth=none,gaussian,updates=1000
    id: ???
    num: ???
    config_name: reward_prediction
    env_set: {}
    env_copy: []
    config:
      override_dirname:
        kv_sep: '='
        item_sep: ','
        exclude_keys:
        - algo
        - env
        - device
        - threads
        - plot
        - data_cache
        - export_demos
  runtime:
    version: 1.3.8
    version_base: '1.3'
    cwd: /work/main
    config_sources:
    - path: hydra.conf
      schema: pkg
      provider: hydra
    - path: /work/main/benchmarks/conf
      schema: file
      provider: main
    - path: ''
      schema: structured
      provider: schema
    output_dir: ???
    choices:
      smooth: gaussian
      env: robodesk
      algo: tdmpc
      hydra/env: default
      hydra/callbacks: null
      hydra/job_logging: default
      hydra/hydra_logging: default
      hydra/hydra_help: default
      hydra/help: default
      hydra/sweeper: basic
      hydra/launcher: joblib
      hydra/output: default
  verbose: false
algo:
  name: tdmpc
  entry: dreamsmooth.backends.tdmpc:train
  preset: tiny
  observations:
  - observation
  - pixels
  latent_dim: null
  enc_dim: null
  mlp_dim: null
  num_channels: null
  frame_stack: null
  shift_pad: null
  horizon: null
  horizon_schedule: null
  std_schedule: null
  min_std: null
  max_std: null
  iterations: null
  num_samples: null
  num_elites: null
  num_pi_trajs: null
  temperature: null
  momentum: null
  batch_size: null
  lr: null
  reward_coef: null
  value_coef: null
  consistency_coef: null
  rho: null
  grad_clip_norm: null
  tau: null
  update_freq: null
  discount: null
  per: null
  per_alpha: null
  per_beta: null
  per_eps: null
  buffer_size: null
  seed_steps: null
  pretrain_updates: null
  update_ratio: null
  collect_steps: null
  num_envs: null
env:
  name: robodesk
  options: {}
smooth:
  kernel: gaussian
  sigma: 3.0
  gamma: 1.0
  boundary: return_preserving
seed: 0
data: scripted
script_noise: 0.3
script_version: 2
data_seed: 0
data_cache: runs/main_job_cache
export_demos: null
episodes: 60
heldout: 20
updates: 1000
measure_at:
- 100
- 300
within_k: 3
device: cpu
threads: 1
plot: false
