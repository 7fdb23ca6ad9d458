"""Demonstration episodes for the loop's replay: loaded from an earlier run or a file, inserted
through the replay's :class:`dreamsmooth.RewardSmoothing` transform like any collected episode.

An agent asks for demonstrations with the attribute ``demo_source = DemoSource(path, count)``
(MBPO's ``algo.demos`` / ``algo.num_demos``); the loop then, before its first collection and only
when it does not resume, calls :func:`load` (the ``count`` episodes with the highest *raw* return),
sizes the replay for them (:func:`entries_needed`), writes them with :func:`insert` and, if the
agent has ``observe_demonstrations(batch)``, hands it every inserted transition once
(``[N, 1]`` in the layout of ``update``'s batches, rewards smoothed). A resumed run finds them in
its own replay log.

Sources (``path``):

* **a run directory of this project** (any backend; it has ``checkpoint/`` and ``replay_log/``):
  its newest intact checkpoint's replay (:mod:`.checkpoint` verifies it; nothing in that directory
  is written or deleted). Every complete episode (its reset entry, then consecutive steps up to one
  marked done) is an episode; raw rewards are ``("next", "reward_raw")`` (``("next", "reward")``
  where the run stored no raw copy, i.e. it did not smooth). An episode a resumed run cut (stored
  as truncated) counts too. Actions are as that run stored them: the wrapped env's, in [-1, 1] for
  TD-MPC2 and MBPO on envs whose bounds differ (:mod:`.actions`). A pixel run that recorded its
  env's state (``env.record_state=true``, :mod:`.record_state`) gives its ``("next", "state")``
  as ``"observation"``: the state observations a state agent (MBPO) reads.
* **a file** ``*.pt`` (``torch.save``) holding a list of episodes, each a dict of tensors or numpy
  arrays, ``T`` steps:

  ==================== ================== =====================================================
  key                  shape / dtype      meaning
  ==================== ================== =====================================================
  ``<obs key>``        ``[T + 1, *obs]``  each observation key the agent stores (MBPO:
                                          ``"observation"``), the reset observation first
  ``action``           ``[T, *action]``   the action taken at each step (the agent's env units)
  ``reward``           ``[T]``            the **raw** reward of each step (smoothed on insertion)
  ``terminated``       ``[T]`` bool       optional (default all False); a True ends the episode
  ``reward_source``    ``[T]`` int        optional (default 0): which sparse reward fired
  ==================== ================== =====================================================

  The last step is stored as done (truncated unless terminated). The file is read with
  ``torch.load(weights_only=True)`` (:mod:`.safe_load`): tensors, numpy arrays of plain dtypes,
  lists, dicts, numbers; a file holding any other type is refused
  (:class:`~.safe_load.UnsafeFileError`, a ``ValueError`` naming the file and the type), and nothing
  in it runs.

Inserted entries follow :mod:`.collect`'s layout exactly (keys, dtypes and shapes from the env's
specs), in their own replay stream ``stream_id = num_envs`` (after the envs' streams), with episode
ids from :data:`DEMO_EPISODE_OFFSET`, so they never join an env's episode.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import LazyTensorStorage, ReplayBuffer

from . import checkpoint, safe_load
from .agent import IS_INIT
from .record_state import STATE_KEY
from .replay import EPISODE_KEY, RESET_ID_OFFSET, RESET_KEY, STEP_KEY, STREAM_KEY, TRAJ_KEY, stored_transitions
from .replay_log import LIST_FILE, ReplayLog

#: episode ids of demonstration episodes start here (the stepper counts from 0)
DEMO_EPISODE_OFFSET = 2**40
BUFFER = "replay"


@dataclasses.dataclass(frozen=True)
class DemoSource:
    """Where demonstrations come from (a run dir or a ``.pt`` file) and how many to take."""

    path: str
    count: int

    def __post_init__(self):
        if int(self.count) < 1:
            raise ValueError(f"the number of demonstrations (algo.num_demos) must be >= 1, got {self.count}")


# ---------------------------------------------------------------------------- loading
class _StoredReplay:
    """A read-only copy of a run's stored replay, filled by :func:`.checkpoint.load` (``loads``)."""

    def __init__(self, run_dir: pathlib.Path):
        self.run_dir = run_dir
        self.data: TensorDictBase | None = None

    def loads(self, path) -> None:
        listing = json.loads((pathlib.Path(path) / LIST_FILE).read_text())
        rb = ReplayBuffer(storage=LazyTensorStorage(max(int(listing["held"]), 1)))
        ReplayLog(rb, self.run_dir / "replay_log").loads(path)  # read only: never dumps() or prune()
        self.data = rb.storage.get(torch.arange(len(rb))) if len(rb) else None

    def reset(self) -> None:
        self.data = None


