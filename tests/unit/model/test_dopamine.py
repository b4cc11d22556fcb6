"""The dopamine engine (docs/model.md §2-6): one step of each update, computed by hand."""

import numpy as np
import pytest

from minibus.experiments.common import held_deficits, run_trial
from minibus.model.config import load_model_config
from minibus.model.dopamine import DopamineEngine
from minibus.model.trials import run_trials

EAT, DRINK, PLAY = 1, 2, 3
ETA = 0.995


def engine(*overrides):
    return DopamineEngine(load_model_config(overrides=list(overrides)))


def hungry():
    return np.array([0.0, 50.0, 0.0, 0.0])  # situation {hunger} = 0b0010


def see(*actions):
    p = np.zeros(4, dtype=bool)
    p[list(actions)] = True
    return p


def test_onset_step_and_the_step_after():
    eng = engine("dopamine.trace_decay=step", "dopamine.trace_input=unit")  # the numbers below
    eng.w[2, EAT, 0] = 2.0
    # t=0, onset: x = e_0, V = 2, v = 0 + 1/20 (2 - 0) = 0.1, eps = 0 + 2 - 0 = 2,
    # dvr = 0 + 1/2 (2 - 0) = 1, e = 0.75*0 + x(-1) = 0 -> w unchanged, p = 0, dreg = 1
    tel = eng.step(see(EAT), hungry())
    assert tel.V[EAT] == 2.0 and tel.v[EAT] == pytest.approx(0.1)
    assert tel.dvr[EAT] == pytest.approx(1.0) and tel.dreg[EAT] == pytest.approx(1.0)
    assert tel.live[EAT] and not tel.live[DRINK] and eng.w[2, EAT, 0] == 2.0
    # t=1: V = 2, v = 0.1 + 0.05 (2 - 0.1) = 0.195, eps = 2 - 2 = 0, dvr = 1 + 0.5 (0 - 1)
    # = 0.5, e = x(0) = e_0, w_0 += 0.03 * 0.5 * 1 -> 2.015, dreg = 0.5 * eta^1
    tel = eng.step(see(EAT), hungry())
    assert tel.v[EAT] == pytest.approx(0.195)
    assert tel.dvr[EAT] == pytest.approx(0.5)
    assert eng.state.e[EAT, 0] == pytest.approx(1.0)
    assert eng.w[2, EAT, 0] == pytest.approx(2.015)
    assert tel.dreg[EAT] == pytest.approx(0.5 * ETA)
    # t=2: V(2) reads the updated w (2.015) and V(1) = 2 was kept: eps = 0.015,
    # dvr = 0.5 + 0.5 (0.015 - 0.5) = 0.2575, e_0 = 0.75 + 1 = 1.75
    tel = eng.step(see(EAT), hungry())
    assert tel.V[EAT] == pytest.approx(2.015)
    assert tel.dvr[EAT] == pytest.approx(0.2575)
    assert eng.w[2, EAT, 0] == pytest.approx(2.015 + 0.03 * 0.2575 * 1.75)


def test_the_trace_keeps_lambda_per_microstate_by_default():
    eng = engine()
    lam = 0.75 ** (1 / 20)  # λ per 20 s microstate, per 1 s step
    g = 0.5  # x(t-1) enters with dt/τδ (Eq. 7)
    assert eng.params.lam_step == pytest.approx(lam) and eng.params.trace_gain == g
    for _ in range(22):  # t = 0..21: x(0..19) = e_0, x(20), x(21) = e_1
        eng.step(see(EAT), hungry())
    # e(21) = λs e(20) + g x(20): e_0 = g λs Σ_{j<20} λs^j, e_1 = g
    e0 = g * sum(lam**j for j in range(20)) * lam
    assert eng.state.e[EAT, 0] == pytest.approx(e0)
    assert eng.state.e[EAT, 1] == pytest.approx(g)
    # after a whole microstate e_0 has lost a factor λ = 0.75, not 0.75**20
    for _ in range(19):
        eng.step(see(EAT), hungry())
    assert eng.state.e[EAT, 0] / e0 == pytest.approx(0.75 / lam)
    step = engine("dopamine.trace_decay=step", "dopamine.trace_input=unit")
    for _ in range(22):
        step.step(see(EAT), hungry())
    assert step.state.e[EAT, 0] == pytest.approx(sum(0.75**j for j in range(20)) * 0.75)


