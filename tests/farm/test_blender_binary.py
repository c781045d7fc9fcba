"""The ``--blender BINARY`` worker path, run for real through a Blender stand-in.

No Blender executable is installed here, so ``tests/farm/shim/blender`` plays one: it parses
Blender's command line (``-b``, ``--factory-startup``, ``--python-exit-code``, a .blend,
``-P``/``--python-expr`` in order, ``--``) and runs the scripts in a Python with bpy but,
like a real Blender, without the farm's venv on ``sys.path`` (strict mode). These tests
check the shim against Blender's documented behaviour, then drive every farm path that
starts a binary (local pool ``--serve``, one-shot ``-P worker.py -- TASK.json``, the Dask
worker's serve/process isolation, ``farm doctor``'s probe) and a whole ``lightloop bake
--blender`` of the tiny room against the bpy-module bundle.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.bpy
pytest.importorskip("bpy")

from lightloop.farm import plan  # noqa: E402
from lightloop.farm.executors import TASK_FN, LocalPoolExecutor, WorkerStartError  # noqa: E402

SHIM_DIR = Path(__file__).with_name("shim")
WORKER = Path(__file__).resolve().parents[2] / "farm" / "worker.py"


@pytest.fixture(scope="module")
def shim(tmp_path_factory):
    """An executable ``blender`` that runs the shim with this test's Python (with bpy)."""
    d = tmp_path_factory.mktemp("shimbin")
    exe = d / "blender"
    exe.write_text(f'#!/bin/sh\nexec "{sys.executable}" "{SHIM_DIR / "blender_shim.py"}" "$@"\n')
    exe.chmod(0o755)
    return str(exe)


def run(shim, *args, **kw):
    return subprocess.run([shim, *args], capture_output=True, text=True, timeout=120,
                          stdin=subprocess.DEVNULL, **kw)


def st_task(tmp_path, name, **params):
    params.setdefault("value", 7)
    return {"id": name, "kind": "selftest", "hash": plan.content_hash({"n": name, "p": params}),
            "outputs": [str(tmp_path / "out" / f"{name}.json")], "params": params, "quality": {},
            "log": str(tmp_path / "logs" / f"{name}.log"), "blend": ""}


# ---------------------------------------------------------------------------------------
# the shim behaves like `blender -b`
# ---------------------------------------------------------------------------------------
def test_checked_in_shim_is_executable_and_reports_blender_4_5():
    exe = SHIM_DIR / "blender"
    assert os.access(exe, os.X_OK), f"{exe} lost its executable bit"
    r = subprocess.run([str(exe), "--version"], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "LIGHTLOOP_SHIM_PYTHON": sys.executable})
    assert r.returncode == 0 and r.stdout.startswith("Blender 4.5"), r.stdout + r.stderr


def test_shim_parses_the_command_line_like_blender(shim, tmp_path):
    import bpy

    blend = tmp_path / "x.blend"
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.data.objects.new("marker", None)
    bpy.context.scene.collection.objects.link(bpy.data.objects["marker"])
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    script = tmp_path / "s.py"
    script.write_text("import bpy, json, sys\n"
                      "print('OUT ' + json.dumps({'argv': sys.argv, 'name': __name__, 'file': __file__,\n"
                      "  'objects': sorted(o.name for o in bpy.data.objects), 'path': bpy.data.filepath,\n"
                      "  'pkg': globals().get('__package__', 'absent'), 'dir_on_path': %r in sys.path}))\n"
                      % str(tmp_path))
    r = run(shim, "-b", "--factory-startup", str(blend), "--python-exit-code", "1", "-P", str(script),
            "--", "--serve", "x")
    assert r.returncode == 0, r.stderr
    out = json.loads(next(x for x in r.stdout.splitlines() if x.startswith("OUT "))[4:])
    # Blender: sys.argv is the whole command line; the .blend given first is open when -P runs
    assert out["argv"][1:] == ["-b", "--factory-startup", str(blend), "--python-exit-code", "1", "-P",
                               str(script), "--", "--serve", "x"]
    assert out["name"] == "__main__" and out["file"] == str(script) and out["pkg"] is None
    assert out["objects"] == ["marker"] and out["path"] == str(blend)
    assert not out["dir_on_path"]  # Blender does not put the script's folder on sys.path
    # an exception: Blender prints it and carries on (exit 0) unless --python-exit-code is set
    bad = "raise ValueError('boom')"
    r0 = run(shim, "-b", "--python-expr", bad)
    r3 = run(shim, "-b", "--python-exit-code", "3", "--python-expr", bad, "--python-expr", "print('NOT RUN')")
    assert r0.returncode == 0 and "ValueError: boom" in r0.stderr
    assert r3.returncode == 3 and "NOT RUN" not in r3.stdout
    assert run(shim, "-b", "--python-expr", "import sys; sys.exit(5)").returncode == 5
    # refused instead of silently ignored; no UI
    assert run(shim, "-b", "-f", "1").returncode == 1
    assert run(shim, "--python-expr", "print(1)").returncode == 1


def test_strict_shim_has_only_what_blender_bundles(shim):
    pytest.importorskip("scipy")
    code = ("import importlib, json\n"
            "ok = {}\n"
            "for m in ('numpy', 'OpenImageIO', 'mathutils', 'json', 'scipy', 'lightloop'):\n"
            "    try:\n        importlib.import_module(m); ok[m] = True\n"
            "    except ModuleNotFoundError:\n        ok[m] = False\n"
            "print('OUT ' + json.dumps(ok))\n")
    r = run(shim, "-b", "--python-expr", code)
    out = json.loads(next(x for x in r.stdout.splitlines() if x.startswith("OUT "))[4:])
    assert out == {"numpy": True, "OpenImageIO": True, "mathutils": True, "json": True,
                   "scipy": False, "lightloop": False}  # the venv's packages are not there


