"""The run's training envs for a worker count: in this process, or in worker processes.

``env.workers`` (:class:`~.config.EnvConfig`) chooses:

- ``0`` (the default): :class:`InProcessEnvs`, the ``num_envs`` envs in this process, stepped one
  after another.
- ``N >= 1``: :class:`WorkerEnvs`, the envs in ``N`` worker processes of torchrl's
  :class:`~torchrl.envs.ParallelEnv` (``num_envs / N`` envs per worker, in a
  :class:`~torchrl.envs.SerialEnv` when that is more than one; ``N`` must divide ``num_envs``).
  All workers step at once; the learner's process waits on the pipes (``use_buffers=False``: no
  busy-wait on shared-memory flags, which would take a core from the workers).
- ``auto``: ``num_envs`` workers where the machine has more usable cores than envs (one for the
  learner), else ``0`` (:func:`resolve_workers`).

Collection and updates: ``step(tds, meanwhile=...)`` runs ``meanwhile()`` while the envs step.
:class:`WorkerEnvs` sends the actions, runs it in this thread, then waits on the pipes and reads
the answers (torchrl's ``ParallelEnv`` calls it between its send and its wait); in-process envs
step after it (an env's rendering context belongs to the thread that made it), so both give the
same steps, in the same order relative to the work. :class:`~.collect.EnvStepper` stores the
step before there; with ``env.overlap`` (:mod:`.loop`) the updates owed for the chunks before run
there too (``benchmarks/speed/env_workers.py --overlap`` measures the time saved).

The evaluation env (:func:`make_eval_env`): with ``env.workers`` >= 1 it steps in a worker process
of its own (:class:`WorkerEnv`: the same seed, the same episodes), unless ``env.eval_worker`` is
false or the video is the env's ``render_rgb()``; with ``workers=0`` in the learner's process. An
evaluation is sequential (each action needs the last observation): the worker adds the pipes'
round trip to each step and keeps the eval env's rendering context out of the learner's process
(``benchmarks/speed/env_workers.py --eval-env`` compares the two).

A script that trains with ``env.workers`` must guard its entry point (``if __name__ ==
"__main__":``): every worker process imports the main script again, as multiprocessing does.

Both present the same interface to :class:`~.collect.EnvStepper`: ``reset(indices)``,
``step(tds, meanwhile=None)`` (one unbatched TensorDict per env, all envs), ``rand_action(i, td)``,
``set_seed(i, seed)``, ``spec_env`` (an env with one env's specs) and ``close()``.

What does not change with the worker count (``tests/test_env_workers.py`` compares the stored
replay of ``workers=0`` and ``workers=2`` entry by entry):

- env ``i`` is built by :func:`.loop.make_env` with seed ``seed + i`` wherever it runs, and every
  later ``set_seed`` (a resume's reseeding) is applied to it in the same order;
- random actions are drawn in the learner's process, from ``spec_env``'s action spec, one draw
  per env and step in env order, as in-process envs draw them (``env.rand_action``);
- an env's episode end resets only that env (``"_reset"`` masks), so each env keeps its stream,
  its stream ids and its smoothing stream.

``agent.wrap_env`` (action scaling, float observations: the backends' :func:`.actions.unit_action_env`)
is applied once to the batched ``ParallelEnv`` in the learner's process, so its transforms run
batched on all envs' data; it is not sent to the workers (it is a bound method of the agent).

Workers are started with the ``forkserver`` method: a clean server process (a fresh interpreter,
started once per learner process) imports this module, torch, torchrl and :mod:`dreamsmooth.envs`
once (:data:`PRELOAD`), and each worker is forked from it, so MuJoCo's EGL/OSMesa context is
created in the worker and none is inherited from the learner's process (as with ``spawn``), while
a worker starts without importing everything again. They start lazily, on the first reset, so
that a resume's reseeding costs no restart; they ignore SIGINT (the learner handles Ctrl-C and
closes them). A worker that dies (its env crashed, or it was killed) ends the step with
:class:`EnvWorkerError` naming the env and the worker; the pipes have a deadline
(``step_timeout`` seconds), so a stuck worker cannot hang the run. Nothing is written when that
happens: the newest checkpoint stays as it was.
"""

from __future__ import annotations

import functools
import os
import signal
import time
from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase

