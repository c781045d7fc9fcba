"""Progress of long runs: one callback shape for every command, one terminal display.

A progress callback is any callable ``progress(stage, done, total)``:

* ``stage`` (str) names what is running, e.g. ``"simulate"``, ``"twin: open-loop sweeps"``,
  ``"calibrate: trying crosstalk"``;
* ``done`` and ``total`` (int or ``None``) count the stage's steps; ``None`` where they are
  not known (a stage that has just started, or one of unknown length).

Code that runs long (the control law's steps, the twin's measurements, calibration's fits)
takes an optional ``progress`` argument and calls it; it never prints. The commands pass
:func:`terminal`'s callback, which rewrites one line of the terminal in place (stage, count,
percent, elapsed time and an ETA from the stage's own pace) at most ten times a second, and
only once a run has lasted ``delay`` seconds, so quick runs print nothing extra. It is
silent with ``quiet`` and whenever the stream is not a terminal (logs, pipes and CI output
stay clean). :func:`silent` is the callback that does nothing.

Pure standard library (ground floor).
"""

from __future__ import annotations

import sys
import time
from typing import Callable, Optional, TextIO

#: the callback shape: ``progress(stage, done, total)``
Progress = Callable[[str, Optional[int], Optional[int]], None]


def silent(stage: str, done: int | None = None, total: int | None = None) -> None:
    """The progress callback that shows nothing."""


def clock(seconds: float) -> str:
    """``m:ss`` or ``h:mm:ss``."""
    s = max(0, int(round(seconds)))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class TerminalProgress:
    """One status line on a terminal, rewritten in place; :meth:`close` clears it."""

    def __init__(self, stream: TextIO, *, delay: float = 2.0, interval: float = 0.1,
                 width: int = 100, now: Callable[[], float] = time.monotonic):
        self.stream, self.delay, self.interval, self.width, self.now = stream, delay, interval, width, now
        self.t0 = now()
        self.stage: str | None = None
        self.stage_t0 = self.t0
        self.last = -1e9
        self.shown = False

    def line(self, stage: str, done: int | None, total: int | None) -> str:
        t = self.now()
        parts = [stage]
        if done is not None and total:
            parts.append(f"{done}/{total} ({100.0 * done / total:3.0f}%)")
        elif done is not None:
            parts.append(str(done))
        parts.append(f"elapsed {clock(t - self.t0)}")
        if done and total and done < total:
            rate = (t - self.stage_t0) / done
            parts.append(f"ETA {clock(rate * (total - done))}")
        return "  ".join(parts)

    def __call__(self, stage: str, done: int | None = None, total: int | None = None) -> None:
        t = self.now()
        if stage != self.stage:
            self.stage, self.stage_t0 = stage, t
        finished = done is not None and total is not None and done >= total
        if t - self.t0 < self.delay or (t - self.last < self.interval and not finished):
            return
        self.last = t
        self.stream.write("\r" + self.line(stage, done, total)[:self.width].ljust(self.width))
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        """Clear the status line (so what the command prints next starts on a clean line)."""
        if self.shown:
            self.stream.write("\r" + " " * self.width + "\r")
            self.stream.flush()
            self.shown = False

    def __enter__(self) -> "TerminalProgress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _Silent:
    """:func:`silent` with the context-manager face of :class:`TerminalProgress`."""

    def __call__(self, stage: str, done: int | None = None, total: int | None = None) -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self) -> "_Silent":
        return self

    def __exit__(self, *exc) -> None:
        pass


def terminal(stream: TextIO | None = None, *, quiet: bool = False, delay: float = 2.0
             ) -> TerminalProgress | _Silent:
    """The commands' progress display: a :class:`TerminalProgress` on ``stream`` (stderr by
    default) when it is a terminal and not ``quiet``, otherwise a silent callback. Use it
    as a context manager so the line is cleared when the run ends."""
    s = sys.stderr if stream is None else stream
    isatty = getattr(s, "isatty", None)
    if quiet or not (callable(isatty) and isatty()):
        return _Silent()
    return TerminalProgress(s, delay=delay)


__all__ = ["Progress", "silent", "terminal", "TerminalProgress", "clock"]
