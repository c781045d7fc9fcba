"""Figures of merit the report prints, each computed from a saved run (never from memory).

A run directory ``out/runs/<key>/`` holds ``trace.npz`` (the controller's trace: ``u`` (T, 3N),
``y`` (T, 3M), ``power_w`` (T,), ...), ``demo.npz`` (``y_des`` (3M,), ``d`` (T, 3M) daylight
readings, ``hours`` (T,) local clock hour of each step or NaN, ``adjacency`` (P, 2),
``full_on_w`` the electrical power with every channel of every fixture at 1) and
``meta.json`` (experiment, room, bundle source, focus fixtures).

Definitions (symbols as in docs/demo.md):

* working-hours mask ``w_t = [h_start <= hour_t < h_end]`` (all steps when a run has no clock);
* mean power ``P = sum_t w_t P_t / sum_t w_t`` (W); energy % of a baseline ``100 P / P_base``;
  % of fully on ``100 P / P_full``, ``P_full = sum_n sum_k power_w[n, k]``;
* brightness ``b_n = mean_k u[3n+k]``; neighbour brightness spread
  ``sigma_b = sqrt(mean_(n,n') (b_n - b_n')^2)`` over the adjacency pairs;
* chromatic part ``c_n = u_n - b_n 1``; neighbour colour spread
  ``sigma_c = sqrt(mean_(n,n') ||c_n - c_n'||^2)``;
* relative setpoint error ``e_t = ||y_t - y_des|| / ||y_des||``;
* light delivered ``q_t,m = Y(y_t)_m / Y(y_des)_m``: sensor m's illuminance as a fraction of
  its setpoint's (``Y`` the luminance-weighted sum of a reading's r, g, b,
  ``bundle.reading_luminance``); the darkest sensor is ``min over w_t, m of q_t,m``;
* daylight share ``sum_t w_t sum_i d_t,i / (sum_t w_t sum_i y_des,i)``.
"""

from __future__ import annotations

import datetime as _dt
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..bundle import UserError, reading_luminance


@dataclass
class Run:
    key: str
    dir: Path
    meta: dict[str, Any]
    trace: dict[str, np.ndarray]
    demo: dict[str, np.ndarray]
    summary: dict[str, Any]

    @property
    def hours(self) -> np.ndarray:
        return np.asarray(self.demo.get("hours", np.full(len(self.trace["power_w"]), np.nan)), float)


class SavedRunError(UserError, ValueError):
    """A saved run file that cannot be read (damaged or hand-edited): named, with the fix."""


def _damaged(path: Path, e: Exception) -> SavedRunError:
    part = Path(path).parent.name
    return SavedRunError(f"{path}: cannot be read ({type(e).__name__}: {e}); the saved run is "
                         f"damaged: rerun it (lightloop demo, or --only the part holding "
                         f"'{part}') or delete the folder")


