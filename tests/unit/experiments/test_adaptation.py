"""Adaptation: after training, one action stops paying; the robot must abandon it, and
take it up again once it pays again."""

import pytest

from minibus.experiments.runner import load_setup, run_one

SEED = 7


def result(overrides=(), seed=SEED):
    return run_one("adaptation", load_setup(overrides=list(overrides)), seed, progress=False)


def metrics(overrides=(), seed=SEED):
    return result(overrides, seed).metrics


@pytest.fixture(scope="module")
def default():
    return metrics()


def test_the_robot_abandons_broccoli_that_no_longer_feeds_and_comes_back(default):
    m = default
    assert m["action"] == "eat" and m["alternatives"] == ["play"]
    assert m["preferred_before"] is True
    mb = m["motivation_before"]
    assert mb["eat"] > mb["play"] > 0
    ext, rec = m["extinction"], m["recovery"]
    # extinction: its motivation falls below play's, then the choice follows
    assert ext["rounds_to_motivation"] is not None
    assert ext["rounds_to_choice"] is not None
    assert ext["rounds_to_motivation"] <= ext["rounds_to_choice"] <= ext["rounds"]
    assert ext["motivation_end"]["eat"] < ext["motivation_end"]["play"]
    assert ext["choices"]["play"] > 0
    # recovery: paid again, it climbs back above play and would be chosen again
    assert rec["rounds_to_motivation"] is not None and rec["rounds_to_choice"] is not None
    assert rec["motivation_end"]["eat"] > rec["motivation_end"]["play"]
    assert m["pass"] is True


def test_the_counts_are_what_the_motivations_and_choices_show():
    res = result()
    m, M, choices = res.metrics, res.series["motivation"], res.series["choices"]
    eat, play = res.series["group"]
    n_ext = m["extinction"]["rounds"]
    # M[0] is after training, M[r] after extinction round r, M[n_ext + r] after recovery r
    gap = M[:, eat] - M[:, play]
    r = m["extinction"]["rounds_to_motivation"]
    assert gap[r] < 0 and (gap[1:r] >= 0).all()
    r = m["recovery"]["rounds_to_motivation"]
    assert gap[n_ext + r] > 0 and (gap[n_ext + 1 : n_ext + r] <= 0).all()
    # extinction: from rounds_to_choice on, `streak` rounds in a row without eat, and
    # no such streak earlier
    c = m["extinction"]["rounds_to_choice"]
    ext = choices[:n_ext]
    assert (ext[c - 1 : c + 2] != eat).all()
    assert not any((ext[i : i + 3] != eat).all() for i in range(c - 1))
    assert m["extinction"]["choices"]["eat"] == int((ext == eat).sum())


def test_each_pass_condition_can_fail(default):
    ext, rec = default["extinction"], default["recovery"]
    # the motivation has fallen, but the choice has not changed for `streak` rounds yet
    m = metrics([f"adaptation.extinction_rounds={ext['rounds_to_motivation']}"])
    assert m["extinction"]["rounds_to_motivation"] is not None
    assert m["extinction"]["rounds_to_choice"] is None and m["pass"] is False
    # recovery too short for the motivation to come back
    m = metrics([f"adaptation.recovery_rounds={rec['rounds_to_motivation'] - 1}"])
    assert m["recovery"]["rounds_to_motivation"] is None and m["pass"] is False
    # back above, but not yet chosen `streak` rounds in a row
    m = metrics([f"adaptation.recovery_rounds={rec['rounds_to_choice'] + 1}"])
    assert m["recovery"]["rounds_to_motivation"] is not None
    assert m["recovery"]["rounds_to_choice"] is None and m["pass"] is False


@pytest.mark.slow
def test_recovery_among_the_alternatives_needs_exploration():
    # with play shown too, eat is taken again only when the robot explores: after
    # 200 rounds it has not recovered; with more rounds it does
    m = metrics(["adaptation.recovery_stimuli=all"])
    assert m["recovery"]["rounds_to_motivation"] is None and m["pass"] is False
    assert 0 < m["recovery"]["choices"]["eat"] < 0.2 * m["recovery"]["rounds"]
    m = metrics(["adaptation.recovery_stimuli=all", "adaptation.recovery_rounds=1000"])
    assert m["recovery"]["rounds_to_motivation"] is not None and m["pass"] is True


def test_without_learning_the_robot_cannot_adapt(default):
    m = metrics(["adaptation.learning=false"])
    assert m["extinction"]["rounds_to_motivation"] is None
    assert m["extinction"]["rounds_to_choice"] is None
    assert m["extinction"]["motivation_end"] == default["motivation_before"]
    # nothing was lost, so nothing "comes back": no recovery count either
    assert m["recovery"]["rounds_to_motivation"] is None and m["recovery"]["rounds_to_choice"] is None
    assert m["pass"] is False


def test_an_action_that_keeps_paying_is_not_abandoned():
    # control: the "extinction" phase with the full effect changes nothing
    m = metrics(["adaptation.extinct_effect=10"])
    assert m["extinction"]["rounds_to_motivation"] is None
    assert m["recovery"]["rounds_to_motivation"] is None
    assert m["pass"] is False


def test_too_short_a_phase_fails():
    m = metrics(["adaptation.extinction_rounds=3"])
    assert m["extinction"]["rounds_to_motivation"] is None and m["pass"] is False


def test_the_action_is_configurable():
    m = metrics(["adaptation.process=moisturising", "adaptation.others=[sleep, entertainment]"])
    assert m["action"] == "drink" and m["alternatives"] == ["sleep", "play"]
    assert m["preferred_before"] is True and m["pass"] is True
    # by action name: the same experiment
    assert metrics(["adaptation.process=drink", "adaptation.others=[sleep, play]"]) == m
    # an alternative worth more than the tested action: there is no choice to change
    m = metrics(["adaptation.process=entertainment", "adaptation.others=[feeding]"])
    assert m["preferred_before"] is False and m["pass"] is False


def test_same_seed_same_metrics(default):
    assert metrics() == default


@pytest.mark.parametrize(
    "override, message",
    [
        ("adaptation.others=[]", "at least one process"),
        ("adaptation.others=[feeding]", "other than"),
        ("adaptation.process=dancing", "unknown process or action"),
    ],
)
def test_bad_protocol_is_a_config_error(override, message):
    from minibus.errors import ConfigError

    with pytest.raises(ConfigError, match=message):
        metrics([override])
