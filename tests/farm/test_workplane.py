"""The annual metrics' workplane grid in the farm (issue 16): ``[workplane]`` in a room spec,
its points read in the coefficient tasks after the room's sensors, and the assembler's
split of those rows into the bundle's workplane arrays (bpy-free; the worker's readings of
the points against closed forms are in test_coefficients_bpy.py)."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import numpy as np
import pytest

from lightloop.bundle.daylight import workplane_grid
from lightloop.farm import assemble as AS
from lightloop.farm import plan
from lightloop.farm.quality import get_quality
from lightloop.farm.roomspec import RoomSpecError, WorkplaneSpec, load_room, parse_room

from .test_plan_runner import fake_room


@pytest.fixture
def tiny():
    return tomllib.loads(Path(load_room("tiny").source).read_text())


def _spec(data):
    return parse_room(data, source=str(Path(load_room("tiny").source)))


def _weather(data, **wp):
    d = copy.deepcopy(data)
    d.setdefault("daylight", {})["weather"] = "default"
    if wp:
        d["workplane"] = wp
    return d


def test_a_weather_room_gets_the_default_grid_and_the_table_overrides_it(tiny):
    assert _spec(tiny).workplane is None                       # no coefficients, no grid
    s = _spec(_weather(tiny))
    assert s.workplane == WorkplaneSpec(0.76, 0.6)
    W, L, _ = s.size
    pts = s.workplane.points(s.size)
    # spacing apart, centred, at least half a spacing from each wall, all at the height
    assert len(pts) == int(W // 0.6) * int(L // 0.6)
    assert np.allclose(pts[:, 2], 0.76)
    assert pts[:, 0].min() >= 0.3 - 1e-9 and W - pts[:, 0].max() >= 0.3 - 1e-9
    assert pts[:, 0].min() == pytest.approx(W - pts[:, 0].max())
    s2 = _spec(_weather(tiny, height=0.85, spacing=0.5))
    assert s2.workplane == WorkplaneSpec(0.85, 0.5)
    np.testing.assert_allclose(s2.workplane.points(s2.size), workplane_grid(W, L, 0.5, 0.85))


@pytest.mark.parametrize("edit, match", [
    (lambda d: d.update(workplane={"height": 0.8}), r"'workplane': .*\[daylight\] weather"),
    (lambda d: _weather_in(d, height=9.0), r"'workplane.height': 9 m is not below the ceiling"),
    (lambda d: _weather_in(d, spacing=0.0), r"workplane.spacing"),
    (lambda d: _weather_in(d, spacing=0.01), r"'workplane.spacing': 0.01 m gives \d+ points"),
    (lambda d: _weather_in(d, heigth=0.8), r"workplane.*heigth"),
    (lambda d: _weather_in(d, height="high"), r"workplane.height"),
])
def test_bad_workplane_tables_name_the_field(tiny, edit, match):
    d = copy.deepcopy(tiny)
    edit(d)
    with pytest.raises(RoomSpecError, match=match):
        _spec(d)


def _weather_in(d, **wp):
    d.setdefault("daylight", {})["weather"] = "default"
    d["workplane"] = wp


def _tasks(data, q="draft"):
    s = _spec(data)
    return s, plan.stage2(s, fake_room(s), get_quality(q), Path("/tmp/x"))


def test_the_points_follow_the_sensors_in_every_coefficient_task(tiny):
    s, tasks = _tasks(_weather(tiny))
    M, G = len(s.sensors), len(s.workplane.points(s.size))
    kinds = {t["kind"] for t in tasks}
    assert {"sky_patches", "sun_patches"} <= kinds
    wpc = [t for t in tasks if t["id"] == "workplane.fixtures"]
    assert len(wpc) == 1 and wpc[0]["kind"] == "sensor_c"
    assert [x["model"] for x in wpc[0]["params"]["sensors"]] == ["plane"] * G
    for t in tasks:
        if t["kind"] in ("sky_patches", "sun_patches"):
            sens = t["params"]["sensors"]
            assert [x["id"] for x in sens[:M]] == s.sensor_ids
            assert [x["direction"] for x in sens[M:]] == [[0.0, 0.0, 1.0]] * G
            np.testing.assert_allclose([x["position"] for x in sens[M:]], s.workplane.points(s.size))
        if t["kind"] == "sun_patches":
            assert t["params"]["direct_from"] == M


def test_a_new_spacing_rebakes_only_the_coefficients_and_the_grid(tiny):
    _, a = _tasks(_weather(tiny))
    _, b = _tasks(_weather(tiny, spacing=0.5))
    ha, hb = ({t["id"]: t["hash"] for t in x} for x in (a, b))
    assert set(ha) == set(hb)
    changed = {k for k in ha if ha[k] != hb[k]}
    assert changed and all(k == "workplane.fixtures" or k.startswith(("sky.", "sun.")) for k in changed)


def test_the_assembler_splits_sensor_and_point_rows_in_patch_order(tiny, tmp_path):
    """Task outputs made up here (known numbers per patch and column): the assembler's rows
    for the sensors and for the points, the direct-sun rows and the points' fixture
    transport come back where they belong."""
    s, tasks = _tasks(_weather(tiny))
    M, G = len(s.sensors), len(s.workplane.points(s.size))
    rng = np.random.default_rng(3)
    cp = plan.coefficient_plan(s, get_quality("draft"))
    from lightloop.climate.patches import reinhart

    P, S = reinhart(cp["sky_mf"]).count, cp["suns"].count
    sky, sun = rng.random((P, 3 * (M + G))), rng.random((S, 3 * (M + G)))
    direct = rng.random((S, 3 * G))
    Cw = rng.random((3 * G, 3 * len(s.fixtures)))
    pos = {int(k): i for i, k in enumerate(cp["suns"].indices)}
    for t in tasks:
        out = tmp_path / f"{t['id']}.npz"
        t["outputs"] = [str(out)]
        if t["kind"] == "sky_patches":
            k = np.array([p["index"] for p in t["params"]["patches"]])
            np.savez(out, rows=sky[k], patches=k)
        elif t["kind"] == "sun_patches":
            k = np.array([p["index"] for p in t["params"]["suns"]])
            i = [pos[int(x)] for x in k]
            np.savez(out, rows=sun[i], rows_direct=direct[i], patches=k)
        elif t["id"] == "workplane.fixtures":
            np.savez(out, C=Cw)
    raw = AS._coefficients_raw(s, tasks, M, get_quality("draft"))
    np.testing.assert_array_equal(raw["D_patch"], sky[:, :3 * M])
    np.testing.assert_array_equal(raw["D_patch_workplane"], sky[:, 3 * M:])
    np.testing.assert_array_equal(raw["D_sun"], sun[:, :3 * M])
    np.testing.assert_array_equal(raw["D_sun_workplane"], sun[:, 3 * M:])
    np.testing.assert_array_equal(raw["D_sun_workplane_direct"], direct)
    np.testing.assert_array_equal(raw["C_workplane"], Cw)
