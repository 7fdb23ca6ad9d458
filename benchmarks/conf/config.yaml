# benchmarks/run.py's config. Every key can be overridden on the command line (key=value).
# The defaults are the gaussian arm of the README's main job (benchmarks/main_job.py runs smooth=none
# and smooth=gaussian side by side): TD-MPC2 (tiny preset) on DMC cartpole balance with the sparse
# reward, about 3.5 minutes on an idle 2-core CPU (10 when it is loaded).
# The top-level values below restate the defaults of RunConfig (backends/common/config.py), their one
# definition and where each is checked; tests/test_run_config.py fails when the two disagree.
defaults:
  - algo: tdmpc2             # conf/algo/<name>.yaml, one per backend
  - env: dmc-cartpole-balance_sparse  # any dreamsmooth.envs name (conf/env/<name>.yaml or generated)
  - smooth: gaussian         # none, gaussian, uniform, uniform_past, uniform_future, ema
  - override hydra/launcher: joblib   # -m sweeps run in parallel here; hydra/launcher=submitit_slurm for SLURM
  - _self_

seed: 0
env:
  workers: 0                 # processes the training envs step in (backends/common/env_pool.py): 0 = in this process;
                             # N (dividing algo.num_envs): N torchrl ParallelEnv workers; auto = algo.num_envs workers
                             # where the machine has more cores than envs, else 0. The stored steps are the same.
  overlap: false             # true: the updates owed after a chunk run while the next chunk's envs step
                             # (backends/common/loop.py): one chunk of data lag, the same update count per chunk
  eval_worker: true          # with workers >= 1: the eval env steps in a worker process of its own (false: in
                             # this process); the same eval results
  record_state: false        # also store the env's state vector beside the pixels, unseen by the agent
                             # (backends/common/record_state.py): a teacher run for benchmarks/export_demos.py
replay:                      # replay options of every backend (backends/common/sparse_sampler.py)
  oversample_sparse: 0.0     # probability that a window is drawn among those holding a step with |reward| >=
                             # sparse_threshold (paper Fig. 10: 0.5, the reference's PrioritizeSparseReward); 0: uniform
  sparse_threshold: 50       # reward magnitude of a sparse reward (paper: 50; 500 for Earthmoving)
  sparse_reward: smoothed    # threshold the smoothed reward (the reference: smoothing happens before the replay) or raw
steps: 8000                  # budget in agent steps (policy decisions of all envs together; raising it on an
                             # existing run dir extends that run). Logs also give env_steps = environment
                             # frames = agent steps x action repeat (2 for DMC), the paper's x-axis unit.
eval_every: 2000             # agent steps between evaluations
eval_episodes: 2             # episodes per evaluation
checkpoint_every: 2000       # agent steps between checkpoints
checkpoint_minutes: 5        # also checkpoint every few minutes of wall time (and on Ctrl-C / SIGTERM)
log_every: 1000              # agent steps between rows of training metrics
device: auto                 # auto (cuda if available), cpu, cuda, cuda:<index>
logger: tensorboard          # metrics.csv always; plus tensorboard and/or wandb: logger=[tensorboard,wandb]
video: auto                  # the first episode of each evaluation as a video (TensorBoard, W&B, run_dir/videos):
                             # auto = on for pixel envs, off for state envs; true (also state envs with render_rgb, e.g. spike); false
threads: 1                   # torch CPU threads per run (0: torch's default, all cores); small models run best on 1
progress: true               # tqdm progress bar
plot: true                   # write results.md and plots/ into the run dir at the end
resume: auto                 # auto: resume the run dir's checkpoint if it has one, start a new run if it is empty
                             # (a run dir holding another run's files is refused); restart: first move the run
                             # dir's files into <run dir>/archive/<time>/ (nothing is deleted), then start a new run

hydra:
  job:
    chdir: false
    config:
      override_dirname:
        # keys that do not change what a run computes (and algo/env, already in the path)
        exclude_keys: [algo, env, env.workers, env.eval_worker, steps, device, logger, video, threads, progress, plot, resume, eval_episodes, checkpoint_every, checkpoint_minutes, log_every]
  run:
    # deterministic, so that starting the same command again resumes the run: runs/<algo>/<env>/<name>, the
    # name from the overridden keys (seed-1_smooth-gaussian; "default": none), every part a safe file name
    dir: ${ds_run_dir:runs,${algo.name},${env.name},${hydra:job.override_dirname}}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${ds_sweep_subdir:${hydra.sweep.dir},${algo.name},${env.name},${hydra:job.override_dirname}}
