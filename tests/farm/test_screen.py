"""Interior solar screens on the glazing (farm/roomspec.py ``Window``, farm/render.py
``screen_material``): the spec's checks, the built pane, and small Cycles bakes against the
closed form of a Lambertian rectangle (bpy tests skip without bpy).

The physics checked: a screen of visible transmittance ``Tv`` and openness ``o`` behind
glazing ``g`` passes ``g o`` of the sun straight through (a sharp sun patch) and scatters
``g (Tv - o)`` of it as a Lambertian emitter, so a point facing the pane at distance ``h``
gets ``E = g o E_sun + g (Tv - o) E_sun F``, with ``F`` the view factor from the point to the
pane (Howell B-3, ``farm.validation.closed_forms.F_parallel``); and its room side returns
``rho_s`` of the light reaching it diffusely, ``E = rho_s E_sun F`` on the lit side.
"""

import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from lightloop.farm.roomspec import RoomSpecError, Window, load_room, parse_room
from lightloop.farm.validation import closed_forms as cf
from lightloop.farm.validation import measure as M

def _win(extra: str) -> Window:
    """The built-in tiny room's window (glazing 0.7) with the TOML lines ``extra`` added."""
    data = tomllib.loads(Path(load_room("tiny").source).read_text())
    data["windows"][0].update(tomllib.loads(extra))
    return parse_room(data, "screened.toml").windows[0]


# ---------------------------------------------------------------------------------------
# pure
# ---------------------------------------------------------------------------------------
def test_screen_splits_its_transmittance_into_straight_and_scattered_parts():
    w = _win("screen_transmittance = 0.07\nscreen_openness = 0.03\nscreen_reflectance = 0.24\n")
    assert w.total_transmittance == pytest.approx(0.7 * 0.07)
    assert w.direct_transmittance == pytest.approx(0.7 * 0.03)
    assert w.diffuse_transmittance == pytest.approx(0.7 * 0.04)
    assert w.direct_transmittance + w.diffuse_transmittance == pytest.approx(w.total_transmittance)
    assert w.diffusing
    # without openness the screen is a plain neutral filter (the earlier model)
    plain = _win("screen_transmittance = 0.07\n")
    assert plain.openness == 0.07 and plain.diffuse_transmittance == 0.0 and not plain.diffusing
    assert plain.direct_transmittance == pytest.approx(plain.total_transmittance)
    bare = _win("")
    assert bare.total_transmittance == pytest.approx(0.7) and not bare.diffusing


@pytest.mark.parametrize("extra, field, hint", [
    ("screen_transmittance = 0.05\nscreen_openness = 0.08\n", "screen_openness", "<= screen_transmittance"),
    ("screen_transmittance = 0.1\nscreen_reflectance = 0.95\n", "screen_reflectance", "exceeds 1"),
    ("screen_reflectance = 0.2\n", "screen_reflectance", "leave screen_reflectance out"),
    ("screen_transmittance = 0.1\nscreen_openness = -0.01\n", "screen_openness", ">= 0"),
])
def test_impossible_screens_are_refused_naming_the_file_and_field(extra, field, hint):
    with pytest.raises(RoomSpecError) as ei:
        _win(extra)
    msg = str(ei.value)
    assert "screened.toml" in msg and f"windows[0].{field}" in msg and hint in msg


def test_built_in_conference_rooms_have_diffusing_light_grey_screens():
    for room in ("conference-60", "conference-16"):
        for w in load_room(room).windows:
            assert (w.screen_transmittance, w.openness, w.screen_reflectance) == \
                pytest.approx((0.07, 0.03, 0.24))


# ---------------------------------------------------------------------------------------
# bpy: the built pane, and Cycles against the closed form
# ---------------------------------------------------------------------------------------
def _closures(mat):
    return {n.bl_idname: tuple(n.inputs["Color"].default_value)[0]
            for n in mat.node_tree.nodes if n.bl_idname.startswith("ShaderNodeBsdf")}


