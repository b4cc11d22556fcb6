"""Where a sweep's runs go: loky worker processes on the local cores, or a Dask cluster.

:func:`local_executor` and :func:`dask_executor` are context managers that yield a
:class:`concurrent.futures.Executor` and shut it down on the way out. A missing optional
package or an unreachable or malformed scheduler address is a
:class:`~minibus.errors.UserError` that says what to install or fix.
"""

from __future__ import annotations

import contextlib
import os
import re
from collections.abc import Iterator
from concurrent.futures import Executor

from minibus.errors import UserError


def _need(module: str, package: str):
    import importlib

    try:
        return importlib.import_module(module)
    except ModuleNotFoundError:
        raise UserError(f"minibus sweep needs {package} here: pip install 'minibus[sweep]'") from None


def local_jobs() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


@contextlib.contextmanager
def local_executor(jobs: int) -> Iterator[Executor]:
    """loky worker processes (joblib's executor), shut down and reaped on the way out."""
    ProcessPoolExecutor = _need("joblib.externals.loky", "joblib").ProcessPoolExecutor
    ex = ProcessPoolExecutor(max_workers=jobs)
    ok = False
    try:
        yield ex
        ok = True
    finally:
        ex.shutdown(wait=True, kill_workers=not ok)


_ADDRESS = re.compile(r"(tcp|tls|ws|wss|ucx)://(\[[0-9A-Fa-f:.]+\]|[^\s/:\[\]]+):\d{1,5}")


def check_scheduler(address: str) -> str:
    if not _ADDRESS.fullmatch(address):
        raise UserError(f"bad --scheduler {address!r}: expected tcp://HOST:PORT")
    return address


@contextlib.contextmanager
def dask_executor(address: str, timeout: float = 10.0) -> Iterator[Executor]:
    """An executor on the Dask scheduler at ``address``; unreachable: a :class:`UserError`."""
    import logging

    check_scheduler(address)

    Client = _need("distributed", "dask[distributed]").Client
    quiet = [
        logging.getLogger(n) for n in ("distributed", "distributed.client", "distributed.core", "distributed.comm")
    ]
    levels = [lg.level for lg in quiet]
    for lg in quiet:
        lg.setLevel(logging.CRITICAL)
    try:
        client = Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise UserError(f"cannot reach the Dask scheduler at {address}: {msg}") from None
    finally:
        for lg, lev in zip(quiet, levels):
            lg.setLevel(lev)
    try:
        yield client.get_executor(pure=False)
    finally:
        client.close()
