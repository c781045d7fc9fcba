"""Is the saving the controller's or the daylight's?  "Daylight alone is above the setpoint".

A run in a sunny room can report "0.1 % of the baseline" because daylight alone meets the
target and every light is off: a true figure, but not a success of the controller. This
module says so, from the run itself (docs/demo.md, "Daylight alone"):

* a step is *daylight-sufficient* when at every sensor the daylight reading alone has at
  least the setpoint's luminance, ``Y(d_t,m) >= Y(y_des,m)`` (Rec.709 weights,
  ``bundle.reading_luminance``; sensors with an unlit setpoint are left out);
* ``hours_above`` is the duration of the daylight-sufficient steps inside the energy window
  (the working hours), ``working_hours`` the duration of all steps in it (each step lasts
  until the next, the last as long as the one before);
* the lights are *off* in those steps when their mean electrical power is at most
  ``OFF_PCT`` (1 %) of fully on.

:func:`daylight_verdict` returns the figures and the sentence the terminal and the report
print ("daylight alone is above the setpoint in 11 of 12 working hours; the lights are
off"). Pure (NumPy); :func:`run_daylight` finds the run's daylight readings in its plant.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..bundle import Bundle, BundleError, load_bundle, reading_luminance
from ..controller.energy import window_mask

OFF_PCT = 1.0
MOST = 0.5  # "most of the working hours": more than this share


@dataclass
class DaylightVerdict:
    hours_above: float          # daylight-sufficient hours inside the window
    working_hours: float        # hours of the window the run covers
    steps_above: int
    steps_in_window: int
    lights_pct_when_above: float | None  # mean power in those steps, % of fully on
    window: list[str] | None
    sentence: str               # "" when daylight alone never meets the setpoint
    most: bool                  # daylight alone meets the setpoint most of the working hours

    def to_json(self) -> dict:
        return asdict(self)


def _hours(x: float) -> str:
    return f"{x:.0f}" if abs(x - round(x)) < 0.05 else f"{x:.1f}"


def daylight_verdict(y_des, d, *, times=(), t_seconds=None, window=None, power_w=None,
                     full_on_w: float | None = None, step_seconds: float = 600.0) -> DaylightVerdict:
    """The verdict of one run: ``y_des`` (3M,) setpoint readings, ``d`` (T, 3M) daylight
    readings per step, ``times`` ISO strings (empty: every step is in the window),
    ``t_seconds`` (T,) step starts, ``power_w`` (T,) and ``full_on_w`` for the lights."""
    d = np.atleast_2d(np.asarray(d, dtype=float))
    T = len(d)
    Ys = reading_luminance(np.asarray(y_des, dtype=float))
    Yd = reading_luminance(d)                                   # (T, M)
    lit = Ys > 0
    # "at least", up to float round-off (1e-9 relative)
    above = np.all(Yd[:, lit] >= Ys[lit] * (1 - 1e-9), axis=1) if lit.any() else np.zeros(T, bool)
    mask = window_mask(list(times), window) if times else None
    inwin = np.ones(T, bool) if mask is None else mask
    ts = np.arange(T) * step_seconds if t_seconds is None else np.asarray(t_seconds, dtype=float)
    gaps = np.diff(ts)
    dur = np.r_[gaps, gaps[-1] if len(gaps) else step_seconds] / 3600.0
    sel = inwin & above
    hours_above, working = float(dur[sel].sum()), float(dur[inwin].sum())
    pct = None
    if power_w is not None and full_on_w and sel.any():
        pct = 100.0 * float(np.mean(np.asarray(power_w, dtype=float)[sel])) / float(full_on_w)
    where = "working hours" if mask is not None else "hours of the run"
    most = working > 0 and hours_above > MOST * working
    sentence = ""
    if sel.any():
        sentence = (f"daylight alone is above the setpoint in {_hours(hours_above)} of "
                    f"{_hours(working)} {where}")
        if pct is not None:
            sentence += ("; the lights are off" if pct <= OFF_PCT else
                         f"; the lights draw {pct:.0f} % of full power then")
        if most:
            sentence += " (the energy saving is the daylight's, not the controller's)"
    return DaylightVerdict(hours_above, working, int(sel.sum()), int(inwin.sum()), pct,
                           list(window) if (window is not None and mask is not None) else None,
                           sentence, bool(most))


def run_daylight(summary: dict, n_steps: int, bundle: Bundle | None = None) -> np.ndarray | None:
    """The daylight readings (n_steps, 3M) the run's sensors saw: the plant bundle's ``D``
    (``summary["plant"]`` when that is a bundle directory, else ``bundle`` or
    ``summary["bundle"]``); None for a run without daylight or when no bundle is found."""
    if not summary.get("daylight", True):
        return None
    src = summary.get("plant")
    plant = None
    if isinstance(src, str) and src not in ("bundle", "given") and Path(src).is_dir():
        try:
            plant = load_bundle(src)
        except BundleError:
            plant = None
    if plant is None:
        plant = bundle
    if plant is None and summary.get("bundle") and Path(summary["bundle"]).is_dir():
        try:
            plant = load_bundle(summary["bundle"])
        except BundleError:
            return None
    if plant is None or plant.n_times < n_steps:
        return None
    return np.asarray(plant.D[:n_steps], dtype=float)


def verdict_of_run(trace, summary: dict, bundle: Bundle | None = None) -> DaylightVerdict | None:
    """:func:`daylight_verdict` of a :class:`~..controller.loop.Trace` and its summary."""
    d = run_daylight(summary, len(trace.u), bundle)
    if d is None:
        return None
    en = summary.get("energy") or {}
    return daylight_verdict(trace.y_des, d, times=list(trace.times or []), t_seconds=trace.t_seconds,
                            window=en.get("window"), power_w=trace.power_w,
                            full_on_w=en.get("full_on_power_w"))
