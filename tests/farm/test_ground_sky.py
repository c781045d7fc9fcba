"""The ground outside the windows and the Nishita sky's magnitude (farm/render.py,
farm/build.py, farm/sun.py): pure geometry and planning checks, then small Cycles checks
against closed forms (bpy tests skip without bpy)."""

import dataclasses
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from lightloop.farm import plan
from lightloop.farm.quality import get_quality
from lightloop.farm.render import GROUND_RING_HALF_SIZES_M, ground_ring_polys
from lightloop.farm.roomspec import RoomSpecError, load_room, parse_room


def _area(poly):
    p = np.asarray(poly)[:, :2]
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))  # signed, +: CCW


# ---------------------------------------------------------------------------------------
# pure
# ---------------------------------------------------------------------------------------
def test_ground_rings_tile_the_plane_around_the_room_to_the_horizon():
    fp = (0.0, 0.0, 3.35, 10.67)
    polys = ground_ring_polys(fp, z=0.0)
    R = GROUND_RING_HALF_SIZES_M[-1]
    areas = [_area(p) for p in polys]
    assert all(a > 0 for a in areas)  # counter-clockwise from above: normals +z
    for p in polys:
        q = np.asarray(p)
        n = np.cross(q[1] - q[0], q[2] - q[0])
        assert n[2] > 0 and abs(n[0]) + abs(n[1]) < 1e-9 * abs(n[2])
        assert np.all(q[:, 2] == 0.0)
        # no vertex strictly inside the footprint: the ground is around, not under, the room
        inside = (q[:, 0] > fp[0] + 1e-9) & (q[:, 0] < fp[2] - 1e-9) & \
                 (q[:, 1] > fp[1] + 1e-9) & (q[:, 1] < fp[3] - 1e-9)
        assert not inside.any()
    # the rings cover exactly the outer square minus the footprint (no gaps, no overlaps)
    assert sum(areas) == pytest.approx((2 * R) ** 2 - (fp[2] - fp[0]) * (fp[3] - fp[1]), rel=1e-12)
    # seen from a 2.5 m window head the ground reaches within 0.01 deg of the horizon
    assert math.degrees(math.atan(2.5 / (R - 11))) < 0.01


def test_ground_rings_refuse_a_bad_footprint():
    with pytest.raises(ValueError, match="empty footprint"):
        ground_ring_polys((1.0, 0.0, 1.0, 2.0))
    with pytest.raises(ValueError, match="does not enclose"):
        ground_ring_polys((0.0, 0.0, 200.0, 2.0), half_sizes=(50.0,))


@pytest.fixture
def tiny_data():
    return tomllib.loads(Path(load_room("tiny").source).read_text())


def test_ground_reflectance_parses_with_a_default_and_a_clear_error(tiny_data):
    assert parse_room(tiny_data).daylight.ground_reflectance == 0.2
    assert parse_room(tiny_data).daylight.beam_efficacy_lm_per_w is None  # Perez by default
    d = json.loads(json.dumps(tiny_data))
    d["daylight"]["ground_reflectance"] = 1.5
    with pytest.raises(RoomSpecError, match="daylight.ground_reflectance"):
        parse_room(d)
    d["daylight"]["ground_reflectance"] = 0.35
    assert parse_room(d).daylight.ground_reflectance == 0.35


def test_daylight_ground_switch_decides_who_gets_a_ground(tiny_data, tmp_path):
    """Left out: built rooms with windows get the ground, a user's .blend does not;
    ``ground = true/false`` forces it; no daylight schedule, no ground."""
    from lightloop.farm.roomspec import has_ground

    assert has_ground(parse_room(tiny_data)) == 0.2
    d = json.loads(json.dumps(tiny_data))
    d["daylight"]["ground"] = False
    assert has_ground(parse_room(d)) is None
    d["daylight"]["ground"] = "yes"
    with pytest.raises(RoomSpecError, match=r"daylight\.ground'.*true or false"):
        parse_room(d)
    d = json.loads(json.dumps(tiny_data))
    del d["daylight"]
    assert has_ground(parse_room(d)) is None
    # a user's .blend with a site and a schedule
    (tmp_path / "mine.blend").write_bytes(b"BLENDER")
    spec_txt = ('name = "mine"\nblend = "mine.blend"\n[site]\nlatitude = 42.7\nlongitude = -73.7\n'
                'timezone = "America/New_York"\n[daylight]\ndate = "2013-06-01"\n')
    (tmp_path / "mine.toml").write_text(spec_txt)
    assert has_ground(load_room(tmp_path / "mine.toml")) is None
    (tmp_path / "mine.toml").write_text(spec_txt + "ground = true\nground_reflectance = 0.3\n")
    spec = load_room(tmp_path / "mine.toml")
    assert has_ground(spec) == 0.3
    # the scan task carries it (and re-runs when it changes); without it the key is as before
    t1 = plan.stage1(spec, None, get_quality("draft"), tmp_path / "c")
    assert t1["kind"] == "scan" and t1["params"]["ground"] == 0.3
    (tmp_path / "mine.toml").write_text(spec_txt)
    t0 = plan.stage1(load_room(tmp_path / "mine.toml"), None, get_quality("draft"), tmp_path / "c")
    assert "ground" not in t0["params"] and t0["hash"] != t1["hash"]


