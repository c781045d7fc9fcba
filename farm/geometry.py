"""Room geometry and the lightmap UV atlas, as plain data (pure: no bpy).

``room_parts(spec, atlas_px)`` turns a :class:`~.roomspec.RoomSpec` into a list of
:class:`Part` (one Blender mesh object each): planar polygons with a material name per
face, plus one UV atlas (``lightloop_atlas``) over *all* faces of *all* parts, so a single
Cycles bake fills one lightmap for the whole room. ``farm/build.py`` turns parts into
Blender objects; keeping the geometry here makes it testable without Blender.

The atlas gives every face its own texel-aligned rectangle, sized by the face's real
extent at one texel density for the whole room (found by bisection so everything fits in
``atlas_px x atlas_px`` with ``gutter`` texels between islands for the bake margin).
Faces face *into* the room (walls, floor, ceiling) or *out of* the object (furniture).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .roomspec import FixtureSpec, Furniture, RoomSpec, Window

Vec = tuple[float, float, float]


@dataclass
class Part:
    """One mesh: polygons (lists of vertex xyz), a material name per polygon."""

    name: str
    collection: str  # "Room", "Furniture", "Fixture bodies"
    polys: list[list[Vec]] = field(default_factory=list)
    materials: list[str] = field(default_factory=list)
    uvs: list[list[tuple[float, float]]] = field(default_factory=list)  # filled by the atlas
    fixture: str | None = None

    def add(self, poly: list[Vec], material: str) -> None:
        self.polys.append([tuple(float(c) for c in p) for p in poly])  # type: ignore[misc]
        self.materials.append(material)


# ---------------------------------------------------------------------------------------
# primitives
# ---------------------------------------------------------------------------------------
def quad(origin: Vec, u: Vec, v: Vec) -> list[Vec]:
    """Quad origin, origin+u, origin+u+v, origin+v (normal = u x v)."""
    o, a, b = np.asarray(origin, float), np.asarray(u, float), np.asarray(v, float)
    return [tuple(o), tuple(o + a), tuple(o + a + b), tuple(o + b)]  # type: ignore[list-item]


def box(center_xy: tuple[float, float], size: Vec, z0: float, facing_deg: float = 0.0,
        bottom: bool = True) -> list[list[Vec]]:
    """An axis box of ``size = (w, d, h)`` standing at height ``z0``, rotated about z.

    Faces point outwards.
    """
    w, d, h = size
    c = math.cos(math.radians(facing_deg))
    s = math.sin(math.radians(facing_deg))

    def P(x: float, y: float, z: float) -> Vec:
        return (center_xy[0] + c * x - s * y, center_xy[1] + s * x + c * y, z0 + z)

    x0, x1, y0, y1 = -w / 2, w / 2, -d / 2, d / 2
    faces = [
        [P(x0, y0, h), P(x1, y0, h), P(x1, y1, h), P(x0, y1, h)],  # top (+z)
        [P(x0, y0, 0), P(x1, y0, 0), P(x1, y0, h), P(x0, y0, h)],  # -y
        [P(x1, y0, 0), P(x1, y1, 0), P(x1, y1, h), P(x1, y0, h)],  # +x
        [P(x1, y1, 0), P(x0, y1, 0), P(x0, y1, h), P(x1, y1, h)],  # +y
        [P(x0, y1, 0), P(x0, y0, 0), P(x0, y0, h), P(x0, y1, h)],  # -x
    ]
    if bottom:
        faces.append([P(x0, y1, 0), P(x1, y1, 0), P(x1, y0, 0), P(x0, y0, 0)])  # -z
    return faces


def subtract_rects(span: float, height: float, holes: list[tuple[float, float, float, float]]
                   ) -> list[tuple[float, float, float, float]]:
    """Rectangle ``[0, span] x [0, height]`` minus holes ``(u0, v0, u1, v1)`` -> rectangles.

    Vertical strips between hole edges, each cut by the holes that cover it.
    """
    us = sorted({0.0, span, *(h[0] for h in holes), *(h[2] for h in holes)})
    out = []
    for a, b in zip(us[:-1], us[1:]):
        if b - a < 1e-9:
            continue
        mid = 0.5 * (a + b)
        cuts = sorted((h[1], h[3]) for h in holes if h[0] < mid < h[2])
        v = 0.0
        for v0, v1 in cuts:
            if v0 - v > 1e-9:
                out.append((a, v, b, v0))
            v = max(v, v1)
        if height - v > 1e-9:
            out.append((a, v, b, height))
    return out


def window_rect(w: Window) -> tuple[float, float, float, float]:
    (u, z), (sw, sh) = w.center, w.size
    return (u - sw / 2, z - sh / 2, u + sw / 2, z + sh / 2)


def wall_frame(wall: str, W: float, L: float) -> tuple[Vec, Vec, Vec, float]:
    """(origin, u axis, inward normal, span) of a wall; u runs along +x or +y."""
    if wall == "-x":
        return (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0), L
    if wall == "+x":
        return (W, 0.0, 0.0), (0.0, 1.0, 0.0), (-1.0, 0.0, 0.0), L
    if wall == "-y":
        return (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), W
    if wall == "+y":
        return (0.0, L, 0.0), (1.0, 0.0, 0.0), (0.0, -1.0, 0.0), W
    raise ValueError(f"unknown wall {wall!r}")


def window_frame(w: Window, W: float, L: float) -> tuple[Vec, Vec, Vec]:
    """(centre, inward normal, along-wall axis) of a window in room coordinates."""
    o, u, n, _ = wall_frame(w.wall, W, L)
    c = np.asarray(o) + np.asarray(u) * w.center[0] + np.array([0, 0, 1.0]) * w.center[1]
    return tuple(c), n, u  # type: ignore[return-value]


def _oriented(poly: list[Vec], normal: Vec) -> list[Vec]:
    """Reverse ``poly`` if its winding normal disagrees with ``normal``."""
    p = np.asarray(poly, float)
    nrm = np.cross(p[1] - p[0], p[2] - p[0])
    return poly if float(np.dot(nrm, normal)) >= 0 else poly[::-1]


# ---------------------------------------------------------------------------------------
# the room
# ---------------------------------------------------------------------------------------
def room_parts(spec: RoomSpec, atlas_px: int, gutter: int = 2) -> list[Part]:
    """All meshes of a spec room, with the UV atlas laid out for ``atlas_px``."""
    W, L, H = spec.size
    room = Part("Room", "Room")
    room.add(_oriented(quad((0, 0, 0), (W, 0, 0), (0, L, 0)), (0, 0, 1)), "floor")
    room.add(_oriented(quad((0, 0, H), (W, 0, 0), (0, L, 0)), (0, 0, -1)), "ceiling")
    for wall in ("-x", "+x", "-y", "+y"):
        o, u, n, span = wall_frame(wall, W, L)
        holes = [window_rect(w) for w in spec.windows if w.wall == wall]
        for (u0, v0, u1, v1) in subtract_rects(span, H, holes):
            org = np.asarray(o) + np.asarray(u) * u0 + np.array([0, 0, v0])
            poly = quad(tuple(org), tuple(np.asarray(u) * (u1 - u0)), (0, 0, v1 - v0))  # type: ignore[arg-type]
            room.add(_oriented(poly, n), "wall" + wall)
    parts = [room]
    for f in spec.furniture:
        parts.append(furniture_part(f))
    for fx in spec.fixtures:
        parts.append(fixture_body(fx, H))
    layout_atlas(parts, atlas_px, gutter)
    return parts


def furniture_part(f: Furniture) -> Part:
    p = Part(f.name, "Furniture")
    mat = f"mat_{f.name}"
    w, d, h = f.size
    if f.kind == "box":
        for poly in box(f.center, f.size, f.elevation, f.facing_deg):
            p.add(poly, mat)
    elif f.kind == "table":
        top = min(0.05, 0.1 * h)
        leg = min(0.08, 0.2 * min(w, d))
        for poly in box(f.center, (w, d, top), f.elevation + h - top, f.facing_deg):
            p.add(poly, mat)
        c, s = math.cos(math.radians(f.facing_deg)), math.sin(math.radians(f.facing_deg))
        for sx in (-1, 1):
            for sy in (-1, 1):
                lx, ly = sx * (w / 2 - leg), sy * (d / 2 - leg)
                cx, cy = f.center[0] + c * lx - s * ly, f.center[1] + s * lx + c * ly
                for poly in box((cx, cy), (leg, leg, h - top), f.elevation, f.facing_deg, bottom=False):
                    p.add(poly, mat)
    elif f.kind == "chair":
        seat_h = 0.52 * h
        seat_t = 0.08 * h
        c, s = math.cos(math.radians(f.facing_deg)), math.sin(math.radians(f.facing_deg))
        # seat block (on a central column) and a backrest at local -y
        for poly in box(f.center, (w, d, seat_t), f.elevation + seat_h - seat_t, f.facing_deg):
            p.add(poly, mat)
        col = 0.12 * min(w, d)
        for poly in box(f.center, (col, col, seat_h - seat_t), f.elevation, f.facing_deg, bottom=False):
            p.add(poly, mat)
        bt = 0.1 * d
        by = -d / 2 + bt / 2
        bc = (f.center[0] - s * by, f.center[1] + c * by)
        for poly in box(bc, (w, bt, h - seat_h), f.elevation + seat_h, f.facing_deg):
            p.add(poly, mat)
    else:  # pragma: no cover - roomspec validates kinds
        raise ValueError(f"unknown furniture kind {f.kind!r}")
    return p


def fixture_body(fx: FixtureSpec, ceiling_z: float) -> Part:
    """The visible body of a fixture (diffuser frame, troffer recess, cone can).

    The emitter itself is a Cycles area light at ``fx.position`` facing ``fx.aim``, built by
    ``farm/build.py``; the body sits just behind it so it never blocks its own light.
    """
    p = Part(f"{fx.id}_body", "Fixture bodies", fixture=fx.id)
    mat = f"housing_{fx.id}"
    x, y, z = fx.position
    w, h = fx.size
    if fx.kind in ("panel", "troffer"):
        depth = fx.depth or (0.01 if fx.kind == "panel" else 0.08)
        top = min(ceiling_z - 0.002, z + depth)
        # a shallow box behind the emitter; its bottom face (the diffuser) is 5 mm above it
        for poly in box((x, y), (w, h, max(top - z - 0.005, 0.002)), z + 0.005, 0.0, bottom=True):
            p.add(poly, mat)
    elif fx.kind == "can":
        depth = fx.depth or 0.18
        r_bot = w / 2 + 0.01
        r_top = 0.6 * r_bot
        z_bot, z_top = z + 0.003, min(z + depth, ceiling_z - 0.002)
        n = 12
        ring = [(math.cos(2 * math.pi * k / n), math.sin(2 * math.pi * k / n)) for k in range(n)]
        for k in range(n):
            a, b = ring[k], ring[(k + 1) % n]
            poly = [(x + r_bot * a[0], y + r_bot * a[1], z_bot), (x + r_bot * b[0], y + r_bot * b[1], z_bot),
                    (x + r_top * b[0], y + r_top * b[1], z_top), (x + r_top * a[0], y + r_top * a[1], z_top)]
            # the can's wall faces inwards (towards its axis): that is what the room sees
            mid = np.mean(np.asarray(poly), axis=0)
            p.add(_oriented(poly, (x - mid[0], y - mid[1], 0.0)), mat)
        cap = [(x + r_top * a[0], y + r_top * a[1], z_top) for a in ring]
        p.add(_oriented(cap, (0, 0, -1)), mat)
    return p


def material_rgb(spec: RoomSpec, name: str) -> tuple[float, float, float]:
    """The diffuse reflectance of a material name used by :func:`room_parts`: a surface
    (``floor``, ``ceiling``, ``wall+x``, ...), ``mat_<furniture name>`` or
    ``housing_<fixture id>`` (the luminaire body, whose face behind a panel's emitter is
    its diffuser: docs/rooms.md, "Luminaires")."""
    if name in spec.surfaces:
        return tuple(spec.surfaces[name])  # type: ignore[return-value]
    if name.startswith("mat_"):
        return next(tuple(f.reflectance) for f in spec.furniture if f"mat_{f.name}" == name)
    if name.startswith("housing_"):
        return next(tuple(f.housing) for f in spec.fixtures if f"housing_{f.id}" == name)
    raise KeyError(name)


# ---------------------------------------------------------------------------------------
# the atlas
# ---------------------------------------------------------------------------------------
def face_frame(poly: list[Vec]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(origin, e1, e2): an orthonormal in-plane frame with e1 along the first edge."""
    p = np.asarray(poly, float)
    e1 = p[1] - p[0]
    e1 /= np.linalg.norm(e1)
    nrm = np.cross(p[1] - p[0], p[2] - p[0])
    if np.linalg.norm(nrm) < 1e-15:
        nrm = np.cross(p[1] - p[0], p[-1] - p[0])
    nrm /= np.linalg.norm(nrm)
    e2 = np.cross(nrm, e1)
    return p[0], e1, e2


