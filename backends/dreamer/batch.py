"""DreamerV3's view of the replay: actions mapped to the model's space, and sampled windows as the
world model's batch. The buffer itself is the common one (dreamsmooth.backends.common.replay:
windows of ``batch_length`` steps of one env's stream, crossing episode ends, ``is_init`` marking
them, as the reference's chunked replay)."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

IS_INIT = "is_init"


class ActionCodec:
    """Maps env actions <-> the model's action vectors: one-hot for discrete (OneHot or Categorical
    specs), ``[-1, 1]`` for bounded continuous ones (affinely mapped to the spec's bounds)."""

    def __init__(self, action_spec):
        from torchrl.data import Categorical, OneHot

        self.spec = action_spec
        self.onehot = isinstance(action_spec, OneHot)
        self.categorical = isinstance(action_spec, Categorical)
        self.discrete = self.onehot or self.categorical
        if self.discrete:
            self.dim = int(action_spec.space.n)
        else:
            if len(action_spec.shape) != 1:
                raise ValueError(f"continuous actions must be vectors, got shape {tuple(action_spec.shape)}")
            self.dim = int(action_spec.shape[-1])
            low = getattr(action_spec.space, "low", None)
            high = getattr(action_spec.space, "high", None)
            if low is None or not torch.isfinite(low).all() or not torch.isfinite(high).all():
                low, high = -torch.ones(self.dim), torch.ones(self.dim)
            self.low, self.high = low.float(), high.float()

    def to_env(self, action: torch.Tensor) -> torch.Tensor:
        if self.onehot:
            return action.detach().round().to(self.spec.dtype)
        if self.categorical:
            return action.argmax(-1).to(self.spec.dtype).reshape(*action.shape[:-1], *self.spec.shape)
        a = action.detach().clamp(-1, 1)
        low, high = self.low.to(a.device), self.high.to(a.device)
        return (low + (a + 1) * 0.5 * (high - low)).to(self.spec.dtype)

    def to_model(self, env_action: torch.Tensor) -> torch.Tensor:
        if self.onehot:
            return env_action.float()
        if self.categorical:
            idx = env_action.reshape(*env_action.shape[: env_action.ndim - len(self.spec.shape)]).long()
            return torch.nn.functional.one_hot(idx, self.dim).float()
        low, high = self.low.to(env_action.device), self.high.to(env_action.device)
        return (2 * (env_action.float() - low) / (high - low) - 1).clamp(-1, 1)


def to_batch(td: TensorDictBase, obs_keys: list[str], codec: ActionCodec) -> dict:
    """Sampled windows ``[B, L]`` (torchrl's layout) -> the world model's batch dict: ``obs`` the
    next observations, ``obs_first`` the root ones (read at episode starts), ``action`` in the
    model's space, ``reward`` (smoothed), ``reward_raw``, ``terminated``, ``is_first``."""
    batch_size, batch_length = td.shape[:2]
    scalar = lambda x: x.reshape(batch_size, batch_length)  # noqa: E731
    return {
        "obs": {k: td.get(("next", k)) for k in obs_keys},
        "obs_first": {k: td.get(k) for k in obs_keys},
        "action": codec.to_model(td.get("action")),
        "reward": scalar(td.get(("next", "reward"))).float(),
        "reward_raw": scalar(td.get(("next", "reward_raw"), td.get(("next", "reward")))).float(),
        "terminated": scalar(td.get(("next", "terminated"))).bool(),
        "is_first": scalar(td.get(IS_INIT)).bool(),
    }
