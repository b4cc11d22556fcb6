"""Internal processes (docs/model.md §1): one step of each rule, computed by hand."""

import numpy as np
import pytest

from minibus.model.config import load_model_config
from minibus.model.homeostasis import Homeostasis, situation_index, situation_mask


@pytest.fixture
def h():
    return Homeostasis(load_model_config())


def test_starts_at_the_initial_deficit(h):
    assert np.allclose(h.deficits, 50.0)
    assert h.values.tolist() == [50.0, 50.0, 50.0, 50.0]
    assert h.wellbeing() == 50.0


def test_drift_one_step(h):
    # fatigue: cv 50 -> 50.2 (ideal 0); hunger/thirst: cv 50 -> 49.5; boredom: 50 -> 49.7
    r = h.step()
    assert np.allclose(r.deficits, [50.2, 50.5, 50.5, 50.3])
    assert np.allclose(r.before, 50.0) and not r.reduction.any()
    assert h.wellbeing() == pytest.approx(100 - (50.2 + 50.5 + 50.5 + 50.3) / 4)


def test_action_effect_replaces_the_drift(h):
    r = h.step("eat")  # hunger 50 -> 40, not 40.5; the others drift
    assert np.allclose(r.deficits, [50.2, 40.0, 50.5, 50.3])
    assert r.reduction.tolist() == [0.0, 10.0, 0.0, 0.0]


def test_effect_is_floored_at_zero(h):
    h.set_deficits({"fatigue": 5.0})
    r = h.step(0)  # sleep: -8 on fatigue 5 -> 0, reduction 5
    assert r.deficits[0] == 0.0 and r.reduction[0] == 5.0


def test_values_are_clipped(h):
    h.set_deficits([100, 100, 100, 100])
    r = h.step()
    assert np.allclose(r.deficits, 100.0)
    assert h.wellbeing() == 0.0


def test_active_mask_and_situation(h):
    h.set_deficits([20.0, 20.5, 0.0, 90.0])  # 20 is not active (d > 20)
    assert h.active().tolist() == [False, True, False, True]
    assert h.situation() == 0b1010
    assert situation_mask(0b1010, 4).tolist() == [False, True, False, True]
    assert situation_index(np.array([[1, 0, 0, 0], [1, 1, 1, 1]], bool)).tolist() == [1, 15]


def test_effects_given_per_process(h):
    r = h.step(effects=np.array([0.0, 4.0, 0.0, 60.0]))
    # hunger 50 -> 46 (no drift), boredom 50 -> 0 (floored), the others drift
    assert np.allclose(r.deficits, [50.2, 46.0, 50.5, 0.0])
    assert np.allclose(r.reduction, [0.0, 4.0, 0.0, 50.0])