def shelf_pack(cells: list[tuple[int, int]], size: int) -> list[tuple[int, int]] | None:
    """Place ``(w, h)`` texel cells in a ``size x size`` square; None if they do not fit."""
    order = sorted(range(len(cells)), key=lambda i: (-cells[i][1], -cells[i][0]))
    pos: list[tuple[int, int]] = [(0, 0)] * len(cells)
    x = y = shelf_h = 0
    for i in order:
        w, h = cells[i]
        if w > size or h > size:
            return None
        if x + w > size:
            y += shelf_h
            x, shelf_h = 0, 0
        if y + h > size:
            return None
        pos[i] = (x, y)
        x += w
        shelf_h = max(shelf_h, h)
    return pos


def layout_atlas(parts: list[Part], atlas_px: int, gutter: int = 2) -> float:
    """Fill ``part.uvs`` with one atlas over all faces; returns texels per metre."""
    faces = [(pi, fi) for pi, p in enumerate(parts) for fi in range(len(p.polys))]
    local = []
    for pi, fi in faces:
        o, e1, e2 = face_frame(parts[pi].polys[fi])
        q = np.asarray(parts[pi].polys[fi], float) - o
        uv = np.stack([q @ e1, q @ e2], axis=1)
        lo, hi = uv.min(0), uv.max(0)
        local.append((uv - lo, np.maximum(hi - lo, 1e-6)))
    area = sum(float(ext[0] * ext[1]) for _, ext in local)
    hi_d = atlas_px / math.sqrt(max(area, 1e-12))  # density at which the area alone fills it
    lo_d = 0.0
    best = None
    for _ in range(40):
        d = 0.5 * (lo_d + hi_d)
        cells = [(max(1, math.ceil(ext[0] * d)) + gutter, max(1, math.ceil(ext[1] * d)) + gutter)
                 for _, ext in local]
        pos = shelf_pack(cells, atlas_px)
        if pos is None:
            hi_d = d
        else:
            lo_d, best = d, (d, cells, pos)
    if best is None:
        raise ValueError(f"{len(faces)} faces do not fit a {atlas_px} px atlas even at one "
                         "texel each; raise the lightmap resolution")
    d, cells, pos = best
    for p in parts:
        p.uvs = [[] for _ in p.polys]
    for k, (pi, fi) in enumerate(faces):
        uv, ext = local[k]
        cw, ch = cells[k][0] - gutter, cells[k][1] - gutter
        x0 = pos[k][0] + gutter / 2
        y0 = pos[k][1] + gutter / 2
        su, sv = cw / ext[0], ch / ext[1]
        parts[pi].uvs[fi] = [((x0 + a * su) / atlas_px, (y0 + b * sv) / atlas_px) for a, b in uv]
    return d
