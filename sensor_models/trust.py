"""How far to trust each fitted effect: held-out contribution, parameter uncertainty,
practical size, bounds, and a verdict.

For every effect e of a fitted model (docs/calibration.md, "Trust per effect"):

* **held-out contribution**: the rise of the held-out RMSE when e is removed and the
  other effects are refitted, with the one-sided z of the per-reading difference of
  squared residuals (significant: z > the threshold, or, for an effect that changes fewer
  held-out readings than that can show, z >= 0.8 sqrt(their number):
  :func:`.fitting.heldout_support`);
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
* **consistency**: the model is refitted on each half of the training blocks (blocks
  0, 3, 6, ... and 2, 5, 8, ...: both halves span the log); if e's prediction from one half
  differs from the other's by more than twice the practical size (about the noise floor)
  and more than 2 % of its own size, its parameters depend on which part of the log they
  were fitted to -- a correct effect, fitted on thousands of readings either way, agrees
  with itself far better than that -- so it
  is absorbing part of a problem it does not describe (a wiring swap bent into gains) --
  unless the whole model already predicts the held-out readings to the noise floor
  (held-out RMSE <= 1.1 sigma_floor): then nothing is left that it could be absorbing, and
  the halves differ only along a direction the data barely fix (a crosstalk diagonal traded
  against an angular exponent moves each half's prediction by about sigma, harmlessly). An
  effect confined to a time window (``occlusion``) is judged where it acts instead (a half
  may not see it): the residual inside its window on its sensor must be no larger than
  1.5 x that sensor's residual outside the window (and the noise floor) -- a gain window
  fitted to a flickering light leaves the flicker inside it. The halves are fitted with
  the probes the search kept (structure outside the library that they capture is then not
  held against a real effect).

Verdict: ``confirmed`` (held-out z > the threshold, practical, no active bound, consistent),
``rejected`` (not significant, or below the practical size) or ``partial`` (significant and
practical but at a bound or inconsistent). Only confirmed effects are written.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .fitting import Fitter, effect, heldout_support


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


#: effects confined to a time window: a half of the training blocks may not see them
WINDOWED = ("occlusion",)


def _halves(fitter: Fitter) -> tuple[np.ndarray, np.ndarray]:
    """Training rows of the even-numbered and the odd-numbered training blocks."""
    from .diagnosis import segments

    segs = segments(fitter.data.train)
    a = [np.arange(s, e) for i, (s, e) in enumerate(segs) if i % 2 == 0]
    b = [np.arange(s, e) for i, (s, e) in enumerate(segs) if i % 2 == 1]
    if not a or not b:  # one training block: split it in two
        tr = fitter.rows("train")
        return tr[: len(tr) // 2], tr[len(tr) // 2:]
    return np.concatenate(a), np.concatenate(b)


def prune_parts(fitter: Fitter, specs: dict[str, dict], min_size: float) -> tuple[dict, list[str]]:
    """Drop the parts of multi-part effects (a second fault, window or drifting device)
    whose own change to the readings is below the practical size; (specs, dropped labels)."""
    P = fitter.predict(specs)[:, fitter.cols]
    dropped = []
    out = dict(specs)
    for name, p in specs.items():
        for label, without in effect(name).parts(p, fitter.ctx):
            size = _channel_rms_max(P, fitter.predict({**out, name: without})[:, fitter.cols])
            if size < min_size:
                out[name] = without
                dropped.append(f"{name} {label} (its change {size:.3g} is below the practical "
                               f"size {min_size:.3g})")
                break  # one part at a time: the parts left are judged again
    return out, dropped


def assess(fitter: Fitter, specs: dict[str, dict], *, info: dict | None, z_threshold: float,
           min_size: float, probes: dict[str, dict] | None = None,
           noise_sigma: float | None = None, progress=None) -> list[dict[str, Any]]:
    """One entry per effect of ``specs`` (see module docstring). ``probes``: the probes the
    search kept; the halves are fitted with them, so structure they capture (a light
    switched on mid-log) does not make a real effect look inconsistent. ``noise_sigma``: the
    noise floor; a model at it is not held inconsistent by its halves."""
    say = progress or (lambda *a: None)
    unc = uncertainty(info, specs, fitter)
    R_full = fitter.residual(specs, "test")
    rmse_full = float(np.sqrt(np.mean(R_full ** 2)))
    at_floor = bool(noise_sigma) and rmse_full <= 1.1 * float(noise_sigma)
    P_full = fitter.predict(specs)[:, fitter.cols]
    halves = []
    if specs:
        say("checking effects", "consistency")
        both = {**specs, **(probes or {})}
        for rows in _halves(fitter):
            halves.append(fitter.fit(both, list(both), rows=rows, max_nfev=25))
    out = []
    for name in specs:
        say("checking effects", name)
        rest = {k: v for k, v in specs.items() if k != name}
        size = _channel_rms_max(P_full, fitter.predict(rest)[:, fitter.cols])
        refit = fitter.fit(rest, list(rest), max_nfev=25) if rest else rest
        R_red = fitter.residual(refit, "test")
        rmse_red = float(np.sqrt(np.mean(R_red ** 2)))
        significant, z, n_changed = heldout_support(R_red, R_full, z_threshold)
        consistent, moved = True, None
        if name in WINDOWED and hasattr(effect(name), "where"):
            R_all = fitter.residual(specs)
            for chans, on in effect(name).where(specs[name], fitter.ctx, fitter.data.t):
                k = fitter.pos[chans]
                k = k[k >= 0]
                if k.size == 0 or on.sum() < 3 or (~on).sum() < 3:
                    continue
                inside = float(np.sqrt(np.mean(R_all[on][:, k] ** 2)))
                outside = float(np.sqrt(np.mean(R_all[~on][:, k] ** 2)))
                if inside > 1.5 * max(outside, min_size):
                    consistent, moved = False, inside
        elif halves:
            pa = fitter.predict({**specs, name: halves[0][name]})[:, fitter.cols]
            pb = fitter.predict({**specs, name: halves[1][name]})[:, fitter.cols]
            moved = _channel_rms_max(pa, pb)
            consistent = moved <= max(0.02 * size, 2.0 * min_size) or at_floor
        bounds = unc[name]["at_bound"]
        practical = size >= min_size
        if not significant or not practical:
            verdict = "rejected"
        elif bounds or not consistent:
            verdict = "partial"
        else:
            verdict = "confirmed"
        why = []
        if not significant:
            why.append(f"held-out z {z:.2f} <= {z_threshold:g} (over the {n_changed} held-out "
                       "readings it changes): removing it does not make the held-out prediction "
                       "significantly worse")
        if not practical:
            why.append(f"its largest change to a reading channel ({size:.3g} RMS) is below the "
                       f"practical size {min_size:.3g}")
        if bounds:
            why.append("at a physical bound (" + "; ".join(bounds[:4]) +
                       (f"; and {len(bounds) - 4} more" if len(bounds) > 4 else "") +
                       "): the data want more than the effect can physically be")
        if not consistent and name in WINDOWED:
            why.append(f"the residual inside its window ({moved:.3g} RMS) is well above that "
                       "sensor's outside it: it explains only part of what happens there")
        elif not consistent:
            why.append(f"fitted on the two halves of the training blocks its predictions differ by "
                       f"{moved:.3g} (its size is {size:.3g}): it is absorbing part of a problem it "
                       "does not describe")
        out.append({"name": name, "verdict": verdict,
                    "heldout_contribution": {"rmse_without": rmse_red, "rmse_with": rmse_full,
                                             "rmse_drop": rmse_red - rmse_full, "z": z},
                    "size": {"rms_change_max": size, "min_practical": min_size},
                    "uncertainty": unc[name]["std_error"], "at_bound": bounds,
                    "consistency": None if moved is None else {"halves_differ": moved,
                                                               "consistent": consistent,
                                                               "model_at_noise_floor": at_floor},
                    "reason": "; ".join(why)})
    return out
