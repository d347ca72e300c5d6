"""Tiny progress reporting on stderr: named stages with timings, and a bar for long loops.

Kept dependency-free on purpose (a dozen lines do what the CLI needs).
"""
from __future__ import annotations

import sys
import time
from collections import deque
from contextlib import contextmanager

_quiet = False
_open_line = False   # a stage label is printed and waits for its time on the same line
_history = deque(maxlen=1000)   # (label, seconds) of the stages finished since the last take_history()


def set_quiet(flag: bool):
    global _quiet
    _quiet = flag


def _err(msg: str, end="\n"):
    if not _quiet:
        sys.stderr.write(msg + end)
        sys.stderr.flush()


@contextmanager
def stage(label: str):
    """``with stage("reading dmi.csv"): ...`` prints the label, then the elapsed time."""
    global _open_line
    _err(f"  {label} ...", end="")
    _open_line = True
    t0 = time.perf_counter()
    try:
        yield
    except BaseException:
        _err(" failed" if _open_line else f"  {label} failed")   # the error message starts on its own line
        _open_line = False
        raise
    dt = time.perf_counter() - t0
    _history.append((label, dt))
    _err(f" {dt:.2f} s" if _open_line else f"  {label} done in {dt:.2f} s")
    _open_line = False


def history() -> list[tuple[str, float]]:
    """The (label, seconds) of the stages finished since the last :func:`take_history` (for run-time reports)."""
    return list(_history)


def take_history() -> list[tuple[str, float]]:
    """:func:`history`, and start a new one."""
    out = list(_history)
    _history.clear()
    return out


class Bar:
    """A text progress bar for loops that take more than a second (updates at most 10x/s)."""

    def __init__(self, total: int, label: str = "", width: int = 30):
        self.total, self.label, self.width = max(int(total), 1), label, width
        self.t0 = self._last = time.perf_counter()
        self.tty = sys.stderr.isatty()

    def update(self, n: int):
        now = time.perf_counter()
        if n < self.total and now - self._last < 0.1:
            return
        self._last = now
        if not self.tty and n < self.total:
            return
        global _open_line
        if _open_line:            # a stage is waiting on this line: the bar gets its own
            _err("")
            _open_line = False
        frac = min(n / self.total, 1.0)
        fill = int(frac * self.width)
        rate = n / max(now - self.t0, 1e-9)
        _err(f"\r  {self.label} [{'#' * fill}{'.' * (self.width - fill)}] {n}/{self.total} "
             f"({rate:,.0f}/s)", end="" if n < self.total else "\n")

    def close(self):
        self.update(self.total)
