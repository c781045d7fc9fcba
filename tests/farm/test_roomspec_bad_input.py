"""Room files the parser must refuse with the file, the field and the fix."""

from __future__ import annotations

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