def _fake_room(spec):
    from lightloop.farm.sun import NISHITA_NODES_DEG, NishitaTable, nishita_key

    tab = NishitaTable(key=nishita_key(spec.daylight, 0.0), elevations_deg=NISHITA_NODES_DEG,
                       irradiance=tuple(1.0 + e / 10 for e in NISHITA_NODES_DEG))
    return {"name": spec.name, "nishita": tab.to_json(),
            "fixtures": [{"id": f.id, "object": f.id, "position": list(f.position)} for f in spec.fixtures],
            "sensors": [{"id": s.id, "object": s.id, "position": list(s.position),
                         "direction": list(s.direction), "disc_radius": s.disc_radius} for s in spec.sensors],
            "atlas_objects": ["Room"], "bounds": [[0, 0, 0], list(spec.size)], "sun": "lightloop_sun",
            "views": []}


def _hashes(data):
    spec = parse_room(data, source=str(Path(load_room("tiny").source)))
    return {t["id"]: t["hash"] for t in plan.stage2(spec, _fake_room(spec), get_quality("draft"), Path("/tmp/x"))}


def test_ground_and_sky_changes_rebake_only_daylight(tiny_data):
    base = _hashes(tiny_data)
    for k, v in (("ground_reflectance", 0.3), ("precipitable_water_cm", 2.0),
                 ("beam_efficacy_lm_per_w", 100.0)):
        d = json.loads(json.dumps(tiny_data))
        d["daylight"][k] = v
        h = _hashes(d)
        assert {t for t in base if base[t] != h[t]} == {"daylight.000"}, k
    # ... and the build task re-runs for the ground (its blend holds it)
    spec0 = parse_room(tiny_data)
    d = json.loads(json.dumps(tiny_data))
    d["daylight"]["ground_reflectance"] = 0.3
    assert plan.stage1(spec0, tiny_data, get_quality("draft"), Path("/tmp/x"))["hash"] != \
        plan.stage1(parse_room(d), d, get_quality("draft"), Path("/tmp/x"))["hash"]


def test_daylight_task_carries_sky_strength_and_ground(tiny_data):
    spec = parse_room(tiny_data, source=str(Path(load_room("tiny").source)))
    t = next(x for x in plan.stage2(spec, _fake_room(spec), get_quality("draft"), Path("/tmp/x"))
             if x["kind"] == "daylight")
    sun = t["params"]["sun"]
    assert sun["ground_reflectance"] == 0.2 and sun["sky_strength"] > 0
    assert 683 * sun["sky_strength"] * sun["nishita_irradiance"] == pytest.approx(
        sun["diffuse_illuminance_lux"], rel=1e-12)
    room = _fake_room(spec)
    del room["nishita"]
    with pytest.raises(ValueError, match="no Nishita sky table"):
        plan.stage2(spec, room, get_quality("draft"), Path("/tmp/x"))


# ---------------------------------------------------------------------------------------
# bpy
# ---------------------------------------------------------------------------------------
def _probe(R, name, center, size, normal_down, rho=0.8):
    """A small square bake plane (own UVs) facing down or up."""
    c = np.asarray(center, float)
    h = size / 2
    pts = [c + [-h, -h, 0], c + [h, -h, 0], c + [h, h, 0], c + [-h, h, 0]]
    uvs = [(0, 0), (1, 0), (1, 1), (0, 1)]
    if normal_down:
        pts, uvs = pts[::-1], uvs[::-1]
    import bpy

    ob = R.mesh_object(name, [[tuple(p) for p in pts]], [R.diffuse_material(name, (rho,) * 3)], [0],
                       bpy.context.scene.collection, uvs=[uvs])
    ob.visible_shadow = False  # it must not shade the ground it looks at (other flags stay on)
    return ob


