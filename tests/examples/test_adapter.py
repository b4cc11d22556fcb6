"""examples/adapter: the sound-level adapters read alike (mock and real), and their levels
reach the bus as ``sensor/microphone`` readings, on the memory bus and in a recorded
`minibus up --sim` of examples/adapter/robot.yaml."""

from __future__ import annotations

import json

import pytest

from examples.adapter import FileSoundLevel, SignalSoundLevel
from minibus.bus.schemas import LightReading
from minibus.config.runtime import read_yaml
from minibus.errors import ConfigError
from minibus.service import Phase
from minibus.testing import MemoryHub, build_service, check_service
from services.sensors import SensorService
from tests.examples.conftest import EXAMPLES

CONFIG = EXAMPLES / "adapter" / "robot.yaml"


def test_the_mock_is_a_square_wave_reported_when_it_changes():
    mock = SignalSoundLevel({"period": 4.0, "loud": 0.8, "quiet": 0.1})
    levels = [(t, r.level if r else None) for t in range(6) for r in [mock.poll(float(t))]]
    assert levels == [(0, 0.8), (1, None), (2, 0.1), (3, None), (4, 0.8), (5, None)]


def test_the_real_meter_maps_decibels_and_counts_what_it_cannot_read(tmp_path):
    path = tmp_path / "sound_db"
    with pytest.raises(ConfigError, match="no device at"):
        FileSoundLevel({"path": str(path)}).open()
    path.write_text("60\n")
    meter = FileSoundLevel({"path": str(path), "floor_db": 30, "ceiling_db": 90})
    meter.open()
    assert meter.poll(0.0) == LightReading(level=0.5, t=0.0)
    assert meter.poll(1.0) is None  # unchanged
    path.write_text("loud")
    assert meter.poll(2.0) is None and meter.failures == 1
    path.write_text("120")
    assert meter.poll(3.0).level == 1.0 and meter.failures == 1  # clamped, and recovered


async def test_the_sensor_service_publishes_its_levels():
    service = build_service(SensorService, CONFIG)
    async with MemoryHub("ears") as hub:
        await hub.start(service)
        for step in range(4):
            hub.tick(step, Phase.SENSE)
            await hub.settle()
    levels = [r.level for r in hub.of(hub.keys.sensor("microphone"), LightReading)]
    assert levels == [0.8, 0.1]


def test_the_sensor_service_passes_check_service_with_it():
    report = check_service(SensorService, CONFIG, steps=8)
    assert [
        LightReading.model_validate_json(p.payload).level
        for p in report.published()
        if p.key.endswith("/sensor/microphone")
    ] == [0.8, 0.1, 0.8, 0.1]


def test_a_recorded_sim_run_has_the_microphones_readings(minibus):
    config = minibus.config(read_yaml(CONFIG))
    out = minibus.cwd / "run.mcap"
    res = minibus.run("up", "--sim", "--steps", "8", "--record", str(out), "--config", str(config))
    assert res.returncode == 0, res.stderr[-3000:]
    info = json.loads(minibus.run("info", str(out), "--json").stdout)
    topics = {t["key"]: (t["schema"], t["count"]) for t in info["topics"]}
    assert topics["mini/ears/sensor/microphone"] == ("LightReading", 4), topics
