"""The sensor noise floor: how small a residual can get, estimated from the log itself.

A perfect model leaves only the sensor's noise; a calibration is "at the floor" when its
held-out residual is no larger. The floor here holds for the sensors a commissioning
engineer meets:

* **Quantised readings** (an ADC): :func:`lattice` finds a step q with every reading on
  ``o + q k`` (k integer). Rounding adds variance q^2/12 to every reading, and identical
  repeats are then data, not clipping.
* **Noise that grows with the reading** (shot noise, a sensor's relative accuracy):
  sigma(y) = a + b y is fitted to the spread of the noise estimates per reading level, and
  residuals are judged standardised, r / sigma(y_hat).
* **Logs without repeated commands** (closed loop): the floor comes from the innovation
  of the residual in time -- second differences r_{i+1} - 2 r_i + r_{i-1}, which cancel any
  structure that is smooth over three samples, have variance 6 sigma^2 -- instead of from
  runs of identical commands.

:func:`estimate` returns a :class:`NoiseFloor` that names the estimate used (``method``):
``"repeated_commands"`` (differences of consecutive residuals within runs of identical
commands: variance 2 sigma^2), ``"time_differences"`` (the innovation), or ``"none"``
when neither has enough samples; then the report says so and claims nothing about noise.
Robust spreads: a trimmed mean square (values beyond 5 x a robust scale dropped, twice),
so a few structured outliers do not inflate it and a lattice of identical values does not
collapse it to zero.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

MIN_PAIRS = 30          # difference samples (rows x channels) a method needs
MIN_ROWS = 12           # rows with usable differences


@dataclass
class NoiseFloor:
    method: str                       # repeated_commands | time_differences | none
    sigma: float | None               # RMS floor over the held-out predictions (normalised units)
    a: float | None = None            # sigma(y) = a + b y (before the lattice term)
    b: float | None = None
    quantization_step: float | None = None
    quantization_origin: float | None = None
    n_samples: int = 0
    level_dependent: bool = False
    notes: list[str] = field(default_factory=list)

    @property
    def known(self) -> bool:
        return self.sigma is not None and self.sigma > 0

    def sd(self, y_hat: np.ndarray) -> np.ndarray:
        """sigma(y_hat) per reading: sqrt((a + b max(y_hat, 0))^2 + q^2 / 12 ... capped
        below at q / sqrt(12))."""
        if self.a is None:
            return np.full(np.shape(y_hat), np.nan)
        s = (self.a or 0.0) + (self.b or 0.0) * np.maximum(np.asarray(y_hat, float), 0.0)
        q = self.quantization_step or 0.0
        return np.sqrt(np.maximum(s ** 2, q * q / 12.0))

    def to_json(self) -> dict:
        return asdict(self)


def _trimmed_ms(d: np.ndarray, floor: float = 0.0) -> float:
    """Trimmed mean square of ``d`` (see module docstring)."""
    d = d[np.isfinite(d)]
    if d.size == 0:
        return math.nan
    keep = d
    for _ in range(2):
        scale = max(1.4826 * float(np.median(np.abs(keep))), math.sqrt(float(np.mean(keep ** 2))) * 0.2, floor)
        keep = d[np.abs(d) <= 5.0 * scale] if scale > 0 else d
        if keep.size == 0:
            keep = d
            break
    return float(np.mean(keep ** 2))


def lattice(Y: np.ndarray, *, tol: float = 1e-6) -> tuple[float, float] | None:
    """(step q, origin o) when the readings sit on a lattice o + q k, else None.

    Candidate q: the smallest gap between distinct readings (pooled over channels),
    refined by least squares on the lattice indices; accepted when >= 99.5 % of the
    readings are within ``tol`` q of a lattice point, there are fewer distinct values than
    half the readings (real-valued noisy readings are all distinct) and at least 4 levels.
    """
    v = np.asarray(Y, float)
    v = v[np.isfinite(v)].ravel()
    if v.size < 50:
        return None
    u = np.unique(v)
    if u.size < 4 or u.size > 0.5 * v.size:
        return None
    gaps = np.diff(u)
    gaps = gaps[gaps > 1e-12 * max(float(np.abs(u).max()), 1e-300)]
    if gaps.size == 0:
        return None
    q = float(np.min(gaps))
    for _ in range(2):
        o = float(u[0])
        k = np.round((u - o) / q)
        if k.max() < 3:
            return None
        A = np.c_[np.ones_like(k), k]
        o, q = (float(x) for x in np.linalg.lstsq(A, u, rcond=None)[0])
    k = np.round((v - o) / q)
    on = np.abs(v - o - q * k) <= tol * q + 1e-12 * np.abs(v)
    if on.mean() < 0.995:
        return None
    # report the lattice point nearest zero as the origin
    o = o - q * round(o / q)
    return q, o


def _differences(R: np.ndarray, P: np.ndarray, U: np.ndarray, t: np.ndarray,
                 clipped: np.ndarray) -> tuple[str, np.ndarray, np.ndarray, float]:
    """(method, noise samples scaled to sigma units, their level, sample variance factor).

    Repeated commands first; otherwise the second differences in time (uniformly spaced
    triples only)."""
    same = np.all(U[1:] == U[:-1], axis=1)
    if same.sum() >= MIN_ROWS:
        d = (R[1:] - R[:-1])[same]
        lev = 0.5 * (P[1:] + P[:-1])[same]
        ok = ~(clipped[1:] | clipped[:-1])[same]
        if ok.sum() >= MIN_PAIRS:
            return "repeated_commands", d[ok], lev[ok], 2.0
    if len(t) >= MIN_ROWS + 2:
        dt = np.diff(t)
        even = np.abs(dt[1:] - dt[:-1]) <= 1e-6 * np.maximum(dt[1:], 1e-12)
        d = (R[2:] - 2 * R[1:-1] + R[:-2])[even]
        lev = P[1:-1][even]
        ok = ~(clipped[2:] | clipped[1:-1] | clipped[:-2])[even]
        if ok.sum() >= MIN_PAIRS:
            return "time_differences", d[ok], lev[ok], 6.0
    return "none", np.zeros(0), np.zeros(0), 1.0


def estimate(R: np.ndarray, P: np.ndarray, U: np.ndarray, t: np.ndarray, Y: np.ndarray,
             *, held_out: np.ndarray | None = None) -> NoiseFloor:
    """The floor for residual ``R`` (T, K) of predictions ``P`` (T, K) of readings ``Y``.

    Readings at their channel's maximum that repeat (a clipped sensor) are left out. The
    level dependence sigma(y) = a + b y is kept when the spread in the top third of the
    reading levels differs from the bottom third by more than 30 % and its fit explains it;
    ``sigma`` is the RMS of sigma(y_hat) over the held-out rows (all rows without them)."""
    notes = []
    lat = lattice(Y)
    q, o = (lat if lat else (None, None))
    ymax = np.nanmax(Y, axis=0, keepdims=True)
    clipped = (Y >= ymax - 1e-12 * np.abs(ymax)) & (np.sum(Y >= ymax - 1e-12 * np.abs(ymax), axis=0) >= 3)
    method, d, lev, k = _differences(R, P, U, t, clipped)
    if method == "none":
        notes.append("no floor: fewer than "
                     f"{MIN_PAIRS} usable noise samples (no runs of repeated commands, and too "
                     "few evenly spaced rows for the innovation estimate)")
        return NoiseFloor(method="none", sigma=None, quantization_step=q,
                          quantization_origin=o, notes=notes)
    dq = q or 0.0
    scale = d / math.sqrt(k)
    ms = _trimmed_ms(scale.ravel(), floor=dq / math.sqrt(12.0) if dq else 0.0)
    a, b = math.sqrt(ms), 0.0
    lv = lev.ravel()
    sv = scale.ravel()
    level_dep = False
    if lv.size >= 6 * MIN_PAIRS and np.ptp(lv) > 0:
        edges = np.unique(np.quantile(lv, np.linspace(0, 1, 9)))
        idx = np.clip(np.searchsorted(edges, lv, side="right") - 1, 0, len(edges) - 2)
        xs, ss, ws = [], [], []
        for bi in range(len(edges) - 1):
            sel = idx == bi
            if sel.sum() >= MIN_PAIRS:
                xs.append(float(np.mean(np.maximum(lv[sel], 0.0))))
                ss.append(math.sqrt(_trimmed_ms(sv[sel])))
                ws.append(float(sel.sum()))
        if len(xs) >= 4:
            xs, ss, ws = np.array(xs), np.array(ss), np.array(ws)
            lo3, hi3 = ss[: max(1, len(ss) // 3)].mean(), ss[-max(1, len(ss) // 3):].mean()
            if hi3 > 1.3 * lo3 or lo3 > 1.3 * hi3:
                Wt = np.sqrt(ws)
                coef = np.linalg.lstsq(np.c_[np.ones_like(xs), xs] * Wt[:, None], ss * Wt, rcond=None)[0]
                fit = coef[0] + coef[1] * xs
                resid_lin = float(np.sum(ws * (ss - fit) ** 2))
                resid_const = float(np.sum(ws * (ss - np.average(ss, weights=ws)) ** 2))
                if coef[0] > 0 and resid_lin < 0.5 * resid_const:
                    a, b = float(coef[0]), float(coef[1])
                    level_dep = True
                    notes.append(f"noise grows with the reading: sigma(y) = {a:.3g} + {b:.3g} y")
    if q:
        notes.append(f"readings are quantised (step {q:.4g}): variance q^2/12 = "
                     f"({q / math.sqrt(12):.3g})^2 is part of the floor")
    nf = NoiseFloor(method=method, sigma=None, a=a, b=b, quantization_step=q, quantization_origin=o,
                    n_samples=int(d.size), level_dependent=level_dep, notes=notes)
    rows = held_out if held_out is not None and held_out.any() else np.ones(len(P), bool)
    nf.sigma = float(np.sqrt(np.mean(nf.sd(P[rows]) ** 2))) or None
    return nf


def standardised_rms(R: np.ndarray, P: np.ndarray, nf: NoiseFloor) -> float | None:
    """RMS of r / sigma(y_hat): 1 at the floor (None without a floor)."""
    if not nf.known:
        return None
    s = nf.sd(P)
    return float(np.sqrt(np.mean((R / s) ** 2)))
