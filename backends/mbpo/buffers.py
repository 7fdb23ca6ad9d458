"""The agent-side transition buffers of MBPO and the rollout-length schedule.

* :class:`TransitionBuffer`: a circular buffer of flat transitions (``observation``, ``action``,
  ``reward``, ``next_observation``, ``terminated``), allocated lazily, growing by doubling up to its
  capacity, resizable (keeping the newest), checkpointed with its filled part only.
* The agent holds two: the *real* buffer (every transition the loop's replay writes, handed over
  once each by the loop's ``observe`` hook; ``("next", "reward")`` already smoothed) for model
  training and rollout start states, and the *model* buffer of model rollouts (the model's own
  reward predictions, never passed through smoothing).
"""

from __future__ import annotations

import torch

FIELDS = ("observation", "action", "reward", "next_observation", "terminated")


def rollout_length(schedule, epoch: float) -> int:
    """MBPO's linear rollout-length schedule ``[min_epoch, max_epoch, min_length, max_length]``:
    ``min_length`` up to ``min_epoch``, then linear in the epoch up to ``max_length`` at
    ``max_epoch``, constant after; truncated to an int (as jannerm/mbpo does)."""
    min_epoch, max_epoch, min_len, max_len = schedule
    if epoch <= min_epoch:
        y = float(min_len)
    else:
        dx = min((epoch - min_epoch) / max(max_epoch - min_epoch, 1e-12), 1.0)
        y = dx * (max_len - min_len) + min_len
    return int(y)


def model_buffer_capacity(rollout_batch_size: int, length: int, epoch_length: int, train_every: int,
                          retain_epochs: int) -> int:
    """Model transitions made in ``retain_epochs`` epochs: ``rollout_batch_size`` starts every
    ``train_every`` steps, ``length`` steps each (jannerm/mbpo's model pool size)."""
    per_epoch = rollout_batch_size * max(1, epoch_length // max(train_every, 1)) * max(length, 1)
    return int(max(retain_epochs, 1) * per_epoch)


class TransitionBuffer:
    """Circular buffer of flat transitions on ``device`` (see the module docstring)."""

    def __init__(self, capacity: int, obs_dim: int, action_dim: int, device):
        self.capacity, self.obs_dim, self.action_dim = int(capacity), int(obs_dim), int(action_dim)
        self.device = torch.device(device)
        self.data: dict[str, torch.Tensor] = {}
        self.size, self.cursor = 0, 0

    def _dims(self):
        return {"observation": (self.obs_dim, torch.float32), "action": (self.action_dim, torch.float32),
                "reward": (1, torch.float32), "next_observation": (self.obs_dim, torch.float32),
                "terminated": (1, torch.bool)}

    def _alloc(self, n: int) -> None:
        new = {k: torch.zeros(n, d, dtype=t, device=self.device) for k, (d, t) in self._dims().items()}
        if self.data:
            ordered = self._ordered()
            for k in new:
                new[k][: self.size] = ordered[k]
        self.data, self.cursor = new, self.size % n if n else 0

    def _allocated(self) -> int:
        return self.data["reward"].shape[0] if self.data else 0

    def _ordered(self) -> dict[str, torch.Tensor]:
        """The stored transitions oldest first."""
        if self.size < self._allocated():
            return {k: v[: self.size] for k, v in self.data.items()}
        return {k: torch.cat([v[self.cursor:], v[: self.cursor]]) for k, v in self.data.items()}

    def __len__(self) -> int:
        return self.size

    def add(self, **items: torch.Tensor) -> None:
        n = items["observation"].shape[0]
        if n == 0:
            return
        if n > self.capacity:  # only the newest fit
            items = {k: v[-self.capacity:] for k, v in items.items()}
            n = self.capacity
        if self.size + n > self._allocated() and self._allocated() < self.capacity:
            want = max(self.size + n, 2 * self._allocated(), 1024)
            self._alloc(min(want, self.capacity))
        idx = (self.cursor + torch.arange(n, device=self.device)) % self._allocated()
        for k in FIELDS:
            self.data[k][idx] = items[k].reshape(n, -1).to(self.data[k].dtype)
        self.cursor = (self.cursor + n) % self._allocated()
        self.size = min(self.size + n, self._allocated())

    def sample(self, n: int) -> dict[str, torch.Tensor]:
        idx = torch.randint(self.size, (int(n),), device=self.device)
        return {k: v[idx] for k, v in self.data.items()}

    def all(self) -> dict[str, torch.Tensor]:
        return self._ordered() if self.data else {}

    def resize(self, capacity: int) -> None:
        """New capacity, keeping the newest transitions that fit."""
        capacity = int(capacity)
        if capacity == self.capacity:
            return
        ordered = self._ordered() if self.data else None
        self.capacity, self.data, self.size, self.cursor = capacity, {}, 0, 0
        if ordered is not None:
            self.add(**ordered)

    def state_dict(self) -> dict:
        return {"capacity": self.capacity, "data": {k: v.clone() for k, v in self.all().items()}}

    def load_state_dict(self, state: dict) -> None:
        self.capacity, self.data, self.size, self.cursor = int(state["capacity"]), {}, 0, 0
        if state["data"]:
            self.add(**{k: v.to(self.device) for k, v in state["data"].items()})

