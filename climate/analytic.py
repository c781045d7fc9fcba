"""Daylight coefficients of a box room with one window, in closed form (no renderer).

An independent model for tests, benchmarks and the demo before (or besides) a Cycles bake:
a room ``width x depth x height`` (x, y, z; floor at z = 0) with one rectangular opening of
transmittance ``tau`` in the wall ``y = 0`` (facing room azimuth 180 deg: due south when the
room's +y points north), black walls and ceiling, a Lambertian floor of reflectance
``rho`` (RGB), no interreflection. Two kinds of receiver:

* **plane points** (a workplane grid, upward normal): the illuminance through the opening,
  ``E = tau integral L(w) max(0, n.w) d omega`` over the directions ``w`` that pass through
  it, by a midpoint rule over the opening (``d omega = cos(theta_w) dA / r^2``);
* **floor-viewing sensors** (the paper's ceiling sensors, looking down): the farm's
  ideal-disc sensor, ``pi`` times the mean radiance of the floor disc of radius
  ``disc_radius`` below it, i.e. ``y = rho * mean(E_floor)`` over the disc
  (:func:`disc_points`: equal-area sample points).

Directions through the opening that point below the horizon see the ground (the Reinhart
ground patch 0, a uniform lower hemisphere, as in Radiance's two-phase method).

* :func:`sky_coefficients` bins those directions into Reinhart patches: (P, G), the
  illuminance per patch of unit radiance (W/m^2 per W/m^2/sr);
* :func:`sky_illuminance` integrates a *continuous* sky (any luminance function) over the
  same directions: the exact hourly value the patch sky approximates (the discretisation
  error of the daylight-coefficient method, measured in ``docs/farm.md``);
* :func:`sun_illuminance`: a sun of unit normal irradiance in each direction (S, G); a
  point is sunlit when the ray towards the sun passes through the opening.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .patches import patch_index, reinhart


@dataclass(frozen=True)
class WindowRoom:
    width: float = 8.0
    depth: float = 6.0
    height: float = 2.7
    window: tuple[float, float, float, float] = (1.0, 7.0, 0.9, 2.3)   # x0, x1, z0, z1 (m)
    transmittance: float = 0.6
    floor_reflectance: tuple[float, float, float] = (0.55, 0.5, 0.45)
    north_deg: float = 0.0          # bearing of the room's +y (the window faces +180)
    window_cells: tuple[int, int] = (96, 36)

    def __post_init__(self):
        x0, x1, z0, z1 = self.window
        if not (0 <= x0 < x1 <= self.width and 0 <= z0 < z1 <= self.height):
            raise ValueError(f"window {self.window} does not fit the wall {self.width} x {self.height} m")
        if not 0 < self.transmittance <= 1:
            raise ValueError(f"transmittance must be in (0, 1], got {self.transmittance}")

    def window_grid(self) -> tuple[np.ndarray, float]:
        """Cell centres (K, 3) of the opening's midpoint rule and the cell area."""
        x0, x1, z0, z1 = self.window
        nx, nz = self.window_cells
        xs = x0 + (np.arange(nx) + 0.5) * (x1 - x0) / nx
        zs = z0 + (np.arange(nz) + 0.5) * (z1 - z0) / nz
        X, Z = np.meshgrid(xs, zs, indexing="ij")
        q = np.stack([X.ravel(), np.zeros(X.size), Z.ravel()], axis=-1)
        return q, (x1 - x0) * (z1 - z0) / (nx * nz)


def room_to_world(d: np.ndarray, north_deg: float) -> np.ndarray:
    """Room-frame vectors (..., 3) in the compass frame (+x east, +y north): the room's
    +y is bearing ``north_deg``."""
    n = np.radians(north_deg)
    c, s = np.cos(n), np.sin(n)
    out = np.empty_like(np.asarray(d, dtype=float))
    out[..., 0] = c * d[..., 0] + s * d[..., 1]
    out[..., 1] = -s * d[..., 0] + c * d[..., 1]
    out[..., 2] = d[..., 2]
    return out


def world_to_room(d: np.ndarray, north_deg: float) -> np.ndarray:
    return room_to_world(d, -north_deg)


def _views(room: WindowRoom, p: np.ndarray, n: np.ndarray):
    """(world directions (K, 3), weights (K,)) through the opening for one point/normal."""
    q, dA = room.window_grid()
    v = q - p
    r2 = np.einsum("ij,ij->i", v, v)
    r = np.sqrt(r2)
    w = v / r[:, None]
    cos_w = -w[:, 1]                      # the opening's inward normal is +y; rays go -y
    cos_n = w @ n
    wt = np.where((cos_w > 0) & (cos_n > 0), room.transmittance * cos_n * cos_w * dA / r2, 0.0)
    return room_to_world(w, room.north_deg), wt


