"""The farm code under test, in one place.

The validation cases reach the farm's photometry, solar-position and sun/sky functions
only through this module (and :mod:`.scenes`, which builds on ``farm/render.py``), so what
is validated is exactly the farm's code (``farm/photometry.py``, ``farm/sun.py``,
``farm/render.py``) and a renamed function breaks here, loudly, not in a silent
re-implementation. Nothing here re-derives a farm formula.
"""

from __future__ import annotations

from .. import photometry as _ph
from .. import sun as _sun

# photometry (farm/photometry.py)
LM_PER_W = _ph.LM_PER_W
bake_to_lux = _ph.bake_to_lux          # lightmap value (E/pi) -> lux
lumens_to_watts = _ph.lumens_to_watts  # white light flux -> Blender light power
luminance = _ph.luminance              # linear Rec.709 RGB (last axis) -> luminance

# sun and sky (farm/sun.py)
SUN_ANGLE_DEG = _sun.SUN_ANGLE_DEG
solar_position = _sun.solar_position   # (times, lat, lon, alt) -> (az, apparent el, el)
sun_states = _sun.sun_states           # (times, site, daylight) -> [SunState]
sun_lamp_euler = _sun.sun_lamp_euler   # (room azimuth, elevation) -> Euler XYZ (rad)
sun_vector = _sun.sun_vector           # (azimuth, elevation, north) -> unit vector to sun
sky_settings = _sun.sky_settings       # SunState -> Nishita node settings
clear_sky_dni = _sun.clear_sky_dni
nishita_key = _sun.nishita_key         # (daylight, altitude) -> the Nishita table's key
NIGHT_ELEVATION_DEG = _sun.NIGHT_ELEVATION_DEG


# bpy layer (farm/render.py): lights, sky, glazing as the farm builds them
def _render():
    from .. import render

    return render


def sun_lamp(**kw):
    """``farm.render.sun_lamp`` (angular size ``SUN_ANGLE_DEG`` by default)."""
    return _render().sun_lamp(**kw)


def set_sun_state(sun_obj, state) -> None:
    """Point and power a Sun lamp for a farm ``SunState`` via ``farm.render.set_sun``."""
    _render().set_sun(sun_obj, room_azimuth_deg=state.room_azimuth_deg,
                      elevation_deg=state.elevation_deg, strength=state.strength)


def set_world_nishita(scene, settings, **kw) -> None:
    """``farm.render.set_world_nishita`` (its default importance-map resolution)."""
    _render().set_world_nishita(scene, settings, **kw)


def portal(name, **kw):
    return _render().portal(name, **kw)


def transparent_material(name, transmittance):
    return _render().transparent_material(name, transmittance)


def nishita_table(key):
    """``farm.render.nishita_table``: the sky's own horizontal irradiance over elevation."""
    return _render().nishita_table(key)


def ground_plane(name, footprint, **kw):
    """``farm.render.ground_plane``: the farm's diffuse ground around a room."""
    return _render().ground_plane(name, footprint, **kw)


# the farm's own room build and basis bake (farm/build.py, farm/worker.py)
def build_room(spec_data, blend_path, lightmap_px):
    """``farm.build.build_room`` of a spec dict: returns (the atlas parts of
    ``farm.geometry.room_parts``, the built scene, its room description)."""
    import bpy

    from ..build import build_room as _build
    from ..geometry import room_parts
    from ..roomspec import parse_room

    spec = parse_room(spec_data, source=str(blend_path))
    room = _build(spec, blend_path, lightmap_px=lightmap_px)
    return room_parts(spec, lightmap_px), bpy.context.scene, room


def configure_basis(scene, *, samples, bounces, transparent_bounces, seed=0) -> None:
    """``farm.render.configure_cycles`` as a fixture basis uses it (no adaptive sampling
    here: the validation compares means)."""
    _render().configure_cycles(scene, samples=samples, max_bounces=bounces,
                               diffuse_bounces=bounces, transparent_bounces=transparent_bounces,
                               seed=seed)


def bake_fixtures_on(scene, room, lightmap_px, margin=2):
    """The worker's lightmap bake (``worker._set_state`` + ``worker._bake``: one joined
    proxy of the atlas objects, DIFFUSE direct + indirect) with every fixture on."""
    from .. import worker

    worker._set_state(scene, room, on=[f["object"] for f in room["fixtures"]], sun=None)
    img, _ = worker._bake(scene, room, {"lightmap_px": lightmap_px, "margin_px": margin})
    return img