def load_npz(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: np.array(z[k]) for k in z.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as e:
        raise _damaged(path, e) from None


def read_json(path: Path) -> Any:
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise _damaged(path, e) from None


def load_saved(out_dir: str | Path, npz_name: str) -> tuple[dict[str, np.ndarray], dict[str, Any]] | None:
    """A batch section's ``<npz_name>`` and ``meta.json`` under ``out_dir``, or None if either is missing.

    ``meta.json`` is written last (after the arrays), so its presence means a complete save.
    """
    d = Path(out_dir)
    if not (d / "meta.json").exists() or not (d / npz_name).exists():
        return None
    return load_npz(d / npz_name), read_json(d / "meta.json")


def load_run(run_dir: str | Path) -> Run | None:
    """The saved run in ``run_dir``, or None when it is absent or incomplete (no meta.json)."""
    d = Path(run_dir)
    mp = d / "meta.json"
    if not mp.exists() or not (d / "trace.npz").exists():
        return None
    meta = read_json(mp)
    summary = read_json(d / "summary.json") if (d / "summary.json").exists() else {}
    demo = load_npz(d / "demo.npz") if (d / "demo.npz").exists() else {}
    return Run(key=meta.get("key", d.name), dir=d, meta=meta, trace=load_npz(d / "trace.npz"),
               demo=demo, summary=summary)


def hours_of(times: list[str] | np.ndarray) -> np.ndarray:
    """Local clock hour (0-24, float) of each ISO-8601 timestamp (its own UTC offset)."""
    out = []
    for t in times:
        dt = _dt.datetime.fromisoformat(str(t))
        out.append(dt.hour + dt.minute / 60.0 + dt.second / 3600.0)
    return np.asarray(out, dtype=float)


def _hm(s: str) -> float:
    h, m = str(s).split(":")[:2]
    return int(h) + int(m) / 60.0


def clock(h: float) -> str:
    """Local clock hour ``h`` as ``"HH:MM"`` ("" for NaN, a run without a clock)."""
    if np.isnan(h):
        return ""
    hh = int(h)
    return f"{hh:02d}:{int(round((h - hh) * 60)) % 60:02d}"


def window_mask(hours: np.ndarray, window: tuple[str, str] = ("08:00", "20:00")) -> np.ndarray:
    """``start <= hour < end``; every step when the run has no clock (hours all NaN)."""
    hours = np.asarray(hours, dtype=float)
    if hours.size == 0 or np.all(np.isnan(hours)):
        return np.ones(hours.shape, dtype=bool)
    a, b = _hm(window[0]), _hm(window[1])
    return (hours >= a) & (hours < b)


def mean_power_w(run: Run, window: tuple[str, str] = ("08:00", "20:00")) -> float:
    p = np.asarray(run.trace["power_w"], dtype=float)
    m = window_mask(run.hours, window)
    return float(p[m].mean())


def pct_of(run: Run, base: Run, window: tuple[str, str] = ("08:00", "20:00")) -> float:
    return 100.0 * mean_power_w(run, window) / mean_power_w(base, window)


def pct_full(run: Run, window: tuple[str, str] = ("08:00", "20:00")) -> float:
    return 100.0 * mean_power_w(run, window) / float(run.demo["full_on_w"])


def brightness(u: np.ndarray) -> np.ndarray:
    """(..., 3N) -> (..., N): b_n = mean_k u[3n+k]."""
    u = np.asarray(u, dtype=float)
    return u.reshape(*u.shape[:-1], -1, 3).mean(axis=-1)


def neighbour_brightness_spread(u: np.ndarray, adjacency: np.ndarray) -> np.ndarray:
    """RMS brightness difference between neighbours, per step: (..., 3N) -> (...)."""
    adj = np.asarray(adjacency, dtype=int).reshape(-1, 2)
    b = brightness(u)
    if len(adj) == 0:
        return np.zeros(b.shape[:-1])
    diff = b[..., adj[:, 0]] - b[..., adj[:, 1]]
    return np.sqrt((diff ** 2).mean(axis=-1))


def neighbour_colour_spread(u: np.ndarray, adjacency: np.ndarray) -> np.ndarray:
    """RMS chromatic difference ||c_n - c_n'|| between neighbours, per step."""
    adj = np.asarray(adjacency, dtype=int).reshape(-1, 2)
    u = np.asarray(u, dtype=float)
    un = u.reshape(*u.shape[:-1], -1, 3)
    c = un - un.mean(axis=-1, keepdims=True)
    if len(adj) == 0:
        return np.zeros(un.shape[:-2])
    diff = c[..., adj[:, 0], :] - c[..., adj[:, 1], :]
    return np.sqrt((diff ** 2).sum(axis=-1).mean(axis=-1))


def equal_dimming_curvature(C: np.ndarray) -> float:
    """``lambda_1 = mean_k ||C 1_k||^2 / N``: the quality term's curvature along "dim every
    fixture's channel k by the same amount" (``1_k`` selects channel k of every fixture).

    Dimming every channel of every fixture by ``delta`` raises ``muQ`` by ``3 N lambda_1
    delta^2`` (at the setpoint, where the residual is zero) and lowers ``aE muE`` by
    ``aE 3 N e_bar delta``, so an equal dimming stops at :func:`equal_dimming_shift`. With
    sensors that see the whole ceiling ``lambda_1`` is far above the curvature of a single
    fixture (``diag C^T C``): dimming one fixture is cheap, dimming all of them is not.
    """
    C = np.asarray(C, dtype=float)
    n = C.shape[1] // 3
    lam = [float(np.sum(C[:, k::3].sum(axis=1) ** 2)) / n for k in range(3)]
    return float(np.mean(lam))


def equal_dimming_shift(lam1: float, a_E: float, e_bar: float = 1.0 / 3.0) -> float:
    """``delta = aE e_bar / (2 lambda_1)``: the equal dimming at which the energy weight's
    pull balances the quality term (exact for every fixture when ``C`` treats all fixtures
    alike, e.g. a circulant ``C`` with equal energy weights; ``e_bar`` = 1/3 is the mean
    channel weight of ``core.energy_weights``)."""
    return float(a_E) * float(e_bar) / (2.0 * float(lam1))


def setpoint_error(y: np.ndarray, y_des: np.ndarray) -> np.ndarray:
    """||y_t - y_des|| / ||y_des|| per step."""
    y = np.asarray(y, dtype=float)
    y_des = np.asarray(y_des, dtype=float)
    return np.linalg.norm(y - y_des, axis=-1) / np.linalg.norm(y_des)


def delivered_fraction(y: np.ndarray, y_des: np.ndarray) -> np.ndarray:
    """``q_t,m = Y(y_t)_m / Y(y_des)_m`` (T, M): each sensor's illuminance as a fraction of its
    setpoint's. Sensors whose setpoint has no light (``Y(y_des)_m = 0``) give NaN."""
    Yd = reading_luminance(y_des)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(Yd > 0, reading_luminance(y) / np.where(Yd > 0, Yd, 1.0), np.nan)


def darkest_sensor(run: Run, window: tuple[str, str] = ("08:00", "20:00")) -> dict[str, Any] | None:
    """The least light any sensor got in working hours, as a fraction of its setpoint's.

    Returns ``{"fraction", "sensor" (index), "step", "hour"}`` for the minimum of ``q_t,m``
    over the working-hours steps, or None when no sensor has a lit setpoint. A least-squares
    ``muQ`` lets over-lit sensors (sun patches) pull the fixtures down, so with daylight this
    shows what the saving costs the darkest place in the room.
    """
    q = delivered_fraction(run.trace["y"], run.demo["y_des"])
    q = np.where(window_mask(run.hours, window)[:, None], q, np.nan)
    if not np.isfinite(q).any():
        return None
    t, m = np.unravel_index(int(np.nanargmin(q)), q.shape)
    return {"fraction": float(q[t, m]), "sensor": int(m), "step": int(t),
            "hour": float(run.hours[t])}


def daylight_share(run: Run, window: tuple[str, str] = ("08:00", "20:00")) -> float:
    d = np.asarray(run.demo.get("d", np.zeros_like(run.trace["y"])), dtype=float)
    if d.size == 0:
        return 0.0
    m = window_mask(run.hours, window)
    return float(d[m].sum(axis=1).mean() / np.asarray(run.demo["y_des"]).sum())


def window_mean(x: np.ndarray, run: Run, window: tuple[str, str] = ("08:00", "20:00")) -> float:
    return float(np.asarray(x)[window_mask(run.hours, window)].mean())


def run_figures(run: Run, window: tuple[str, str] = ("08:00", "20:00")) -> dict[str, Any]:
    """The per-run numbers shown in the report's tables (floats; ``darkest`` is
    :func:`darkest_sensor`'s dict or None)."""
    adj = run.demo.get("adjacency", np.zeros((0, 2), int))
    u, y = run.trace["u"], run.trace["y"]
    return {
        "mean_power_w": mean_power_w(run, window),
        "pct_full": pct_full(run, window),
        "brightness_spread": window_mean(neighbour_brightness_spread(u, adj), run, window),
        "colour_spread": window_mean(neighbour_colour_spread(u, adj), run, window),
        "setpoint_error": window_mean(setpoint_error(y, run.demo["y_des"]), run, window),
        "final_setpoint_error": float(setpoint_error(y[-1], run.demo["y_des"])),
        "daylight_share": daylight_share(run, window),
        "darkest": darkest_sensor(run, window),
    }


def nearest_step(hours: np.ndarray, hour: float) -> int | None:
    """The step whose clock hour is nearest ``hour`` (None without a clock)."""
    hours = np.asarray(hours, dtype=float)
    if hours.size == 0 or np.all(np.isnan(hours)):
        return None
    return int(np.nanargmin(np.abs(hours - hour)))


def pareto_mask(points: np.ndarray) -> np.ndarray:
    """Rows of ``points`` (S, K) not dominated by any other (all objectives minimised)."""
    P = np.asarray(points, dtype=float)
    keep = np.ones(len(P), dtype=bool)
    for i in range(len(P)):
        dominated = np.all(P <= P[i], axis=1) & np.any(P < P[i], axis=1)
        keep[i] = not dominated.any()
    return keep
