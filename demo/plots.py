"""Report figures (matplotlib, Agg backend, PNG), each drawn from a saved run.

Every function takes saved arrays (a :class:`~.metrics.Run`, a sweep's npz) and a path, and
writes the PNG atomically. :func:`fresh` lets the report skip a figure whose PNG is newer
than the data it shows, so rebuilding the report after each experiment stays cheap.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np

from ..bundle import atomic_write_bytes
from . import metrics

RGB = ("tab:red", "tab:green", "tab:blue")


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def fresh(png: Path, *sources: Path) -> bool:
    """True when ``png`` exists and is newer than every existing source."""
    if not png.exists():
        return False
    t = png.stat().st_mtime
    return all(t >= s.stat().st_mtime for s in sources if s.exists())


def _save(fig: Any, path: Path) -> None:
    plt = _plt()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def _xaxis(run: metrics.Run) -> tuple[np.ndarray, str]:
    h = run.hours
    if h.size and not np.all(np.isnan(h)):
        return h, "local time (h)"
    t = run.trace.get("t_seconds")
    if t is not None and len(t) == len(run.trace["u"]):
        return np.asarray(t, float), "time (s)"
    return np.arange(len(run.trace["u"]), dtype=float), "step"


def plot_focus(run: metrics.Run, path: Path) -> None:
    """Sensor readings (top) and LED inputs (bottom) of the focus fixtures over the run."""
    plt = _plt()
    focus = run.meta.get("focus_resolved", [])[:3]
    x, xl = _xaxis(run)
    fig, axes = plt.subplots(2, max(1, len(focus)), figsize=(4.2 * max(1, len(focus)), 5.2),
                             sharex=True, squeeze=False)
    y, u, y_des = run.trace["y"], run.trace["u"], run.demo["y_des"]
    for j, f in enumerate(focus):
        m, n = f["sensor_index"], f["index"]
        ax = axes[0, j]
        for k in range(3):
            ax.plot(x, y[:, 3 * m + k], color=RGB[k], lw=1.2)
            ax.axhline(y_des[3 * m + k], color=RGB[k], ls="--", lw=0.8, alpha=0.7)
        ax.set_title(f"sensor {f['sensor_id']} (paper {f['paper']})", fontsize=9)
        ax.set_ylabel("reading (normalised)")
        ax = axes[1, j]
        for k in range(3):
            ax.plot(x, u[:, 3 * n + k], color=RGB[k], lw=1.2)
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(f"LED {f['id']} input", fontsize=9)
        ax.set_ylabel("command u")
        ax.set_xlabel(xl)
    fig.suptitle(run.meta.get("title", run.key) + " (dashed: setpoint)", fontsize=10)
    _save(fig, path)


def plot_plan(run: metrics.Run, t: int, path: Path, title: str) -> None:
    """Ceiling plan: each fixture in its commanded colour at step t (sRGB display of u)."""
    plt = _plt()
    from matplotlib.patches import Rectangle

    pos = np.asarray(run.demo["fixture_pos"], float)
    size = np.asarray(run.demo["fixture_size"], float)
    u = np.asarray(run.trace["u"][t], float).reshape(-1, 3)
    disp = np.where(u <= 0.0031308, 12.92 * u, 1.055 * np.clip(u, 0, 1) ** (1 / 2.4) - 0.055)
    fig, ax = plt.subplots(figsize=(6.4, 2.6 if np.ptp(pos[:, 1]) < np.ptp(pos[:, 0]) else 4.5))
    ax.set_facecolor("#202020")
    ids = run.meta.get("fixture_ids", [])
    mark = {f["index"] for f in run.meta.get("focus_resolved", [])}
    sun = (run.meta.get("sun_fixture_07") or {}).get("index")
    for n in range(len(pos)):
        w, h = max(size[n, 0], 0.05), max(size[n, 1], 0.05)
        ax.add_patch(Rectangle((pos[n, 0] - w / 2, pos[n, 1] - h / 2), w, h,
                               facecolor=np.clip(disp[n], 0, 1),
                               edgecolor="yellow" if n == sun else ("white" if n in mark else "none"),
                               lw=1.5))
        if len(pos) <= 64 and ids:
            ax.text(pos[n, 0], pos[n, 1], ids[n], ha="center", va="center", fontsize=5,
                    color="black" if disp[n].mean() > 0.5 else "white")
    pad = float(size.max()) if size.size else 0.5
    ax.set_xlim(pos[:, 0].min() - pad, pos[:, 0].max() + pad)
    ax.set_ylim(pos[:, 1].min() - pad, pos[:, 1].max() + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title + "  (white: plotted fixtures, yellow: most daylight at 07:00)", fontsize=8)
    _save(fig, path)


def plot_energy_bars(rows: list[dict[str, Any]], path: Path, ylabel: str) -> None:
    """Ours vs paper, one pair of bars per run (paper bar omitted where it has no figure)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(max(4.0, 0.9 * len(rows) + 1.5), 3.2))
    x = np.arange(len(rows))
    ours = [r["ours"] for r in rows]
    paper = [r.get("paper") if r.get("paper") is not None else np.nan for r in rows]
    ax.bar(x - 0.2, ours, 0.4, label="ours", color="tab:orange")
    ax.bar(x + 0.2, paper, 0.4, label="paper", color="tab:gray")
    for i, v in enumerate(ours):
        ax.text(i - 0.2, v + 1, f"{v:.0f}", ha="center", fontsize=7)
    ax.set_xticks(x, [r["label"] for r in rows], rotation=30, ha="right", fontsize=8)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=8)
    _save(fig, path)


