"""Room specs: built-in rooms match the paper, malformed specs give clear errors (pure)."""

import math
import tomllib

import pytest

from lightloop.farm.roomspec import FT, RoomSpecError, builtin_rooms, load_room, parse_room

TINY = """
name = "t"
[room]
size = [3.0, 4.0, 2.5]
[[fixtures]]
id = "A"
kind = "panel"
position = [1.0, 1.0, 2.49]
size = [0.6, 0.6]
lumens = 3000
power_w = [10, 10, 10]
[[sensors]]
id = "s"
position = [1.0, 1.0, 2.4]
"""


def write(tmp_path, text, name="room.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_builtin_rooms_exist():
    assert {"conference-60", "conference-16", "smart-space", "tiny"} <= set(builtin_rooms())


def test_conference_60_matches_paper():
    s = load_room("conference-60")
    W, L, H = s.size
    assert (W, L, H) == pytest.approx((11 * FT, 35 * FT, 9 * FT))
    assert len(s.fixtures) == 60 and len(s.sensors) == 60
    assert all(f.kind == "panel" and f.size == pytest.approx((2 * FT, 2 * FT)) for f in s.fixtures)
    # a downward sensor at the centre of each panel
    for sn in s.sensors:
        f = next(f for f in s.fixtures if f.id == sn.fixture)
        assert sn.position[:2] == pytest.approx(f.position[:2])
        assert sn.direction == pytest.approx((0, 0, -1))
    # 5 x 12 grid, 4-neighbour adjacency: nx(ny-1) + ny(nx-1) pairs
    assert len(s.adjacency) == 5 * 11 + 12 * 4
    # windows on one long wall (+x), daylight: 144 times 10 minutes apart on 1 June 2013
    assert s.windows and {w.wall for w in s.windows} == {"+x"}
    t = s.times()
    assert len(t) == 144 and t[0].isoformat() == "2013-06-01T00:00:00-04:00"
    assert (t[1] - t[0]).total_seconds() == 600
    assert s.site.latitude == pytest.approx(42.73, abs=0.01)
    assert any(f.kind == "table" for f in s.furniture) and sum(f.kind == "chair" for f in s.furniture) == 12


def test_conference_16_and_smart_space():
    c16 = load_room("conference-16")
    assert len(c16.fixtures) == 16 and {f.kind for f in c16.fixtures} == {"troffer"}
    assert len({round(f.position[0], 6) for f in c16.fixtures}) == 2  # two rows of 8
    # F13 and F14 (the paper's adjacent pair) are neighbours
    assert ("F13", "F14") in c16.adjacency or ("F14", "F13") in c16.adjacency
    ss = load_room("smart-space")
    assert ss.size == pytest.approx((8 * FT, 12 * FT, 8 * FT))
    assert not ss.windows and ss.daylight is None and ss.times() == []
    assert len(ss.fixtures) == 12 and {f.kind for f in ss.fixtures} == {"can"}
    assert len(ss.sensors) == 12
    # sensors slightly offset from their light
    for sn in ss.sensors:
        f = next(f for f in ss.fixtures if f.id == sn.fixture)
        d = math.dist(sn.position[:2], f.position[:2])
        assert 0.05 < d < 0.5


def test_units_ft_are_converted(tmp_path):
    p = write(tmp_path, TINY.replace('name = "t"', 'name = "t"\nunits = "ft"'))
    s = load_room(p)
    assert s.size == pytest.approx((3 * FT, 4 * FT, 2.5 * FT))
    assert s.fixtures[0].position == pytest.approx((FT, FT, 2.49 * FT))


@pytest.mark.parametrize("edit, field, hint", [
    (lambda t: t.replace("size = [3.0, 4.0, 2.5]", ""), "room.size", "missing"),
    (lambda t: t.replace("[room]", "[room]\nheight = 3"), "room.height", "unknown key"),
    (lambda t: t + "[surfaces]\nfloor = [0.5, 1.2, 0.5]\n", "surfaces.floor", "[0, 1)"),
    (lambda t: t + "[surfaces]\nfloor = \"purple-ish\"\n", "surfaces.floor", "unknown colour"),
    (lambda t: t.replace('kind = "panel"', 'kind = "spot"'), "fixtures[0].kind", "panel"),
    (lambda t: t.replace("position = [1.0, 1.0, 2.49]", "position = [9.0, 1.0, 2.49]"),
     "fixtures[A].position", "outside"),
    (lambda t: t.replace("lumens = 3000", "lumens = -3"), "fixtures[0].lumens", "> 0"),
    (lambda t: t.replace("power_w = [10, 10, 10]", "power_w = [10, 10]"), "fixtures[0].power_w", "3 numbers"),
    (lambda t: t + '[[windows]]\nwall = "+x"\ncenter = [3.5, 1.0]\nsize = [2.0, 1.0]\n', "windows[0]", "does not fit"),
    (lambda t: t + '[[windows]]\nwall = "north"\ncenter = [1, 1]\nsize = [1, 1]\n', "windows[0].wall", "+x"),
    (lambda t: t + '[site]\nlatitude = 40\nlongitude = -70\ntimezone = "Mars/Olympus"\n', "site.timezone", "IANA"),
    (lambda t: t + '[daylight]\ndate = "2013-06-01"\n', "daylight", "[site]"),
    (lambda t: t.replace('id = "s"', 'id = "s"\nfixture = "Z"'), "sensors[s].fixture", "unknown fixture"),
    (lambda t: t + '[[sensors]]\nid = "s"\nposition = [1, 1, 1]\n', "sensors", "duplicate"),
    (lambda t: t + '[[furniture]]\nkind = "table"\ncenter = [2.9, 2]\nsize = [1, 1, 0.7]\n', "furniture[0]", "sticks out"),
])
def test_malformed_specs_name_file_field_and_fix(tmp_path, edit, field, hint):
    p = write(tmp_path, edit(TINY))
    with pytest.raises(RoomSpecError) as ei:
        load_room(p)
    msg = str(ei.value)
    assert str(p) in msg, msg
    assert f"'{field}'" in msg, msg
    assert hint in msg, msg


def test_bad_toml_and_unknown_room(tmp_path):
    p = write(tmp_path, "name = \n")
    with pytest.raises(RoomSpecError, match="not valid TOML"):
        load_room(p)
    with pytest.raises(RoomSpecError, match="built-in rooms"):
        load_room("no-such-room")


def test_grid_ids_positions_and_adjacency():
    data = tomllib.loads(TINY.split("[[fixtures]]")[0] + """
[[fixture_grid]]
nx = 3
ny = 2
extent = [0.0, 0.0, 3.0, 4.0]
z = 2.4
kind = "panel"
size = [0.5, 0.5]
lumens = 1000
power_w = [1, 1, 1]
[fixture_grid.sensor]
offset = [0.0, 0.0, -0.05]
""")
    s = parse_room(data)
    assert [f.id for f in s.fixtures] == ["F01", "F02", "F03", "F04", "F05", "F06"]
    assert s.fixtures[4].position == pytest.approx((1.5, 3.0, 2.4))  # cell centres
    assert s.sensors[4].position == pytest.approx((1.5, 3.0, 2.35)) and s.sensors[4].fixture == "F05"
    assert set(map(frozenset, s.adjacency)) == {frozenset(p) for p in [
        ("F01", "F02"), ("F02", "F03"), ("F04", "F05"), ("F05", "F06"),
        ("F01", "F04"), ("F02", "F05"), ("F03", "F06")]}


def test_window_screen_multiplies_the_glazing_and_is_checked(tmp_path):
    win = '[[windows]]\nwall = "+x"\ncenter = [2.0, 1.2]\nsize = [1.0, 0.8]\ntransmittance = 0.6\n'
    s = load_room(write(tmp_path, TINY + win))
    assert s.windows[0].screen_transmittance == 1.0           # default: no screen
    assert s.windows[0].total_transmittance == pytest.approx(0.6)
    s = load_room(write(tmp_path, TINY + win + "screen_transmittance = 0.05\n"))
    assert s.windows[0].total_transmittance == pytest.approx(0.6 * 0.05)
    p = write(tmp_path, TINY + win + "screen_transmittance = 1.5\n")
    with pytest.raises(RoomSpecError) as ei:
        load_room(p)
    assert "'windows[0].screen_transmittance'" in str(ei.value) and "<= 1" in str(ei.value)
    # the built-in conference rooms are screened (docs/rooms.md, "Windows and screens")
    for room in ("conference-60", "conference-16"):
        assert all(w.screen_transmittance == pytest.approx(0.07) for w in load_room(room).windows)