def test_microstate_index_advances_every_micro_t():
    eng = engine()
    eng.w[2, EAT, :3] = [1.0, 2.0, 3.0]
    eng.learning = False
    V = [eng.step(see(EAT), hungry()).V[EAT] for _ in range(41)]
    assert V[0] == V[19] == 1.0 and V[20] == V[39] == 2.0 and V[40] == 3.0


def reward_round(eng, reward_at=3):
    """Onset of eat at t=0, eating (hunger 50 -> 40) at t=reward_at."""
    tels = []
    for t in range(reward_at + 1):
        red = np.array([0.0, 10.0 if t == reward_at else 0.0, 0.0, 0.0])
        tels.append(eng.step(see(EAT), hungry(), reduction=red))
    return tels


def test_reward_step_literal_trace_end():
    eng = engine("dopamine.trace_end=reward", "dopamine.trace_decay=step", "dopamine.trace_input=unit")
    tel = reward_round(eng)[-1]
    # r = 10 * gamma = 10 * (1 + 50/100) = 15; x(3) = 0 so V = 0; eps = 15; dvr = 7.5
    # e = 0.75 * 1.75 + 1 = 2.3125 -> w_0 += 0.03 * 7.5 * 2.3125; p = 10 * 0.1 * 1.5 * 1
    assert tel.V[EAT] == 0.0 and not tel.live[EAT]
    assert tel.dvr[EAT] == pytest.approx(7.5)
    assert eng.w[2, EAT, 0] == pytest.approx(0.03 * 7.5 * 2.3125)
    assert tel.p[EAT] == pytest.approx(1.5)
    assert tel.dreg[EAT] == pytest.approx((7.5 + 1.5) * ETA**3)
    assert eng.delay_count[2, EAT] == 1 and eng.delay_mean[2, EAT] == 3.0


def test_reward_step_default_trace_runs_on():
    eng = engine("dopamine.trace_decay=step", "dopamine.trace_input=unit", "dopamine.reward_closes_microstate=false")
    tel = reward_round(eng)[-1]
    assert tel.live[EAT] and tel.dvr[EAT] == pytest.approx(7.5)
    tel = eng.step(np.zeros(4, bool), hungry())
    # the trace still reads w_0, now 0.52..., so V(4) - V(3) = w_0 - 0
    assert tel.live[EAT] and tel.V[EAT] == pytest.approx(0.03 * 7.5 * 2.3125)


def test_pleasure_rises_with_the_reduction_and_decays_linearly():
    eng = engine("dopamine.trace_end=reward")
    reward_round(eng)
    ps = [eng.step(np.zeros(4, bool), hungry()).p[EAT] for _ in range(40)]
    assert ps[0] == pytest.approx(1.45) and ps[9] == pytest.approx(1.0)
    assert ps[29] == pytest.approx(0.0, abs=1e-12) and min(ps) == 0.0


def test_user_preference_scales_pleasure_only():
    eng = engine("dopamine.trace_end=reward")
    eng.step(see(EAT), hungry())
    tel = eng.step(see(EAT), hungry(), reduction=np.array([0, 10.0, 0, 0]), beta=2.0)
    assert tel.p[EAT] == pytest.approx(3.0) and tel.dvr[EAT] == pytest.approx(7.5)


def test_external_reward_is_signed_and_gives_no_pleasure():
    eng = engine()
    eng.step(see(PLAY), np.array([0, 0, 0, 50.0]))
    tel = eng.step(see(PLAY), np.array([0, 0, 0, 50.0]), external=np.array([0, 0, 0, -4.0]))
    assert tel.dvr[PLAY] == pytest.approx(-2.0) and tel.p[PLAY] == 0.0
    assert tel.dreg[PLAY] == pytest.approx(-2.0 * ETA)


def test_time_discount_freezes_at_the_reward():
    eng = engine()
    reward_round(eng, reward_at=5)
    discounts = [eng.step(np.zeros(4, bool), hungry()).discount[EAT] for _ in range(10)]
    assert discounts == pytest.approx([ETA**5] * 10)


def test_habituation_congruent_inconsistent_and_forgotten():
    eng = engine("dopamine.trace_end=reward")
    reward_round(eng)  # reward of eat (broccoli) at t=3
    off = np.zeros(4, dtype=bool)
    for _ in range(6):
        eng.step(off, hungry())  # t=4..9
    tel = eng.step(see(EAT), hungry())  # t=10: broccoli again, 7 s after its reward
    assert tel.phi[EAT] == 0.75
    tel = eng.step(see(EAT, DRINK), hungry())  # t=11: water, 8 s after a broccoli reward
    assert tel.phi[DRINK] == 0.5
    while eng.t < 40:
        eng.step(see(EAT, DRINK), hungry())
    tel = eng.step(see(EAT, DRINK, PLAY), hungry())  # t=40 > 3 + 30
    assert tel.phi[PLAY] == 1.0