def stored_replay(run_dir) -> TensorDictBase:
    """Every entry of the replay of ``run_dir``'s newest intact checkpoint (read only), in storage
    order; ``ValueError`` if it has none."""
    run_dir = pathlib.Path(run_dir)
    stored = _StoredReplay(run_dir)
    if checkpoint.load(run_dir, buffers={BUFFER: stored}) is None or stored.data is None:
        raise ValueError(f"demonstrations: {run_dir} holds no checkpoint with a stored replay")
    return stored.data


def observation_sources(keys, obs_keys, where) -> dict[str, str]:
    """``{obs key: stored key}``: each of ``obs_keys`` from the entries' ``("next", ...)`` ``keys``,
    ``"observation"`` from the recorded :data:`~.record_state.STATE_KEY` where only that is stored;
    ``ValueError`` naming ``where``, the missing keys and ``env.record_state=true`` otherwise."""
    keys = set(keys)
    sources = {k: k if k in keys else STATE_KEY if k == "observation" and STATE_KEY in keys else None
               for k in obs_keys}
    missing = [k for k, v in sources.items() if v is None]
    if missing:
        have = sorted(k for k in keys if k not in ("reward", "reward_raw", "done", "terminated", "truncated",
                                                   "reward_source"))
        raise ValueError(f"demonstrations: {where} has no observation {missing} (it stores {have}); use a run on "
                         "the state variant of the env, or a pixel run that recorded its state "
                         "(env.record_state=true)")
    return sources


def _from_run(run_dir: pathlib.Path, obs_keys) -> list[dict]:
    data = stored_replay(run_dir)
    sources = observation_sources(data["next"].keys(), obs_keys, f"the replay of {run_dir}")
    order = torch.argsort(data.get(STREAM_KEY).reshape(-1) * (2**40) + data.get(STEP_KEY).reshape(-1))
    data = data[order]
    raw_key = ("next", "reward_raw") if ("next", "reward_raw") in data.keys(True) else ("next", "reward")
    stream, step = data.get(STREAM_KEY).reshape(-1).tolist(), data.get(STEP_KEY).reshape(-1).tolist()
    reset = data.get(RESET_KEY).reshape(-1).tolist()
    done = data.get(("next", "done")).reshape(len(data), -1).any(-1).tolist()
    n, episodes = len(data), []
    for start in (i for i in range(n) if reset[i]):
        end = start + 1  # the steps after the reset entry, consecutive in the same stream, up to a done one
        while (end < n and not reset[end] and stream[end] == stream[start] and step[end] == step[end - 1] + 1
               and not done[end]):
            end += 1
        if end >= n or reset[end] or not done[end] or stream[end] != stream[start] or step[end] != step[end - 1] + 1:
            continue  # incomplete: cut by the buffer's end or the replay's overwrite
        episodes.append(episode_from_entries(data[start:end + 1], obs_keys, raw_key, sources))
    return episodes


def episode_from_entries(entries: TensorDictBase, obs_keys, raw_key=("next", "reward"),
                         sources: dict | None = None) -> dict:
    """One complete episode in the replay layout, ``[T + 1]`` entries (its reset entry, then its
    ``T`` steps in order), as a dict of the file format (module docstring). ``raw_key`` holds the
    raw rewards (``("next", "reward_raw")`` in a smoothing run's replay); ``sources``: the stored
    key of each of ``obs_keys`` (:func:`observation_sources`; default: the same key)."""
    steps = entries[1:]
    src = {k: k for k in obs_keys} | dict(sources or {})
    ep = {k: torch.cat([entries[0].get(("next", src[k])).unsqueeze(0), steps.get(("next", src[k]))])
          for k in obs_keys}
    ep.update(action=steps.get("action"), reward=steps.get(raw_key).reshape(-1),
              terminated=steps.get(("next", "terminated")).reshape(len(steps), -1).any(-1))
    if ("next", "reward_source") in steps.keys(True):
        ep["reward_source"] = steps.get(("next", "reward_source")).reshape(-1)
    return ep


