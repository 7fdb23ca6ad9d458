"""MBRL backends that take their rewards through :class:`dreamsmooth.RewardSmoothing`.

Every backend is a sub-package ``dreamsmooth.backends.<algo>`` that exposes one entry
point, which the benchmark harness (``benchmarks/run.py``) calls through the ``entry``
key of the backend's Hydra config group ``benchmarks/conf/algo/<algo>.yaml``::

    def train(cfg: omegaconf.DictConfig, run_dir: pathlib.Path) -> dict[str, float]:
        '''Train (or resume, if ``run_dir`` holds a checkpoint) and return final metrics.'''

``cfg`` is the harness's resolved config:

- ``cfg.algo``: the backend's own group (``name``, ``entry``, ``preset`` and its keys). Keys the
  harness reads and a backend must accept and ignore: ``name``, ``entry``, ``observations``
  (list of the observation keys the backend can use, ``observation`` and/or ``pixels``; the
  harness refuses envs providing none of them), ``label`` and ``smoothed_label`` (optional
  names for plots, e.g. ``TD-MPC`` / ``"{label} + DreamSmooth-{kernel}"``);
- ``cfg.env``: ``name`` (a :func:`dreamsmooth.envs.names` entry) and ``options`` (kwargs
  for :func:`dreamsmooth.envs.make`);
- ``cfg.smooth``: keyword arguments of :class:`dreamsmooth.RewardSmoother`
  (``kernel`` plus ``sigma``/``delta``/``alpha``/``gamma``/``boundary``);
- ``cfg.seed``, ``cfg.steps`` (budget in env steps), ``cfg.eval_every`` (env steps),
  ``cfg.eval_episodes``, ``cfg.checkpoint_every`` (env steps), ``cfg.device``,
  ``cfg.logger`` (``csv``, ``tensorboard`` or ``wandb``); other top-level keys (``threads``,
  ``progress``, ``plot``) are the harness's and are applied before ``train`` is called.

Shared run infrastructure (logging, reward diagnostics, checkpoints) lives in
:mod:`dreamsmooth.backends.common` so that every backend logs the same things the same way.
What the harness reads back from ``run_dir``:

- ``metrics.csv`` written by :class:`~dreamsmooth.backends.common.run_logger.RunLogger`
  (``step`` = env steps), with ``eval/return`` (mean raw return of the evaluation episodes) at
  every evaluation and optionally ``eval/score`` (the env's task metric);
- ``curves/*.npz`` from :func:`~dreamsmooth.backends.common.diagnostics.save_reward_curves`
  for evaluation episodes (raw, smoothed, predicted reward, reward source);
- ``checkpoint/`` from :func:`~dreamsmooth.backends.common.checkpoint.save` with
  ``state["step"]`` = env steps done (the replay buffer goes in incrementally through
  :class:`~dreamsmooth.backends.common.replay_log.ReplayLog`, its segments in ``replay_log/``).

Progress: every ``RunLogger.log(step, ...)`` call reports ``step`` to the harness's progress bar;
a backend that logs rarely can call :func:`dreamsmooth.backends.common.progress.report` (env
steps, optional metrics) more often. Backends never print progress bars themselves.
"""
