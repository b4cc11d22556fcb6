"""Habituation φ (paper §3.3, Eq. 11, after Seitz et al.; docs/model.md).

For ``memory_window`` (30 s) after a reward the robot remembers the stimulus that led to
it: a new onset of the same stimulus inside that window is congruent (``phi_congruent``,
0.75), one of another stimulus inconsistent (``phi_inconsistent``, 0.5). Two processes are
trained side by side with their deficits held active; then, learning off, three episodes
(``congruent``, ``inconsistent``, ``control`` outside the window) measure the tested
action's dopamine peak at a repeated onset over its peak at the first exposure.

Output (metrics): each condition's ratio, the same for the motivation, the pleasure left
at the onset, and the same episodes by a robot without the memory (how far the protocol
isolates φ). Pass: every ratio within ``tolerance`` of the paper's factor (1 for the
control); with φ = 1 the experiment fails. The protocol in full is in :func:`run`'s
docstring.
"""

from __future__ import annotations

import copy

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from minibus.errors import ConfigError
from minibus.experiments.common import Result, process_index
from minibus.experiments.selection import PEAK_WINDOW
from minibus.model.config import ModelConfig
from minibus.model.dopamine import DopamineEngine, record_delays
from minibus.model.trials import run_trials

CONDITIONS = ("congruent", "inconsistent", "control")


