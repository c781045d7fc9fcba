"""Isolux plans: illuminance over a plan grid, its isolines, and EN 12464-1's figures.

A :class:`PlanGrid` is illuminance ``E`` (lux) at the centres of a regular plan grid
(``x``, ``y`` in metres; not-a-number where no surface is), e.g. a workplane grid or the
room's floor and desk tops read from the lightmap atlas (:func:`plan_from_atlas`). From it
(formulas in docs/pictures.md, "Isolux plans"):

* :func:`plan_stats` -- ``Emin``, ``Emean`` (the mean over the grid points: equal areas),
  ``Emax`` and the uniformity ``U0 = Emin / Emean`` as EN 12464-1 defines it, over the
  calculation area: the grid less a band of ``border`` (0.5 m) along the walls, which the
  standard leaves out unless a task area lies in it;
* :func:`isolines` -- the lines ``E = level`` of the piecewise-linear interpolant
  (marching squares, ``contourpy``): each vertex lies on a grid edge where the linear
  interpolation between its two end values equals the level;
* :func:`isolux_plan` -- the picture: the plan in false colour on a fixed scale, the
  isolines labelled in lux, fixture outlines and ids, sensor positions, the windows, the
  scale with its unit and the figures above beside it; PNG plus the grid as NPZ.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from . import canvas
from .falsecolor import ILLUMINANCE, Scale

#: EN 12464-1's scale of illuminance steps (lx): the default isolines
EN12464_STEPS = (20, 30, 50, 75, 100, 150, 200, 300, 500, 750, 1000, 1500, 2000, 3000, 5000,
                 7500, 10000, 15000, 20000, 30000, 50000)
WALL_BAND_M = 0.5


@dataclass
class PlanGrid:
    """Illuminance ``E`` (ny, nx) in lux at plan points ``x`` (nx,) by ``y`` (ny,), metres."""

    x: np.ndarray
    y: np.ndarray
    E: np.ndarray
    bounds: tuple[float, float, float, float] | None = None  # room x0, x1, y0, y1 (m)
    z: np.ndarray | None = None        # height of the surface read at each point (m)
    label: str = "plan"

    def __post_init__(self):
        self.x = np.asarray(self.x, dtype=float)
        self.y = np.asarray(self.y, dtype=float)
        self.E = np.asarray(self.E, dtype=float)
        if self.E.shape != (len(self.y), len(self.x)):
            raise ValueError(f"E must be (len(y), len(x)) = ({len(self.y)}, {len(self.x)}), got {self.E.shape}")
        if len(self.x) < 2 or len(self.y) < 2 or np.any(np.diff(self.x) <= 0) or np.any(np.diff(self.y) <= 0):
            raise ValueError("plan grid: x and y need at least 2 strictly increasing points each")
        if self.bounds is None:
            dx, dy = self.x[1] - self.x[0], self.y[1] - self.y[0]
            self.bounds = (self.x[0] - dx / 2, self.x[-1] + dx / 2, self.y[0] - dy / 2, self.y[-1] + dy / 2)


@dataclass
class PlanStats:
    Emin: float
    Emean: float
    Emax: float
    U0: float            # Emin / Emean (EN 12464-1)
    n_points: int
    border_m: float
    note: str = ""

    def line(self) -> str:
        return (f"Emin {self.Emin:.0f} lx, Emean {self.Emean:.0f} lx, Emax {self.Emax:.0f} lx, "
                f"U0 = Emin/Emean = {self.U0:.2f}")

    def to_json(self) -> dict:
        return {"Emin_lx": self.Emin, "Emean_lx": self.Emean, "Emax_lx": self.Emax,
                "U0": self.U0, "n_points": self.n_points, "border_m": self.border_m,
                "definition": "U0 = Emin / Emean over the calculation area (EN 12464-1), "
                              f"a {self.border_m:g} m band along the walls excluded",
                "note": self.note}


def calculation_mask(grid: PlanGrid, border: float = WALL_BAND_M) -> np.ndarray:
    x0, x1, y0, y1 = grid.bounds
    X, Y = np.meshgrid(grid.x, grid.y)
    inside = (X >= x0 + border) & (X <= x1 - border) & (Y >= y0 + border) & (Y <= y1 - border)
    return inside & np.isfinite(grid.E)


def plan_stats(grid: PlanGrid, border: float = WALL_BAND_M) -> PlanStats:
    """Emin, Emean, Emax, U0 = Emin/Emean over the grid less ``border`` metres along the walls."""
    m = calculation_mask(grid, border)
    note = ""
    if not m.any():
        m = np.isfinite(grid.E)
        note = f"the room is too small for a {border:g} m wall band: every point used"
        border = 0.0
    if not m.any():
        raise ValueError(f"{grid.label}: no finite illuminance on the grid")
    v = grid.E[m]
    mean = float(v.mean())
    return PlanStats(Emin=float(v.min()), Emean=mean, Emax=float(v.max()),
                     U0=float(v.min() / mean) if mean > 0 else float("nan"), n_points=int(v.size),
                     border_m=float(border), note=note)


def default_levels(grid: PlanGrid, most: int = 7) -> list[float]:
    """EN 12464-1 steps strictly between the grid's smallest and largest value."""
    v = grid.E[np.isfinite(grid.E)]
    if not v.size:
        return []
    lv = [float(s) for s in EN12464_STEPS if v.min() < s < v.max()]
    while len(lv) > most:
        lv = lv[::2]
    return lv


