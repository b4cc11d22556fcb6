"""An action's lifecycle, bus-free.

States: ``idle`` → ``running`` (start) ⇄ ``paused`` (pause/resume) → ``stopped`` (stop)
or ``finished`` (its deficit reached 0) → ``idle`` on the next step. A running action
reports its effect (the deficit it reduces and by how much per step); homeostasis applies
it. Commands that make no sense in the current state (resume while idle) are ignored and
counted, never raised.
"""

from __future__ import annotations

from dataclasses import dataclass

TRANSITIONS = {
    ("idle", "start"): "running",
    ("stopped", "start"): "running",
    ("finished", "start"): "running",
    ("running", "pause"): "paused",
    ("paused", "resume"): "running",
    ("running", "stop"): "stopped",
    ("paused", "stop"): "stopped",
}


@dataclass
class Lifecycle:
    state: str = "idle"
    ignored: int = 0
    steps_run: int = 0

    def command(self, command: str) -> bool:
        nxt = TRANSITIONS.get((self.state, command))
        if nxt is None:
            if not (self.state == "running" and command in ("start", "resume")):
                self.ignored += 1
            return False
        self.state = nxt
        return True

    def step(self, deficit: float) -> str:
        """The state to report this step (``finished`` once the deficit is 0)."""
        if self.state in ("stopped", "finished"):
            self.state = "idle"
        elif self.state == "running":
            if deficit <= 0:
                self.state = "finished"
            else:
                self.steps_run += 1
        return self.state
