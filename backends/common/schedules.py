"""When the loop does something, as small checkpointable objects (danijar/dreamerv3's
``embodied.when.Every`` / ``when.Ratio``, written for this loop).

Both count in agent steps and keep their state in :meth:`state_dict`, so a resumed run evaluates,
checkpoints and updates exactly where the uninterrupted run would have.
"""

from __future__ import annotations


class Every:
    """Fires once each time the step counter passes a multiple of ``every`` (``every <= 0``: never).

    ``Every(100)(0) == False``, ``(99) == False``, ``(100) == True``, ``(150) == False``,
    ``(350) == True`` (once, however many multiples were passed).
    """

    def __init__(self, every: int):
        self.every = int(every)
        self.next = self.every

    def __call__(self, step: int) -> bool:
        if self.every <= 0 or step < self.next:
            return False
        while self.next <= step:
            self.next += self.every
        return True

    def state_dict(self) -> dict:
        return {"every": self.every, "next": self.next}

    def load_state_dict(self, state: dict) -> None:
        # a resumed run may change the period: the next event is re-derived from the old one
        if int(state["every"]) == self.every:
            self.next = int(state["next"])
        else:
            self.next = (int(state["next"]) - int(state["every"])) + self.every


class Ratio:
    """Updates owed for new agent steps: ``ratio`` updates per step, fractions carried over.

    ``r = Ratio(0.25); r(8) == 2; r(3) == 0; r(3) == 1`` (0.75, then 1.5 owed). With ``burst > 0``
    the first call instead pays that one-off burst (TD-MPC's pre-training updates) and owes
    nothing for that call's steps.

    Each call also adds its count to :attr:`owed`, the updates not yet run; the loop runs them one
    by one, calling :meth:`paid` after each, so a run stopped in the middle of a burst keeps the
    rest in its checkpoint (:meth:`state_dict`) and a resumed run runs them first.
    """

    def __init__(self, ratio: float, burst: int = 0):
        if ratio < 0:
            raise ValueError(f"update ratio must be >= 0, got {ratio}")
        if burst < 0:
            raise ValueError(f"burst (pre-training updates) must be >= 0, got {burst}")
        self.ratio, self.burst = float(ratio), int(burst)
        self.debt = 0.0
        self.started = False
        self.owed = 0

    def __call__(self, new_steps: int) -> int:
        """How many updates to run now for ``new_steps`` agent steps (also added to :attr:`owed`)."""
        if not self.started:
            self.started = True
            if self.burst:
                self.owed += self.burst
                return self.burst
        self.debt += self.ratio * new_steps
        n = int(self.debt)
        self.debt -= n
        self.owed += n
        return n

    def paid(self) -> None:
        """One owed update has run."""
        if self.owed <= 0:
            raise RuntimeError("Ratio.paid: no update is owed")
        self.owed -= 1

    def state_dict(self) -> dict:
        return {"debt": self.debt, "started": self.started, "owed": self.owed}

    def load_state_dict(self, state: dict) -> None:
        self.debt, self.started = float(state["debt"]), bool(state["started"])
        self.owed = int(state.get("owed", 0))  # checkpoints written before a burst could be cut: none
