# benchmarks/reward_prediction.py's config: a backend's reward model trained offline on fixed
# episodes, then measured on held-out episodes. Same config groups as run.py.
defaults:
  - algo: dreamer
  - env: dmc-cartpole-balance_sparse   # random play reaches its sparse reward in every episode
  - smooth: gaussian
  - override hydra/launcher: joblib
  - _self_

seed: 0                 # model initialisation and replay sampling
data: random            # "random" (uniform random actions), "scripted" (the env's scripted controller: robodesk, hand) or the path of an earlier run dir of run.py
script_noise: 0.3       # data=scripted: std of the Gaussian noise added to the controller's actions (action units)
script_version: null    # data=scripted: the controller's version (null: its newest; robodesk 1 = the first study's data, task 1 only)
data_seed: 0            # env seed of the random episodes: the same episodes for every seed and kernel
data_cache: null        # a directory: the random or scripted episodes are collected there once (one run at a time collects, the others wait and read them)
export_demos: null      # a .pt path: also write all the episodes there as demonstrations (algo.demos=<path>; backends/common/demos.py)
episodes: 24            # episodes collected (random) or taken from the run's replay (the newest complete ones)
heldout: 8              # of them, the last ones are held out for the measurement (never trained on)
updates: 300            # agent.update calls, each on transitions(rb.sample()) as in the training loop
measure_at: null        # e.g. [1000,2000]: also measure after these update counts (rates_by_updates.csv; random states kept, so the final rows are unchanged)
within_k: 3             # rate_within_k: predicted at some step within +-k of the event
device: cpu             # auto, cpu, cuda, cuda:<index>
threads: 1              # torch CPU threads
plot: true              # write plots/ into the run dir

hydra:
  job:
    chdir: false
    config:
      override_dirname:
        exclude_keys: [algo, env, device, threads, plot, data_cache, export_demos]
  run:
    dir: runs/reward_prediction/${algo.name}/${env.name}/${ds_run_name:${hydra:job.override_dirname}}
  sweep:
    dir: multirun/reward_prediction/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${algo.name}/${env.name}/${hydra:job.override_dirname}