def episode_from_steps(steps: TensorDictBase, obs_keys, sources: dict | None = None) -> dict:
    """One episode of ``T`` steps in torchrl's layout (root observations and ``("next", ...)``,
    e.g. :func:`.evaluate.run_episode`'s greedy episodes, raw rewards) as a dict of the file format;
    ``sources`` as in :func:`episode_from_entries`."""
    src = {k: k for k in obs_keys} | dict(sources or {})
    ep = {k: torch.cat([steps[0].get(src[k]).unsqueeze(0), steps.get(("next", src[k]))]) for k in obs_keys}
    ep.update(action=steps.get("action"), reward=steps.get(("next", "reward")).reshape(-1),
              terminated=steps.get(("next", "terminated")).reshape(len(steps), -1).any(-1))
    if ("next", "reward_source") in steps.keys(True):
        ep["reward_source"] = steps.get(("next", "reward_source")).reshape(-1)
    return ep


def save(path, episodes: list[dict]) -> pathlib.Path:
    """Write ``episodes`` (dicts of the file format) to ``path`` (a ``.pt`` file, replaced
    atomically) for ``algo.demos=<path>``."""
    path = pathlib.Path(path).expanduser()
    if path.suffix != ".pt":
        raise ValueError(f"demonstrations: the file must end in .pt, got {str(path)!r}")
    if not episodes:
        raise ValueError("demonstrations: no episode to save")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save([{k: torch.as_tensor(v).clone() for k, v in ep.items()} for ep in episodes], tmp)
    tmp.replace(path)
    return path


def _from_file(path: pathlib.Path, obs_keys) -> list[dict]:
    try:
        raw = safe_load.load(path, map_location="cpu", what="demonstrations file")
    except safe_load.UnsafeFileError:
        raise
    except Exception as e:  # noqa: BLE001 - name the file
        raise ValueError(f"demonstrations: {path} cannot be loaded with torch.load ({type(e).__name__}: {e})") from e
    if isinstance(raw, dict):
        raw = [raw]
    if not isinstance(raw, (list, tuple)) or not raw:
        raise ValueError(f"demonstrations: {path} must hold a non-empty list of episode dicts, got {type(raw).__name__}")
    episodes = []
    for i, ep in enumerate(raw):
        need = [*obs_keys, "action", "reward"]
        if not isinstance(ep, dict) or any(k not in ep for k in need):
            have = sorted(ep) if isinstance(ep, dict) else type(ep).__name__
            raise ValueError(f"demonstrations: episode {i} of {path} needs the keys {need} "
                             f"(optional: terminated, reward_source); it has {have}")
        ep = {k: torch.as_tensor(v) for k, v in ep.items()}
        T = int(ep["reward"].reshape(-1).shape[0])
        for k in obs_keys:
            if ep[k].shape[0] != T + 1:
                raise ValueError(f"demonstrations: episode {i} of {path}: {k!r} needs T + 1 = {T + 1} rows (the reset "
                                 f"observation first) for its {T} rewards, got {ep[k].shape[0]}")
        if ep["action"].shape[0] != T or T == 0:
            raise ValueError(f"demonstrations: episode {i} of {path}: 'action' needs T = {T} rows (T >= 1), "
                             f"got {ep['action'].shape[0]}")
        ep["reward"] = ep["reward"].reshape(-1)
        ep["terminated"] = ep.get("terminated", torch.zeros(T, dtype=torch.bool)).reshape(-1).bool()
        episodes.append(ep)
    return episodes


def load(source: DemoSource, obs_keys) -> list[dict]:
    """The ``source.count`` episodes with the highest raw return (fewer if the source has fewer;
    ties in source order), each a dict as in the file format of the module docstring."""
    path = pathlib.Path(source.path).expanduser()
    if path.is_dir():
        episodes = _from_run(path, list(obs_keys))
    elif path.is_file():
        episodes = _from_file(path, list(obs_keys))
    else:
        raise ValueError(f"demonstrations: {path} is neither a run directory nor a .pt file of episodes "
                         "(benchmarks/export_demos.py writes one from a run)")
    if not episodes:
        raise ValueError(f"demonstrations: {path} holds no complete episode")
    returns = torch.tensor([float(ep["reward"].double().sum()) for ep in episodes])
    best = torch.sort(torch.argsort(-returns, stable=True)[: int(source.count)]).values
    return [episodes[i] for i in best.tolist()]