def isolines(grid: PlanGrid, levels: Sequence[float]) -> dict[float, list[np.ndarray]]:
    """``{level: [(k, 2) xy polylines]}`` where the piecewise-linear ``E`` equals ``level``."""
    import contourpy

    z = np.ma.masked_invalid(grid.E)
    gen = contourpy.contour_generator(grid.x, grid.y, z, line_type=contourpy.LineType.Separate)
    return {float(lv): [np.asarray(a, float) for a in gen.lines(float(lv)) if len(a) >= 2]
            for lv in levels}


def _sample(img: np.ndarray, c: np.ndarray, r: np.ndarray, rect: tuple[int, int, int, int]) -> np.ndarray:
    """Bilinear value of ``img`` at continuous texel coordinates (``c``, ``r``) (texel i spans
    [i, i+1)), clamped to the texel rectangle ``rect = (c0, r0, c1, r1)`` (exclusive ends) so
    neighbouring atlas islands never bleed in."""
    c0, r0, c1, r1 = rect
    cc = np.clip(c - 0.5, c0, c1 - 1)
    rr = np.clip(r - 0.5, r0, r1 - 1)
    i0 = np.floor(cc).astype(int)
    j0 = np.floor(rr).astype(int)
    i1 = np.minimum(i0 + 1, c1 - 1)
    j1 = np.minimum(j0 + 1, r1 - 1)
    fx, fy = cc - i0, rr - j0
    return ((1 - fy) * ((1 - fx) * img[j0, i0] + fx * img[j0, i1])
            + fy * ((1 - fx) * img[j1, i0] + fx * img[j1, i1]))


@dataclass
class PlanFace:
    """An upward-facing surface (floor, desk top) as the atlas holds it.

    ``polygon`` (k, 2): its outline in plan (m); ``z`` its height; ``to_texel`` (2, 3): the
    affine map ``[col, row] = to_texel @ [x, y, 1]`` to continuous atlas texel coordinates
    (column from the left, row from the top; texel i spans [i, i+1)); ``rect``: its texel
    rectangle ``(c0, r0, c1, r1)``.
    """

    polygon: np.ndarray
    z: float
    to_texel: np.ndarray
    rect: tuple[int, int, int, int]
    name: str = ""