def test_learning_off_freezes_weights():
    eng = engine()
    eng.w[2, EAT] = 5.0
    eng.learning = False
    reward_round(eng)
    assert (eng.w[2, EAT] == 5.0).all()


def test_motivation_intensity():
    eng = engine()
    eng.w[2, EAT, 0] = 4.0
    eng.delay_mean[2, EAT] = 100.0
    eng.delay_count[2, EAT] = 3
    M, cand, untried = eng.motivation(hungry(), see(EAT))
    assert M[EAT] == pytest.approx(4.0 * ETA**100)
    assert cand.tolist() == [False, True, False, False]
    assert untried.tolist() == [True, False, True, True]
    _, cand, _ = eng.motivation(np.zeros(4), see(EAT))  # no active deficit: no candidate
    assert not cand.any()
    assert eng.anticipation(hungry())[EAT] == pytest.approx(4.0 * ETA**100)


def test_an_action_is_a_candidate_only_for_its_own_active_deficit():
    # issue 7, seen 6 (paper §2.3): eat when broccoli is seen and hunger is active; water
    # in sight does not make drink a candidate while thirst is not active
    eng = engine()
    _, cand, _ = eng.motivation(hungry(), see(EAT, DRINK, PLAY))
    assert cand.tolist() == [False, True, False, False]
    both = np.array([0.0, 50.0, 30.0, 10.0])  # hunger and thirst active, boredom not
    _, cand, _ = eng.motivation(both, see(EAT, DRINK, PLAY))
    assert cand.tolist() == [False, True, True, False]
    old = engine("arbiter.candidates=any_deficit")  # the starting rule, kept as an option
    _, cand, _ = old.motivation(hungry(), see(EAT, DRINK, PLAY))
    assert cand.tolist() == [False, True, True, True]


def test_a_step_touches_only_the_bound_channels():
    eng = engine()
    rng = np.random.default_rng(0)
    eng.w[:] = rng.normal(size=eng.w.shape)
    before = eng.w.copy()
    for _ in range(30):
        eng.step(see(EAT, DRINK), hungry(), reduction=np.array([0, 1.0, 0, 0]))
    changed = np.argwhere((eng.w != before).any(axis=2))
    assert sorted(map(tuple, changed.tolist())) == [(2, EAT), (2, DRINK)]


def test_telemetry_dict():
    tel = engine().step(see(EAT), hungry())
    d = tel.as_dict()
    assert set(d) == {"sleep", "eat", "drink", "play"}
    assert {"dreg", "v", "V", "dvr", "p", "phi", "live", "motivation"} <= set(d["eat"])
    assert d["eat"]["live"] is True and isinstance(d["eat"]["dreg"], float)


@pytest.mark.parametrize("mode", ["horizon", "reward", "closes"])
def test_bulk_trials_match_the_engine(mode):
    over = ["dopamine.reward_closes_microstate=true"] if mode == "closes" else [f"dopamine.trace_end={mode}"]
    cfg = load_model_config(overrides=over)
    eng = DopamineEngine(cfg)
    d = held_deficits(cfg, EAT, 50.0)
    ws = np.zeros((1, eng.K))
    for _ in range(3):
        tr = run_trial(eng, EAT, 70, 300, 420, d)  # the reward falls inside microstate 11
        out = run_trials(ws, [70], [300], [15.0], [15.0], 420, cfg.dopamine, record=True)
        ws = out.ws
        assert np.allclose(out.dreg[0], tr.dreg, atol=1e-12)
        assert np.allclose(out.v[0], tr.v, atol=1e-12)
        assert np.allclose(ws[0], eng.w[2, EAT], atol=1e-12)


@pytest.mark.parametrize("closed", ["whole", "elapsed"])
def test_a_microstate_closed_after_1_s_matches_the_engine(closed):
    # a reward 201 s after the onset closes microstate 10 one step after it began: the
    # engine, the bulk step loop and the closed form agree on what it learns
    cfg = load_model_config(overrides=[f"dopamine.closed_microstate_trace={closed}"])
    eng = DopamineEngine(cfg)
    d = held_deficits(cfg, EAT, 50.0)
    ws = np.zeros((2, eng.K))
    for _ in range(3):
        tr = run_trial(eng, EAT, 70, 271, 420, d)  # microstate 10 began at 270
        out = run_trials(ws, [70, 0], [271, 201], [15.0, 15.0], [15.0, 15.0], 420, cfg.dopamine, record=True)
        fast = run_trials(
            ws, [70, 0], [271, 201], [15.0, 15.0], [15.0, 15.0], 420, cfg.dopamine, tail=20, closed_form=True
        ).ws
        ws = out.ws
        assert np.allclose(out.dreg[0], tr.dreg, atol=1e-12)
        assert np.allclose(ws[0], eng.w[2, EAT], atol=1e-12)
        assert np.allclose(fast, ws, atol=1e-10)
    # whole: the 1 s microstate learns like a 20 s one; elapsed: from one step's input
    assert (ws[0, 10] > 0.4 * ws[0, 9]) == (closed == "whole"), ws[0, 8:12]