def _check_points(room: WindowRoom, points, normals):
    p = np.atleast_2d(np.asarray(points, dtype=float))
    n = np.broadcast_to(np.asarray(normals, dtype=float), p.shape)
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    if np.any(p[:, 1] <= 0) or np.any(p[:, 1] > room.depth):
        raise ValueError("receiver points must lie inside the room (0 < y <= depth)")
    return p, n


def sky_coefficients(room: WindowRoom, points, normals=(0.0, 0.0, 1.0), mf: int = 1) -> np.ndarray:
    """(P, G) illuminance at each point per Reinhart patch of unit radiance (patch 0: the
    ground), light straight through the opening."""
    p, n = _check_points(room, points, normals)
    P = reinhart(mf).count
    out = np.zeros((P, p.shape[0]))
    for g in range(p.shape[0]):
        d, wt = _views(room, p[g], n[g])
        out[:, g] = np.bincount(patch_index(d, mf), weights=wt, minlength=P)
    return out


def sky_illuminance(room: WindowRoom, points, luminance: Callable[[np.ndarray], np.ndarray],
                    normals=(0.0, 0.0, 1.0)) -> np.ndarray:
    """(T, G) illuminance from a continuous sky: ``luminance(world_dirs (K, 3)) -> (T, K)``
    (whatever unit; the result is that unit times sr), evaluated at every direction through
    the opening (below the horizon: the function's ground)."""
    p, n = _check_points(room, points, normals)
    cols = []
    for g in range(p.shape[0]):
        d, wt = _views(room, p[g], n[g])
        keep = wt > 0
        cols.append(luminance(d[keep]) @ wt[keep])
    return np.stack(cols, axis=-1)


def sun_illuminance(room: WindowRoom, points, sun_dirs_world, normals=(0.0, 0.0, 1.0)) -> np.ndarray:
    """(S, G) illuminance per sun of unit normal irradiance in each world direction (S, 3)
    (0 below the horizon or when the ray towards the sun misses the opening)."""
    p, n = _check_points(room, points, normals)
    s = world_to_room(np.atleast_2d(np.asarray(sun_dirs_world, dtype=float)), room.north_deg)
    x0, x1, z0, z1 = room.window
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -p[None, :, 1] / s[:, None, 1]                 # (S, G) to the plane y = 0
        hx = p[None, :, 0] + t * s[:, None, 0]
        hz = p[None, :, 2] + t * s[:, None, 2]
    hit = (s[:, None, 1] < 0) & (s[:, None, 2] > 0) & (hx >= x0) & (hx <= x1) & (hz >= z0) & (hz <= z1)
    return np.where(hit, room.transmittance * np.maximum(s @ n.T, 0.0), 0.0)


# ---------------------------------------------------------------------------------------
# the floor under the sensors
# ---------------------------------------------------------------------------------------
def disc_points(centres, radius: float = 0.15, rings: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Equal-area sample points of a disc of ``radius`` on the floor below each centre
    (M, 2 or 3): ``(points (M * K, 3) at z = 0, owner (M * K,))``; ``K = 1 + 6 + 12 + ...``
    over ``rings`` rings (1 + 6 + 12 = 19 for 2)."""
    c = np.atleast_2d(np.asarray(centres, dtype=float))[:, :2]
    total = 1 + 3 * rings * (rings + 1)
    edge = [radius * np.sqrt((1 + 3 * r * (r + 1)) / total) for r in range(rings + 1)]
    off = [(0.0, 0.0)]
    for r in range(1, rings + 1):
        n = 6 * r
        rad = np.sqrt(0.5 * (edge[r - 1] ** 2 + edge[r] ** 2))   # the annulus' area midpoint
        off += [(rad * np.cos(2 * np.pi * j / n), rad * np.sin(2 * np.pi * j / n)) for j in range(n)]
    off = np.asarray(off)
    pts = (c[:, None, :] + off[None, :, :]).reshape(-1, 2)
    owner = np.repeat(np.arange(len(c)), len(off))
    return np.column_stack([pts, np.zeros(len(pts))]), owner


def point_source_illuminance(sources, points, normals=(0.0, 0.0, 1.0)) -> np.ndarray:
    """(G, N) illuminance per unit intensity of downward Lambertian point sources
    (``I(theta) = cos theta``, W/sr) at ``sources`` (N, 3) on ``points`` (G, 3)."""
    src = np.atleast_2d(np.asarray(sources, dtype=float))
    p = np.atleast_2d(np.asarray(points, dtype=float))
    n = np.broadcast_to(np.asarray(normals, dtype=float), p.shape)
    v = p[:, None, :] - src[None, :, :]          # from source to point
    d2 = np.einsum("gni,gni->gn", v, v)
    d = np.sqrt(d2)
    cos_src = -v[..., 2] / d                     # the source faces down
    cos_pt = -np.einsum("gni,gi->gn", v, n) / d
    return np.where((cos_src > 0) & (cos_pt > 0), cos_src * cos_pt / d2, 0.0)


__all__ = ["WindowRoom", "room_to_world", "world_to_room", "sky_coefficients", "sky_illuminance",
           "sun_illuminance", "disc_points", "point_source_illuminance"]