def plan_from_atlas(atlas_lux: np.ndarray, faces: Sequence[PlanFace], spacing: float,
                    bounds: tuple[float, float, float, float], label: str = "") -> PlanGrid:
    """Illuminance on the top-most upward surface over each plan point (the floor where
    nothing stands, a desk top where a desk does), read from an atlas in lux."""
    from matplotlib.path import Path as MPath

    x0, x1, y0, y1 = bounds
    xs = np.arange(x0 + spacing / 2, x1, spacing)
    ys = np.arange(y0 + spacing / 2, y1, spacing)
    X, Y = np.meshgrid(xs, ys)
    pts = np.column_stack([X.ravel(), Y.ravel()])
    E = np.full(X.size, np.nan)
    Z = np.full(X.size, np.nan)
    for f in sorted(faces, key=lambda f: f.z):
        inside = MPath(np.asarray(f.polygon, float)).contains_points(pts, radius=1e-9)
        if not inside.any():
            continue
        p = pts[inside]
        cr = np.asarray(f.to_texel, float) @ np.vstack([p.T, np.ones(len(p))])
        E[inside] = _sample(atlas_lux, cr[0], cr[1], f.rect)
        Z[inside] = f.z
    return PlanGrid(xs, ys, E.reshape(X.shape), bounds=bounds, z=Z.reshape(X.shape),
                    label=label or "top surfaces from the lightmap atlas")


@dataclass
class PlanMarks:
    """What is drawn over the plan: fixtures, sensors and windows."""

    fixtures: list[tuple[str, float, float, float, float]] = field(default_factory=list)  # id, x, y, w, d
    sensors: list[tuple[str, float, float]] = field(default_factory=list)                 # id, x, y
    windows: list[tuple[float, float, float, float]] = field(default_factory=list)       # x0, y0, x1, y1

    @classmethod
    def from_bundle(cls, bundle, windows=()) -> "PlanMarks":
        fx = [(f.id, float(f.position[0]), float(f.position[1]), float(f.size[0]), float(f.size[1]))
              for f in bundle.fixtures]
        ss = [(s.id, float(s.position[0]), float(s.position[1])) for s in bundle.sensors]
        return cls(fx, ss, [tuple(map(float, w)) for w in windows])


@dataclass
class IsoluxPlan:
    grid: PlanGrid
    levels: list[float]
    lines: dict[float, list[np.ndarray]]
    stats: PlanStats
    scale: Scale
    png: bytes
    title: str

    def write(self, path_png: str | Path) -> list[Path]:
        """``NAME.png`` (scale, figures and labels burnt in) and ``NAME.npz`` (the grid)."""
        g = self.grid
        return canvas.write_picture(path_png, self.png, {
            "x_m": g.x, "y_m": g.y, "E_lx": g.E, "z_m": g.z if g.z is not None else np.zeros(0),
            "levels_lx": np.asarray(self.levels, float), "bounds_m": np.asarray(g.bounds, float),
            "Emin_lx": self.stats.Emin, "Emean_lx": self.stats.Emean, "Emax_lx": self.stats.Emax,
            "U0": self.stats.U0, "border_m": self.stats.border_m, "edges_lx": self.scale.edges,
            "title": self.title})


