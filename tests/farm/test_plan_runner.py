"""Content hashes re-bake exactly what changed; the runner resumes, retries and reports
failures (bpy-free: real worker processes running the ``selftest`` task kind)."""

import io
import json
import tomllib
from pathlib import Path

import pytest

from lightloop.farm import plan
from lightloop.farm.executors import LocalPoolExecutor
from lightloop.farm.quality import get_quality
from lightloop.farm.roomspec import load_room, parse_room
from lightloop.farm.runner import failure_report, is_done, run_tasks


def fake_room(spec):
    """What build.describe_scene reports for a spec room (object name = id), with a
    made-up Nishita table (build.py measures the real one)."""
    from lightloop.farm.sun import NISHITA_NODES_DEG, NishitaTable, nishita_key

    nishita = NishitaTable(key=nishita_key(spec.daylight, 0.0), elevations_deg=NISHITA_NODES_DEG,
                           irradiance=tuple(1.0 + e / 10 for e in NISHITA_NODES_DEG)).to_json()
    return {"name": spec.name, "nishita": nishita,
            "fixtures": [{"id": f.id, "object": f.id, "position": list(f.position), "size": list(f.size),
                          "kind": f.kind, "power_w": list(f.power_w)} for f in spec.fixtures],
            "sensors": [{"id": s.id, "object": s.id, "position": list(s.position),
                         "direction": list(s.direction), "disc_radius": s.disc_radius,
                         "fixture": s.fixture} for s in spec.sensors],
            "atlas_objects": ["Room"], "bounds": [[0, 0, 0], list(spec.size)], "sun": "lightloop_sun",
            "views": [{"name": v.name, "location": list(v.location), "look_at": list(v.look_at),
                       "lens_mm": v.lens_mm, "resolution": list(v.resolution), "rotation_euler": [0, 0, 0]}
                      for v in spec.views]}


def hashes(data, q="draft", tmp=Path("/tmp/x")):
    spec = parse_room(data, source=str(Path(load_room("tiny").source)))
    qq = get_quality(q)
    return {t["id"]: t["hash"] for t in plan.stage2(spec, fake_room(spec), qq, tmp)}


@pytest.fixture
def tiny_data():
    return tomllib.loads(Path(load_room("tiny").source).read_text())


def changed(a, b):
    assert set(a) == set(b)
    return {k for k in a if a[k] != b[k]}


def test_tiny_plan_has_one_task_per_basis(tiny_data):
    h = hashes(tiny_data)
    assert {k for k in h if k.startswith("lightmap.fixture.")} == {f"lightmap.fixture.F0{i}" for i in range(1, 5)}
    # 2 schedule times: noon is day, 23:00 is night -> exactly one daylight task
    assert [k for k in h if k.startswith("daylight.")] == ["daylight.000"]
    assert "sensor.fixtures" in h and "view.overview.fixtures" in h and "angles.000" in h
    assert plan.stage2(parse_room(tiny_data), fake_room(parse_room(tiny_data)), get_quality("draft"),
                       Path("/tmp/x"))  # plannable without a file


def test_unchanged_spec_gives_identical_hashes(tiny_data):
    assert hashes(tiny_data) == hashes(json.loads(json.dumps(tiny_data)))


def test_power_w_rebakes_nothing(tiny_data):
    d = json.loads(json.dumps(tiny_data))
    d["fixture_grid"][0]["power_w"] = [1.0, 2.0, 3.0]
    assert changed(hashes(tiny_data), hashes(d)) == set()


def test_one_fixtures_lumens_rebakes_only_what_it_lights(tiny_data):
    d = json.loads(json.dumps(tiny_data))
    g = d.pop("fixture_grid")[0]
    # the same four panels, written out, with F03 brighter
    d["fixtures"] = []
    for i, (x, y) in enumerate([(0.5, 0.5), (1.5, 0.5), (0.5, 1.5), (1.5, 1.5)]):
        d["fixtures"].append({"id": f"F0{i + 1}", "kind": "panel", "position": [x, y, g["z"]],
                              "size": g["size"], "lumens": g["lumens"] * (2 if i == 2 else 1),
                              "power_w": g["power_w"]})
    d["sensors"] = [{"id": f"S0{i + 1}", "position": [x, y, g["z"] - 0.02], "fixture": f"F0{i + 1}",
                     "disc_radius": 0.15} for i, (x, y) in enumerate([(0.5, 0.5), (1.5, 0.5), (0.5, 1.5), (1.5, 1.5)])]
    d["adjacency"] = [["F01", "F02"], ["F01", "F03"], ["F02", "F04"], ["F03", "F04"]]
    same = json.loads(json.dumps(d))
    same["fixtures"][2]["lumens"] = g["lumens"]
    assert hashes(same) == hashes(tiny_data)  # written-out grid == the grid
    assert changed(hashes(same), hashes(d)) == {"lightmap.fixture.F03", "sensor.fixtures", "angles.000",
                                                "view.overview.fixtures"}


def test_geometry_quality_and_schedule_changes(tiny_data):
    base = hashes(tiny_data)
    d = json.loads(json.dumps(tiny_data))
    d["furniture"][0]["reflectance"] = [0.3, 0.3, 0.3]
    assert changed(base, hashes(d)) == set(base)  # materials shape every basis
    d = json.loads(json.dumps(tiny_data))
    d["daylight"]["date"] = "2013-06-02"
    assert changed(base, hashes(d)) == {"daylight.000"}
    d = json.loads(json.dumps(tiny_data))
    d["views"][0]["lens_mm"] = 20.0
    assert changed(base, hashes(d)) == {"view.overview.fixtures", "daylight.000"}
    assert changed(base, hashes(tiny_data, "preview")) == set(base)


