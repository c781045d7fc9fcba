"""Daylight coefficients of a box room with one window, in closed form (no renderer).

An independent model for tests, benchmarks and the demo before (or besides) a Cycles bake:
a room ``width x depth x height`` (x, y, z; floor at z = 0) with one rectangular opening of
transmittance ``tau`` in the wall ``y = 0`` (facing room azimuth 180 deg: due south when the
room's +y points north), black walls and ceiling, a Lambertian floor of reflectance
``rho`` (RGB), no interreflection. Two kinds of receiver:

* **plane points** (a workplane grid, upward normal): the illuminance through the opening,
  ``E = tau integral L(w) max(0, n.w) d omega`` over the directions ``w`` that pass through
  it, by equal-solid-angle direction samples inside each sky patch (so patch boundaries are
  exact; the opening's edge is resolved to the sample spacing, ~0.4 deg);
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

from .patches import reinhart


@dataclass(frozen=True)
class WindowRoom:
    width: float = 8.0
    depth: float = 6.0
    height: float = 2.7
    window: tuple[float, float, float, float] = (1.0, 7.0, 0.9, 2.3)   # x0, x1, z0, z1 (m)
    transmittance: float = 0.6
    floor_reflectance: tuple[float, float, float] = (0.55, 0.5, 0.45)
    north_deg: float = 0.0          # bearing of the room's +y (the window faces +180)

    def __post_init__(self):
        x0, x1, z0, z1 = self.window
        if not (0 <= x0 < x1 <= self.width and 0 <= z0 < z1 <= self.height):
            raise ValueError(f"window {self.window} does not fit the wall {self.width} x {self.height} m")
        if not 0 < self.transmittance <= 1:
            raise ValueError(f"transmittance must be in (0, 1], got {self.transmittance}")

    def through_window(self, p: np.ndarray, d_room: np.ndarray) -> np.ndarray:
        """Which room-frame directions (K, 3) from point ``p`` leave through the opening."""
        x0, x1, z0, z1 = self.window
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -p[1] / d_room[:, 1]
            hx = p[0] + t * d_room[:, 0]
            hz = p[2] + t * d_room[:, 2]
        return (d_room[:, 1] < 0) & (hx >= x0) & (hx <= x1) & (hz >= z0) & (hz <= z1)


def room_to_world(d: np.ndarray, north_deg: float) -> np.ndarray:
    """Room-frame vectors (..., 3) in the compass frame (+x east, +y north): the room's
    +y is bearing ``north_deg``."""
    n = np.radians(north_deg)
    c, s = np.cos(n), np.sin(n)
    d = np.asarray(d, dtype=float)
    out = np.empty_like(d)
    out[..., 0] = c * d[..., 0] + s * d[..., 1]
    out[..., 1] = -s * d[..., 0] + c * d[..., 1]
    out[..., 2] = d[..., 2]
    return out


def world_to_room(d: np.ndarray, north_deg: float) -> np.ndarray:
    return room_to_world(d, -north_deg)


def sample_directions(mf: int = 1, per_side: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Equal-solid-angle direction samples of the whole sphere in the world frame:
    ``(patch (K,), direction (K, 3), solid angle (K,))``: ``per_side^2`` samples in every
    Reinhart sky patch (default ``32 / MF``, at least 4) and the lower hemisphere (patch 0,
    the ground) sampled as densely."""
    n = per_side or max(4, 32 // int(mf))
    k, d, om = reinhart(mf).samples(n)
    na = int(round(np.sqrt(k.size / 2)))          # lower hemisphere: as many samples as the sky
    s = (np.arange(na) + 0.5) / na
    a = 2 * np.pi * (np.arange(2 * na) + 0.5) / (2 * na)
    S, Az = np.meshgrid(s, a, indexing="ij")
    c = np.sqrt(1 - S ** 2)
    g = np.stack([np.sin(Az) * c, np.cos(Az) * c, -S], axis=-1).reshape(-1, 3)
    return (np.concatenate([k, np.zeros(len(g), dtype=int)]), np.concatenate([d, g]),
            np.concatenate([om, np.full(len(g), 2 * np.pi / len(g))]))


def _check_points(room: WindowRoom, points, normals):
    p = np.atleast_2d(np.asarray(points, dtype=float))
    n = np.broadcast_to(np.asarray(normals, dtype=float), p.shape)
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    if np.any(p[:, 1] <= 0) or np.any(p[:, 1] > room.depth):
        raise ValueError("receiver points must lie inside the room (0 < y <= depth)")
    return p, n


def _weights(room: WindowRoom, p, n, d_room, om):
    cos = d_room @ n
    out = np.zeros(len(om))
    cand = np.flatnonzero((cos > 0) & (d_room[:, 1] < 0))      # towards the window wall, in front
    vis = room.through_window(p, d_room[cand])
    out[cand[vis]] = room.transmittance * cos[cand[vis]] * om[cand[vis]]
    return out


def sky_coefficients(room: WindowRoom, points, normals=(0.0, 0.0, 1.0), mf: int = 1,
                     per_side: int | None = None) -> np.ndarray:
    """(P, G) illuminance at each point per Reinhart patch of unit radiance (patch 0: the
    ground), light straight through the opening (:func:`sample_directions`)."""
    p, n = _check_points(room, points, normals)
    k, d, om = sample_directions(mf, per_side)
    dr = world_to_room(d, room.north_deg)
    P = reinhart(mf).count
    out = np.zeros((P, p.shape[0]))
    for g in range(p.shape[0]):
        out[:, g] = np.bincount(k, weights=_weights(room, p[g], n[g], dr, om), minlength=P)
    return out


def sky_illuminance(room: WindowRoom, points, luminance: Callable[[np.ndarray], np.ndarray],
                    normals=(0.0, 0.0, 1.0), mf: int = 1, per_side: int | None = None) -> np.ndarray:
    """(T, G) illuminance from a continuous sky: ``luminance(world_dirs (K, 3)) -> (T, K)``
    (whatever unit; the result is that unit times sr), evaluated at the same direction
    samples as :func:`sky_coefficients` uses (below the horizon: the function's ground), so
    the two differ only by the sky's discretisation into patches."""
    p, n = _check_points(room, points, normals)
    _, d, om = sample_directions(mf, per_side)
    dr = world_to_room(d, room.north_deg)
    cols = []
    for g in range(p.shape[0]):
        w = _weights(room, p[g], n[g], dr, om)
        keep = w > 0
        cols.append(luminance(d[keep]) @ w[keep])
    return np.stack(cols, axis=-1)


def sun_illuminance(room: WindowRoom, points, sun_dirs_world, normals=(0.0, 0.0, 1.0)) -> np.ndarray:
    """(S, G) illuminance per sun of unit normal irradiance in each world direction (S, 3)
    (0 below the horizon or when the ray towards the sun misses the opening)."""
    p, n = _check_points(room, points, normals)
    s = world_to_room(np.atleast_2d(np.asarray(sun_dirs_world, dtype=float)), room.north_deg)
    hit = np.stack([room.through_window(pg, s) for pg in p], axis=1) & (s[:, None, 2] > 0)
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


__all__ = ["WindowRoom", "room_to_world", "world_to_room", "sample_directions", "sky_coefficients",
           "sky_illuminance",
           "sun_illuminance", "disc_points", "point_source_illuminance"]
