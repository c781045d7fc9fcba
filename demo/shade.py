"""Daylight what-if: Experiment 1e with the daylight scaled, and its converged optimum.

Why this section exists. How much Exp-1e dims, and whether uniformity costs energy, depend
on how much daylight the room gets, which its glazing and shading set (the built-in
conference rooms carry interior screens: docs/rooms.md). A designer asks two questions
here, and this section answers both from the same bundle, without a re-bake:

1. *How does the controller behave at other daylight levels?* A further neutral,
   non-diffusing filter of transmittance ``tau`` on the glazing multiplies every daylight
   basis by ``tau`` (light transport is linear), so ``d_t -> tau d_t`` exactly, without a
   re-bake (the filter-glass interreflection is neglected). The factors of
   :func:`shade_factors` are relative to the bundle as baked; a bundle baked with a
   plain-filter interior screen on every window gets "screens raised" (``1 / Tv``) first
   (a scattering or reflecting screen reshapes the daylight and ``C``, so raising it needs
   a re-bake). For each factor the Exp-1e series (aUc = 1, aUb in :data:`SHADE_A_UB`,
   aE = 0) and Exp-1f (aUc = 1, aUb = 0.001, aE = 0.1) run as one vectorised batch with the
   paper's law (30 iterations per 10-minute step).
2. *Does uniformity cost energy in this room at all, or is it the controller's lag?* For the
   same settings the converged optimum of ``J`` (``controller.core.solve``, no lag) is
   computed every :data:`OPT_EVERY` steps of the working hours. docs/demo.md derives why the
   brightness-uniformity term can move the total either way: its gradient sums to zero over
   the fixtures, so it only redistributes light, and the sign of the energy change is set by
   the room's transport ``C`` and by which fixtures are clamped at 0.

Saved in ``out/runs/shade/shade.npz``: ``taus`` (K,) daylight factors and their ``labels``,
``weights`` (S, 3), ``u`` (K, S, T, 3N)
and ``y`` (K, S, T, 3M) of the batch runs, ``u_opt`` (K, S, P, 3N) at the steps ``opt_steps``
(P,), ``D_share`` (K,) (daylight as % of the setpoint reading, working-hours mean), plus
``y_des``, ``u_sp``, ``hours``, ``adjacency``, ``power_w_fixture``. The report recomputes every
figure from these arrays.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..bundle import Bundle
from ..controller.core import Weights, energy_weights, solve
from ..controller.loop import run_batch
from . import experiments as X
from . import metrics, pipeline

#: Daylight multipliers tried, relative to the bundle as baked (1). A bundle whose windows all
#: carry one plain (non-diffusing, non-reflecting) interior screen (``farm.daylight.windows``)
#: also gets "screens raised", 1 / Tv.
SHADE_TAUS = (1.0, 0.3, 0.1, 0.03)
#: The Exp-1e aUb series (paper Table 2), then Exp-1f.
SHADE_A_UB = (0.001, 0.01, 0.1, 1.0)
#: Converged optimum every this many steps (30 min at 10-minute steps).
OPT_EVERY = 3


def shade_factors(bundle: Bundle) -> list[tuple[float, str]]:
    """``[(factor, label)]``: the daylight multipliers of the what-if, largest first.

    With one screen of visible transmittance ``Tv < 1`` on every window the first row is the
    screens raised (``1 / Tv``: the bare glazing) and the smallest multiplier is dropped.
    """
    rows = [(t, "as baked" if t == 1.0 else f"x {t:g}") for t in SHADE_TAUS]
    wins = (((bundle.extra.get("farm") or {}).get("daylight") or {}).get("windows")) or []
    wins = [w for w in wins if isinstance(w, dict)]
    screens = {round(float(w.get("screen_transmittance", 1.0)), 9) for w in wins}
    # raising a screen is a pure scale of D only for a plain filter: one that scatters
    # (openness < Tv) or reflects also reshapes the daylight and C, which needs a re-bake
    plain = all(float(w.get("screen_openness", w.get("screen_transmittance", 1.0)))
                >= float(w.get("screen_transmittance", 1.0)) - 1e-12
                and float(w.get("screen_reflectance", 0.0)) == 0.0 for w in wins)
    if plain and len(screens) == 1 and 0.0 < (tv := screens.pop()) < 1.0:
        rows = [(1.0 / tv, f"screens raised (x {1.0 / tv:.3g})")] + rows[:-1]
    return rows


def shade_weights() -> np.ndarray:
    """(S, 3) settings: Exp-1e for each aUb, then Exp-1f."""
    w = [(X.SWEEP_A_UC, ub, 0.0) for ub in SHADE_A_UB]
    w.append(tuple(X.BY_KEY["exp1f"].weights))
    return np.array(w, dtype=float)


def opt_steps(hours: np.ndarray, every: int = OPT_EVERY,
              window: tuple[str, str] = X.ENERGY_WINDOW) -> np.ndarray:
    """Working-hours steps at which the converged optimum is computed."""
    idx = np.flatnonzero(metrics.window_mask(hours, window))
    return idx[::every]


def run_shade(bundle: Bundle, out_dir: Path, *, source: str, note: str,
              progress: Callable[[str], None] = print) -> Path:
    """Run every (tau, setting) pair; save ``shade.npz`` + ``meta.json``; return the npz path."""
    if not bundle.n_times:
        raise pipeline.Skipped(f"{bundle.room} has no daylight bases: nothing to scale")
    t0 = time.perf_counter()
    W = shade_weights()
    N = bundle.n_fixtures
    u_sp = np.tile(np.asarray(X.UNIFORM_SETPOINT, float), (N, 1))
    y_des = bundle.C @ u_sp.ravel()
    e = energy_weights(bundle.power_w, N)
    u0 = np.tile(np.asarray(X.INITIAL_U, float), N)
    hours = metrics.hours_of(bundle.times)
    steps = opt_steps(hours)
    factors = shade_factors(bundle)
    K, S, T = len(factors), len(W), bundle.n_times
    U = np.zeros((K, S, T, 3 * N), np.float32)
    Y = np.zeros((K, S, T, 3 * bundle.n_sensors), np.float32)
    U_opt = np.zeros((K, S, len(steps), 3 * N))
    share = np.zeros(K)
    m = metrics.window_mask(hours, X.ENERGY_WINDOW)
    for k, (tau, label) in enumerate(factors):
        progress(f"  shade: daylight {label}: {S} settings x {T} steps (one batch) + converged "
                 f"optimum at {len(steps)} steps")
        D = tau * bundle.D
        bt = run_batch(bundle.C, y_des, D, W, adjacency=bundle.adjacency_index, e=e,
                       iterations=X.ITERATIONS, u0=u0)
        U[k], Y[k] = np.asarray(bt.u), np.asarray(bt.y)
        share[k] = 100.0 * float(D[m].sum(axis=1).mean() / y_des.sum())
        for s, w in enumerate(W):
            prev = None
            for p, t in enumerate(steps):
                u, _ = solve(bundle.C, D[t], y_des, bundle.adjacency_index, e, Weights(*w),
                             u0=prev, tol=1e-9)
                U_opt[k, s, p] = prev = u
    out_dir.mkdir(parents=True, exist_ok=True)
    meta_path = out_dir / "meta.json"
    if meta_path.exists():
        meta_path.unlink()
    pipeline.save_npz(out_dir / "shade.npz", {
        "taus": np.asarray([f for f, _ in factors], float), "labels": np.asarray([lb for _, lb in factors]),
        "weights": W, "u": U, "y": Y, "u_opt": U_opt,
        "opt_steps": steps, "D_share": share, "y_des": y_des, "u_sp": u_sp, "hours": hours,
        "adjacency": bundle.adjacency_index, "power_w_fixture": bundle.power_w})
    pipeline.write_meta(out_dir, {"key": "shade", "room": bundle.room, "bundle_source": source,
                                  "bundle_note": note, "seconds": round(time.perf_counter() - t0, 3)})
    return out_dir / "shade.npz"


def shade_objectives(npz: dict[str, np.ndarray],
                     window: tuple[str, str] = X.ENERGY_WINDOW) -> dict[str, np.ndarray]:
    """Per (tau, setting): energy % of Exp-1a's inputs (controller and optimum), spread, error."""
    pw = np.asarray(npz["power_w_fixture"], float).ravel()
    P_sp = float(np.asarray(npz["u_sp"], float).ravel() @ pw)
    m = metrics.window_mask(npz["hours"], window)
    u = np.asarray(npz["u"], float)                       # (K, S, T, 3N)
    energy = 100.0 * (u @ pw)[..., m].mean(axis=-1) / P_sp
    energy_opt = 100.0 * (np.asarray(npz["u_opt"], float) @ pw).mean(axis=-1) / P_sp
    # the controller at the same steps as the optimum: the lag comparison is like for like
    at = np.asarray(npz["opt_steps"], int)
    energy_at = 100.0 * (u[..., at, :] @ pw).mean(axis=-1) / P_sp
    spread = metrics.neighbour_brightness_spread(u, npz["adjacency"])[..., m].mean(axis=-1)
    err = metrics.setpoint_error(np.asarray(npz["y"], float), npz["y_des"])[..., m].mean(axis=-1)
    taus = np.asarray(npz["taus"], float)
    labels = [str(x) for x in npz["labels"]] if "labels" in npz else [f"x {t:g}" for t in taus]
    return {"taus": taus, "labels": labels, "weights": np.asarray(npz["weights"], float),
            "energy_pct": energy, "energy_opt_pct": energy_opt, "energy_at_opt_steps_pct": energy_at,
            "brightness_spread": spread,
            "setpoint_error": err, "daylight_share": np.asarray(npz["D_share"], float)}


def load_shade(out_dir: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]] | None:
    return metrics.load_saved(out_dir, "shade.npz")