def test_the_closing_topup_is_the_input_a_whole_microstate_gathers():
    p = load_model_config().dopamine
    lam, g = p.lam_step, p.trace_gain
    whole = g * sum(lam**i for i in range(20))
    # 1 step of microstate 10 (delay 201) is owed the other 19; a reward on the grid
    # (delay 200) or 20 steps in closes nothing early
    top = p.closing_topup(np.array([201, 210, 200, 220]))
    assert np.isclose(g + top[0], whole)
    assert np.isclose(top[1], g * sum(lam**i for i in range(10, 20)))
    assert top[2] == 0 and top[3] == 0
    assert (
        load_model_config(overrides=["dopamine.closed_microstate_trace=elapsed"]).dopamine.closing_topup(
            np.array([201])
        )
        == 0
    ).all()


@pytest.mark.parametrize("trace_end", ["horizon", "reward"])
def test_closed_form_batch_matches_the_step_loop(trace_end):
    p = load_model_config(overrides=[f"dopamine.trace_end={trace_end}"]).dopamine
    rng = np.random.default_rng(1)
    w0 = rng.normal(0, 5, (6, 30))
    rt = np.full(6, 240) if trace_end == "reward" else rng.integers(180, 301, 6)
    r = rng.uniform(-5, 20, 6)
    fast = run_trials(w0, np.zeros(6, int), rt, r, r, 621, p, tail=20, closed_form=True).ws
    loop = run_trials(w0, np.zeros(6, int), rt, r, r, 621, p, record=True).ws
    assert np.abs(fast - w0).max() > 0.1
    assert np.allclose(fast, loop, atol=1e-10)


@pytest.mark.parametrize("trace_end", ["horizon", "reward"])
def test_weights_stay_bounded_over_1000_rounds(trace_end):
    p = load_model_config(overrides=[f"dopamine.trace_end={trace_end}"]).dopamine
    # random reward times drawn from a few values (so the bulk runner's closed form is
    # reused and the test stays fast) and a random reward size: an appetitive channel
    # (eating, +γ·Δd with pleasure) and an aversive one (hits)
    rng = np.random.default_rng(2)
    ws = np.zeros((2, 30))
    onset = np.zeros(2, dtype=int)
    for _ in range(1000):
        rt = np.full(2, rng.choice([180, 240, 300]))
        r = np.array([rng.uniform(10, 20), -rng.uniform(2, 10)])
        ws = run_trials(ws, onset, rt, r, [r[0], 0.0], 640, p, tail=20, closed_form=True).ws
        assert np.isfinite(ws).all() and np.abs(ws).max() < 40.0
    assert 5.0 < ws[0, 0] < 30.0 and -12.0 < ws[1, 0] < -1.0


def test_a_reward_can_close_its_microstate():
    eng = engine("dopamine.reward_closes_microstate=true")
    eng.w[2, EAT, :4] = [1.0, 2.0, 3.0, 4.0]
    eng.learning = False
    V = []
    for t in range(50):
        red = np.array([0, 10.0 if t == 25 else 0.0, 0, 0])
        V.append(eng.step(see(EAT), hungry(), reduction=red).V[EAT])
    # onset grid until the reward at t=25 (microstate 1), then microstate 2 from t=25 on,
    # 3 from t=45 on; without the option t=25..39 would still read microstate 1
    assert V[24] == 2.0 and V[25] == 3.0 and V[44] == 3.0 and V[45] == 4.0
    plain = engine("dopamine.reward_closes_microstate=false")
    plain.w[2, EAT, :4] = [1.0, 2.0, 3.0, 4.0]
    plain.learning = False
    V = [plain.step(see(EAT), hungry(), reduction=np.array([0, 10.0 * (t == 25), 0, 0])).V[EAT] for t in range(50)]
    assert V[25] == 2.0 and V[40] == 3.0
