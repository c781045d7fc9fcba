"""A farm-built room as a Radiance scene, for fixture bases (the bpy side reads the .blend).

What goes in, as the farm's fixture bases see the room:

* every atlas mesh (room, furniture, luminaire bodies): one ``plastic`` per Blender
  material, its linear RGB reflectance (``lightloop_reflectance``), no specular part;
* every glazing pane: a ``trans`` of the pane's closures (``render.screen_material``):
  specular transmission ``g o`` (Cycles' Transparent BSDF), diffuse transmission
  ``g (Tv - o)`` (Translucent) and diffuse reflection ``rho_s`` (Diffuse) -- with
  ``C = rho_s + g Tv``, ``trans = g Tv / C``, ``tspec = o / Tv``; no outdoor ground (fixture
  bases leave it out, ``worker._set_state``) and a black sky;
* every fixture: its area light as a source polygon of radiance ``P / (pi A)`` in the
  light's colour, one modifier per fixture (``fixture_<index>``) so that ``rcontrib -m``
  separates them. Only Lambertian (spread 180 deg) rectangles and disks are exported; a
  narrower spread is refused (Radiance's sources have no such falloff).

**Radiance cannot hold the farm's panel model.** The farm's emitter is transparent and the
diffuser behind it reflects (``docs/rooms.md``, "Luminaires"). In Radiance every
light-source material ends the indirect rays that reach it: measured with rtrace and
rcontrib 5.x (pyradiance 1.3.1), a reflector 5 mm behind an ``illum`` -- its alternate
material ``void`` or a plastic -- returned no light of another source to a point below
(``-ab 1`` minus ``-ab 0``: -0.0008 and +0.0006 against 0.0475 without the illum); the
alternate material serves view rays only. So ``lamps="light"`` (the default) exports the
emitters as opaque black ``light`` polygons, which is exactly the farm's *old* rule
(Cycles with no transparent bounces): the two renderers agree on that scene (conference-60,
5 bounces: own-fixture readings within 0.2 %), so it is the scene to compare their speed
on. ``lamps="illum"`` exports ``illum`` sources (for direct light they are the same; for
interreflection they absorb like ``light``).

Units are Blender's radiometric ones (W, W/m^2/sr), so an rcontrib radiance compares with
a Cycles pixel directly.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from . import radiance as RAD


def _fmt(v) -> str:
    return " ".join(f"{x:.9g}" for x in v)


def _plastic(name: str, rgb) -> str:
    return f"void plastic {name}\n0\n0\n5 {_fmt(rgb)} 0 0\n"


def _trans(name: str, g_tv: float, g_o: float, rho: float) -> str:
    c = rho + g_tv
    if c <= 0:
        return _plastic(name, (0.0, 0.0, 0.0))
    t = g_tv / c
    ts = g_o / g_tv if g_tv > 0 else 0.0
    return f"void trans {name}\n0\n0\n7 {c:.9g} {c:.9g} {c:.9g} 0 0 {t:.9g} {ts:.9g}\n"


def fixture_modifier(n: int) -> str:
    return f"fixture_{n:03d}"


def export_scene(scene: Any, room: dict[str, Any], lamps: str = "light") -> str:
    """The Radiance scene text of the farm room open in ``scene`` (``room`` = room.json);
    ``lamps``: ``"light"`` or ``"illum"`` (see the module docstring), or ``"none"``: no
    emitters at all, which is the farm's daylight bases exactly (their lamps are off and
    transparent, the diffusers behind them reflect: ``docs/rooms.md``, "Luminaires")."""
    if lamps not in ("light", "illum", "none"):
        raise ValueError(f"lamps must be 'light', 'illum' or 'none', not {lamps!r}")
    from mathutils import Vector

    out: list[str] = []
    mats: dict[str, str] = {}
    for name in room["atlas_objects"]:
        ob = scene.objects[name]
        M = ob.matrix_world
        me = ob.data
        for k, poly in enumerate(me.polygons):
            mat = ob.material_slots[poly.material_index].material if ob.material_slots else None
            key = mat.name if mat is not None else "lightloop_grey"
            if key not in mats:
                rgb = tuple(mat.get("lightloop_reflectance", (0.5, 0.5, 0.5))) if mat is not None else (0.5,) * 3
                mats[key] = f"m{len(mats):03d}"
                out.append(_plastic(mats[key], rgb))
            verts = [M @ me.vertices[i].co for i in poly.vertices]
            out.append(RAD.polygon(mats[key], f"{mats[key]}_{name}_{k}".replace(" ", "_"), verts))
    for name in room.get("glazing", []):
        ob = scene.objects[name]
        mat = ob.material_slots[0].material
        g_tv = float(mat.get("lightloop_transmittance", 0.0))
        g_o = float(mat.get("lightloop_direct_transmittance", g_tv))
        rho = float(mat.get("lightloop_screen_reflectance", 0.0))
        mname = f"pane_{len(mats)}"
        mats[mname] = mname
        out.append(_trans(mname, g_tv, g_o, rho))
        M = ob.matrix_world
        for k, poly in enumerate(ob.data.polygons):
            out.append(RAD.polygon(mname, f"{mname}_{k}", [M @ ob.data.vertices[i].co for i in poly.vertices]))
    for n, f in enumerate(room["fixtures"] if lamps != "none" else []):
        ob = scene.objects[f["object"]]
        d = ob.data
        if ob.type != "LIGHT" or d.type != "AREA":
            raise ValueError(f"fixture {f['id']}: only area lights export to Radiance")
        if abs(math.degrees(d.spread) - 180.0) > 1e-3:
            raise ValueError(f"fixture {f['id']}: spread {math.degrees(d.spread):.0f} deg; only "
                             "Lambertian (180 deg) area lights export to Radiance")
        M = ob.matrix_world
        if d.shape in ("RECTANGLE", "SQUARE"):
            w, h = d.size, (d.size_y if d.shape == "RECTANGLE" else d.size)
            local = [(-w / 2, -h / 2), (-w / 2, h / 2), (w / 2, h / 2), (w / 2, -h / 2)]
            area = w * h
        elif d.shape in ("DISK", "ELLIPSE"):
            a, b = d.size / 2, (d.size_y if d.shape == "ELLIPSE" else d.size) / 2
            k = 48  # a polygon of the same area as the disk
            s = math.sqrt(2 * math.pi / (k * math.sin(2 * math.pi / k)))
            local = [(s * a * math.cos(-2 * math.pi * i / k), s * b * math.sin(-2 * math.pi * i / k)) for i in range(k)]
            area = math.pi * a * b
        else:
            raise ValueError(f"fixture {f['id']}: area light shape {d.shape} not exported")
        # the light emits along its local -Z: wind the polygon so its normal points there
        verts = [M @ Vector((x, y, 0.0)) for x, y in local]
        normal = (M.to_3x3() @ Vector((0, 0, -1))).normalized()
        v = np.array([tuple(p) for p in verts])
        if float(np.cross(v[1] - v[0], v[2] - v[0]) @ np.array(tuple(normal))) < 0:
            verts = verts[::-1]
        L = d.energy / (math.pi * area)
        rgb = tuple(L * c for c in d.color)
        mod = fixture_modifier(n)
        head = "1 void" if lamps == "illum" else "0"
        out.append(f"void {lamps} {mod}\n{head}\n0\n3 {_fmt(rgb)}\n")
        out.append(RAD.polygon(mod, f"{mod}_emitter", verts))
    return "".join(out)
