"""MBRL backends that take their rewards through :class:`dreamsmooth.RewardSmoothing`.

One training loop serves every backend: :func:`dreamsmooth.backends.common.loop.train`. It owns
the envs (:func:`dreamsmooth.envs.make`), the smoother and the replay buffer with
``RewardSmoothing`` on its write path, collection, the update schedule, evaluation with the reward
diagnostics, logging, checkpoints and resume. A backend is a package ``dreamsmooth.backends.<algo>``
with an *agent* behind the protocol of :mod:`dreamsmooth.backends.common.agent` (``act``,
``update``, ``predict_rewards``, ``state_dict``/``load_state_dict``, a
:class:`~dreamsmooth.backends.common.agent.TrainSpec`), its networks and its presets, and:

- ``build_agent(cfg, env, device)``: the agent for the harness config and an env like ``env``;
- ``train(cfg, run_dir) -> dict[str, float]``: ``loop.train(cfg, run_dir, build_agent)``; trains,
  or resumes if ``run_dir`` holds a checkpoint; returns the final metrics;
- ``ACTIONS`` / ``OBSERVATIONS``: the action kinds (``continuous``, ``discrete``) and observation
  keys (``observation``, ``pixels``) it handles (``tests/test_backends.py`` runs every combination).

Backends are listed in :mod:`dreamsmooth.backends.registry` (the one place that knows them) and have
a Hydra group ``benchmarks/conf/algo/<algo>.yaml`` for the harness (``benchmarks/run.py``).

``cfg`` is the harness's resolved config, read once into a
:class:`~dreamsmooth.backends.common.config.RunConfig` (each key's default and allowed values;
``build_agent`` receives it; each backend builds its own frozen settings from ``algo``):

- ``cfg.algo``: the backend's group (``name``, ``preset`` and its settings). Keys every backend
  accepts and ignores: :data:`~dreamsmooth.backends.registry.SHARED_ALGO_KEYS` (``name``,
  ``entry``, ``preset``, ``observations``, ``label``, ``smoothed_label``, ``sparse_threshold``);
- ``cfg.env``: ``name`` and ``options`` (kwargs for :func:`dreamsmooth.envs.make`);
- ``cfg.smooth``: keyword arguments of :class:`dreamsmooth.RewardSmoother`;
- ``cfg.seed``, ``cfg.steps`` (budget in *agent steps*: policy decisions of all envs together),
  ``cfg.eval_every``, ``cfg.checkpoint_every``, ``cfg.log_every`` (agent steps),
  ``cfg.checkpoint_minutes``, ``cfg.eval_episodes``, ``cfg.device`` (``auto|cpu|cuda|cuda:N``, for
  every backend: models, optimisers, batches, the planner), ``cfg.logger``, ``cfg.threads``.

What a run directory holds: ``metrics.csv`` (:class:`~dreamsmooth.backends.common.run_logger.RunLogger`;
``step`` = agent steps; the names in :mod:`dreamsmooth.backends.common.metrics`, the same for every
backend, with ``env_steps`` = environment frames = agent steps x action repeat), ``curves/*.npz``
(reward curves of the evaluation episodes: raw, smoothed, predicted, reward source), and
``checkpoint/`` (+ ``checkpoint.gen<N>/``, the older generations kept) and ``replay_log/`` (atomic,
verified checkpoints, :mod:`~dreamsmooth.backends.common.checkpoint`; the replay goes in
incrementally), and ``.lock`` (:mod:`~dreamsmooth.backends.common.run_lock`: one process per run
dir). The loop stops at the first non-finite update and never checkpoints a non-finite tensor
(:mod:`~dreamsmooth.backends.common.guards`).
"""
