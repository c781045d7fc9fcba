"""How far to trust each fitted effect: held-out contribution, parameter uncertainty,
practical size, bounds, and a verdict.

For every effect e of a fitted model (docs/calibration.md, "Trust per effect"):

* **held-out contribution**: the rise of the held-out RMSE when e is removed and the
  other effects are refitted, with the one-sided z of the per-reading difference of
  squared residuals;
* **parameter uncertainty**: standard errors from the Gauss-Newton covariance
  ``s^2 (J^T J)^-1``, ``s^2 = SSE / (n - p)`` on the training rows (discrete settings --
  a lag, a wiring map, a fault's location, a window's edges -- have none);
* **practical size**: the largest RMS change, over the sensor channels, that e makes to
  the predicted readings (the others unchanged); it must reach
  ``max(0.5 sigma_floor, 0.001 x the reading range)`` (range: the 99.9th percentile of
  the measured readings) -- smaller corrections change no control decision, whatever
  their statistics;
* **bounds**: parameter elements at a physical bound where the data pull beyond it
  (the cost falls going out of bounds);
* **stability**: when unexplained structure remains, the effect is refitted together
  with a library-free model of that structure (held fixed, :func:`.diagnosis.structure_tests`);
  if its prediction then moves by more than half its own size, it was absorbing structure
  it does not model.

Verdict: ``confirmed`` (held-out z > the threshold, practical, no active bound, stable),
``rejected`` (not significant, or below the practical size) or ``partial`` (significant and
practical but at a bound or unstable). Only confirmed effects are written.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .fitting import Fitter, effect, heldout_z


def min_practical_size(nf_sigma: float | None, Y: np.ndarray) -> float:
    y = np.abs(Y[np.isfinite(Y)])
    rng = float(np.quantile(y, 0.999)) if y.size else 1.0
    return max(0.5 * (nf_sigma or 0.0), 1e-3 * rng)


def _channel_rms_max(A: np.ndarray, B: np.ndarray) -> float:
    return float(np.sqrt(np.mean((A - B) ** 2, axis=0)).max()) if A.size else 0.0


def uncertainty(info: dict | None, specs: dict, fitter: Fitter) -> dict[str, dict[str, Any]]:
    """{effect: {"std_error": {element: se}, "at_bound": [elements]}} from a fit's info."""
    out: dict[str, dict[str, Any]] = {n: {"std_error": {}, "at_bound": []} for n in specs}
    if not info:
        return out
    A, x, lo, hi = info["A"], info["x"], info["lo"], info["hi"]
    n, p = info["n"], x.size
    s2 = info["sse"] / max(n - p, 1)
    d = np.diag(A)
    ok = d > 1e-14 * max(float(d.max()), 1e-300)
    se = np.full(p, math.nan)
    if ok.any():
        sub = A[np.ix_(ok, ok)]
        try:
            cov = np.linalg.pinv(sub, rcond=1e-12, hermitian=True) * s2
            se[ok] = np.sqrt(np.maximum(np.diag(cov), 0.0))
        except np.linalg.LinAlgError:
            pass
    g = info.get("g")
    span = np.where(np.isfinite(hi - lo), hi - lo, 1.0)
    for i, name in enumerate(info["names"]):
        a, b = info["offsets"][i], info["offsets"][i + 1]
        names = effect(name).vector_names(specs[name], fitter.ctx)
        for j, el in zip(range(a, b), names):
            out[name]["std_error"][el] = None if not np.isfinite(se[j]) else float(se[j])
            at_lo = x[j] - lo[j] <= 1e-6 * span[j]
            at_hi = hi[j] - x[j] <= 1e-6 * span[j]
            # dC/dx = 2 g (g = J^T r, J = d resid / dx): does the cost fall going out?
            pull_out = g is None or (at_lo and g[j] > 0) or (at_hi and g[j] < 0)
            if (at_lo or at_hi) and pull_out:
                out[name]["at_bound"].append(f"{el} at its {'lower' if at_lo else 'upper'} bound "
                                             f"{lo[j] if at_lo else hi[j]:.4g}")
    return out


def assess(fitter: Fitter, specs: dict[str, dict], *, info: dict | None, z_threshold: float,
           min_size: float, structure: np.ndarray | None = None, progress=None) -> list[dict[str, Any]]:
    """One entry per effect of ``specs`` (see module docstring). ``structure`` (T, K): the
    library-free prediction of the unexplained residual, for the stability check."""
    say = progress or (lambda *a: None)
    unc = uncertainty(info, specs, fitter)
    R_full = fitter.residual(specs, "test")
    rmse_full = float(np.sqrt(np.mean(R_full ** 2)))
    P_full = fitter.predict(specs)[:, fitter.cols]
    out = []
    stab_specs = None
    if structure is not None and specs:
        say("checking effects", "stability")
        fitter.shift = structure
        try:
            stab_specs = fitter.fit(specs, list(specs), max_nfev=30)
        finally:
            fitter.shift = None
    for name in specs:
        say("checking effects", name)
        rest = {k: v for k, v in specs.items() if k != name}
        size = _channel_rms_max(P_full, fitter.predict(rest)[:, fitter.cols])
        refit = fitter.fit(rest, list(rest), max_nfev=25) if rest else rest
        R_red = fitter.residual(refit, "test")
        rmse_red = float(np.sqrt(np.mean(R_red ** 2)))
        z = heldout_z(R_red, R_full)
        stable, moved = True, 0.0
        if stab_specs is not None:
            alt = {**specs, name: stab_specs[name]}
            moved = _channel_rms_max(P_full, fitter.predict(alt)[:, fitter.cols])
            stable = moved <= 0.5 * max(size, 1e-300)
        bounds = unc[name]["at_bound"]
        significant = z > z_threshold
        practical = size >= min_size
        if not significant or not practical:
            verdict = "rejected"
        elif bounds or not stable:
            verdict = "partial"
        else:
            verdict = "confirmed"
        why = []
        if not significant:
            why.append(f"held-out z {z:.2f} <= {z_threshold:g}: removing it does not make the "
                       "held-out prediction significantly worse")
        if not practical:
            why.append(f"its largest change to a reading channel ({size:.3g} RMS) is below the "
                       f"practical size {min_size:.3g}")
        if bounds:
            why.append("at a physical bound (" + "; ".join(bounds) + "): the data want more than "
                       "the effect can physically be")
        if not stable:
            why.append(f"its prediction moves by {moved:.3g} (over half its size {size:.3g}) when "
                       "the unexplained structure is modelled: it was absorbing structure it does "
                       "not describe")
        out.append({"name": name, "verdict": verdict,
                    "heldout_contribution": {"rmse_without": rmse_red, "rmse_with": rmse_full,
                                             "rmse_drop": rmse_red - rmse_full, "z": z},
                    "size": {"rms_change_max": size, "min_practical": min_size},
                    "uncertainty": unc[name]["std_error"], "at_bound": bounds,
                    "stability": None if stab_specs is None else {"moved": moved, "stable": stable},
                    "reason": "; ".join(why)})
    return out
