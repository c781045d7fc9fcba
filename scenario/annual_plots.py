"""The annual run's figures, as PNG bytes (matplotlib's Agg canvas, no pyplot state).

* ``heatmap_daylight_share`` -- 365 days x 24 hours: the fraction of the sensors' setpoint
  brightness daylight alone provides (:func:`.annual.daylight_share`);
* ``heatmap_power`` -- the same grid: the law's electric lighting power (W; 0 outside the
  schedule), beside the fixed output's for scale;
* ``monthly_energy`` -- monthly kWh per strategy, grouped bars;
* ``workplane_map`` -- the floor plan: DA_300 per workplane point (sDA's input) and the
  hours of direct sun >= 1000 lx (ASE's), with the fixtures and sensors marked;
* ``sweep`` -- the weight sweep over the year: annual energy against the RMS neighbour
  brightness difference, coloured by the setpoint error.
"""

from __future__ import annotations

import io

import numpy as np

from .annual import AnnualResult, daylight_share

MONTHS = "JFMAMJJASOND"
_COLOURS = {"law": "#1f77b4", "fixed": "#7f7f7f", "harvesting": "#ff7f0e"}


def _fig(w, h):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h))
    FigureCanvasAgg(fig)
    return fig


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


def day_hour_grid(values: np.ndarray, hours_per_day: int = 24) -> np.ndarray:
    """(days, 24) from an hourly series that starts at the year's first hour."""
    v = np.asarray(values, dtype=float)
    n = (v.size // hours_per_day) * hours_per_day
    return v[:n].reshape(-1, hours_per_day)


def _heat(ax, grid, title, label, cmap, vmax=None):
    im = ax.imshow(grid.T, aspect="auto", origin="lower", cmap=cmap, vmin=0, vmax=vmax,
                   extent=(0, grid.shape[0], 0, 24), interpolation="nearest")
    ax.set(title=title, xlabel="day of the year", ylabel="hour (standard time)", yticks=range(0, 25, 6))
    cb = ax.figure.colorbar(im, ax=ax)
    cb.set_label(label)


def heatmap_daylight_share(res: AnnualResult) -> bytes:
    fig = _fig(10, 3.6)
    _heat(fig.subplots(), day_hour_grid(daylight_share(res)),
          f"{res.room}: daylight share of the setpoint ({res.weather['source']})",
          "daylight / setpoint (capped at 1)", "magma", 1.0)
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.15, top=0.9)
    return _png(fig)


def heatmap_power(res: AnnualResult) -> bytes:
    names = [k for k in ("law", "harvesting", "fixed") if k in res.power]
    fig = _fig(10, 3.2 * len(names))
    axes = np.atleast_1d(fig.subplots(len(names), 1))
    vmax = max(float(res.power[k].max()) for k in names) or 1.0
    for ax, k in zip(axes, names):
        _heat(ax, day_hour_grid(res.power[k]), f"{k}: electric lighting power", "W", "viridis", vmax)
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.08, top=0.95, hspace=0.45)
    return _png(fig)


def monthly_energy(res: AnnualResult) -> bytes:
    s = res.summary["strategies"]
    names = list(s)
    fig = _fig(8, 3.6)
    ax = fig.subplots()
    x = np.arange(12)
    w = 0.8 / max(len(names), 1)
    for i, k in enumerate(names):
        ax.bar(x + (i - (len(names) - 1) / 2) * w, s[k]["monthly_kwh"], w,
               label=f"{k} ({s[k]['energy_kwh']:.0f} kWh/yr)", color=_COLOURS.get(k))
    ax.set(xticks=x, xticklabels=list(MONTHS), ylabel="kWh", title="monthly electric lighting energy")
    ax.legend(fontsize=8)
    fig.subplots_adjust(left=0.1, right=0.98, bottom=0.12, top=0.9)
    return _png(fig)


def workplane_map(res: AnnualResult) -> bytes:
    wm = res.workplane
    fig = _fig(11, 4)
    a, b = fig.subplots(1, 2)
    p = wm.points
    fx, sx = res.floor_plan
    for ax, val, title, lab, cmap, vmax in (
            (a, 100 * wm.da, f"DA 300 lx (sDA = {100 * wm.sda:.0f} %: DA >= 50 %)", "% of hours", "cividis", 100),
            (b, wm.sun_hours, f"direct sun >= 1000 lx (ASE = {100 * wm.ase:.0f} %: > 250 h)", "hours",
             "inferno", max(300.0, float(wm.sun_hours.max())))):
        sc = ax.scatter(p[:, 0], p[:, 1], c=val, s=60, marker="s", cmap=cmap, vmin=0, vmax=vmax)
        ax.scatter(fx[:, 0], fx[:, 1], marker="+", color="w", s=40, label="fixtures / sensors")
        ax.set(title=title, xlabel="x (m)", ylabel="y (m)", aspect="equal")
        fig.colorbar(sc, ax=ax).set_label(lab)
        if ax is b:
            ax.contour(*_grid(p, wm.sun_hours > 250), levels=[0.5], colors="c", linewidths=1)
    fig.subplots_adjust(left=0.06, right=0.97, bottom=0.13, top=0.9, wspace=0.25)
    return _png(fig)


def _grid(p, v):
    xs, ys = np.unique(p[:, 0]), np.unique(p[:, 1])
    Z = np.zeros((ys.size, xs.size))
    Z[np.searchsorted(ys, p[:, 1]), np.searchsorted(xs, p[:, 0])] = v
    return xs, ys, Z


def sweep_plot(res: AnnualResult) -> bytes:
    sw = res.sweep
    fig = _fig(7, 4)
    ax = fig.subplots()
    sc = ax.scatter(sw["brightness_rms"], sw["energy_kwh"], c=sw["setpoint_error"], cmap="plasma", s=30)
    fixed = res.summary["strategies"].get("fixed", {}).get("energy_kwh")
    if fixed:
        ax.axhline(fixed, color="0.5", ls="--", lw=1, label="fixed output")
    harv = res.summary["strategies"].get("harvesting", {}).get("energy_kwh")
    if harv:
        ax.axhline(harv, color=_COLOURS["harvesting"], ls=":", lw=1.5, label="harvesting dimmer")
    ax.set(xlabel="RMS neighbour brightness difference", ylabel="annual energy (kWh)",
           title="weight sweep over the year (aUc = 1; aUb x aE)")
    ax.legend(fontsize=8)
    fig.colorbar(sc, ax=ax).set_label("mean setpoint error")
    fig.subplots_adjust(left=0.12, right=0.97, bottom=0.13, top=0.9)
    return _png(fig)


def all_plots(res: AnnualResult) -> dict[str, bytes]:
    out = {"heatmap_daylight_share": heatmap_daylight_share(res), "heatmap_power": heatmap_power(res),
           "monthly_energy": monthly_energy(res)}
    if res.workplane is not None:
        out["workplane_map"] = workplane_map(res)
    if res.sweep is not None:
        out["sweep"] = sweep_plot(res)
    return out


__all__ = ["day_hour_grid", "heatmap_daylight_share", "heatmap_power", "monthly_energy",
           "workplane_map", "sweep_plot", "all_plots"]