# ---------------------------------------------------------------------------------------
# the runner, with real worker processes and the bpy-free selftest task kind
# ---------------------------------------------------------------------------------------
def st_tasks(tmp_path, n, params=None):
    params = params or {}
    out = []
    for i in range(n):
        p = dict(params.get(i, {}))
        p.setdefault("value", i)
        t = {"id": f"t{i:02d}", "kind": "selftest", "hash": plan.content_hash({"i": i, "p": p}),
             "outputs": [str(tmp_path / "out" / f"t{i:02d}.json")], "params": p, "quality": {},
             "log": str(tmp_path / "logs" / f"t{i:02d}.log"), "blend": ""}
        out.append(t)
    return out


@pytest.fixture
def pool(tmp_path):
    ex = LocalPoolExecutor(2, log_dir=tmp_path / "logs")
    yield ex
    ex.close()


def test_run_resume_and_unchanged_rerun(tmp_path, pool):
    tasks = st_tasks(tmp_path, 6)
    s = io.StringIO()
    ran, fails = run_tasks(tasks, pool, stream=s)
    assert not fails and len(ran) == 6 and all(is_done(t) for t in tasks)
    assert json.loads(Path(tasks[3]["outputs"][0]).read_text())["value"] == 3
    assert "ETA" in s.getvalue()
    ran, fails = run_tasks(tasks, pool, stream=None)
    assert ran == [] and fails == []
    # lose two tasks' outputs/sidecars (as a kill mid-write would): only those re-run
    Path(tasks[1]["outputs"][0]).unlink()
    Path(tasks[4]["outputs"][0] + ".done.json").unlink()
    ran, fails = run_tasks(tasks, pool, stream=None)
    assert sorted(t["id"] for t in ran) == ["t01", "t04"]
    # a sidecar with another hash (the task changed) means not done
    tasks[2]["hash"] = "changed"
    assert not is_done(tasks[2])
    ran, _ = run_tasks(tasks, pool, stream=None)
    assert [t["id"] for t in ran] == ["t02"]


def test_failed_task_is_retried_then_reported_with_its_log(tmp_path, pool):
    flag = tmp_path / "failed-once"
    tasks = st_tasks(tmp_path, 4, {1: {"fail_once_flag": str(flag)}, 2: {"fail": True}})
    s = io.StringIO()
    ran, fails = run_tasks(tasks, pool, retries=1, stream=s)
    assert sorted(t["id"] for t in ran) == ["t00", "t01", "t03"]  # t01 succeeded on its retry
    assert flag.exists() and "retrying" in s.getvalue()
    assert [t["id"] for t, _ in fails] == ["t02"]
    rep = failure_report(fails)
    assert "t02" in rep and "failed on purpose" in rep and tasks[2]["log"] in rep
    assert is_done(tasks[0]) and is_done(tasks[3]) and not is_done(tasks[2])


def test_a_task_that_kills_its_worker_does_not_stop_the_rest(tmp_path, pool):
    tasks = st_tasks(tmp_path, 5, {2: {"crash": True}})
    ran, fails = run_tasks(tasks, pool, retries=1, stream=None)
    assert sorted(t["id"] for t in ran) == ["t00", "t01", "t03", "t04"]
    assert [t["id"] for t, _ in fails] == ["t02"]
    assert "worker process died" in fails[0][1]["error"]


def test_bake_refuses_to_replace_a_directory_that_is_not_a_bundle(tmp_path):
    from lightloop.farm.runner import FarmError, bake

    out = tmp_path / "precious"
    out.mkdir()
    (out / "thesis.tex").write_text("do not delete")
    with pytest.raises(FarmError, match="not a lightloop bundle"):
        bake("tiny", out, progress=False)
    assert (out / "thesis.tex").exists()


def test_worker_runs_as_a_plain_script_like_blender_dash_P(tmp_path):
    # `blender -b -P farm/worker.py -- TASK.json` runs the file outside the package; the
    # same script path must work with any Python (here: isolated mode, no cwd on sys.path)
    import subprocess
    import sys

    import lightloop.farm.worker as W

    (t,) = st_tasks(tmp_path, 1, {0: {"value": 42}})
    tf = tmp_path / "task.json"
    tf.write_text(json.dumps(t))
    r = subprocess.run([sys.executable, "-I", W.__file__, "--", str(tf)], capture_output=True, text=True,
                       cwd=tmp_path, timeout=60)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout.strip().splitlines()[-1])["hash"] == t["hash"]
    assert is_done(t) and json.loads(Path(t["outputs"][0]).read_text())["value"] == 42


def test_ids_that_would_share_a_basis_file_are_refused(tiny_data):
    """'a/b' and 'a_b' both map to fixture_a_b.exr: one bake would overwrite the other."""
    spec = parse_room(tiny_data, source="tiny.toml")
    room = fake_room(spec)
    room["fixtures"][0]["id"], room["fixtures"][1]["id"] = "a/b", "a_b"
    with pytest.raises(ValueError, match=r"tiny\.toml: fixture ids 'a/b' and 'a_b' share the basis file"):
        plan.stage2(spec, room, get_quality("draft"), Path("/tmp/x"))