def plot_spreads(runs: list[metrics.Run], path: Path) -> None:
    """Neighbour brightness and colour spread over the day, one line per run."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2), sharex=True)
    for r in runs:
        x, xl = _xaxis(r)
        adj = r.demo["adjacency"]
        axes[0].plot(x, metrics.neighbour_colour_spread(r.trace["u"], adj), lw=1, label=r.key)
        axes[1].plot(x, metrics.neighbour_brightness_spread(r.trace["u"], adj), lw=1, label=r.key)
    axes[0].set_title("neighbour colour spread sigma_c", fontsize=9)
    axes[1].set_title("neighbour brightness spread sigma_b", fontsize=9)
    for a in axes:
        a.set_xlabel(xl)
    axes[1].legend(fontsize=6, ncol=2)
    _save(fig, path)


def plot_exp4(traces: dict[str, dict[str, np.ndarray]], sensor: int, fixture: int,
              full_on_w: float, y_des: np.ndarray, path: Path, switch_s: float | None = None) -> None:
    """Paper Fig. 18 style: columns measured / calibrated / uncalibrated; rows y, u, energy."""
    plt = _plt()
    cols = [k for k in ("measured", "calibrated", "uncalibrated") if k in traces]
    fig, axes = plt.subplots(3, len(cols), figsize=(3.6 * len(cols), 7), sharex=True,
                             sharey="row", squeeze=False)
    for j, name in enumerate(cols):
        tr = traces[name]
        t = np.asarray(tr["t_seconds"], float)
        for k in range(3):
            axes[0, j].plot(t, tr["y"][:, 3 * sensor + k], color=RGB[k], lw=1.2)
            axes[0, j].axhline(y_des[3 * sensor + k], color=RGB[k], ls="--", lw=0.7)
            axes[1, j].plot(t, tr["u"][:, 3 * fixture + k], color=RGB[k], lw=1.2)
        axes[2, j].plot(t, 100 * np.asarray(tr["power_w"], float) / full_on_w, color="k", lw=1.2)
        axes[0, j].set_title(name, fontsize=10)
        axes[2, j].set_xlabel("time (s)")
        if switch_s is not None:
            for i in range(3):
                axes[i, j].axvline(switch_s, color="0.6", lw=0.8, ls=":")
    axes[0, 0].set_ylabel("sensor reading")
    axes[1, 0].set_ylabel("LED input u")
    axes[2, 0].set_ylabel("energy (% of fully on)")
    _save(fig, path)


def plot_pareto(obj: dict[str, np.ndarray], path: Path) -> None:
    """Energy vs brightness non-uniformity, colour = setpoint error; Pareto front ringed."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    e, s, err, par = obj["energy_pct"], obj["brightness_spread"], obj["setpoint_error"], obj["pareto"]
    sc = ax.scatter(e, s, c=100 * err, cmap="viridis", s=36, zorder=3)
    ax.scatter(e[par], s[par], facecolors="none", edgecolors="red", s=110, lw=1.2, zorder=4,
               label="Pareto front (energy, non-uniformity, setpoint error)")
    W = obj["weights"]
    for i in np.flatnonzero(par):
        ax.annotate(f"aUb={W[i, 1]:g}\naE={W[i, 2]:g}", (e[i], s[i]), fontsize=6,
                    xytext=(4, 4), textcoords="offset points")
    fig.colorbar(sc, ax=ax, label="setpoint error (%)")
    ax.set_xlabel("energy, 08:00-20:00 (% of setpoint inputs = Exp-1a)")
    ax.set_ylabel("neighbour brightness spread sigma_b")
    ax.legend(fontsize=7, loc="lower left")
    _save(fig, path)


