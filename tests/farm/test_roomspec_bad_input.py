"""Room files the parser must refuse with the file, the field and the fix."""

from __future__ import annotations

import math
import re

import pytest

from lightloop.farm.roomspec import RoomSpecError, load_room, parse_room


def _grid(**kw):
    g = {"kind": "panel", "nx": 2, "ny": 1, "z": 2.0, "origin": [0.5, 0.5], "pitch": [1.0, 1.0],
         "size": [0.4, 0.4], "lumens": 1000, "power_w": [3, 3, 3]}
    g.update(kw)
    return {"name": "t", "room": {"size": [2.0, 1.0, 2.4]}, "fixture_grid": [g]}


@pytest.mark.parametrize("kw, field", [
    ({"start": "one"}, "start"), ({"start": 1.7}, "start"), ({"flip_x": "false"}, "flip_x"),
    ({"id_format": "F{n[0]}"}, "id_format"), ({"id_format": "F{n.foo}"}, "id_format"),
])
def test_grid_fields_are_checked(kw, field):
    with pytest.raises(RoomSpecError, match=rf"field 'fixture_grid\[0\]\.{field}'"):
        parse_room(_grid(**kw), source="t.toml")


def test_unreadable_room_files(tmp_path):
    b = tmp_path / "binary.toml"
    b.write_bytes(b"\xff\xfe")
    with pytest.raises(RoomSpecError, match="not UTF-8"):
        load_room(str(b))
    (tmp_path / "dir.toml").mkdir()
    with pytest.raises(RoomSpecError, match="is a directory"):
        load_room(str(tmp_path / "dir.toml"))


@pytest.mark.parametrize("kw, field", [
    ({"id_format": "../F{n}"}, r"fixture_grid\[0\]"), ({"id_format": " "}, r"fixture_grid\[0\]"),
])
def test_ids_that_are_paths_or_blank_are_refused(kw, field):
    with pytest.raises(RoomSpecError, match=rf"field '{field}.*\.id'.*without '/'"):
        parse_room(_grid(**kw), source="t.toml")


def test_room_name_of_dots_and_boolean_resolution_are_refused():
    d = _grid()
    d["name"] = ".."
    with pytest.raises(RoomSpecError, match=r"field 'name'.*only dots"):
        parse_room(d, source="t.toml")
    d = _grid(sensor={})
    d["views"] = [{"name": "v", "location": [1, 0.2, 1.5], "look_at": [1, 1, 1], "resolution": [True, 5]}]
    with pytest.raises(RoomSpecError, match=r"views\[0\]\.resolution"):
        parse_room(d, source="t.toml")


def test_an_upper_case_suffix_is_told_to_rename_not_that_it_is_no_built_in_room(tmp_path):
    (tmp_path / "TINY.TOML").write_text("name = 'x'\n")
    with pytest.raises(RoomSpecError, match=r"rename it to TINY\.toml"):
        load_room(str(tmp_path / "TINY.TOML"))


# ---------------------------------------------------------------------------------------
# plausibility limits, compass walls, "did you mean", empty schedules
# ---------------------------------------------------------------------------------------
def _office(**top):
    d = {"name": "office", "units": "m", "room": {"size": [6.0, 4.0, 2.8]},
         "fixtures": [{"id": "P1", "kind": "panel", "position": [3.0, 2.0, 2.79],
                       "size": [0.6, 0.6], "lumens": 3000, "power_w": [10, 10, 10]}],
         "sensors": [{"id": "S1", "position": [3.0, 2.0, 0.75], "direction": [0, 0, 1]}]}
    d.update(top)
    return d


def test_a_room_written_in_millimetres_is_refused_naming_the_unit_and_the_override():
    d = _office(room={"size": [6000, 4000, 2800]})
    d["fixtures"][0]["position"] = [3000, 2000, 2790]
    with pytest.raises(RoomSpecError) as ei:
        parse_room(d, source="office.toml")
    msg = str(ei.value)
    assert msg.startswith("office.toml: field 'room.size': [6000, 4000, 2800] m is more than "
                          "the plausible maximum 200 m"), msg
    assert "millimetres" in msg and "[limits] room_side_m" in msg
    d["limits"] = {"room_side_m": 10000}  # a user who means it raises the limit
    assert parse_room(d, source="office.toml").size == (6000.0, 4000.0, 2800.0)