@pytest.mark.bpy
def test_sunlit_ground_reflects_rho_times_the_horizontal_sun():
    """A down-facing plane above the farm's ground, lit only by a sun of strength S at
    elevation e: the ground's exitance is rho S sin e everywhere (no shadows near the probe)
    and it fills the lower hemisphere, so E = rho S sin e (lux = 683 rho S sin e)."""
    pytest.importorskip("bpy")
    from lightloop.farm import render as R

    sc = R.reset_scene()
    R.configure_cycles(sc, samples=16, max_bounces=1, diffuse_bounces=1)
    R.set_world_black(sc)
    rho_g, S, el = 0.2, 100.0, 35.0
    R.ground_plane("ground", (0.0, 0.0, 2.0, 2.0), reflectance=rho_g)
    sun = R.sun_lamp()
    R.set_sun(sun, room_azimuth_deg=120.0, elevation_deg=el, strength=S)
    probe = _probe(R, "probe", (30.0, 1.0, 1.0), 0.1, normal_down=True)
    v = R.bake_diffuse(sc, [probe], 4, margin=0)
    ref = rho_g * S * math.sin(math.radians(el)) / math.pi
    assert float(v.mean()) == pytest.approx(ref, rel=0.005)


@pytest.mark.bpy
def test_nishita_table_against_a_horizontal_bake_and_direct_measurement():
    """E_N from the equirectangular quadrature (the table) against an independent Cycles
    estimate: a bake of an up-facing plane under the same sky (transport + MC)."""
    pytest.importorskip("bpy")
    from lightloop.farm import render as R
    from lightloop.farm import sun as SUN

    R.reset_scene()
    key = SUN.nishita_key(None, 0.0)
    tab = R.nishita_table(key)
    assert tab.key == key and len(tab.irradiance) == len(SUN.NISHITA_NODES_DEG)
    # off the nodes the spline agrees with a direct measurement
    e = 27.3
    direct = R.nishita_irradiance(key, [e])[0]
    assert float(tab(e)[0]) == pytest.approx(direct, rel=1e-3)
    # the bake: a roof-like plane seeing the whole upper hemisphere, sun disc off
    sc = R.reset_scene()
    R.configure_cycles(sc, samples=128, max_bounces=0, diffuse_bounces=0, seed=3)
    R.set_world_nishita(sc, {"sky_type": "NISHITA", "sun_disc": False,
                             "sun_elevation": math.radians(e), "sun_rotation": 1.0, **key},
                        strength=2.0)
    probe = _probe(R, "roof", (0.0, 0.0, 0.0), 0.3, normal_down=False)
    v = R.bake_diffuse(sc, [probe], 8, margin=0)
    lum = v.reshape(-1, 3) @ np.array([0.2126, 0.7152, 0.0722])
    # bake value = E/pi with E = strength * E_N
    assert float(lum.mean()) * math.pi == pytest.approx(2.0 * direct, rel=0.005)


@pytest.mark.bpy
def test_built_room_has_the_ground_outside_and_fixture_bakes_ignore_it(tmp_path):
    """The tiny room (one window): the ground is there, not in the atlas, the room's bounds
    are the room's; a fixture lightmap is the same with and without it (fixture light never
    passes the glazing), to float precision with the same seed."""
    pytest.importorskip("bpy")
    import bpy

    from lightloop.farm import render as R
    from lightloop.farm import worker
    from lightloop.farm.build import build_room

    spec = load_room("tiny")
    desc = build_room(spec, tmp_path / "room.blend", lightmap_px=32)
    g = bpy.data.objects.get("lightloop_ground")
    assert g is not None and g["lightloop_ground"] == pytest.approx(0.2)
    assert "lightloop_ground" not in desc["atlas_objects"]
    assert desc["bounds"][0] == pytest.approx([0, 0, 0], abs=1e-6)
    assert desc["bounds"][1] == pytest.approx(list(spec.size), abs=1e-6)
    assert desc["nishita"]["key"] == {"air_density": 1.0, "dust_density": 1.0,
                                      "ozone_density": 1.0, "altitude": 0.0}
    # the same fixture bake with and without the ground
    q = get_quality("draft").to_json()
    room = {"fixtures": [{"id": f["id"], "object": f["object"]} for f in desc["fixtures"]],
            "atlas_objects": desc["atlas_objects"], "sun": desc["sun"]}
    out = []
    for keep in (True, False):
        sc = worker._open({"blend": str(tmp_path / "room.blend")})
        if not keep:
            bpy.data.objects.remove(bpy.data.objects["lightloop_ground"])
        R.configure_cycles(sc, samples=8, max_bounces=q["max_bounces"],
                           diffuse_bounces=q["diffuse_bounces"], transparent_bounces=0, threads=1)
        worker._set_state(sc, room, on=[room["fixtures"][1]["object"]], sun=None)
        objs = [sc.objects[n] for n in room["atlas_objects"]]
        out.append(R.bake_diffuse(sc, objs, 32))
    assert out[0].max() > 0
    assert np.abs(out[0] - out[1]).max() <= 1e-6 * out[0].max()


