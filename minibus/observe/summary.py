"""What a run did, collected from the bus by the supervisor: the ``--summary-json`` file.

The collector subscribes to ``homeostasis/state``, ``decision``, ``stimulus/*`` and
``action/*/command`` and keeps, per step, the well-being; it counts the actions started
and the stimulus onsets. :meth:`SummaryCollector.summary` returns a JSON-ready dict:
``steps``, ``wellbeing`` (one value per step), ``mean_wellbeing_60_N`` (N = steps),
``mean_wellbeing``, ``initial_wellbeing``, ``final_deficits``, ``actions`` (starts per
action), ``starts`` ([step, action] for each start), ``decisions`` (steps per chosen
action, ``idle`` included), ``stimuli`` (onsets per stimulus), ``onsets`` (for each
stimulus onset: its step, stimulus, action and *onset dopamine*: the dopamine of that
action's channel with the largest magnitude in the ``onset_window`` steps from the onset,
the response to the stimulus itself), ``feedback`` (count and total reward), and per step
(of the last ``window`` steps when a window is set; ``first_step`` is the first kept)
``deficits`` (per deficit) and ``running`` (the action decided, or ``idle``).
:func:`plot` draws a summary as a figure.
"""

from __future__ import annotations

import asyncio
from collections import Counter, deque

from minibus.bus import Bus, waiting
from minibus.bus.schemas import ActionCommand, Decision, Dopamine, Feedback, HomeostasisState, Stimulus


class SummaryCollector:
    def __init__(
        self,
        bus: Bus,
        stimulus_actions: dict[str, str] | None = None,
        onset_window: int = 10,
        window: int | None = None,
    ) -> None:
        """``window``: keep the per-step traces of the last ``window`` steps only (a robot
        that runs for days must not grow without bound); ``None`` keeps every step."""
        self.bus = bus
        self.window = window
        self.stimulus_actions = stimulus_actions or {}
        self.onset_window = onset_window
        self.dopamine: dict[tuple[int, str], float] = {}
        self.onsets: deque[tuple[int, str]] = deque()
        self.starts: deque[tuple[int, str]] = deque()
        self.wellbeing: dict[int, float] = {}
        self.final: HomeostasisState | None = None
        self.actions: Counter[str] = Counter()
        self.step_decisions: dict[int, str] = {}
        self.deficits: dict[int, dict[str, float]] = {}
        self.stimuli: Counter[str] = Counter()
        self.feedback_count = 0
        self.feedback_total = 0.0
        # the well-being figures of the whole run, whatever the window keeps of its traces
        self.initial: float | None = None
        self.first: int | None = None
        self._counted = -1  # the last step added to the sums (a re-sent step counts once)
        self._counted_wb = 0.0  # its well-being (a summary of fewer steps leaves it out)
        self._sum = self._sum60 = 0.0
        self._n = self._n60 = 0
        self.changed = asyncio.Event()

    def start(self) -> None:
        k = self.bus.keys
        self.bus.subscribe(k.homeostasis_state(), HomeostasisState, self._state, maxsize=1_000_000)
        self.bus.subscribe(k.decision(), Decision, self._decision, maxsize=1_000_000)
        self.bus.subscribe(k.stimulus("*"), Stimulus, self._stimulus, maxsize=1_000_000)
        self.bus.subscribe(k.action_command("*"), ActionCommand, self._command, maxsize=1_000_000)
        self.bus.subscribe(k.feedback(), Feedback, self._feedback, maxsize=1_000_000)
        self.bus.subscribe(k.dopamine("*"), Dopamine, self._dopamine, maxsize=1_000_000)

    def _feedback(self, msg: Feedback) -> None:
        self.feedback_count += 1
        self.feedback_total += msg.reward

    def _trim(self, step: int) -> None:
        cutoff = step - self.window + 1
        for trace in (self.wellbeing, self.deficits, self.step_decisions):
            while trace and next(iter(trace)) < cutoff:
                del trace[next(iter(trace))]
        while self.dopamine and next(iter(self.dopamine))[0] < cutoff - self.onset_window:
            del self.dopamine[next(iter(self.dopamine))]
        for events in (self.onsets, self.starts):
            while events and events[0][0] < cutoff:
                events.popleft()

    def _dopamine(self, msg: Dopamine) -> None:
        self.dopamine[(msg.step, msg.action)] = msg.dopamine

    def _state(self, msg: HomeostasisState) -> None:
        self.wellbeing[msg.step] = msg.wellbeing
        if msg.step > self._counted:
            wb = round(msg.wellbeing, 6)
            if self.initial is None:
                self.initial, self.first = wb, msg.step
            self._counted, self._counted_wb = msg.step, wb
            self._sum += wb
            self._n += 1
            if msg.step >= 60:
                self._sum60 += wb
                self._n60 += 1
        self.deficits[msg.step] = msg.deficits
        if self.final is None or msg.step >= self.final.step:
            self.final = msg
        if self.window is not None:
            self._trim(msg.step)
        self.changed.set()

    def _decision(self, msg: Decision) -> None:
        if not msg.preview:  # one per step (a re-sent step's decision counts once)
            self.step_decisions[msg.step] = msg.action or "idle"

    def _stimulus(self, msg: Stimulus) -> None:
        if msg.present and msg.source == "perception":
            self.stimuli[msg.name] += 1
            self.onsets.append((msg.step, msg.name))

    def _command(self, msg: ActionCommand) -> None:
        if msg.command == "start":
            self.actions[msg.action] += 1
            self.starts.append((msg.step, msg.action))

    async def wait_for_step(self, step: int, timeout: float = 2.0) -> bool:
        """Wait until the homeostasis state of ``step`` has arrived."""
        return await waiting.until(lambda: step in self.wellbeing, timeout, self.changed)

    def _onsets(self) -> list[dict]:
        out = []
        for step, stimulus in sorted(self.onsets):
            action = self.stimulus_actions.get(stimulus)
            window = [
                self.dopamine[(s, action)]
                for s in range(step, step + self.onset_window)
                if (s, action) in self.dopamine
            ]
            peak = max(window, key=abs) if window else None
            out.append(
                {
                    "step": step,
                    "stimulus": stimulus,
                    "action": action,
                    "dopamine": None if peak is None else round(peak, 6),
                }
            )
        return out

    def summary(self, steps: int, seed: int) -> dict:
        """The summary of the run's first ``steps`` steps: a run stopped early counts the steps
        it completed, not the one in flight whose state had already come."""
        done = sorted(s for s in self.wellbeing if s < steps)
        trace = [round(self.wellbeing[s], 6) for s in done]
        n, total, n60, total60 = self._n, self._sum, self._n60, self._sum60
        if self._counted >= steps:  # the step in flight (at most one: the clock completes each in turn)
            n, total = n - 1, total - self._counted_wb
            if self._counted >= 60:
                n60, total60 = n60 - 1, total60 - self._counted_wb
        last = max((s for s in self.deficits if s < steps), default=None)
        final = self.deficits[last] if last is not None else (self.final.deficits if self.final else {})
        return {
            "steps": steps,
            "seed": seed,
            "steps_recorded": len(trace),
            # the steps whose state arrived, over the whole run (the traces keep the window's)
            "steps_heard": n,
            "first_step": done[0] if done else None,
            # of the whole run (the first step heard, steps 60 on, every step), not of the window
            "initial_wellbeing": self.initial,
            f"mean_wellbeing_60_{steps}": round(total60 / n60, 6) if n60 else None,
            "mean_wellbeing": round(total / n, 6) if n else None,
            "final_deficits": {k: round(v, 6) for k, v in final.items()},
            "actions": dict(sorted(self.actions.items())),
            "decisions": dict(sorted(Counter(self.step_decisions.values()).items())),
            "starts": [[step, action] for step, action in sorted(self.starts)],
            "stimuli": dict(sorted(self.stimuli.items())),
            "onsets": self._onsets(),
            "feedback": {"count": self.feedback_count, "total": round(self.feedback_total, 6)},
            "wellbeing": trace,
            "deficits": {
                name: [round(self.deficits[s][name], 6) for s in sorted(self.deficits) if s < steps]
                for name in (self.final.deficits if self.final else {})
            },
            "running": [self.step_decisions.get(s, "idle") for s in done],
        }