@pytest.mark.parametrize("where, value, field, unit", [
    ("lumens", 1e300, "fixtures[0].lumens", "lm"),
    ("power_w", [1e300, 1, 1], "fixtures[0].power_w", "W"),
])
def test_overflowing_fixture_values_are_refused_up_front(where, value, field, unit):
    d = _office()
    d["fixtures"][0][where] = value
    with pytest.raises(RoomSpecError, match=rf"field '{re.escape(field)}': .*1e\+300.* {unit} is "
                                            rf"more than the plausible maximum"):
        parse_room(d, source="office.toml")


def test_a_huge_grid_is_refused_before_it_is_expanded():
    with pytest.raises(RoomSpecError, match=r"'fixture_grid\[0\]\.nx': nx x ny = 1000000000000 "
                                            r"is more than the plausible maximum 2000"):
        parse_room(_grid(nx=10**6, ny=10**6), source="t.toml")


def test_an_empty_daylight_schedule_is_refused():
    d = _office(site={"latitude": 40.4, "longitude": -3.7, "timezone": "Europe/Madrid"},
                daylight={"date": "2024-03-20", "count": 0})
    with pytest.raises(RoomSpecError, match=r"'daylight\.count'.*>= 1, got 0.*no \[daylight\] table"):
        parse_room(d, source="office.toml")


def test_unknown_keys_get_did_you_mean():
    with pytest.raises(RoomSpecError, match=r"'room\.sise': unknown key.*did you mean 'size'\?"):
        parse_room(_office(room={"sise": [6, 4, 2.8], "size": [6, 4, 2.8]}), source="o.toml")
    d = _office()
    d["fixtures"][0]["lumen"] = 3000
    with pytest.raises(RoomSpecError, match=r"'fixtures\[0\]\.lumen'.*did you mean 'lumens'\?"):
        parse_room(d, source="o.toml")
    with pytest.raises(RoomSpecError, match=r"'sitee'.*did you mean 'site'\?"):
        parse_room(_office(sitee={}), source="o.toml")


def _bearing_of_outward_normal(wall: str, north_deg: float) -> float:
    """Independent of the parser: rotate the wall's outward normal into compass axes (x east,
    y north) by the room's +y bearing, and read its bearing off with atan2."""
    nx, ny = {"+x": (1, 0), "-x": (-1, 0), "+y": (0, 1), "-y": (0, -1)}[wall]
    a = math.radians(north_deg)  # clockwise rotation of the room seen from above
    e, n = nx * math.cos(a) + ny * math.sin(a), -nx * math.sin(a) + ny * math.cos(a)
    return math.degrees(math.atan2(e, n)) % 360


@pytest.mark.parametrize("north_deg", [0.0, 10.0, 90.0, 200.0, -30.0])
def test_compass_wall_names_pick_the_wall_facing_that_way(north_deg):
    site = {"latitude": 40.4, "longitude": -3.7, "timezone": "Europe/Madrid", "north_deg": north_deg}
    for name, bearing in {"north": 0, "east": 90, "south": 180, "west": 270}.items():
        d = _office(site=site, windows=[{"wall": name, "center": [2.0, 1.4], "size": [1.0, 1.0]}],
                    surfaces={f"wall-{name}": "white"})
        s = parse_room(d, source="o.toml")
        w = s.windows[0].wall
        off = abs((_bearing_of_outward_normal(w, north_deg) - bearing + 180) % 360 - 180)
        assert off < 45, (name, w, off)
        assert s.surfaces["wall" + w] == (0.85, 0.85, 0.85)  # the same wall by compass name


def test_compass_names_need_the_orientation_and_a_clear_side():
    d = _office(windows=[{"wall": "south", "center": [2.0, 1.4], "size": [1.0, 1.0]}])
    with pytest.raises(RoomSpecError, match=r"'windows\[0\]\.wall'.*needs the room's orientation.*"
                                            r"north_deg"):
        parse_room(d, source="o.toml")
    d["site"] = {"latitude": 40.4, "longitude": -3.7, "timezone": "Europe/Madrid", "north_deg": 45}
    with pytest.raises(RoomSpecError, match=r"falls on a corner"):
        parse_room(d, source="o.toml")
