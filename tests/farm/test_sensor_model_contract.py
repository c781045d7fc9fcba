"""Sensor models and the cosine arrays across the spec, the plan and the bundle (pure)."""

import json

import numpy as np
import pytest

from lightloop.bundle import Bundle, BundleError, Fixture, Sensor, load_bundle, normalise, save_bundle
from lightloop.bundle.format import LEGACY_SENSOR_MODELS, SENSOR_MODELS, sensor_row_model
from lightloop.farm import plan
from lightloop.farm.quality import get_quality
from lightloop.farm.roomspec import RoomSpecError, load_room, parse_room


def _bundle(models=("plane", "floor_disc"), T=2, **arrays):
    M, N = len(models), 2
    rng = np.random.default_rng(0)
    C = rng.random((3 * M, 3 * N)) + 0.1
    return Bundle(room="r", fixtures=[Fixture(f"F{n}", (n, 0, 2), (0.6, 0.6), (1, 1, 1)) for n in range(N)],
                  sensors=[Sensor(f"S{m}", (m, 0, 0.76), (0, 0, 1), model=mo) for m, mo in enumerate(models)],
                  adjacency=[], times=[f"2013-06-01T{7 + t:02d}:00:00-04:00" for t in range(T)],
                  C=C, D=rng.random((T, 3 * M)), **arrays)


def test_cosine_arrays_round_trip_and_share_the_normalisation(tmp_path):
    b = _bundle()
    C_cos, D_cos = b.C * 1.5, b.D * 2.0
    Cn, Dn, lpu, ex = normalise(b.C * 7, b.D * 7, 683.0, C_cos=C_cos * 7, D_cos=D_cos * 7)
    assert lpu == pytest.approx(683.0 * 7 * b.C.max())
    b.C, b.D, b.C_cos, b.D_cos, b.lux_per_unit = Cn, Dn, ex["C_cos"], ex["D_cos"], lpu
    out = load_bundle(save_bundle(b, tmp_path / "b"))
    np.testing.assert_allclose(out.C_cos * out.lux_per_unit, C_cos * 7 * 683.0)  # lux, as C
    np.testing.assert_allclose(out.D_cos * out.lux_per_unit, D_cos * 7 * 683.0)
    assert [s.model for s in out.sensors] == ["plane", "floor_disc"]


@pytest.mark.parametrize("arrays, field", [
    ({"C_cos": np.ones((6, 5))}, "C_cos"),
    ({"C_cos": np.ones((6, 6)), "D_cos": np.ones((3, 6))}, "D_cos"),
    ({"D_cos": np.ones((2, 6))}, "C_cos"),
])
def test_cosine_arrays_of_the_wrong_shape_are_named(tmp_path, arrays, field):
    with pytest.raises(BundleError, match=rf"transport\.npz: field '{field}'"):
        _bundle(**arrays).validate(str(tmp_path))


def test_sensor_models_are_checked_and_legacy_labels_read_as_floor_disc(tmp_path):
    assert set(SENSOR_MODELS) == {"plane", "floor_disc"}
    for label in LEGACY_SENSOR_MODELS:  # bundles baked before the models existed
        assert sensor_row_model(label) == "floor_disc"
        _bundle(models=(label, "plane")).validate()
    with pytest.raises(BundleError, match=r"sensors\[1\]\.model.*'bogus'.*floor_disc.*plane"):
        _bundle(models=("plane", "bogus")).validate(str(tmp_path))
    # a manifest without a model (the oldest bundles): a floor-disc reading
    p = save_bundle(_bundle(), tmp_path / "old")
    man = json.loads((p / "manifest.json").read_text())
    for s in man["sensors"]:
        del s["model"]
    (p / "manifest.json").write_text(json.dumps(man))
    assert {s.model for s in load_bundle(p).sensors} == {"floor_disc"}


def _spec(sensor: str) -> dict:
    return {"name": "r", "units": "m", "room": {"size": [3.0, 3.0, 2.5]},
            "fixtures": [{"id": "F1", "kind": "panel", "position": [1.5, 1.5, 2.49], "size": [0.6, 0.6],
                          "lumens": 3000, "power_w": [1, 1, 1]}],
            "sensors": [json.loads(sensor)]}


def test_spec_models_default_to_plane_and_take_the_old_labels():
    s = parse_room(_spec('{"id": "S", "position": [1, 1, 0.76], "direction": [0, 0, 1]}'))
    assert s.sensors[0].model == "plane"
    for old, new in (("ideal-disc", "floor_disc"), ("cosine", "plane"), ("fisheye", "plane"),
                     ("floor_disc", "floor_disc")):
        s = parse_room(_spec(f'{{"id": "S", "position": [1, 1, 0.76], "model": "{old}"}}'))
        assert s.sensors[0].model == new
    with pytest.raises(RoomSpecError, match=r"sensors\[0\]\.model"):
        parse_room(_spec('{"id": "S", "position": [1, 1, 0.76], "model": "lux-meter"}'))
    for room in ("conference-60", "conference-16", "smart-space", "tiny"):  # the paper's reading
        assert {x.model for x in load_room(room).sensors} == {"floor_disc"}


def _room_json(spec):
    return {"name": spec.name, "fixtures": [{"id": f.id, "object": f.id, "position": list(f.position)}
                                            for f in spec.fixtures],
            "sensors": [{"id": s.id, "object": s.id, "position": list(s.position), "model": s.model,
                         "direction": list(s.direction), "disc_radius": s.disc_radius} for s in spec.sensors],
            "atlas_objects": ["Room"], "bounds": [[0, 0, 0], list(spec.size)], "sun": None, "views": []}


def test_the_plan_carries_each_model_and_keeps_the_floor_camera_above_workplanes(tmp_path):
    s = parse_room(_spec('{"id": "S", "position": [1, 1, 0.76], "direction": [0, 0, 1]}'))
    q = get_quality("draft")
    room = _room_json(s)
    _, z = plan.ortho_setup(room, q)
    assert z == pytest.approx(2.48)  # a plane sensor at 0.76 m does not pull the camera down
    room["sensors"][0]["model"] = "floor_disc"
    assert plan.ortho_setup(room, q)[1] == pytest.approx(0.75)
    t = {t["id"]: t for t in plan.stage2(s, _room_json(s), q, tmp_path)}
    assert t["sensor.fixtures"]["params"]["sensors"][0]["model"] == "plane"
    s2 = parse_room(_spec('{"id": "S", "position": [1, 1, 0.76], "direction": [0, 0, 1], "model": "floor_disc"}'))
    t2 = {t["id"]: t for t in plan.stage2(s2, _room_json(s2), q, tmp_path)}
    changed = {k for k in t if t[k]["hash"] != t2[k]["hash"]}
    assert changed == {"sensor.fixtures"}  # the model re-renders the sensor rows only
