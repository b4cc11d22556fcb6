"""Configuration: defaults, foreign sections, refusals and overrides."""

import pytest
import yaml

from minibus.errors import ConfigError
from minibus.model.config import (
    DEFAULT_CONFIG_PATH,
    ModelConfig,
    apply_overrides,
    load_model_config,
    load_yaml,
    parse_override,
)


def raw():
    return load_yaml(DEFAULT_CONFIG_PATH)


def test_default_config_is_the_papers_table():
    cfg = load_model_config()
    assert cfg.process_names == ["sleep", "feeding", "moisturising", "entertainment"]
    assert cfg.action_names == ["sleep", "eat", "drink", "play"]
    assert [p.effect for p in cfg.processes] == [8, 10, 10, 6]
    assert cfg.dopamine.n_micro == 30  # ceil(600 / 20)
    assert cfg.dopamine.lam == 0.75 and cfg.homeostasis.activation_threshold == 20


def test_runtime_sections_are_ignored():
    data = raw() | {"robot_id": "mini1", "bus": {"mode": "peer"}, "services": [{"x": 1}], "adapters": {"rfid": "mock"}}
    cfg = ModelConfig.from_mapping(data)
    assert cfg.n == 4


def test_unknown_key_in_a_model_section_is_named():
    data = raw()
    data["dopamine"]["taus"] = 3
    with pytest.raises(ConfigError, match=r"dopamine\.taus: unknown key"):
        ModelConfig.from_mapping(data)


@pytest.mark.parametrize(
    "override, key",
    [
        ("processes.feeding.effect=0", "processes.feeding.effect"),
        ("processes.sleep.rate=.inf", "processes.sleep.rate"),
        ("homeostasis.activation_threshold=120", "homeostasis.activation_threshold"),
        ("dopamine.tau=abc", "dopamine.tau"),
        ("dopamine.lambda=1.0", "dopamine.lambda"),
        ("arbiter.exploration=greedy", "arbiter.exploration"),
    ],
)
def test_invalid_values_are_refused_with_their_key(override, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_model_config(overrides=[override])


def test_overrides_reach_sections_and_processes():
    cfg = load_model_config(
        overrides=["dopamine.tau=25", "processes.feeding.rate=-0.7", "processes.3.effect=7", "arbiter.epsilon=0.2"]
    )
    assert cfg.dopamine.tau == 25.0
    assert cfg.processes[1].rate == -0.7
    assert cfg.processes[3].effect == 7.0
    assert cfg.arbiter.epsilon == 0.2


@pytest.mark.parametrize("bad", ["dopamine.tau", "tau=3", ".tau=3", "dopamine..tau=1"])
def test_bad_override_syntax(bad):
    with pytest.raises(ConfigError, match="SECTION.KEY=VALUE"):
        parse_override(bad)


def test_override_of_unknown_section_or_process():
    with pytest.raises(ConfigError, match="unknown section 'bus'"):
        load_model_config(overrides=["bus.mode=peer"])
    with pytest.raises(ConfigError, match="no entry 'flying'"):
        load_model_config(overrides=["processes.flying.rate=1"])


def test_apply_overrides_does_not_touch_the_input():
    data = raw()
    out = apply_overrides(data, ["dopamine.eta=0.99"])
    assert out["dopamine"]["eta"] == 0.99 and data["dopamine"]["eta"] == 0.995


def test_duplicate_names_and_dt_mismatch_are_refused():
    data = raw()
    data["processes"][1]["action"] = "sleep"
    with pytest.raises(ConfigError, match="each process's action must be unique"):
        ModelConfig.from_mapping(data)
    with pytest.raises(ConfigError, match="dt must be equal"):
        load_model_config(overrides=["dopamine.dt=0.5"])


def test_missing_or_malformed_file(tmp_path):
    with pytest.raises(ConfigError, match="cannot read config"):
        load_model_config(tmp_path / "nope.yaml")
    p = tmp_path / "bad.yaml"
    p.write_text("robot_id: mini\nprocesses: [unclosed\n")
    with pytest.raises(ConfigError, match=r"invalid YAML at line 3, column 1: expected ',' or ']'"):
        load_model_config(p)  # where the parser gave up, so the user can find it


def five_process_config(tmp_path):
    data = raw()
    data["processes"].append(
        {
            "name": "social",
            "deficit": "loneliness",
            "ideal": 100,
            "rate": -0.4,
            "stimulus": "caress",
            "action": "cuddle",
            "effect": 7,
        }
    )
    p = tmp_path / "robot5.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_a_fifth_process_is_a_config_edit(tmp_path):
    import numpy as np

    from minibus.experiments import selection
    from minibus.model.dopamine import DopamineEngine
    from minibus.model.homeostasis import Homeostasis

    cfg = load_model_config(five_process_config(tmp_path))
    assert cfg.n == 5 and cfg.stimulus_names[-1] == "caress"
    eng = DopamineEngine(cfg)
    assert eng.w.shape == (32, 5, 30)
    h = Homeostasis(cfg)
    assert h.deficits.shape == (5,)
    selection.train(eng, selection.SelectionParams(), np.random.default_rng(0), rounds=20)
    metrics, _ = selection.evaluate(eng, selection.SelectionParams())
    assert metrics["total"] == 31
