"""Weight sweep: a grid of (alpha_Ub, alpha_E) at alpha_Uc = 1, one vectorised batch run.

For every weight setting ``s`` the controller runs the whole day with daylight
(``controller.loop.run_batch``, linear plant ``y = C u + d_t``). Saved in
``out/runs/sweep/sweep.npz``: ``weights`` (S, 3), ``u`` (S, T, 3N), ``y`` (S, T, 3M),
``y_des``, ``hours``, ``adjacency``, ``power_w_fixture``, ``u_sp``. The report derives the three
objectives per setting from those arrays (working hours only):

* energy: ``100 * mean_t P_t / P_sp`` with ``P_t = sum_i power_w[i] u_t[i]`` and ``P_sp`` the
  power of the setpoint inputs (Exp-1a's converged state), so it reads as "% of Exp-1a";
* brightness non-uniformity: mean neighbour brightness spread ``sigma_b`` (see metrics);
* setpoint error: mean ``||y_t - y_des|| / ||y_des||``.

A setting is on the Pareto front when no other setting is at least as good on all three and
better on one.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..bundle import Bundle
from ..controller.core import energy_weights
from ..controller.loop import run_batch
from ..scenario.simulate import DEFAULT_STEPS
from . import experiments as X
from . import metrics, pipeline

GRID_BY_QUALITY = {  # (alpha_Ub values, alpha_E values) per --quality
    # one vectorised batch runs 40 settings over a day in about a second on 2 cores, so even
    # draft gets the whole grid; final adds the in-between decades for a denser front
    "draft": (X.SWEEP_A_UB, X.SWEEP_A_E),
    "preview": (X.SWEEP_A_UB, X.SWEEP_A_E),
    "final": (tuple(sorted(set(X.SWEEP_A_UB) | {0.0003, 0.002, 0.005, 0.02, 0.05, 0.2, 0.5})),
              tuple(sorted(set(X.SWEEP_A_E) | {0.003, 0.02, 0.05, 0.2}))),
}


def sweep_grid(quality: str) -> np.ndarray:
    a_ub, a_e = GRID_BY_QUALITY.get(quality, GRID_BY_QUALITY["preview"])
    a_ub = sorted(set(a_ub))
    a_e = sorted(set(a_e))
    return np.array([(X.SWEEP_A_UC, ub, e) for e in a_e for ub in a_ub], dtype=float)


def run_sweep(bundle: Bundle, out_dir: Path, quality: str, *, source: str, note: str,
              progress: Callable[[str], None] = print) -> Path:
    """Run the grid in one batch and save ``sweep.npz`` + ``meta.json``; returns the npz path."""
    t0 = time.perf_counter()
    W = sweep_grid(quality)
    N = bundle.n_fixtures
    u_sp = np.tile(np.asarray(X.UNIFORM_SETPOINT, float), (N, 1))
    y_des = bundle.C @ u_sp.ravel()
    D = bundle.D if bundle.n_times else np.zeros((DEFAULT_STEPS, 3 * bundle.n_sensors))
    u0 = np.tile(np.asarray(X.INITIAL_U, float), N)
    progress(f"  sweep: {len(W)} weight settings x {len(D)} steps x {X.ITERATIONS} iterations "
             "(one batch)")
    bt = run_batch(bundle.C, y_des, D, W, adjacency=bundle.adjacency_index,
                   e=energy_weights(bundle.power_w, N), iterations=X.ITERATIONS, u0=u0)
    hours = metrics.hours_of(bundle.times) if bundle.times else np.full(len(D), np.nan)
    out_dir.mkdir(parents=True, exist_ok=True)
    meta_path = out_dir / "meta.json"
    if meta_path.exists():
        meta_path.unlink()
    pipeline.save_npz(out_dir / "sweep.npz", {
        "weights": W, "u": np.asarray(bt.u, np.float32), "y": np.asarray(bt.y, np.float32),
        "y_des": y_des, "u_sp": u_sp, "hours": hours, "adjacency": bundle.adjacency_index,
        "power_w_fixture": bundle.power_w})
    meta = {"key": "sweep", "room": bundle.room, "bundle_source": source, "bundle_note": note,
            "n_settings": int(len(W)), "quality": quality,
            "seconds": round(time.perf_counter() - t0, 3)}
    pipeline.write_meta(out_dir, meta)
    return out_dir / "sweep.npz"


def sweep_objectives(npz: dict[str, np.ndarray],
                     window: tuple[str, str] = X.ENERGY_WINDOW) -> dict[str, np.ndarray]:
    """Per setting: energy (% of setpoint power), brightness spread, setpoint error; Pareto."""
    u = np.asarray(npz["u"], float)            # (S, T, 3N)
    y = np.asarray(npz["y"], float)
    m = metrics.window_mask(npz["hours"], window)
    pw = np.asarray(npz["power_w_fixture"], float).ravel()
    P = u @ pw                                  # (S, T)
    P_sp = float(np.asarray(npz["u_sp"], float).ravel() @ pw)
    energy = 100.0 * P[:, m].mean(axis=1) / P_sp
    spread = metrics.neighbour_brightness_spread(u, npz["adjacency"])[:, m].mean(axis=1)
    err = metrics.setpoint_error(y, npz["y_des"])[:, m].mean(axis=1)
    pts = np.stack([energy, spread, err], axis=1)
    return {"weights": np.asarray(npz["weights"], float), "energy_pct": energy,
            "brightness_spread": spread, "setpoint_error": err, "pareto": metrics.pareto_mask(pts)}


def load_sweep(out_dir: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]] | None:
    return metrics.load_saved(out_dir, "sweep.npz")
