"""The progress bar of long CLI runs (``minibus train``, ``experiment``, ``sweep``, ``play``).

A thin front of :mod:`rich.progress`: label, bar, ``done/total``, elapsed and remaining
time. It draws on a terminal only (``stream.isatty()``), redrawn at most ~10 times a
second, and is silent otherwise, so piped output and tests stay clean; rich is imported
only when there is a terminal to draw on::

    with Progress(total=1000, label="selection") as bar:
        for i in range(1000):
            ...
            bar.update(i + 1)
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    def __init__(
        self, total: int, label: str = "", stream: TextIO | None = None, width: int = 30, enabled: bool | None = None
    ):
        self.total = max(1, int(total))
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        isatty = getattr(self.stream, "isatty", None)
        self.enabled = bool(isatty and isatty()) if enabled is None else enabled
        self._last = 0.0
        self.done = 0
        self._bar = None
        self._task = None
        if self.enabled:
            self._start()

    def _start(self) -> None:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn
        from rich.progress import Progress as Bar

        console = Console(file=self.stream, force_terminal=True, highlight=False)
        self._bar = Bar(
            TextColumn("{task.description:>12}"),
            BarColumn(bar_width=self.width),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            console=console,
            auto_refresh=False,
        )
        self._task = self._bar.add_task(self.label, total=self.total)
        self._bar.start()

    def update(self, done: int) -> None:
        self.done = done
        if self._bar is None:
            return
        now = time.monotonic()
        self._bar.update(self._task, completed=min(done, self.total))
        if done < self.total and now - self._last < 0.1:
            return
        self._last = now
        self._bar.refresh()

    def close(self) -> None:
        if self._bar is not None:
            if self.done < self.total:
                self.update(self.total)
            self._bar.stop()  # the last drawing stays, followed by a newline
            self._bar = None

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
