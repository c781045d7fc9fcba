"""One sky patch as the only light: the World for the sky-patch daylight coefficients (bpy).

A Reinhart patch ``k`` of subdivision ``MF`` (``climate/patches.py``, Radiance's numbering)
of *unit radiance* (1 W/m^2/sr in Blender's units, white) and black everywhere else, as a
World shader built from math nodes (no image, so the patch's edges are exact)::

    w = Texture Coordinate.Generated      (the ray's direction in the room frame)
    alt = asin(w_z),  a = atan2(w_x, w_y) + north        (compass bearing of w)
    inside = [alt_lo <= alt < alt_hi] * [| ((a - a_c + pi) mod 2 pi) - pi | < width / 2]
    Background strength = inside

(the zenith cap and the ground span every azimuth: no azimuth test). The room's +y points at
bearing ``north`` (``site.north_deg``), so the World's bearing is the room azimuth plus
``north``. A built room's ground plane hides the lower hemisphere, so the ground patch's
coefficient is (nearly) zero there and the ground's own light is in every sky patch's and
sun patch's coefficient (it reflects what lights it; docs/farm.md, "Daylight coefficients").

``set_world_perez`` makes the World one hour's continuous Perez sky instead (the same
direction frame), to measure what the patches cost (``farm/validation/sky_hours.py``).

``patch_bounds`` is pure (used by the plan); ``set_world_patch`` and ``set_world_perez``
need bpy.
"""

from __future__ import annotations

import math
from typing import Any

from ..climate.patches import reinhart

NODE_PREFIX = "lightloop_patch"


def patch_bounds(mf: int, k: int) -> dict[str, float]:
    """Altitude bounds, centre bearing and width (degrees) of Reinhart patch ``k``."""
    p = reinhart(mf)
    if not 0 <= k < p.count:
        raise ValueError(f"patch {k} is not one of Reinhart MF:{mf}'s {p.count} patches")
    return {"alt_lo_deg": float(p.alt_lo_deg[k]), "alt_hi_deg": float(p.alt_hi_deg[k]),
            "azimuth_deg": float(p.azimuth_deg[k]), "az_width_deg": float(p.az_width_deg[k])}


def _world_nodes(scene: Any):
    """The World's node tree emptied of this module's nodes and the Background's links,
    with ``node(kind)`` and ``math_node(op, a, b)`` helpers that add (named) nodes to it.
    Returns ``(world, node_tree, background, node, math_node)``."""
    from . import render as R

    w = R._world(scene)
    nt = w.node_tree
    for n in [n for n in nt.nodes if n.name.startswith(NODE_PREFIX)]:
        nt.nodes.remove(n)
    bg = R._background(w)
    for link in list(bg.inputs["Color"].links) + list(bg.inputs["Strength"].links):
        nt.links.remove(link)
    bg.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)

    def node(kind, **kw):
        n = nt.nodes.new(kind)
        n.name = f"{NODE_PREFIX}_{len([x for x in nt.nodes if x.name.startswith(NODE_PREFIX)])}"
        for k, v in kw.items():
            setattr(n, k, v)
        return n

    def math_node(op, a, b=None):
        n = node("ShaderNodeMath", operation=op)
        for i, x in enumerate((a, b)):
            if x is None:
                continue
            if isinstance(x, (int, float)):
                n.inputs[i].default_value = float(x)
            else:
                nt.links.new(x, n.inputs[i])
        return n.outputs[0]

    return w, nt, bg, node, math_node


def _direction(node, nt):
    """The ray's direction in the room frame (Texture Coordinate.Generated) and its x, y, z."""
    tc = node("ShaderNodeTexCoord")
    sep = node("ShaderNodeSeparateXYZ")
    nt.links.new(tc.outputs["Generated"], sep.inputs[0])
    return tc.outputs["Generated"], sep.outputs[0], sep.outputs[1], sep.outputs[2]


