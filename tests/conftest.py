"""Fixtures shared by unit and functional tests.

``async def`` tests run in a fresh event loop bounded by a timeout, the loop every minibus
process runs (:func:`minibus.run.loop.run`: uvloop where installed; ``MINIBUS_LOOP=asyncio``
runs them on asyncio's)
(``@pytest.mark.async_timeout(seconds)``, default :data:`ASYNC_TIMEOUT`), so no
pytest-asyncio is needed. The ``router`` fixture is an embedded Zenoh router on a free
loopback port, one per test, with multicast scouting off (:class:`minibus.testing.Router`).
Tests under ``tests/system``, and those of ``tests/examples`` that run the ``minibus``
command (its ``minibus`` fixture), are marked ``system``; tests of seconds of CPU ``slow``;
the fast loop leaves both out: ``python -m pytest -q -m "not system and not slow"``.
"""

from __future__ import annotations

import asyncio
import inspect
from pathlib import Path

import pytest

from minibus.run import loop as event_loop
from minibus.testing import Router

ASYNC_TIMEOUT = 15.0
SYSTEM = Path(__file__).resolve().parent / "system"


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark ``system`` every test that starts the CLI in subprocesses: those under
    ``tests/system`` and those using the examples' ``minibus`` fixture. Markers are
    registered in pyproject.toml."""
    for item in items:
        if SYSTEM in item.path.parents or "minibus" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.system)


@pytest.hookimpl(tryfirst=True)
def pytest_pyfunc_call(pyfuncitem: pytest.Function):
    """Run ``async def`` tests with :func:`minibus.run.loop.run` under a timeout."""
    func = pyfuncitem.obj
    if not inspect.iscoroutinefunction(func):
        return None
    marker = pyfuncitem.get_closest_marker("async_timeout")
    timeout = marker.args[0] if marker else ASYNC_TIMEOUT
    names = pyfuncitem._fixtureinfo.argnames
    kwargs = {name: pyfuncitem.funcargs[name] for name in names}

    async def bounded():
        task = asyncio.ensure_future(func(**kwargs))
        done, _ = await asyncio.wait({task}, timeout=timeout)
        if not done:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
            pytest.fail(f"async test did not finish within {timeout}s")
        task.result()

    event_loop.run(bounded())
    return True


@pytest.fixture
def router():
    """An embedded Zenoh router on tcp/127.0.0.1:<free port>; closed after the test."""
    with Router() as r:
        yield r


def _security_dir(tmp_path_factory, name: str, auth: str = "mtls", raw: dict | None = None) -> str:
    """A `minibus security init` directory for config/robot.yaml (or ``raw``)."""
    import shutil

    import yaml

    from minibus.config.paths import REPO_ROOT
    from minibus.run.security import init

    shipped = raw is None
    raw = raw if raw is not None else yaml.safe_load((REPO_ROOT / "config" / "robot.yaml").read_text())
    path = tmp_path_factory.mktemp(name) / "security"
    init(path, raw, source="config/robot.yaml", auth=auth)
    if shipped and auth == "mtls":  # the shipped example is the ACL under test
        shutil.copyfile(REPO_ROOT / "config" / "zenoh" / "acl.json5", path / "acl.json5")
    return str(path)


@pytest.fixture(scope="session")
def security_dir(tmp_path_factory) -> str:
    """Mutual TLS identities of config/robot.yaml's services, made once per test session."""
    return _security_dir(tmp_path_factory, "mtls")


@pytest.fixture(scope="session")
def other_ca_dir(tmp_path_factory) -> str:
    """Valid-looking identities (operator, supervisor) signed by another CA."""
    return _security_dir(tmp_path_factory, "otherca", raw={"robot_id": "mini", "services": []})


@pytest.fixture(scope="session")
def usrpwd_dir(tmp_path_factory) -> str:
    """User/password identities of config/robot.yaml's services."""
    return _security_dir(tmp_path_factory, "usrpwd", auth="usrpwd")
