"""``env.record_state=true``: a pixel run stores the env's state vector beside the pixels it
trains on, without the agent seeing it (the state observations that MBPO's demonstrations need,
paper Table 3: episodes of a trained pixel DreamerV3 policy, replayed from states). On benchmarks/run.py's
command line: ``env.record_state=true`` (``conf/config.yaml``: false).

The env is built with ``with_state=True`` (the families with a state vector: DMC, Hand, RoboDesk,
Meta-World, Spike) and its ``"observation"`` entry is renamed :data:`STATE_KEY` (``"state"``,
float32 ``[state_dim]``, the same vector the state variant of the env observes). No agent reads
that key (DreamerV3 skips it, the TD-MPCs read ``"pixels"``); the stepper stores it as
``("next", "state")`` of every entry, the reset entry included (:mod:`.collect`), so a run's
replay holds each episode's ``T + 1`` states. :mod:`.demos` reads them as ``"observation"``.
"""

from __future__ import annotations

from torchrl.envs import RenameTransform, TransformedEnv

#: the replay key of the recorded state vector (an ``("next", STATE_KEY)`` entry of every step)
STATE_KEY = "state"
#: the key of ``make_env``'s options that asks for it (taken by :func:`split_options`)
OPTION = "record_state"


def split_options(options: dict) -> tuple[dict, bool]:
    """``(env options, record_state)``: ``options`` without :data:`OPTION`, and its value (a
    bool; anything else raises ``ValueError`` naming ``env.record_state``)."""
    options = dict(options or {})
    record = options.pop(OPTION, False)
    if not isinstance(record, bool):
        raise ValueError(f"env.record_state: expected true or false, got {record!r}")
    if record:
        if options.get("with_state") is False:
            raise ValueError("env.record_state=true records the env's state vector: it cannot be combined "
                             "with env.options.with_state=false")
        options["with_state"] = True
    return options, record


def recording(env, name: str = "env"):
    """``env`` (built with ``with_state=True``) with its ``"observation"`` renamed :data:`STATE_KEY`.

    Raises ``ValueError`` for an env without pixels (a state env's replay already holds its state
    as ``"observation"``) or without a state vector."""
    keys = set(env.observation_spec.keys())
    if STATE_KEY in keys:
        raise ValueError(f"env.record_state: {name} already has an observation {STATE_KEY!r}")
    if "pixels" not in keys:
        raise ValueError(f"env.record_state=true is for pixel envs; {name} observes {sorted(map(str, keys))} "
                         "(a state env's replay already holds its state observation: export from it as is)")
    if "observation" not in keys:
        raise ValueError(f"env.record_state: {name} has no state vector (its observations are "
                         f"{sorted(map(str, keys))}); the families with one: DMC, Hand, RoboDesk, Meta-World, Spike")
    return TransformedEnv(env, RenameTransform(in_keys=["observation"], out_keys=[STATE_KEY]))