#: ``env.workers`` values besides the integers >= 0
AUTO = "auto"
#: what the forkserver imports once, before it forks the workers
PRELOAD = ["torch", "torchrl.envs", "dreamsmooth.envs", __name__, __package__ + ".loop"]


class EnvWorkerError(RuntimeError):
    """A worker process of :class:`WorkerEnvs` died or stopped answering."""


def usable_cores() -> int:
    """CPU cores this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def resolve_workers(workers: int | str, num_envs: int, cores: int | None = None) -> int:
    """The worker count of ``env.workers`` for ``num_envs`` envs: an integer is checked (``0`` or
    a divisor of ``num_envs``); ``auto`` is ``num_envs`` where ``cores`` (default: the usable
    cores) exceeds ``num_envs`` (a core for each env's worker and one for the learner), else ``0``.
    A bad value raises ``ValueError`` naming ``env.workers`` and the allowed values."""
    if workers == AUTO:
        cores = usable_cores() if cores is None else int(cores)
        return num_envs if cores > num_envs else 0
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
        raise ValueError(f"env.workers: expected an integer >= 0 or {AUTO!r}, got {workers!r}")
    if workers and num_envs % workers:
        divisors = [d for d in range(1, num_envs + 1) if num_envs % d == 0]
        raise ValueError(f"env.workers={workers} does not divide algo.num_envs={num_envs} (each worker "
                         f"holds the same number of envs); allowed: 0, {AUTO}, "
                         f"{', '.join(map(str, divisors))}")
    return workers


def make_pool(name: str, options: dict, seed: int, num_envs: int, workers: int | str, wrap, first_env=None,
              step_timeout: float = 600.0):
    """The ``num_envs`` training envs of a run, env ``i`` seeded ``seed + i`` and wrapped by
    ``wrap`` (``agent.wrap_env``): :class:`InProcessEnvs` for ``workers`` 0, else
    :class:`WorkerEnvs` (``workers`` resolved by :func:`resolve_workers`). ``first_env``: env 0,
    already built in this process (the agent was built from it): the in-process pool uses it, the
    worker pool keeps it (wrapped) for its specs only."""
    from .loop import make_env

    count = resolve_workers(workers, num_envs)
    if first_env is None:
        first_env = make_env(name, options, seed)
    if count == 0:
        raw = [first_env] + [make_env(name, options, seed + i) for i in range(1, num_envs)]
        return InProcessEnvs([wrap(e) for e in raw])
    return WorkerEnvs(name, options, [seed + i for i in range(num_envs)], count, wrap, wrap(first_env),
                      step_timeout=step_timeout)


class InProcessEnvs:
    """``envs`` in this process: each reset and step runs here, one env after another."""

    def __init__(self, envs: Sequence):
        self.envs = list(envs)
        self.spec_env = self.envs[0]
        self.workers = 0

    def __len__(self) -> int:
        return len(self.envs)

    def reset(self, indices: Sequence[int]) -> list[TensorDictBase]:
        return [self.envs[i].reset() for i in indices]

    def step(self, tds: Sequence[TensorDictBase], meanwhile=None) -> list[TensorDictBase]:
        """Step each env with its ``td``; ``meanwhile()``, if given, runs first (the envs step
        after it, in this thread: an env's rendering context belongs to the thread that made it).
        An error it raises is raised after the step, as :meth:`WorkerEnvs.step` does."""
        err = None
        if meanwhile is not None:
            try:
                meanwhile()
            except BaseException as e:  # noqa: BLE001 - raised after the step
                err = e
        out = [env.step(td) for env, td in zip(self.envs, tds)]
        if err is not None:
            raise err
        return out

    def rand_action(self, i: int, td: TensorDictBase) -> torch.Tensor:
        return self.envs[i].rand_action(td).get("action")

    def set_seed(self, i: int, seed: int) -> None:
        self.envs[i].set_seed(seed)

    def close(self) -> None:
        for env in self.envs:
            try:
                env.close()
            except Exception:  # noqa: BLE001 - closing must not hide the run's own error
                pass


#: Mesa's llvmpipe (software OpenGL: MuJoCo's EGL/OSMesa rendering without a GPU) reads its
#: render thread count from this variable when a process creates its first GL context
RENDER_THREADS_VAR = "LP_NUM_THREADS"


def worker_render_threads(workers: int, cores: int | None = None) -> int:
    """Render threads for each of ``workers`` env worker processes (``LP_NUM_THREADS``): a worker's
    share of the ``cores`` (default: the usable cores), or ``0`` (render in the worker's own thread)
    where that share is one core or less. llvmpipe's default, a thread per core in every process,
    would give each worker as many render threads as the machine has cores: with a worker per core
    they only compete with the other workers, and each frame pays their hand-offs."""
    cores = usable_cores() if cores is None else int(cores)
    share = cores // max(1, int(workers))
    return share if share > 1 else 0


def _set_render_threads(threads: int | None) -> None:
    # before the worker's first GL context; LP_NUM_THREADS set by the user (inherited) is kept
    if threads is not None:
        os.environ.setdefault(RENDER_THREADS_VAR, str(int(threads)))


def _quiet_worker() -> None:
    # the learner's process handles Ctrl-C (a checkpoint, then it closes the workers)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from dreamsmooth.envs.quiet import silence_third_party

    silence_third_party()  # also where the worker was not forked from a quiet process (spawn)
    _tensors_by_value(True)  # for good: this process only runs envs


# ---------------------------------------------------------------------- tensors through the pipes
# torch.multiprocessing makes multiprocessing pickle a tensor by moving its storage to shared
# memory and handing that over (a socket connection with an authentication handshake, or a
# named shared-memory file), which costs more than a pixel env's step. The steps' tensors are
# small: copying their bytes through the pipe is several times cheaper. A plain CPU tensor is
# pickled as its bytes, dtype and shape (torch's own tensor pickling rebuilds each tensor through
# its storage and a fake-mode check, several times slower for a step's ten small tensors); other
# tensors keep torch's pickling, with their storages by value. Workers pickle by value for good;
# the learner only while it talks to them (WorkerEnvs._call), so that nothing else in its process
# changes.
def _tensor_from_bytes(data: bytes, dtype: torch.dtype, shape: tuple) -> torch.Tensor:
    if not data:
        return torch.empty(shape, dtype=dtype)
    return torch.frombuffer(bytearray(data), dtype=torch.uint8).view(dtype).reshape(shape)


def _reduce_tensor(tensor: torch.Tensor):
    if (type(tensor) is not torch.Tensor or tensor.device.type != "cpu" or tensor.layout != torch.strided
            or tensor.requires_grad or tensor.is_quantized):
        return tensor.__reduce_ex__(2)  # torch's pickling (its storage by value, below)
    flat = tensor.resolve_conj().resolve_neg().reshape(-1)
    if flat.stride(0) != 1:  # an expanded one-element tensor (stride 0) is "contiguous" but not packed
        flat = torch.empty(flat.shape, dtype=flat.dtype).copy_(flat)
    return _tensor_from_bytes, (flat.view(torch.uint8).numpy().tobytes(), tensor.dtype, tuple(tensor.shape))


def _untyped_from_bytes(data: bytes):
    return torch.frombuffer(bytearray(data), dtype=torch.uint8).untyped_storage() if data else torch.UntypedStorage(0)


def _storage_bytes(storage) -> bytes:
    return torch.empty(0, dtype=torch.uint8).set_(storage).numpy().tobytes()


def _reduce_untyped(storage):
    return _untyped_from_bytes, (_storage_bytes(storage),)


def _typed_from_bytes(data: bytes, dtype):
    return torch.TypedStorage(wrap_storage=_untyped_from_bytes(data), dtype=dtype, _internal=True)


def _reduce_typed(storage):
    return _typed_from_bytes, (_storage_bytes(storage._untyped_storage), storage.dtype)


@functools.lru_cache(maxsize=1)
def _torch_reduced_classes(classes: tuple) -> tuple:
    return tuple(cls for cls in classes if isinstance(cls, type) and (issubclass(cls, torch.Tensor) or (
        cls.__module__.startswith("torch") and cls.__name__.endswith("Storage"))))


def _torch_reduced(reducers: dict) -> tuple:
    """The tensor and storage classes torch.multiprocessing registered a (shared-memory) reducer for."""
    return _torch_reduced_classes(tuple(reducers))


def _tensors_by_value(on: bool, saved: dict | None = None) -> dict:
    """Make multiprocessing pickle torch tensors and storages by value (``on``), returning the
    reducers it had; ``on=False`` puts ``saved`` back."""
    import torch.multiprocessing  # noqa: F401 - registers torch's reducers first, so they are the ones replaced
    from multiprocessing.reduction import ForkingPickler

    reducers = ForkingPickler._extra_reducers
    if not on:
        reducers.clear()
        reducers.update(saved or {})
        return {}
    before = dict(reducers)
    for cls in _torch_reduced(reducers):
        reducers.pop(cls, None)
    reducers[torch.Tensor] = _reduce_tensor
    reducers[torch.UntypedStorage] = _reduce_untyped
    reducers[torch.TypedStorage] = _reduce_typed
    return before


def worker_env(name: str, options: dict, seeds: Sequence[int]):
    """One env, built in a worker process: :func:`.loop.make_env` with ``seeds[0]``, then
    ``set_seed`` with each later seed, in order (what the in-process env went through)."""
    _quiet_worker()
    from .loop import make_env

    env = make_env(name, options, int(seeds[0]))
    for s in seeds[1:]:
        env.set_seed(int(s))
    return env


def worker_envs(name: str, options: dict, seed_lists: Sequence[Sequence[int]], render_threads: int | None = None):
    """A worker's envs: one :func:`worker_env`, or a :class:`~torchrl.envs.SerialEnv` of several
    (module-level, so that ``functools.partial`` of it pickles for ``spawn``). ``render_threads``:
    ``LP_NUM_THREADS`` for this worker's software rendering (:func:`worker_render_threads`),
    unless the user set it; ``None`` leaves it alone."""
    _set_render_threads(render_threads)
    _quiet_worker()
    if len(seed_lists) == 1:
        return worker_env(name, options, seed_lists[0])
    from torchrl.envs import SerialEnv

    return SerialEnv(len(seed_lists), [functools.partial(worker_env, name, options, list(s)) for s in seed_lists])


class WorkerEnvs:
    """``len(seeds)`` envs ``name`` in ``workers`` worker processes (torchrl ``ParallelEnv``), wrapped
    by ``wrap`` in this process; env ``i`` lives in worker ``i // (len(seeds) // workers)``.

    ``spec_env``: an env in this process with one env's (wrapped) specs; random actions are drawn
    from it. ``step_timeout``: seconds a reset or step may take before :class:`EnvWorkerError`.
    """

    def __init__(self, name: str, options: dict, seeds: Sequence[int], workers: int, wrap, spec_env,
                 step_timeout: float = 600.0, start_method: str = "forkserver"):
        if workers < 1 or len(seeds) % workers:
            raise ValueError(f"env.workers={workers} must be >= 1 and divide the {len(seeds)} envs")
        self.name, self.options = str(name), dict(options)
        self.seed_lists = [[int(s)] for s in seeds]
        self.workers, self.per_worker = int(workers), len(seeds) // workers
        self.wrap, self.spec_env = wrap, spec_env
        self.step_timeout, self.start_method = float(step_timeout), start_method
        self.env = None  # the wrapped ParallelEnv, once started
        self._parallel = None
        self._meanwhile = None  # step(meanwhile=...): the work to run while the workers step
        self._meanwhile_error: BaseException | None = None
        self._reducers: dict = {}  # multiprocessing's reducers outside _call

    def __len__(self) -> int:
        return len(self.seed_lists)

    # ------------------------------------------------------------------ processes
    def _start(self):
        import multiprocessing

        from torchrl.envs import ParallelEnv

        from .torchrl_private import before_batched_wait

        if self.start_method == "forkserver":
            multiprocessing.get_context("forkserver").set_forkserver_preload(PRELOAD)
        k, threads = self.per_worker, worker_render_threads(self.workers)
        fns = [functools.partial(worker_envs, self.name, self.options, self.seed_lists[w * k:(w + 1) * k], threads)
               for w in range(self.workers)]
        # consolidate=False: each step's few small tensors are pickled one by one, by value
        # (_reduce_tensor), cheaper than packing them into one storage first on both sides
        parallel = ParallelEnv(self.workers, fns, mp_start_method=self.start_method, use_buffers=False,
                               consolidate=False, metadata_from_workers=True, shutdown_timeout=5.0, daemon=True,
                               num_threads=torch.get_num_threads())  # the learner's threads stay as set
        self._parallel = parallel
        before_batched_wait(parallel, self._before_wait)
        parallel.BATCHED_PIPE_TIMEOUT = self.step_timeout  # the learner's deadline on each reset/step
        self.env = self.wrap(parallel)
        return self.env

    def worker_processes(self) -> list:
        """The worker processes (``multiprocessing.Process``; empty before the first reset)."""
        if self._parallel is None:
            return []
        from .torchrl_private import batched_env_workers

        return batched_env_workers(self._parallel)

    def _failed(self, err: BaseException) -> EnvWorkerError:
        procs = self.worker_processes()
        deadline = time.monotonic() + 2.0  # a closed pipe can come a moment before the exit status
        while True:
            dead = [(w, p) for w, p in enumerate(procs) if not p.is_alive()]
            if dead or time.monotonic() > deadline:
                break
            time.sleep(0.05)
        k = self.per_worker
        if dead:
            w, p = dead[0]
            code = p.exitcode
            how = (f"killed by {signal.Signals(-code).name}" if code is not None and code < 0
                   else f"exit code {code}")
            envs = list(range(w * k, (w + 1) * k))
            msg = (f"env worker {w} (pid {p.pid}) of {self.name!r} stopped ({how}) while stepping env"
                   f"{'s' if k > 1 else ''} {', '.join(map(str, envs))}; the run stops here, its newest "
                   "checkpoint is intact: run the same command again to resume")
        else:
            msg = (f"the env workers of {self.name!r} did not answer ({type(err).__name__}: {err}); "
                   "the run stops here, its newest checkpoint is intact")
        self.close()
        return EnvWorkerError(msg)

    def _call(self, fn, *args):
        saved = self._reducers = _tensors_by_value(True)
        try:
            env = self.env if self.env is not None else self._start()
            return fn(env, *args)
        except (RuntimeError, EOFError, OSError) as err:
            raise self._failed(err) from err
        finally:
            _tensors_by_value(False, saved)

    # ------------------------------------------------------------------ the stepper's interface
    @property
    def batch_shape(self) -> torch.Size:
        return torch.Size([self.workers] if self.per_worker == 1 else [self.workers, self.per_worker])

    def reset(self, indices: Sequence[int]) -> list[TensorDictBase]:
        """Reset envs ``indices`` only (a ``"_reset"`` mask); their reset TensorDicts, in order."""
        n = len(self)
        mask = torch.zeros(n, 1, dtype=torch.bool)
        mask[list(indices)] = True

        def run(env):
            shape = self.batch_shape
            td = TensorDict({key: mask.reshape(*shape, 1) for key in env.reset_keys}, batch_size=shape)
            return env.reset(td).reshape(n)

        out = self._call(run)
        return [out[i].clone() for i in indices]

    def step(self, tds: Sequence[TensorDictBase], meanwhile=None) -> list[TensorDictBase]:
        """Step every env with its ``td``'s action (only the action and state keys go to the
        workers); each ``td`` gets its ``"next"`` entry, as ``env.step`` gives it.

        ``meanwhile()``, if given, runs in this thread while the workers step: after the actions
        are sent, before their answers are read (torchrl's wait on the pipes,
        :func:`.torchrl_private.before_batched_wait`). An error it raises is raised once the step
        is received (each ``td`` has its ``"next"``; the pipes stay in step); a worker that died raises
        :class:`EnvWorkerError`."""
        self._meanwhile, self._meanwhile_error = meanwhile, None
        try:
            nxt = self._step_all(tds)
            self._run_meanwhile()  # where torchrl did not wait (it always does): after the step
        finally:
            self._meanwhile = None
        out = self._stepped(tds, nxt)
        err, self._meanwhile_error = self._meanwhile_error, None
        if err is not None:
            raise err
        return out

    def _run_meanwhile(self) -> None:
        work, self._meanwhile = self._meanwhile, None
        if work is not None:
            try:
                work()
            except BaseException as err:  # noqa: BLE001 - raised after the step is received
                self._meanwhile_error = err

    def _before_wait(self) -> None:
        # the parallel env calls it after it sent a command, before it waits for the answers
        if self._meanwhile is not None:
            _tensors_by_value(False, self._reducers)  # the work sees this process's own pickling
            try:
                self._run_meanwhile()
            finally:
                _tensors_by_value(True)

    @torch.no_grad()
    def _step_all(self, tds: Sequence[TensorDictBase]) -> TensorDictBase:
        def run(env):
            keys = [*env.action_keys, *env.full_state_spec.keys(True, True)]
            inp = torch.stack([td.select(*keys, strict=False) for td in tds]).reshape(self.batch_shape)
            return env.step(inp).get("next").reshape(len(tds))

        return self._call(run)  # received fresh on each step: the envs' views of it are theirs

    @staticmethod
    def _stepped(tds: Sequence[TensorDictBase], nxt: TensorDictBase) -> list[TensorDictBase]:
        for i, td in enumerate(tds):
            td.set("next", nxt[i])
        return list(tds)

    def rand_action(self, i: int, td: TensorDictBase) -> torch.Tensor:
        return self.spec_env.rand_action(td).get("action")

    def set_seed(self, i: int, seed: int) -> None:
        """Reseed env ``i`` (after those before it): a started pool restarts its workers, which
        rebuild every env through the same seeds."""
        self.seed_lists[i].append(int(seed))
        if self.env is not None:
            self.close()

    def close(self) -> None:
        """Stop the workers (those still alive are asked to close, then terminated)."""
        parallel, self._parallel, self.env = self._parallel, None, None
        if parallel is None:
            return
        procs = []
        try:
            from .torchrl_private import batched_env_workers

            procs = list(batched_env_workers(parallel))
        except Exception:  # noqa: BLE001
            pass
        if any(not p.is_alive() for p in procs):  # a dead worker cannot answer a close: stop the others
            for p in procs:
                if p.is_alive():
                    p.kill()
        try:
            parallel.close(raise_if_closed=False)
        except Exception:  # noqa: BLE001 - closing must not hide the run's own error
            pass
        for p in procs:
            try:
                p.join(timeout=5)
                if p.is_alive():
                    p.kill()
            except ValueError:  # torchrl closed the process object: it has been joined
                pass


class WorkerEnv:
    """One env in a worker process of its own, with an env's unbatched ``reset()`` and
    ``step(td)`` (what :func:`.evaluate.run_episode` calls): a one-env :class:`WorkerEnvs`.

    ``dreamsmooth_name``, ``action_repeat`` and ``observation_spec`` are ``spec_env``'s (an env in
    this process with the same specs); it has no ``render_rgb`` (its frames are drawn in the worker).
    """

    def __init__(self, name: str, options: dict, seed: int, wrap, spec_env, step_timeout: float = 600.0,
                 start_method: str = "forkserver"):
        self.pool = WorkerEnvs(name, options, [int(seed)], 1, wrap, spec_env, step_timeout=step_timeout,
                               start_method=start_method)
        self.dreamsmooth_name = getattr(spec_env, "dreamsmooth_name", None)
        self.action_repeat = int(getattr(spec_env, "action_repeat", 1) or 1)
        self.observation_spec = spec_env.observation_spec

    def reset(self) -> TensorDictBase:
        return self.pool.reset([0])[0]

    def step(self, td: TensorDictBase) -> TensorDictBase:
        return self.pool.step([td])[0]

    def set_seed(self, seed: int) -> None:
        self.pool.set_seed(0, seed)

    def worker_processes(self) -> list:
        return self.pool.worker_processes()

    def close(self) -> None:
        self.pool.close()


#: the evaluation env's seed is the run's seed plus this (training env i: seed + i)
EVAL_SEED_OFFSET = 10_000


def eval_in_worker(workers: int | str, num_envs: int, rendered: bool = False) -> bool:
    """Whether the evaluation env steps in a worker process (:func:`make_eval_env`): where
    ``workers`` (``env.workers``, or 0 for ``env.eval_worker=false``) resolves to >= 1 for
    ``num_envs`` envs, unless the video is the env's ``render_rgb()`` (``rendered``)."""
    return not rendered and resolve_workers(workers, num_envs) >= 1


def make_eval_env(name: str, options: dict, seed: int, workers: int | str, num_envs: int, wrap, spec_env=None,
                  rendered: bool = False, step_timeout: float = 600.0):
    """The evaluation env (seed ``seed``, wrapped by ``wrap``): a :class:`WorkerEnv` in a worker
    process of its own where ``workers`` (the training envs' ``env.workers``, for ``num_envs``
    envs) resolves to >= 1, else in this process, and in this process too for a video of the
    env's ``render_rgb()`` (``rendered``). ``spec_env``: an env in this process with the wrapped
    specs (the training pool's), built when not given."""
    from .loop import make_env

    if not eval_in_worker(workers, num_envs, rendered):
        return wrap(make_env(name, options, seed))
    if spec_env is None:
        spec_env = wrap(make_env(name, options, seed))
    return WorkerEnv(name, options, seed, wrap, spec_env, step_timeout=step_timeout)
