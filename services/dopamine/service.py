"""Dopamine engine service: the model of docs/model.md §2-6, learning online.

Purpose
    Steps :class:`minibus.model.dopamine.DopamineEngine` once per step on what came in.
Subscribes
    ``perception``, ``homeostasis/state`` and ``user/profile`` (latest), ``feedback`` and
    ``action/*/status`` (FIFO), ``stimulus/*`` (FIFO, real-time previews).
Publishes
    ``motivation`` every step (phase VALUE), then ``dopamine/<action>`` for every action;
    in real time also a ``motivation`` preview as soon as a stimulus appears or goes.
State
    The engine (learned gains, traces), checkpointed in ``<state_dir>`` (:class:`DopamineService`).
Failure
    A missing, corrupt or mismatched model file stops the service (no restart); feedback
    beyond ``trust.feedback_rate`` is rejected; a failed last checkpoint fails the run."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from pydantic import Field

from minibus.bus.schemas import (
    ActionStatus,
    Dopamine,
    Feedback,
    HomeostasisState,
    Motivation,
    Perception,
    Stimulus,
    Tick,
    UserProfile,
)
from minibus.errors import ModelFileError
from minibus.model import persistence
from minibus.model.config import ModelConfig
from minibus.model.dopamine import DopamineEngine
from minibus.service import Phase, Pub, QoS, Service, ServiceConfig, Sub, WorkLost, derived


class DopamineConfig(ServiceConfig):
    learning: bool = True
    checkpoint_every: int = Field(30, ge=1, description="steps between checkpoints")
    checkpoint_keep: int = Field(3, ge=1, description="good checkpoints kept (the newest and older ones)")
    model: str | None = Field(None, description="model file to start from (the run's --model wins)")
    feedback_action: str | None = Field(
        None,
        description="action credited with feedback when none runs "
        "(default: the action of the stimulus a presence device perceives)",
    )
    #: the model sections (processes, homeostasis, dopamine, arbiter, users: the engine,
    #: its .npz and its users' β are all of them)
    sections: ModelConfig | None = derived(None, "the model sections of the robot spec")
    user_stimulus: str | None = derived(None, "the stimulus a presence device perceives (the user there)")

    @classmethod
    def from_spec(cls, spec, params) -> DopamineConfig:
        config = super().from_spec(spec, params)
        model = spec.require_model()
        fb, user = config.feedback_action, spec.user_stimulus  # the stimulus a presence device (camera) perceives
        if fb is None and user in model.stimulus_names:
            fb = model.action_names[model.stimulus_names.index(user)]
        if fb is not None and fb not in model.action_names:
            raise ValueError(
                "feedback_action", f"feedback_action {fb!r} is not an action ({', '.join(model.action_names)})"
            )
        return config.model_copy(update={"sections": model, "feedback_action": fb, "user_stimulus": user})


class DopamineService(Service):
    """Steps the engine with what the robot perceives, its deficits, the reductions its
    actions achieved and the user's feedback, and publishes every motivation's dopamine.

    ``motivation`` is published first (phase VALUE: the arbiter's step starts when it
    arrives), then ``dopamine/<action>`` for every action (telemetry for observers).

    Learned knowledge (the learned gain vectors) is saved atomically to
    ``<state_dir>/dopamine.npz`` every ``checkpoint_every`` steps and on stop, never with
    non-finite weights, keeping the ``checkpoint_keep - 1`` previous ones
    (``dopamine.1.npz``, ...), and fsync'ed, but for a temporary state directory
    (``minibus up --sim`` without ``--state``, run option ``temporary_state``: it is deleted
    when the run ends). At start the service removes the temporary files of killed saves
    and resumes from the newest good checkpoint (a corrupt or non-finite newer one is
    skipped with a warning naming it), else from the run's ``--model`` file, else it
    starts fresh.

    Failure: a missing, corrupt or mismatched model file stops the service with one clear
    line (no restart: it would not help). Feedback beyond ``trust.feedback_rate`` a second
    per source is rejected, and a step's reward stays within ``±trust.max_reward``. If the
    last checkpoint of a run fails, the run fails and says why (``WorkLost``), so it does
    not end as if the robot's learning were saved. Feedback arriving with no action to
    credit goes to ``feedback_action`` (default: the action of the user stimulus).
    """

    Config = DopamineConfig
    phase = Phase.VALUE

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        cfg = self.model = self.config.sections
        self.engine = DopamineEngine(cfg, learning=self.config.learning)
        self.actions, self.stimuli, self.deficit_names = cfg.action_names, cfg.stimulus_names, cfg.deficit_names
        self.feedback_action = self.config.feedback_action
        run = self.ctx.run  # where the robot's state lives, the model to start from
        self.checkpoint = Path(run.state_dir) / "dopamine.npz" if run.state_dir else None
        self.model_path = run.model or self.config.model
        self.perceived = np.zeros(len(self.actions), dtype=bool)
        self.preview_perceived: np.ndarray | None = None  # stimuli seen since the last frame
        self.homeostasis: HomeostasisState | None = None
        self.feedback = 0.0
        self.beta = np.full(len(self.actions), cfg.users.default_beta)
        self.status: dict[str, str] = {}
        self.ended = np.zeros(len(self.actions), dtype=bool)
        self.resumed_from: str | None = None
        self.last_motivation: Motivation | None = None
        self.checkpoint_error: str | None = None  # the last save's failure, None once one succeeds

    def publications(self) -> list[Pub]:
        return [*(Pub(self.keys.dopamine(a), Dopamine) for a in self.actions), Pub(self.keys.motivation(), Motivation)]

    def subscriptions(self) -> list[Sub]:
        k = self.keys
        return [
            Sub(k.perception(), Perception, self.on_perception, QoS.STATE),
            Sub(k.homeostasis_state(), HomeostasisState, self.on_homeostasis, QoS.STATE),
            # feedback enters the robot here (perception's touches, or injected): its one rate limit
            Sub(k.feedback(), Feedback, self.on_feedback, QoS.COMMANDS.limited("feedback")),
            Sub(k.user_profile(), UserProfile, self.on_profile, QoS.STATE),
            Sub(k.action_status("*"), ActionStatus, self.on_status, QoS.COMMANDS),
            # injected stimuli are limited where they enter, by perception; what they make
            # here (previews) by the arbiter, on its own input
            Sub(k.stimulus("*"), Stimulus, self.on_stimulus, QoS.COMMANDS),
        ]

    async def on_start(self) -> None:
        path, resume = None, False
        if self.checkpoint is not None:
            for stale in persistence.clean_stale(self.checkpoint):
                self.log.warning("stale_temp_removed", path=str(stale))
            # ModelFileError if no checkpoint is good: one clear line, no restart
            path, skipped = persistence.load_latest(self.checkpoint, self.engine, self.config.checkpoint_keep)
            for bad, reason in skipped:
                self.log.warning("checkpoint_skipped", path=str(bad), reason=reason, using=str(path))
                print(
                    f"minibus: warning: {bad} is unusable ({reason}); resuming from {path}", file=sys.stderr, flush=True
                )
            resume = path is not None
        if path is None and self.model_path is not None:
            path = self.model_path
            persistence.load_into(path, self.engine)
        if path is not None:
            self.resumed_from = str(path)
            self.log.info(
                "model_loaded", path=str(path), resumed=resume, w_sum=round(float(np.abs(self.engine.w).sum()), 6)
            )

    async def on_stop(self) -> None:
        self.save()
        if self.checkpoint_error is not None:  # the run's end must not claim it was saved
            raise WorkLost(f"what the robot learned could not be saved: {self.checkpoint_error}")

    def save(self) -> None:
        if self.checkpoint is not None and self.engine.learning:
            try:
                self.checkpoint.parent.mkdir(parents=True, exist_ok=True)
                # a temporary state directory (deleted when the run ends) needs no fsync
                persistence.save(
                    self.checkpoint,
                    self.engine,
                    keep=self.config.checkpoint_keep,
                    durable=not self.ctx.run.temporary_state,
                )
                self.checkpoint_error = None
            except (OSError, ModelFileError) as exc:  # the previous checkpoint is intact (atomic save)
                self.bus.stats.errors += 1
                self.checkpoint_error = str(exc)
                self.log.error("checkpoint_failed", path=str(self.checkpoint), reason=str(exc))

    # -- inputs ----------------------------------------------------------------------------
    def on_perception(self, msg: Perception) -> None:
        self.perceived = np.array([msg.present.get(s, False) for s in self.stimuli])
        self.preview_perceived = None  # the step's frame supersedes the previews

    def on_homeostasis(self, msg: HomeostasisState) -> None:
        self.homeostasis = msg

    def on_feedback(self, msg: Feedback) -> None:
        bound = self.trust.max_reward  # a step's reward stays within the bound of one message
        self.feedback = min(bound, max(-bound, self.feedback + msg.reward))

    def on_profile(self, msg: UserProfile) -> None:
        default = self.model.users.default_beta
        self.beta = np.array([msg.beta.get(s, default) for s in self.stimuli])

    def on_status(self, msg: ActionStatus) -> None:
        was = self.status.get(msg.action)
        self.status[msg.action] = msg.state
        if was in ("running", "paused") and msg.state in ("stopped", "finished", "idle"):
            self.ended[self.actions.index(msg.action)] = True

    def on_stimulus(self, msg: Stimulus) -> None:
        """Real time: a stimulus appeared or went: publish the motivations it makes now."""
        if self.sim or self.homeostasis is None:
            return
        i = self.stimuli.index(msg.name)
        if self.preview_perceived is None:
            self.preview_perceived = self.perceived.copy()
        if self.preview_perceived[i] == msg.present:
            return
        self.preview_perceived[i] = msg.present
        self.publish(
            self.keys.motivation(), self._motivation(self.preview_perceived.copy(), self.homeostasis, preview=True)
        )

    # -- one step ----------------------------------------------------------------------------
    def _deficits(self, msg: HomeostasisState, field: str) -> np.ndarray:
        values = getattr(msg, field) or msg.deficits
        return np.array([values[d] for d in self.deficit_names])

    def _motivation(
        self,
        perceived: np.ndarray,
        state: HomeostasisState,
        preview: bool,
        step: int | None = None,
        t: float | None = None,
    ) -> Motivation:
        deficits = self._deficits(state, "deficits")
        M, cand, untried = self.engine.motivation(deficits, perceived)
        antic = self.engine.anticipation(deficits)
        return Motivation(
            step=state.step if step is None else step,
            t=state.t if t is None else t,
            intensities={a: float(M[i]) for i, a in enumerate(self.actions) if perceived[i]},
            candidates=[a for i, a in enumerate(self.actions) if cand[i]],
            untried=[a for i, a in enumerate(self.actions) if untried[i]],
            anticipation={a: float(x) for a, x in zip(self.actions, antic)},
            deficits=dict(state.deficits),
            preview=preview,
        )

    def on_repeat(self, step: int) -> None:
        """The clock re-sent this step's tick: the arbiter may not have had its motivation."""
        if self.last_motivation is not None and self.last_motivation.step == step:
            self.publish(self.keys.motivation(), self.last_motivation)

    def on_tick(self, tick: Tick) -> None:
        state = self.homeostasis
        if state is None:  # homeostasis has not spoken yet: nothing to feel, but the arbiter waits
            self.last_motivation = Motivation(step=tick.step, t=tick.t, intensities={})
            self.publish(self.keys.motivation(), self.last_motivation)
            return
        before = self._deficits(state, "before")
        reduction = np.array([state.reductions.get(d, 0.0) for d in self.deficit_names])
        external = np.zeros(len(self.actions))
        if self.feedback:
            credit = state.action or self.feedback_action
            if credit is not None:
                external[self.actions.index(credit)] = self.feedback
        self.feedback = 0.0
        running = np.array([self.status.get(a) == "running" for a in self.actions])
        ended = self.ended | (~self.perceived & ~running)
        self.ended = np.zeros_like(self.ended)
        tel = self.engine.step(
            self.perceived, before, reduction=reduction, external=external, beta=self.beta, ended=ended
        )
        # the motivation first: the arbiter's step (and the phase's chain) waits for it,
        # while the per-action telemetry only goes to observers (the run's summary, recorders)
        self.last_motivation = self._motivation(self.perceived, state, False, tick.step, tick.t)
        self.publish(self.keys.motivation(), self.last_motivation)
        situation = [d for d in self.deficit_names if d in state.active]
        for i, action in enumerate(self.actions):
            self.publish(
                self.keys.dopamine(action),
                Dopamine(
                    action=action,
                    step=tick.step,
                    t=tick.t,
                    situation=situation,
                    dopamine=float(tel.dreg[i]),
                    expected_reward=float(tel.v[i]),
                    value=float(tel.V[i]),
                    reward_dopamine=float(tel.dvr[i]),
                    pleasure=float(tel.p[i]),
                    phi=float(tel.phi[i]),
                    live=bool(tel.live[i]),
                ),
            )
        if tick.step % self.config.checkpoint_every == self.config.checkpoint_every - 1:
            self.save()
