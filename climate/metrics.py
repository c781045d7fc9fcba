"""Annual daylight metrics on a workplane grid: DA, sDA, ASE, UDI, and the target met.

Inputs are hourly illuminances ``E`` (T, G) in lux at G workplane points and a boolean
mask of the analysis hours (T,). Definitions (``docs/climate.md``, "Annual metrics"):

* **DA** (daylight autonomy, per point): the fraction of analysis hours with
  ``E >= threshold`` (300 lx by default);
* **sDA_300/50%** (IES LM-83-12): the fraction of points whose DA_300 is at least 50 %;
* **ASE_1000,250h** (IES LM-83-12): the fraction of points that receive *direct sunlight
  only* (no interreflection, LM-83's rule: ``E_sun``) of at least 1000 lx for more than
  250 analysis hours;
* **UDI** (useful daylight illuminance, Mardaljevic's bands): per point, the fractions of
  hours in ``[0, 100)`` (fell short), ``[100, 300)`` (supplementary), ``[300, 3000]``
  (autonomous) and above 3000 lx (exceeded);
* **target met** (the controlled room): per point, the fraction of (occupied) hours with
  daylight plus electric light ``E_total >= target``.

LM-83's analysis hours are 08:00-18:00 local *standard* time on every day of the year
(3650 hours): :func:`lm83_hours`. LM-83 also asks that sDA be computed with operable
shades closed whenever more than 2 % of the points see direct sun above 1000 lx; we model
no shades, so ``sDA`` here is the "no shades" value and says so.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

DEFAULT_UDI_BANDS = (100.0, 300.0, 3000.0)
LM83_HOURS = (8, 18)


def _prep(E, hours) -> tuple[np.ndarray, np.ndarray]:
    E = np.asarray(E, dtype=float)
    if E.ndim != 2:
        raise ValueError(f"illuminance must be (hours, points), got shape {E.shape}")
    h = np.ones(E.shape[0], bool) if hours is None else np.asarray(hours, dtype=bool)
    if h.shape != (E.shape[0],):
        raise ValueError(f"hours mask has shape {h.shape}, expected ({E.shape[0]},)")
    if not h.any():
        raise ValueError("no analysis hours: the hours mask selects nothing")
    return E, h


def _fraction_at_least(E, h, thr) -> np.ndarray:
    return np.count_nonzero(E[h] >= thr, axis=0) / float(h.sum())


def daylight_autonomy(E, threshold: float = 300.0, hours=None) -> np.ndarray:
    """(G,) fraction of the analysis hours with ``E >= threshold`` at each point."""
    E, h = _prep(E, hours)
    return _fraction_at_least(E, h, threshold)


def spatial_daylight_autonomy(E, threshold: float = 300.0, fraction: float = 0.5,
                              hours=None) -> float:
    """sDA: the fraction of points whose DA at ``threshold`` is at least ``fraction``."""
    return float(np.mean(daylight_autonomy(E, threshold, hours) >= fraction))


def sun_hours(E_sun, threshold: float = 1000.0, hours=None) -> np.ndarray:
    """(G,) analysis hours with direct-sun-only illuminance of at least ``threshold``."""
    E, h = _prep(E_sun, hours)
    return np.count_nonzero(E[h] >= threshold, axis=0)


def annual_sunlight_exposure(E_sun, threshold: float = 1000.0, max_hours: int = 250,
                             hours=None) -> float:
    """ASE: the fraction of points with more than ``max_hours`` hours of direct sun at or
    above ``threshold`` (``E_sun``: direct sun only, LM-83)."""
    return float(np.mean(sun_hours(E_sun, threshold, hours) > max_hours))


def useful_daylight_illuminance(E, bands=DEFAULT_UDI_BANDS, hours=None) -> dict[str, np.ndarray]:
    """Per point, the fraction of hours in each UDI band (``fell_short``, ``supplementary``,
    ``autonomous``, ``exceeded``; the four sum to 1). ``bands`` = (low, supplementary
    limit, high) in lux; the autonomous band includes its upper limit."""
    E, h = _prep(E, hours)
    lo, mid, hi = (float(b) for b in bands)
    if not 0 <= lo <= mid <= hi:
        raise ValueError(f"UDI bands must increase, got {bands}")
    x = E[h]
    n = float(x.shape[0])
    return {"fell_short": np.count_nonzero(x < lo, axis=0) / n,
            "supplementary": np.count_nonzero((x >= lo) & (x < mid), axis=0) / n,
            "autonomous": np.count_nonzero((x >= mid) & (x <= hi), axis=0) / n,
            "exceeded": np.count_nonzero(x > hi, axis=0) / n}


def target_met(E_total, target, hours=None, tolerance: float = 0.0) -> np.ndarray:
    """(G,) fraction of the (occupied) hours each point gets at least ``target`` lux
    (scalar or per point) from daylight and electric light together; ``tolerance`` is a
    relative allowance (0.02: 2 % below the target still counts)."""
    E, h = _prep(E_total, hours)
    t = np.broadcast_to(np.asarray(target, dtype=float), (E.shape[1],))
    return _fraction_at_least(E, h, t * (1.0 - tolerance))


def lm83_hours(hour_of_day: np.ndarray, start: int = LM83_HOURS[0], end: int = LM83_HOURS[1]) -> np.ndarray:
    """LM-83's analysis hours from each row's clock hour (the hour its interval starts):
    ``start <= hour < end`` every day (08:00-18:00: 3650 hours a year)."""
    h = np.asarray(hour_of_day)
    return (h >= start) & (h < end)


@dataclass
class AnnualMetrics:
    """The designer's numbers for one workplane and year (fractions in [0, 1])."""

    points: np.ndarray           # (G, 3)
    analysis_hours: int
    da: np.ndarray               # (G,) DA_300
    sda: float                   # sDA_300/50% (no shades)
    ase: float                   # ASE_1000,250h
    sun_hours: np.ndarray        # (G,) hours >= 1000 lx direct sun
    udi: dict[str, np.ndarray]   # per band, (G,)
    thresholds: dict[str, Any]

    def to_json(self) -> dict[str, Any]:
        return {"analysis_hours": self.analysis_hours, "sDA_300_50": self.sda,
                "ASE_1000_250h": self.ase, "DA_300_mean": float(self.da.mean()),
                "UDI_mean": {k: float(v.mean()) for k, v in self.udi.items()},
                "thresholds": self.thresholds,
                "note": "sDA without operable shades (none modelled); ASE from direct sun only"}