def plot(summary: dict, path, action_of: dict[str, str] | None = None) -> None:
    """Well-being and deficits over the run, with the action decided at each step;
    ``action_of`` (deficit -> action) draws each action in its deficit's colour."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    first = summary.get("first_step") or 0
    steps = range(first, first + len(summary["wellbeing"]))
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(10, 5.5), sharex=True, height_ratios=[4, 1])
    colour = {}
    for i, (name, trace) in enumerate(summary["deficits"].items()):
        colour[(action_of or {}).get(name, name)] = f"C{i}"
        top.plot(steps[: len(trace)], trace, lw=1, alpha=0.8, color=f"C{i}", label=f"{name} deficit")
    top.plot(steps, summary["wellbeing"], color="black", lw=2, label="well-being")
    mean_key = f"mean_wellbeing_60_{summary['steps']}"
    if summary.get(mean_key) is not None:
        top.axhline(
            summary[mean_key],
            color="black",
            ls=":",
            lw=1,
            label=f"mean over steps 60-{summary['steps']}: {summary[mean_key]:.1f}",
        )
    top.set_ylim(0, 100)
    top.set_ylabel("level (0-100)")
    top.legend(loc="lower right", fontsize=8, ncol=2)
    top.set_title(f"Mini over {summary['steps']} steps (seed {summary['seed']})")
    ran = {a for a in summary["running"] if a != "idle"}
    actions = [a for a in colour if a in ran] + sorted(ran - set(colour))
    lanes = {a: i for i, a in enumerate(actions)}
    for a in actions:
        xs = [s for s, r in zip(steps, summary["running"]) if r == a]
        bottom.scatter(xs, [lanes[a]] * len(xs), marker="|", s=80, color=colour.get(a, "grey"))
    bottom.set_yticks(range(len(actions)), actions)
    bottom.set_ylim(-0.5, max(len(actions), 1) - 0.5)
    bottom.set_xlabel("step")
    bottom.set_ylabel("action")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