@pytest.mark.bpy
def test_built_pane_carries_the_three_closures(tmp_path):
    pytest.importorskip("bpy")
    import bpy

    from lightloop.farm.build import build_room

    spec = load_room("tiny")
    w = dataclasses.replace(spec.windows[0], screen_transmittance=0.1, screen_openness=0.04,
                            screen_reflectance=0.3)
    build_room(dataclasses.replace(spec, windows=(w,)), tmp_path / "room.blend", lightmap_px=32)
    pane = bpy.data.objects["glazing_00"]
    got = _closures(pane.material_slots[0].material)
    g = w.transmittance
    assert got == pytest.approx({"ShaderNodeBsdfTransparent": g * 0.04,
                                 "ShaderNodeBsdfTranslucent": g * 0.06,
                                 "ShaderNodeBsdfDiffuse": 0.3})
    assert pane["lightloop_screen_openness"] == pytest.approx(0.04)
    assert pane["lightloop_screen_reflectance"] == pytest.approx(0.3)


PANE_HALF = 1.0      # m: the pane is [-1, 1]^2 at z = PANE_Z
PANE_Z = 1.0
PROBE_Z = 0.5        # the probe faces up, 0.5 m below the pane
PROBE_SIZE = 0.6
E_SUN = 100.0        # W/m^2 normal to the beam
G, TV, OPEN, RHO = 0.7, 0.2, 0.05, 0.4


def _bake_probe(sun_from_above: bool):
    """Bake an up-facing probe under a horizontal screened pane lit by a vertical sun."""
    import bpy

    from lightloop.farm import render as FR
    from lightloop.farm.validation import scenes as S

    sc = S.reset()
    S.Sampling(samples=256, max_bounces=1, diffuse_bounces=1, transparent_max_bounces=4,
               seed=3).apply(sc)
    mat = FR.screen_material("screen", G, TV, OPEN, RHO)
    h = PANE_HALF
    FR.mesh_object("pane", [[(-h, -h, PANE_Z), (h, -h, PANE_Z), (h, h, PANE_Z), (-h, h, PANE_Z)]],
                   [mat], [0], sc.collection)
    probe = S.add_plane("probe", (0.0, 0.0, PROBE_Z), (PROBE_SIZE, 0, 0), (0, PROBE_SIZE, 0),
                        res=(6, 6), rho=0.5)
    probe.obj.visible_shadow = False  # the sun from below reaches the pane through it
    sun = FR.sun_lamp("sun", coll=sc.collection, angle_deg=0.0)
    sun.data.energy = E_SUN
    # a Sun lamp shines along its local -z: identity = straight down, 180 deg about x = up
    sun.rotation_euler = (0.0, 0.0, 0.0) if sun_from_above else (math.pi, 0.0, 0.0)
    bpy.context.view_layer.update()
    S.bake_planes([probe])
    return probe, math.pi * probe.values[..., 1]  # bake value is E / pi


def _view_factor(pts):
    h = PANE_HALF
    return cf.F_parallel(pts[..., 0], pts[..., 1], PANE_Z - pts[..., 2], -h, h, -h, h)


@pytest.mark.bpy
def test_cycles_screen_transmits_straight_and_lambertian_parts_as_the_closed_form():
    pytest.importorskip("bpy")
    probe, E = _bake_probe(sun_from_above=True)
    F = M.texel_average(_view_factor, probe.center, probe.U, probe.V, probe.res)
    ref = G * OPEN * E_SUN + G * (TV - OPEN) * E_SUN * F
    ratio = E / ref
    # 256 spp on a pane filling most of the hemisphere: per-texel noise well under 1 %
    assert np.mean(ratio) == pytest.approx(1.0, abs=0.01)
    assert np.max(np.abs(ratio - 1.0)) < 0.04
    # and the scattered part is really there: a plain filter would give G * OPEN * E_SUN
    assert np.mean(E) > 1.5 * G * OPEN * E_SUN


@pytest.mark.bpy
def test_cycles_screen_room_side_reflects_lambertian_rho_s():
    pytest.importorskip("bpy")
    probe, E = _bake_probe(sun_from_above=False)
    F = M.texel_average(_view_factor, probe.center, probe.U, probe.V, probe.res)
    ratio = E / (RHO * E_SUN * F)
    assert np.mean(ratio) == pytest.approx(1.0, abs=0.01)
    assert np.max(np.abs(ratio - 1.0)) < 0.04