def isolux_plan(grid: PlanGrid, levels: Sequence[float] | None = None, *,
                marks: PlanMarks | None = None, scale: Scale = ILLUMINANCE,
                border: float = WALL_BAND_M, title: str = "", dpi: int = 100) -> IsoluxPlan:
    """The isolux plan of ``grid``: false colour on ``scale``, isolines at ``levels`` (default
    :func:`default_levels`), fixtures, sensors and windows from ``marks``, EN 12464-1 figures."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Rectangle

    levels = default_levels(grid) if levels is None else [float(v) for v in levels]
    stats = plan_stats(grid, border)
    lines = isolines(grid, levels)
    marks = marks or PlanMarks()
    x0, x1, y0, y1 = grid.bounds
    w_m, d_m = x1 - x0, y1 - y0
    # a long, narrow room is drawn turned a quarter (x down the page): a rotation, not a mirror
    rot = d_m > 1.3 * w_m

    def P(x, y):
        return (y, x) if rot else (x, y)

    pw, ph = (d_m, w_m) if rot else (w_m, d_m)
    fig_w = 7.5
    fig_h = max(3.2, min(9.5, (fig_w - (0.4 if rot else 1.6)) * ph / max(pw, 1e-6) + (1.4 if rot else 1.3)))
    fig, ax = plt.subplots(figsize=(fig_w, fig_h), dpi=dpi, layout="constrained")
    cols = scale.colours / 255.0
    cmap = ListedColormap(cols).with_extremes(under=cols[0], over=cols[-1], bad=(0.25, 0.25, 0.25))
    norm = BoundaryNorm(scale.edges, scale.n)
    dx, dy = grid.x[1] - grid.x[0], grid.y[1] - grid.y[0]
    xe = np.r_[grid.x - dx / 2, grid.x[-1] + dx / 2]
    ye = np.r_[grid.y - dy / 2, grid.y[-1] + dy / 2]
    Em = np.ma.masked_invalid(grid.E)
    mesh = (ax.pcolormesh(ye, xe, Em.T, cmap=cmap, norm=norm, shading="flat") if rot else
            ax.pcolormesh(xe, ye, Em, cmap=cmap, norm=norm, shading="flat"))
    for lv, segs in lines.items():
        for seg in segs:
            ax.plot(*P(seg[:, 0], seg[:, 1]), color="black", lw=0.9)
        if segs:
            longest = max(segs, key=len)
            mx, my = longest[len(longest) // 2]
            ax.text(*P(mx, my), f"{lv:g}", fontsize=7, ha="center", va="center",
                    bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.8})
    few = len(marks.fixtures) <= 40
    for fid, fx, fy, fw, fd in marks.fixtures:
        ax.add_patch(Rectangle(P(fx - fw / 2, fy - fd / 2), *P(fw, fd), fill=False, ec="white",
                               lw=0.8, ls="--"))
        if few:
            ax.text(*P(fx, fy), fid, fontsize=6, ha="center", va="center", color="white")
    if marks.sensors:
        s = np.array([[sx, sy] for _, sx, sy in marks.sensors])
        ax.plot(*P(s[:, 0], s[:, 1]), "o", ms=3.5, mfc="none", mec="magenta", mew=1.0,
                label="sensor (plan position)")
    for i, (wx0, wy0, wx1, wy1) in enumerate(marks.windows):
        ax.plot(*P(np.array([wx0, wx1]), np.array([wy0, wy1])), color="deepskyblue", lw=4,
                solid_capstyle="butt", label="window" if i == 0 else None)
    if border > 0 and stats.border_m > 0:
        ax.add_patch(Rectangle(P(x0 + border, y0 + border), *P(w_m - 2 * border, d_m - 2 * border),
                               fill=False, ec="0.9", lw=0.6, ls=":"))
    lims = ((x0 - 0.05 * w_m, x1 + 0.05 * w_m), (y0 - 0.05 * d_m, y1 + 0.05 * d_m))
    ax.set_xlim(*lims[1 if rot else 0])
    ax.set_ylim(*lims[0 if rot else 1])
    ax.set_aspect("equal")
    ax.set_xlabel("y (m)" if rot else "x (m)")
    ax.set_ylabel("x (m), downwards" if rot else "y (m)")
    if rot:
        ax.invert_yaxis()
    if marks.sensors or marks.windows:
        ax.legend(fontsize=7, loc="lower right", bbox_to_anchor=(1.0, 1.0), ncol=2, frameon=False,
                  borderaxespad=0.2)
    cb = fig.colorbar(mesh, ax=ax, extend="both", ticks=scale.edges, fraction=0.05,
                      orientation="horizontal" if rot else "vertical")
    step = 2 if scale.n > 8 else 1  # every other edge labelled when they would crowd
    cb.set_ticks(scale.edges[::step], labels=[canvas._num(e) for e in scale.edges[::step]])
    cb.set_label(f"illuminance E ({scale.unit}), {scale.kind} scale", fontsize=8)
    cb.ax.tick_params(labelsize=7)
    band = (f"; a {stats.border_m:g} m wall band excluded" if stats.border_m > 0 else
            f"; {stats.note}" if stats.note else "")
    lv_txt = ", ".join(f"{v:g}" for v in levels) or "none in range"
    fig.suptitle((title + "\n" if title else "") + stats.line() + " (EN 12464-1" + band + ")\n"
                 f"{grid.label}; isolines at {lv_txt} lx; dotted: calculation area", fontsize=8,
                 y=1.0, va="bottom")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return IsoluxPlan(grid=grid, levels=levels, lines=lines, stats=stats, scale=scale,
                      png=buf.getvalue(), title=title)