def entries_needed(episodes: list[dict]) -> int:
    """Replay entries the episodes take (``T + 1`` each: a reset entry and ``T`` steps)."""
    return sum(int(ep["reward"].shape[0]) + 1 for ep in episodes)


def raw_return(ep: dict) -> float:
    return float(ep["reward"].double().sum())


# ---------------------------------------------------------------------------- inserting
def _template(env, obs_keys) -> TensorDict:
    """One zero entry with the keys, dtypes and shapes the stepper stores for ``env``."""
    nxt = env.full_done_spec.zero()
    nxt.update(env.full_reward_spec.zero())
    for k in obs_keys:
        nxt.set(k, env.observation_spec[k].zero())
    if "reward_source" in env.observation_spec.keys():
        nxt.set("reward_source", env.observation_spec["reward_source"].zero())
    entry = TensorDict({"action": env.full_action_spec[env.action_key].zero(), IS_INIT: torch.tensor([False]),
                        RESET_KEY: torch.tensor([False]), "next": nxt}, [])
    for k in (STREAM_KEY, STEP_KEY, TRAJ_KEY, EPISODE_KEY):
        entry.set(k, torch.tensor(0, dtype=torch.long))
    return entry


def episode_entries(ep: dict, template: TensorDict, obs_keys, stream: int, first_step: int,
                    episode_id: int) -> TensorDict:
    """The ``[T + 1]`` replay entries of one episode (reset entry first), raw rewards."""
    T = int(ep["reward"].shape[0])
    td = template.expand(T + 1).clone()
    nxt = td.get("next")
    for k in obs_keys:
        nxt.set(k, ep[k].to(nxt.get(k).dtype).reshape(nxt.get(k).shape))
    act = td.get("action")
    act[1:] = ep["action"].to(act.dtype).reshape(act[1:].shape)
    rew = nxt.get("reward")
    rew[1:] = ep["reward"].to(rew.dtype).reshape(rew[1:].shape)
    term = ep["terminated"].reshape(-1).bool()
    end = torch.zeros(T + 1, dtype=torch.bool)
    end[0], end[-1] = True, True  # the reset entry is its own one-step episode, as the stepper writes it
    for k, v in (("done", end), ("terminated", torch.cat([torch.tensor([False]), term])),
                 ("truncated", end & ~torch.cat([torch.tensor([False]), term]))):
        if k in nxt.keys():
            nxt.set(k, v.reshape(-1, *([1] * (nxt.get(k).ndim - 1))).expand_as(nxt.get(k)).clone())
    if "reward_source" in nxt.keys() and "reward_source" in ep:
        src = nxt.get("reward_source")
        src[1:] = ep["reward_source"].to(src.dtype).reshape(src[1:].shape)
    td.get(IS_INIT)[1] = True  # obs_t of the first step is the reset observation
    td.get(RESET_KEY)[0] = True
    td.set(STREAM_KEY, torch.full((T + 1,), stream, dtype=torch.long))
    td.set(STEP_KEY, torch.arange(first_step, first_step + T + 1, dtype=torch.long))
    td.set(EPISODE_KEY, torch.full((T + 1,), episode_id, dtype=torch.long))
    traj = torch.full((T + 1,), episode_id, dtype=torch.long)
    traj[0] = RESET_ID_OFFSET + episode_id
    td.set(TRAJ_KEY, traj)
    return td


def insert(rb, env, episodes: list[dict], obs_keys, stream: int) -> TensorDictBase:
    """Write ``episodes`` into ``rb`` (through its smoothing transform) in replay stream ``stream``;
    returns their transitions ``[N, 1]`` as ``update`` receives them (smoothed rewards), read back
    from the storage. ``rb`` must hold nothing yet (the demos come first)."""
    if len(rb):
        raise ValueError("demonstrations go into an empty replay (they are inserted before collection)")
    template = _template(env, obs_keys)
    step = 0
    for i, ep in enumerate(episodes):
        td = episode_entries(ep, template, obs_keys, stream, step, DEMO_EPISODE_OFFSET + i)
        rb.extend(td)
        step += len(td)
    if len(rb) != step:
        raise RuntimeError(f"demonstrations: {step} entries written but the replay holds {len(rb)} "
                           "(the smoothing transform kept some back: an episode did not end)")
    return stored_transitions(rb, obs_keys)