def plot_shade(obj: dict[str, np.ndarray], n_ub: int, paper: list[float], path: Path) -> None:
    """Exp-1e energy vs aUb for each screen transmittance: controller (solid), optimum (dashed)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ub = obj["weights"][:n_ub, 1]
    for k, lb in enumerate(obj["labels"]):
        line, = ax.plot(ub, obj["energy_pct"][k, :n_ub], "o-", label=f"daylight {lb} (controller)")
        ax.plot(ub, obj["energy_opt_pct"][k, :n_ub], "--", color=line.get_color(), lw=1,
                label=f"daylight {lb} (converged optimum)")
    if paper:
        ax.plot(ub, paper, "s:", color="black", label="paper, Table 2")
    ax.set_xscale("log")
    ax.set_xlabel("aUb (aUc = 1, aE = 0)")
    ax.set_ylabel("energy, 08:00-20:00 (% of Exp-1a)")
    ax.legend(fontsize=6, ncol=2)
    _save(fig, path)


# ---------------------------------------------------------------------------------------
# figures of any run (lightloop report RUN_DIR): arrays in, PNG out
# ---------------------------------------------------------------------------------------
def plot_run_traces(x: np.ndarray, xl: str, u: np.ndarray, lux: np.ndarray, lux_des: np.ndarray,
                    title: str, path: Path, sensor_ids: list[str] | None = None) -> None:
    """Readings (top: each sensor's illuminance, its setpoint dashed) and commands (bottom:
    each fixture's brightness, thin; the mean of each channel over fixtures, bold)."""
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(6.4, 5.4), sharex=True)
    M = lux.shape[1]
    cm = plt.get_cmap("viridis")
    for m in range(M):
        c = cm(m / max(M - 1, 1))
        axes[0].plot(x, lux[:, m], color=c, lw=0.8 if M > 8 else 1.2,
                     label=(sensor_ids[m] if sensor_ids and M <= 8 else None))
        axes[0].axhline(lux_des[m], color=c, ls="--", lw=0.6, alpha=0.6)
    axes[0].set_ylabel("sensor illuminance (lx)")
    if sensor_ids and M <= 8:
        axes[0].legend(fontsize=6, ncol=4)
    axes[0].set_title(f"{title}: readings (dashed: each sensor's setpoint)", fontsize=9)
    b = metrics.brightness(u)
    for n in range(b.shape[1]):
        axes[1].plot(x, b[:, n], color="0.75", lw=0.5)
    un = np.asarray(u, float).reshape(len(u), -1, 3)
    for k in range(3):
        axes[1].plot(x, un[:, :, k].mean(axis=1), color=RGB[k], lw=1.4)
    axes[1].set_ylim(-0.02, 1.02)
    axes[1].set_ylabel("command u")
    axes[1].set_xlabel(xl)
    axes[1].set_title("commands: each fixture's brightness (grey), channel means (r, g, b)", fontsize=9)
    _save(fig, path)


def plot_runs_series(series: list[tuple[str, np.ndarray, np.ndarray]], xl: str, ylabel: str,
                     title: str, path: Path, ylim: tuple[float, float] | None = None) -> None:
    """One line per run: ``series`` is ``[(label, x, y), ...]``."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 3.0))
    for label, x, y in series:
        ax.plot(x, y, lw=1.2, label=label)
    ax.set_xlabel(xl)
    ax.set_ylabel(ylabel)
    if ylim:
        ax.set_ylim(*ylim)
    ax.set_title(title, fontsize=9)
    if len(series) > 1:
        ax.legend(fontsize=7)
    _save(fig, path)


def plot_ceiling_over_day(pos: np.ndarray, size: np.ndarray, ids: list[str], frames: list[np.ndarray],
                          labels: list[str], title: str, path: Path) -> None:
    """Small multiples of the ceiling plan: each fixture in its commanded colour (sRGB of u)."""
    plt = _plt()
    from matplotlib.patches import Rectangle

    from ..pictures.tonemap import srgb_encode

    n = len(frames)
    cols = min(n, 3)
    rows = int(np.ceil(n / cols))
    wide = np.ptp(pos[:, 0]) >= np.ptp(pos[:, 1])
    fig, axes = plt.subplots(rows, cols, figsize=(3.3 * cols, (1.9 if wide else 3.6) * rows),
                             squeeze=False)
    pad = float(size.max()) if size.size else 0.5
    for i, ax in enumerate(axes.ravel()):
        ax.set_axis_off()
        if i >= n:
            continue
        disp = srgb_encode(np.asarray(frames[i], float).reshape(-1, 3))
        ax.set_facecolor("#202020")
        ax.add_patch(Rectangle((pos[:, 0].min() - pad, pos[:, 1].min() - pad),
                               np.ptp(pos[:, 0]) + 2 * pad, np.ptp(pos[:, 1]) + 2 * pad,
                               facecolor="#202020"))
        for k in range(len(pos)):
            w, h = max(size[k, 0], 0.05), max(size[k, 1], 0.05)
            ax.add_patch(Rectangle((pos[k, 0] - w / 2, pos[k, 1] - h / 2), w, h,
                                   facecolor=np.clip(disp[k], 0, 1), edgecolor="none"))
            if len(pos) <= 24:
                ax.text(pos[k, 0], pos[k, 1], ids[k], ha="center", va="center", fontsize=5,
                        color="black" if disp[k].mean() > 0.5 else "white")
        ax.set_xlim(pos[:, 0].min() - pad, pos[:, 0].max() + pad)
        ax.set_ylim(pos[:, 1].min() - pad, pos[:, 1].max() + pad)
        ax.set_aspect("equal")
        ax.set_title(labels[i], fontsize=8)
    fig.suptitle(title + " (each fixture in its commanded colour, x right, y up)", fontsize=9)
    _save(fig, path)