class HabituationParams(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    train_rounds: int = Field(150, ge=0)
    process: str = "feeding"
    other: str = "moisturising"
    deficit: float = Field(40.0, ge=0.0, le=100.0)
    stimulus_time: float = Field(70.0, ge=0.0)
    reward_time: float = Field(290.0, gt=0.0)
    train_duration: float = Field(400.0, gt=0.0)
    repeat_gap: float = Field(29.0, ge=0.0)
    control_gap: float = Field(60.0, ge=0.0)
    expected_congruent: float = Field(0.75, gt=0.0)
    expected_inconsistent: float = Field(0.5, gt=0.0)
    tolerance: float = Field(0.05, ge=0.0)
    min_response: float = Field(0.5, ge=0.0)


def _episode(engine: DopamineEngine, first: int, tested: int, d: np.ndarray, st: int, rt: int, gap: int) -> dict:
    """Pairing of action ``first`` over [st, rt], then ``tested`` from rt + gap on."""
    cfg = engine.config
    A = engine.A
    thr = cfg.homeostasis.activation_threshold
    effect = np.array([p.effect for p in cfg.processes])
    delay = rt - st
    on2 = rt + gap
    rt2 = on2 + delay
    steps = rt2 + int(round(PEAK_WINDOW / cfg.dopamine.dt))
    engine.reset_episode()
    engine.learning = False
    dreg = np.zeros((steps, A))
    v = np.zeros((steps, A))
    motivation = np.zeros((steps, A))
    pleasure = np.zeros((steps, A))
    zeros = np.zeros(A)
    for i in range(steps):
        perceived = np.zeros(A, dtype=bool)
        if st <= i <= rt:
            perceived[first] = True
        if on2 <= i <= rt2:
            perceived[tested] = True
        red = zeros
        ended = np.zeros(A, dtype=bool)
        for a, at in ((first, rt), (tested, rt2)):
            if i == at:
                red = red.copy()
                red[a] = min(effect[a], d[a]) if d[a] > thr else 0.0
                ended[a] = True
        tel = engine.step(perceived, d, red, None, None, ended)
        dreg[i] = tel.dreg
        v[i] = tel.v
        motivation[i] = tel.motivation
        pleasure[i] = tel.p
    dt = cfg.dopamine.dt
    return {
        "t": np.arange(steps) * dt,
        "dreg": dreg,
        "v": v,
        "motivation": motivation,
        "pleasure": pleasure,
        "st": st * dt,
        "rt": rt * dt,
        "onset": on2 * dt,
        "rt2": rt2 * dt,
        "first": first,
        "tested": tested,
    }


def _peak(ep: dict, start: float, a: int) -> float:
    t = ep["t"]
    win = (t >= start) & (t < start + PEAK_WINDOW)
    return float(ep["dreg"][win, a].max())


def train(engine: DopamineEngine, actions: list[int], d: np.ndarray, params: HabituationParams, progress=None) -> None:
    """Train the channels of ``actions`` in the situation of ``d`` side by side."""
    cfg = engine.config
    prm = cfg.dopamine
    dt = prm.dt
    thr = cfg.homeostasis.activation_threshold
    effect = np.array([p.effect for p in cfg.processes])
    S = engine.situation(d)
    ch = np.array([S * engine.A + a for a in actions])
    red = np.array([min(effect[a], d[a]) if d[a] > thr else 0.0 for a in actions])
    rew = red * (1.0 + d[actions] / prm.vmax)
    st, rt = int(round(params.stimulus_time / dt)), int(round(params.reward_time / dt))
    steps = int(round(params.train_duration / dt))
    w_flat = engine.w.reshape(-1, engine.K)
    B = len(actions)
    for r in range(params.train_rounds):
        out = run_trials(
            w_flat[ch],
            np.full(B, st),
            np.full(B, rt),
            rew,
            rew,
            steps,
            prm,
            learn=True,
            tail=int(round(PEAK_WINDOW / dt)),
            closed_form=True,
        )
        w_flat[ch] = out.ws
        paid = rew != 0
        if paid.any():
            record_delays(engine.delay_mean.reshape(-1), engine.delay_count.reshape(-1), ch[paid], out.delays[paid])
        if progress is not None:
            progress.update(r + 1)


def run(config: ModelConfig, params: HabituationParams, rng: np.random.Generator, progress=None) -> Result:
    """Runs the experiment.

    The paper's second addition to DopAct: for ``memory_window`` (30 s) after a reward the
    robot remembers the stimulus that led to it; a new onset of the *same* stimulus inside
    that window is congruent and its dopamine is scaled by ``phi_congruent`` (0.75), an onset
    of *another* stimulus inside it is inconsistent (``phi_inconsistent``, 0.5).

    Protocol. Two processes (``process``, the tested one, and ``other``) have their deficits
    held at ``deficit`` (both active, the rest inactive, as in the paper's held-deficit
    protocols). Their two channels are first trained side by side for ``train_rounds`` rounds
    (stimulus at ``stimulus_time``, reward, one application of the action's effect weighted
    by γ, at ``reward_time``), so the tested stimulus has a learned onset response. Then,
    with learning off, three test episodes step the engine one second at a time:

    ``congruent``     the tested stimulus–reward pairing, then the same stimulus again
                      ``repeat_gap`` s after the reward (inside the memory window), paired
                      with its reward ``reward_time − stimulus_time`` s later;
    ``inconsistent``  the other process's pairing first, then the tested stimulus
                      ``repeat_gap`` s after that reward;
    ``control``       as congruent, the repeat ``control_gap`` s after the reward (outside).

    The measured *ratio* of a condition is the tested action's dopamine peak (max δreg in
    [onset, onset + 40 s)) at the repeated onset divided by its peak at the *first exposure*
    (the tested stimulus's onset at ``stimulus_time`` in the congruent episode, when nothing
    is in the memory). That reference contains no φ, so the ratio is a measurement: it equals
    φ only if nothing but φ makes the repeated onset differ from the first. The default
    protocol is chosen so that this holds for a robot without φ: the first reward's pleasure
    (Eq. 8, ``Δd·s·γ`` = 1.4 at deficit 40, falling by ``k`` = 0.05 a second) has decayed 28 s
    after the reward, and the repeat comes at 29 s, inside the 30 s memory.
    ``pleasure_at_onset`` reports what is left of it at the repeated onset. With a shorter
    ``repeat_gap`` (10 s) the pleasure is still there and the congruent ratio is 0.85, not
    0.75. ``motivation_ratio`` is the same ratio for the arbiter's motivation at the onset.

    Each episode is also run by a robot without the reward memory (``memory_window = 0``,
    so φ = 1) on the same knowledge and inputs: ``peak_without_memory``, and
    ``ratio_without_memory`` (that peak over the first exposure's) says how far the protocol
    isolates φ: 1.00 with the default protocol, 1.12 with ``repeat_gap`` 10 (the pleasure),
    where a repeated stimulus would release more dopamine than the first one without φ.

    Pass: every ratio within ``tolerance`` (0.05) of the paper's factor
    (``expected_congruent`` 0.75, ``expected_inconsistent`` 0.5, and 1 for the control), with
    a first-exposure peak of at least ``min_response``. With ``--set
    dopamine.phi_congruent=1 --set dopamine.phi_inconsistent=1`` the ratios are about 1 and
    the experiment fails.
    """
    if not params.stimulus_time < params.reward_time <= params.train_duration:
        raise ConfigError("habituation: need stimulus_time < reward_time <= train_duration")
    a = process_index(config, params.process)
    b = process_index(config, params.other)
    if a == b:
        raise ConfigError("habituation: process and other must be different processes")
    d = np.zeros(config.n)
    d[[a, b]] = params.deficit
    engine = DopamineEngine(config)
    train(engine, [a, b], d, params, progress)
    forgetful_cfg = config.model_copy(update={"dopamine": config.dopamine.model_copy(update={"memory_window": 0.0})})
    dt = config.dopamine.dt
    st, rt = int(round(params.stimulus_time / dt)), int(round(params.reward_time / dt))
    gaps = {"congruent": params.repeat_gap, "inconsistent": params.repeat_gap, "control": params.control_gap}
    firsts = {"congruent": a, "inconsistent": b, "control": a}
    expected = {"congruent": params.expected_congruent, "inconsistent": params.expected_inconsistent, "control": 1.0}
    metrics: dict = {
        "expected": expected,
        "memory_window": config.dopamine.memory_window,
        "phi": {"congruent": config.dopamine.phi_congruent, "inconsistent": config.dopamine.phi_inconsistent},
    }
    curves: dict = {}
    first_peak = first_motivation = None
    ok_all = True
    for name in CONDITIONS:
        gap = int(round(gaps[name] / dt))
        robot = copy.deepcopy(engine)
        forgetful = DopamineEngine(forgetful_cfg)
        forgetful.set_knowledge(engine.w, engine.delay_mean, engine.delay_count)
        ep = _episode(robot, firsts[name], a, d, st, rt, gap)
        ep0 = _episode(forgetful, firsts[name], a, d, st, rt, gap)
        if first_peak is None:  # the congruent episode's first exposure (memory empty)
            first_peak = _peak(ep, ep["st"], a)
            first_motivation = float(ep["motivation"][st, a])
        peak = _peak(ep, ep["onset"], a)
        peak0 = _peak(ep0, ep0["onset"], a)
        i_on = int(round(ep["onset"] / dt))
        m, m0 = float(ep["motivation"][i_on, a]), float(ep0["motivation"][i_on, a])
        ratio = peak / first_peak if first_peak != 0 else float("nan")
        ok = bool(first_peak >= params.min_response and abs(ratio - expected[name]) <= params.tolerance)
        ok_all &= ok
        metrics[name] = {
            "onset": ep["onset"],
            "gap": gap * dt,
            "peak": peak,
            "ratio": ratio,
            "peak_without_memory": peak0,
            "ratio_without_memory": peak0 / first_peak if first_peak != 0 else float("nan"),
            "pleasure_at_onset": float(ep0["pleasure"][i_on, a]),
            "motivation": m,
            "motivation_without_memory": m0,
            "motivation_ratio": m / first_motivation if first_motivation else float("nan"),
            "pass": ok,
        }
        curves[name] = {"with": ep, "without": ep0}
    metrics["first_exposure_peak"] = first_peak
    metrics["first_exposure_motivation"] = first_motivation
    metrics["pass"] = ok_all
    series = {"curves": curves, "names": config.action_names, "window": config.dopamine.memory_window}
    return Result("habituation", metrics, series, engine)
