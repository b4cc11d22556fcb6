"""The ``minibus`` command finds a config's service classes in the working directory."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import yaml

from minibus.testing import free_port

SERVICE = """
from minibus.bus.schemas import Expression, Tick
from minibus.service import Phase, Pub, Service


class Greeter(Service):
    phase = Phase.WORLD

    def publications(self):
        return [Pub(self.keys.expression(), Expression)]

    def on_tick(self, tick: Tick) -> None:
        self.log.info("greeted", step=tick.step)
        self.publish(self.keys.expression(), Expression(name="hi", source=self.name, t=tick.t))
"""


def test_the_console_script_imports_a_class_from_the_working_directory(tmp_path: Path):
    (tmp_path / "mypkg").mkdir()
    (tmp_path / "mypkg" / "__init__.py").write_text(SERVICE)
    config = {
        "robot_id": "cwd",
        "bus": {"mode": "embedded", "endpoint": f"tcp/127.0.0.1:{free_port()}"},
        "services": [{"name": "greeter", "class": "mypkg:Greeter"}],
    }
    (tmp_path / "robot.yaml").write_text(yaml.safe_dump(config))
    script = Path(sys.executable).with_name("minibus")  # the installed entry point, not `python -m`
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    done = subprocess.run(
        [
            str(script),
            "up",
            "--sim",
            "--steps",
            "3",
            "--log-level",
            "info",
            "--config",
            "robot.yaml",
            "--state",
            str(tmp_path / "state"),
        ],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert (done.stdout + done.stderr).count("greeted") == 3