# ---------------------------------------------------------------------------------------
# every farm path that starts a binary
# ---------------------------------------------------------------------------------------
def test_worker_one_shot_through_the_binary(shim, tmp_path):
    # the Dask 'process' isolation's command: blender -b ... -P farm/worker.py -- TASK.json
    t = st_task(tmp_path, "one", value=42)
    tf = tmp_path / "task.json"
    tf.write_text(json.dumps(t))
    cmd = ["-b", "--factory-startup", "--python-exit-code", "1", "-P", str(WORKER), "--", str(tf)]
    r = run(shim, *cmd)
    assert r.returncode == 0, r.stdout + r.stderr
    assert json.loads(Path(t["outputs"][0]).read_text()) == {"value": 42}
    assert json.loads(Path(t["outputs"][0] + ".done.json").read_text())["hash"] == t["hash"]
    tf.write_text(json.dumps(st_task(tmp_path, "bad", fail=True)))
    r = run(shim, *cmd)
    assert r.returncode == 1 and "failed on purpose" in r.stderr


def test_local_pool_serves_tasks_and_reports_failures_through_the_binary(shim, tmp_path):
    ex = LocalPoolExecutor(1, blender=shim, log_dir=tmp_path / "logs")
    tasks = [st_task(tmp_path, "a", value=1), st_task(tmp_path, "b", fail=True),
             st_task(tmp_path, "c", crash=True), st_task(tmp_path, "d", value=4)]
    got = {}
    try:
        ex.map(TASK_FN, tasks, lambda t, o: got.__setitem__(t["id"], o))
    finally:
        ex.close()
    assert got["a"]["ok"] and got["d"]["ok"] and got["a"]["result"]["stats"] == {"value": 1}
    assert not got["b"]["ok"] and "failed on purpose" in got["b"]["error"]
    assert not got["c"]["ok"] and "worker process died" in got["c"]["error"]  # a fresh worker ran d
    logs = "".join(p.read_text() for p in (tmp_path / "logs").glob("worker-*.log"))
    assert "blender-shim" in logs  # the binary ran them, not the bpy module


def test_dask_worker_runs_tasks_through_the_binary(shim, tmp_path):
    pytest.importorskip("distributed")
    from lightloop.farm.dask_executor import close_serving_children, run_task_in_worker

    try:
        for iso in ("process", "serve"):
            t = st_task(tmp_path, f"dask_{iso}", value=3)
            res = run_task_in_worker(t, blender=shim, isolation=iso)
            assert res["stats"] == {"value": 3}
            assert f"blender {shim}" in Path(t["log"]).read_text()
    finally:
        close_serving_children()


def test_doctor_probes_the_binary(shim):
    from lightloop.farm.doctor import probe_blender_binary

    rep = probe_blender_binary(shim)
    assert rep["version"].startswith("4.5") and rep["path"] == shim
    assert any(d["type"] == "CPU" for d in rep.get("devices", [])), rep


def test_bad_blender_binaries_give_clear_errors(tmp_path):
    from lightloop.farm.runner import FarmError, bake

    with pytest.raises(FileNotFoundError, match="--blender"):
        LocalPoolExecutor(1, blender=str(tmp_path / "no-such-blender"))
    fake = tmp_path / "fake-blender"
    fake.write_text("#!/bin/sh\necho 'this is not blender'\nexit 2\n")
    fake.chmod(0o755)
    with pytest.raises(FarmError, match="failed to start") as e:
        bake("tiny", tmp_path / "b", workers=1, progress=False, blender=str(fake))
    assert "this is not blender" in str(e.value) and "exit code 2" in str(e.value)
    assert not isinstance(e.value, WorkerStartError)  # reported as a user error


# ---------------------------------------------------------------------------------------
# a whole bake through the binary
# ---------------------------------------------------------------------------------------
def test_bake_with_blender_binary_equals_the_bpy_module_bundle(shim, tiny_bundle, tmp_path):
    from lightloop.bundle import load_bundle
    from lightloop.bundle.lightmaps import read_exr

    ref = Path(tiny_bundle[0])
    out = tmp_path / "tiny"
    r = subprocess.run([sys.executable, "-m", "lightloop.cli", "bake", "tiny", "--out", str(out),
                        "--workers", "2", "--blender", shim, "--quiet"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    logs = "".join(p.read_text() for p in (Path(str(out) + ".farm") / "logs").glob("worker-*.log"))
    assert "blender-shim" in logs
    load_bundle(out)
    # same tasks, same seeds, same thread counts: the renders and bakes are bit-identical
    with np.load(ref / "transport.npz") as a, np.load(out / "transport.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for k in a.files:
            assert np.array_equal(a[k], b[k]), k
    exrs = sorted(p.relative_to(ref) for p in ref.rglob("*.exr"))
    assert exrs == sorted(p.relative_to(out) for p in out.rglob("*.exr")) and len(exrs) >= 10
    for rel in exrs:
        (x, mx), (y, my) = read_exr(ref / rel), read_exr(out / rel)
        assert np.array_equal(x, y) and mx == my, rel
    ma, mb = (json.loads((p / "manifest.json").read_text()) for p in (ref, out))
    ma["farm"].pop("created"), mb["farm"].pop("created")
    assert ma == mb