@pytest.mark.bpy
def test_built_pane_passes_glazing_times_screen(tmp_path):
    """The pane's Transparent BSDF is glazing x screen (the validation checks that a pane
    passes exactly its colour of the sun: docs/validation.md, "Glazing")."""
    pytest.importorskip("bpy")
    import bpy

    from lightloop.farm.build import build_room

    spec = load_room("tiny")
    w = spec.windows[0]
    screened = dataclasses.replace(spec, windows=(dataclasses.replace(w, screen_transmittance=0.25),))
    build_room(screened, tmp_path / "room.blend", lightmap_px=32)
    pane = bpy.data.objects["glazing_00"]
    mat = pane.material_slots[0].material
    bsdf = next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeBsdfTransparent")
    assert tuple(bsdf.inputs["Color"].default_value)[:3] == pytest.approx((0.7 * 0.25,) * 3)
    assert pane["lightloop_glazing"] == pytest.approx(0.7) and pane["lightloop_screen"] == pytest.approx(0.25)


@pytest.mark.bpy
def test_a_users_blend_gets_the_ground_only_when_asked(tmp_path):
    """``scan_user_blend(ground=rho)`` adds the farm's ground at the lowest point of the
    room surfaces, around their footprint, outside the atlas; a re-scan replaces it."""
    pytest.importorskip("bpy")
    import bpy

    from lightloop.farm import render as R
    from lightloop.farm.build import scan_user_blend

    R.reset_scene()
    faces = [[(0, 0, 0.5), (0, 2, 0.5), (3, 2, 0.5), (3, 0, 0.5)],
             [(0, 0, 3.0), (3, 0, 3.0), (3, 2, 3.0), (0, 2, 3.0)]]
    R.mesh_object("slabs", faces, [R.diffuse_material("g", (0.5,) * 3)], [0, 0], R.collection("Walls"))
    R.area_light("lamp", location=(1.5, 1.0, 2.9), direction=(0, 0, -1), size=(0.4, 0.4),
                 power_w=5, coll=R.collection("Fixtures"))
    e = bpy.data.objects.new("sens", None)
    R.collection("Sensors").objects.link(e)
    e.location = (1.5, 1.0, 2.8)
    src = tmp_path / "mine.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(src))

    desc = scan_user_blend(src, tmp_path / "plain.blend", lightmap_px=32, name="mine")
    assert bpy.data.objects.get("lightloop_ground") is None
    desc = scan_user_blend(src, tmp_path / "room.blend", lightmap_px=32, name="mine", ground=0.3)
    g = bpy.data.objects["lightloop_ground"]
    assert g["lightloop_ground"] == pytest.approx(0.3)
    assert "lightloop_ground" not in desc["atlas_objects"]
    co = np.array([g.matrix_world @ v.co for v in g.data.vertices])
    assert np.allclose(co[:, 2], 0.5)  # at the lowest room surface
    inner = co[(np.abs(co[:, 0] - 1.5) <= 1.5 + 1e-6) & (np.abs(co[:, 1] - 1.0) <= 1.0 + 1e-6)]
    assert len(inner) > 0 and np.all((np.abs(inner[:, 0] - 1.5) > 1.5 - 1e-6) |
                                     (np.abs(inner[:, 1] - 1.0) > 1.0 - 1e-6))  # around, not under
    # scanning the scanned file again does not stack a second ground
    scan_user_blend(tmp_path / "room.blend", tmp_path / "again.blend", lightmap_px=32, name="mine",
                    ground=0.3)
    assert sum(1 for o in bpy.data.objects if "lightloop_ground" in o) == 1
