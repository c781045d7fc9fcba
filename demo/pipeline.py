"""The demo's plumbing: bundles in, runs out.

* :func:`obtain_bundle` bakes a built-in room with the farm (or takes the bundle a caller
  injects, as the tests do), :func:`resolve_fixture` finds a fixture by the paper's number;
* :func:`write_run` saves one run: the controller's own outputs plus what the report needs
  to recompute every number (:func:`save_npz`, :func:`write_meta`).

The sections call the control law directly (``scenario.simulate.simulate``,
``controller.loop.run_batch``).
"""

from __future__ import annotations

import io
import os
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..bundle import (Bundle, atomic_write_bytes, atomic_write_text, find_fixture, json_dumps,
                      load_bundle)
from ..farm import bake
from ..scenario.spec import write_outputs


class Skipped(Exception):
    """A section that does not apply to this room (e.g. no daylight to scale)."""


# ---- bundles ----------------------------------------------------------------------------
def bake_room(room: str, out_dir: Path, quality: str, workers: int | None,
              progress: Callable[[str], None]) -> Path:
    """Bake (or reuse) built-in ``room`` into ``out_dir`` with the farm; returns the bundle dir.

    The farm writes its progress to a text stream; :class:`LineStream` turns that into the
    demo's progress lines (``\r`` updates are passed on at most every few seconds).
    """
    kw: dict[str, Any] = {"workers": workers} if workers else {}
    return Path(bake(room, out_dir, quality=quality, progress=LineStream(progress, prefix="  "), **kw))


class LineStream:
    """A minimal text stream (write/flush) that hands complete lines to a callback."""

    def __init__(self, say: Callable[[str], None], prefix: str = "", every_s: float = 5.0):
        self.say, self.prefix, self.every_s = say, prefix, every_s
        self.buf = ""
        self._last = 0.0

    def write(self, s: str) -> int:
        self.buf += str(s)
        while True:
            i_n, i_r = self.buf.find("\n"), self.buf.find("\r")
            cuts = [i for i in (i_n, i_r) if i >= 0]
            if not cuts:
                break
            i = min(cuts)
            line, sep, self.buf = self.buf[:i], self.buf[i], self.buf[i + 1:]
            if not line.strip():
                continue
            now = time.monotonic()
            if sep == "\n" or now - self._last >= self.every_s:
                self.say(self.prefix + line.rstrip())
                self._last = now
        return len(s)

    def flush(self) -> None:
        pass

    def isatty(self) -> bool:
        return False


def obtain_bundle(room: str, out: Path, quality: str, workers: int | None,
                  progress: Callable[[str], None],
                  injected: "Bundle | str | Path | None" = None) -> tuple[Bundle, str, str]:
    """The bundle for ``room``: ``(bundle, source, note)``; source is ``injected`` or ``baked``."""
    if injected is not None:
        b = injected if isinstance(injected, Bundle) else load_bundle(injected)
        return b, "injected", f"bundle given by the caller ({b.path or 'in memory'})"
    path = bake_room(room, out / "bundles" / room, quality, workers, progress)
    try:  # as the user typed it: relative to the folder above out/, so the page moves with it
        shown = os.path.relpath(path, Path(out).resolve().parent)
    except ValueError:  # another drive (Windows)
        shown = str(path)
    return load_bundle(path), "baked", f"baked at {quality} quality into {shown}"


# ---- fixtures by the paper's numbering --------------------------------------------------
def resolve_fixture(bundle: Bundle, number: str) -> tuple[int, bool]:
    """Index of the fixture the paper calls ``number``: ``(index, exact)``.

    The one rule of ``bundle.views.find_fixture`` (the id itself, else the one id ending in
    that number); when the room has no such fixture, index ``(number - 1) mod N`` with
    ``exact`` False, so a smaller test room still has something to plot.
    """
    try:
        return find_fixture(bundle, number), True
    except KeyError:
        return (int(number) - 1) % bundle.n_fixtures, False


# ---- saving a run -----------------------------------------------------------------------
TRACE_FIELDS = ("u", "y", "J", "power_w", "kkt", "t_seconds")


def trace_arrays(trace: Any) -> dict[str, np.ndarray]:
    out = {}
    for k in TRACE_FIELDS:
        v = getattr(trace, k, None)
        if v is not None:
            out[k] = np.asarray(v, dtype=float)
    times = getattr(trace, "times", None)
    out["times"] = np.asarray([str(t) for t in (times or [])], dtype=str)
    return out


def write_run(trace: Any, summary: dict, run_dir: Path, extra: dict[str, np.ndarray],
              meta: dict) -> None:
    """Save one run: the controller's own outputs plus the demo's ``demo.npz``/``meta.json``.

    ``trace.npz``/``summary.json``/``trace.csv`` come from ``scenario.spec.write_outputs``
    (the files ``lightloop simulate`` writes). ``demo.npz``
    holds what the report needs to recompute every number: the setpoint readings ``y_des``,
    the daylight ``d`` per step, fixture power, adjacency, step hours. ``meta.json`` is
    written last: its presence marks the run complete.
    """
    run_dir.mkdir(parents=True, exist_ok=True)
    meta_path = run_dir / "meta.json"
    if meta_path.exists():
        meta_path.unlink()
    write_outputs(trace, summary, run_dir)
    save_npz(run_dir / "demo.npz", extra)
    write_meta(run_dir, meta)


def write_meta(run_dir: Path, meta: dict) -> None:
    atomic_write_text(Path(run_dir) / "meta.json", json_dumps(meta))


def save_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    atomic_write_bytes(path, buf.getvalue())


__all__ = ["Skipped", "obtain_bundle", "resolve_fixture", "trace_arrays", "write_run",
           "write_meta", "save_npz"]
