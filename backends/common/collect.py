"""Collection: ``len(envs)`` envs stepped in lockstep, one batched ``agent.act`` per step.

``envs``: an env pool of :mod:`.env_pool` (in this process, or in worker processes: the stored
steps are the same), or a list of envs (an :class:`~.env_pool.InProcessEnvs`). Each lockstep
step resets the envs whose episode ended (only those), chooses the actions, then steps all envs
at once; while they step, this process stores the step before and, with ``collect(between=...)``
(the loop's ``env.overlap``), runs ``between`` (updates).

A plain ``env.step`` loop rather than torchrl's ``Collector``: the agents are recurrent (DreamerV3's
RSSM state, TD-MPC's warm-started MPPI mean) and their state lives here, per env, between chunks;
and the loop's counters must be exact for resuming. Random actions (one draw per env and step, as
torchrl's collector draws them: ``env.rand_action``) replace the policy before learning starts.

What is stored: each observation once (see :mod:`.replay`). A step keeps only its *next*
observation (``("next", obs)``), and each episode begins with one *reset entry* holding the reset
observation as its ``("next", obs)`` (the reference's layout: one reset step per episode, reward 0);
the root observation of a step is the next observation of the entry before it in the same stream,
rebuilt at sampling time (:func:`.replay.transitions`).

Each env is one replay *stream* (``stream_id`` = its index); every entry gets the stream's entry
counter (``stream_step``) and its episode's id (``episode_id``); both continue across resumes
(:meth:`EnvStepper.state_dict`). A reset entry is its own one-step episode for the smoothing
transform (``("collector", "traj_ids")`` = :data:`.replay.RESET_ID_OFFSET` + episode id, done, reward
0): the episodes' smoothed rewards are exactly what they are without it.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs.utils import step_mdp

from dreamsmooth import RewardSmoother

from .agent import IS_INIT, LoopClock
from .env_pool import InProcessEnvs
from .record_state import STATE_KEY
from .replay import EPISODE_KEY, RESET_ID_OFFSET, RESET_KEY, STEP_KEY, STREAM_KEY, TRAJ_KEY

#: ``("next", k)`` entries stored for every step besides the observations (``STATE_KEY``: where the
#: env records its state, env.record_state, record_state.py).
NEXT_KEYS = ("reward", "done", "terminated", "truncated", "reward_source", STATE_KEY)


def observation_batch(tds: list[TensorDictBase], obs_keys, is_init: torch.Tensor, device) -> TensorDict:
    """The ``[B]`` TensorDict ``act`` receives: the observation keys and ``is_init`` [B, 1]."""
    data = {k: torch.stack([td.get(k) for td in tds]) for k in obs_keys}
    data[IS_INIT] = is_init.reshape(-1, 1)
    return TensorDict(data, batch_size=[len(tds)]).to(device, non_blocking=True)


def _flag(value: bool) -> torch.Tensor:
    return torch.tensor([value])


class EnvStepper:
    """Steps ``envs`` in lockstep with ``agent``; keeps the agent's state and each env's episode.

    ``collect(n)`` returns, per env, the entries of its ``n`` steps (a ``[m]`` TensorDict, ``m``
    = ``n`` plus one reset entry per episode that began) and the episodes that finished, each
    ``{"return": raw return, "return_smoothed": smoother's return, "length": steps}``, plus
    ``"last_step"``: ``{k: nested list}`` of the episode's last ``("next", k)`` for each of
    ``episode_keys`` the env writes (e.g. Crafter's ``achievements``, for ``train/score``).
    ``clock``: the loop's :class:`~.agent.LoopClock`, ticked ``len(envs)`` agent steps after each
    lockstep step, so the agent's clock is current inside a chunk.
    """

    def __init__(self, envs, agent, obs_keys, smoother: RewardSmoother, clock: LoopClock | None = None,
                 episode_keys=()):
        self.envs = envs if hasattr(envs, "spec_env") else InProcessEnvs(envs)
        self.agent, self.obs_keys, self.smoother = agent, list(obs_keys), smoother
        self.clock = clock
        self.episode_keys = tuple(episode_keys)
        n = len(self.envs)
        self.tds: list[TensorDictBase | None] = [None] * n
        self.state = agent.initial_state(n)
        self.is_init = torch.ones(n, dtype=torch.bool)
        self.ep_rewards: list[list[float]] = [[] for _ in range(n)]
        self.traj = [-1] * n
        self.stream_steps = [0] * n
        self.next_traj = 0
        self.keep = ["action", IS_INIT, RESET_KEY, STREAM_KEY, STEP_KEY, TRAJ_KEY, EPISODE_KEY,
                     *[("next", k) for k in self.obs_keys], *[("next", k) for k in NEXT_KEYS]]

    def state_dict(self) -> dict:
        return {"stream_steps": list(self.stream_steps), "next_traj": self.next_traj}

    def load_state_dict(self, state: dict) -> None:
        if len(state["stream_steps"]) != len(self.envs):
            raise ValueError(f"the checkpoint was written with num_envs={len(state['stream_steps'])}, "
                             f"not {len(self.envs)}")
        self.stream_steps = [int(x) for x in state["stream_steps"]]
        self.next_traj = int(state["next_traj"])

    def _ids(self, i: int, entry: TensorDictBase, traj: int) -> None:
        entry.set(STREAM_KEY, torch.tensor(i, dtype=torch.long))
        entry.set(STEP_KEY, torch.tensor(self.stream_steps[i], dtype=torch.long))
        entry.set(TRAJ_KEY, torch.tensor(traj, dtype=torch.long))
        entry.set(EPISODE_KEY, torch.tensor(self.traj[i], dtype=torch.long))
        self.stream_steps[i] += 1

    def _reset_entry(self, i: int, td: TensorDictBase) -> TensorDictBase:
        """Env ``i`` was reset to ``td`` (:meth:`_begin_episodes`): its episode's bookkeeping starts
        and its reset entry is returned."""
        env = self.envs.spec_env
        self.ep_rewards[i] = []
        self.traj[i] = self.next_traj
        self.next_traj += 1
        nxt = env.full_done_spec.zero()
        nxt.update(env.full_reward_spec.zero())
        for k in ("done", "truncated"):
            if k in nxt.keys():
                nxt.set(k, torch.ones_like(nxt.get(k)))
        for k in self.obs_keys:
            nxt.set(k, td.get(k))
        if STATE_KEY in td.keys():  # env.record_state: the reset state too
            nxt.set(STATE_KEY, td.get(STATE_KEY))
        if "reward_source" in env.observation_spec.keys():
            nxt.set("reward_source", env.observation_spec["reward_source"].zero())
        entry = TensorDict({"action": env.full_action_spec[env.action_key].zero(), IS_INIT: _flag(False),
                            RESET_KEY: _flag(True), "next": nxt}, [])
        self._ids(i, entry, RESET_ID_OFFSET + self.traj[i])
        return entry.select(*self.keep, strict=False)

    def _begin_episodes(self) -> list[tuple[int, TensorDictBase]]:
        """Reset the envs whose episode ended (only those): what the next action needs (their
        observation, ``is_init``). Their bookkeeping and reset entries follow in :meth:`_store`,
        after the entries of the step before."""
        ended = [i for i in range(len(self.envs)) if self.tds[i] is None]
        if not ended:
            return []
        resets = list(zip(ended, self.envs.reset(ended)))
        for i, td in resets:
            self.tds[i] = td
            self.is_init[i] = True
        return resets

    def _actions(self, random_policy: bool) -> None:
        """The next lockstep step's actions, written into each env's TensorDict."""
        if random_policy:
            actions = [self.envs.rand_action(i, td) for i, td in enumerate(self.tds)]
        else:
            obs = observation_batch(self.tds, self.obs_keys, self.is_init, self.agent.device)
            action, self.state = self.agent.act(obs, self.state, explore=True)
            actions = list(action.to("cpu").unbind(0))
        for i, td in enumerate(self.tds):
            td.set("action", actions[i])
            td.set(IS_INIT, self.is_init[i].reshape(1).clone())
            td.set(RESET_KEY, _flag(False))

    def _advance(self, stepped: list[TensorDictBase]) -> list[TensorDictBase]:
        """What the next action needs from a received step: each env's next TensorDict, or ``None``
        where its episode ended (reset before the next step). Returns ``stepped``, whose entries
        :meth:`_store` writes later."""
        for i, td in enumerate(stepped):
            self.is_init[i] = False
            self.tds[i] = None if bool(td.get(("next", "done")).any()) else step_mdp(td, exclude_action=True)
        return stepped

    def _store(self, stepped, resets, entries: list[list[TensorDictBase]], finished: list[dict]) -> None:
        """The bookkeeping of a received step (``stepped``, after :meth:`_advance`; ``None``: none):
        its entries, ids, episode returns; then the reset entries of the envs reset after it
        (``resets`` of :meth:`_begin_episodes`), in each env's stream order."""
        for i, td in enumerate(stepped or ()):
            entry = td.select(*self.keep, strict=False).clone()
            self._ids(i, entry, self.traj[i])
            entries[i].append(entry)
            self.ep_rewards[i].append(float(td.get(("next", "reward")).sum()))
            if bool(td.get(("next", "done")).any()):
                raw = np.asarray(self.ep_rewards[i], dtype=np.float64)
                finished.append({"return": float(raw.sum()), "length": len(raw),
                                 "return_smoothed": float(np.sum(self.smoother(raw))),
                                 "last_step": {k: td.get(("next", k)).tolist() for k in self.episode_keys
                                               if ("next", k) in td.keys(True)}})
        for i, td in resets:
            entries[i].append(self._reset_entry(i, td))

    @torch.no_grad()
    def collect(self, n: int, random_policy: bool, should_stop=None,
                between=None) -> tuple[list[TensorDictBase], list[dict]]:
        """``should_stop()``, if given, is asked after each lockstep step; ``True`` ends the chunk
        there (fewer than ``n`` steps: count the non-reset entries returned).

        ``between(steps_left)``, if given, runs at each lockstep step while the envs step (with
        gradients on), with the number of lockstep steps left including this one (``n`` at the
        first): the envs' ``step(tds, meanwhile=...)`` runs it after the actions are sent and
        before the answers are read. Envs in worker processes step during it; envs in this
        process step after it: the same steps and the same order either way.

        Each lockstep step sends its actions first, then stores the entries of the step before
        (in the same ``meanwhile``, before ``between``): only the resets and the actions wait for
        the step before, and the workers step while this process stores."""
        entries: list[list[TensorDictBase]] = [[] for _ in range(len(self.envs))]
        finished: list[dict] = []
        stepped = None  # the step received last, not stored yet
        for t in range(n):
            resets = self._begin_episodes()
            self._actions(random_policy)

            def meanwhile(before=stepped, resets=resets, steps_left=n - t) -> None:
                self._store(before, resets, entries, finished)
                if between is not None:
                    with torch.enable_grad():
                        between(steps_left)

            stepped = self._advance(self.envs.step(self.tds, meanwhile=meanwhile))
            if self.clock is not None:
                self.clock.tick(len(self.envs))
            if should_stop is not None and should_stop():
                break
        self._store(stepped, [], entries, finished)
        return [torch.stack(e, 0) for e in entries if e], finished