def set_world_patch(scene: Any, bounds: dict[str, float], *, north_deg: float = 0.0,
                    radiance: float = 1.0, map_resolution: int = 256) -> None:
    """The World emits ``radiance`` inside the patch ``bounds`` (:func:`patch_bounds`) and
    nothing elsewhere (module docstring). Rebuilds its own nodes on every call."""
    w, nt, bg, node, math_node = _world_nodes(scene)
    _, x, y, z = _direction(node, nt)
    alt = math_node("ARCSINE", z)
    lo, hi = math.radians(bounds["alt_lo_deg"]), math.radians(bounds["alt_hi_deg"])
    inside = math_node("MULTIPLY", math_node("GREATER_THAN", alt, lo - 1e-7),
                       math_node("LESS_THAN", alt, hi))
    if bounds["az_width_deg"] < 359.999:
        bearing = math_node("ADD", math_node("ARCTAN2", x, y), math.radians(north_deg))
        d = math_node("SUBTRACT",
                      math_node("FLOORED_MODULO",
                                math_node("ADD", bearing, math.pi - math.radians(bounds["azimuth_deg"])),
                                2 * math.pi), math.pi)
        inside = math_node("MULTIPLY", inside,
                           math_node("LESS_THAN", math_node("ABSOLUTE", d),
                                     math.radians(bounds["az_width_deg"]) / 2))
    nt.links.new(math_node("MULTIPLY", inside, float(radiance)), bg.inputs["Strength"])
    w.cycles.sampling_method = "MANUAL"
    w.cycles.sample_map_resolution = int(map_resolution)


def set_world_perez(scene: Any, sky: dict[str, Any], *, map_resolution: int = 1024) -> None:
    """The World as one hour's continuous Perez all-weather sky (no patches): radiance
    ``scale * (1 + a exp(b / cos theta)) (1 + c exp(d gamma) + e cos^2 gamma)`` above the
    horizon (theta the ray's zenith angle, gamma its angle to the sun, eq. 1 of Perez et al.
    1993, as ``climate/perez.relative_luminance``) and a uniform ``ground`` below, in
    W/m^2/sr. ``sky`` is :func:`lightloop.farm.validation.sky_hours.hour_sky`'s dict
    (``coefficients`` a..e, ``sun_room`` the sun's unit vector in the room frame, ``scale``,
    ``ground``). A finer importance map than a patch's: the circumsolar peak is small."""
    a, b, c, d, e = (float(v) for v in sky["coefficients"])
    w, nt, bg, node, math_node = _world_nodes(scene)
    vec, _, _, z = _direction(node, nt)
    dot = node("ShaderNodeVectorMath", operation="DOT_PRODUCT")
    nt.links.new(vec, dot.inputs[0])
    dot.inputs[1].default_value = tuple(float(v) for v in sky["sun_room"])
    cg = math_node("MINIMUM", math_node("MAXIMUM", dot.outputs["Value"], -1.0), 1.0)
    gamma = math_node("ARCCOSINE", cg)
    inv = math_node("DIVIDE", 1.0, math_node("MAXIMUM", z, 1e-4))
    grad = math_node("ADD", 1.0, math_node("MULTIPLY", a, math_node("EXPONENT", math_node("MULTIPLY", b, inv))))
    ind = math_node("ADD", math_node("ADD", 1.0, math_node("MULTIPLY", c, math_node(
        "EXPONENT", math_node("MULTIPLY", d, gamma)))), math_node("MULTIPLY", e, math_node("MULTIPLY", cg, cg)))
    lsky = math_node("MULTIPLY", math_node("MULTIPLY", grad, ind), float(sky["scale"]))
    up = math_node("GREATER_THAN", z, 0.0)
    down = math_node("SUBTRACT", 1.0, up)
    strength = math_node("ADD", math_node("MULTIPLY", up, math_node("MAXIMUM", lsky, 0.0)),
                         math_node("MULTIPLY", down, float(sky["ground"])))
    nt.links.new(strength, bg.inputs["Strength"])
    w.cycles.sampling_method = "MANUAL"
    w.cycles.sample_map_resolution = int(map_resolution)


__all__ = ["patch_bounds", "set_world_patch", "set_world_perez"]