def annual_metrics(E, E_sun, hours, *, da_threshold: float = 300.0, sda_fraction: float = 0.5,
                   ase_threshold: float = 1000.0, ase_hours: int = 250,
                   udi_bands=DEFAULT_UDI_BANDS, points=None) -> AnnualMetrics:
    """All of the above for daylight ``E`` and direct-sun-only ``E_sun`` (T, G), lux."""
    E, h = _prep(E, hours)
    da = _fraction_at_least(E, h, da_threshold)
    sh = sun_hours(E_sun, ase_threshold, h)
    return AnnualMetrics(
        points=np.zeros((E.shape[1], 3)) if points is None else np.asarray(points, float),
        analysis_hours=int(h.sum()), da=da, sda=float(np.mean(da >= sda_fraction)),
        ase=float(np.mean(sh > ase_hours)), sun_hours=sh,
        udi=useful_daylight_illuminance(E, udi_bands, h),
        thresholds={"DA_lux": da_threshold, "sDA_fraction": sda_fraction,
                    "ASE_lux": ase_threshold, "ASE_hours": ase_hours, "UDI_bands_lux": list(udi_bands)})


__all__ = ["DEFAULT_UDI_BANDS", "LM83_HOURS", "daylight_autonomy", "spatial_daylight_autonomy",
           "sun_hours", "annual_sunlight_exposure", "useful_daylight_illuminance", "target_met",
           "lm83_hours", "AnnualMetrics", "annual_metrics"]
