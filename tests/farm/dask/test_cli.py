"""``lightloop bake`` Dask options (dask_cli) and ``lightloop farm doctor`` on this machine
and on every worker of a real Dask cluster."""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import platform

import pytest

pytest.importorskip("distributed")

from lightloop.farm import cli as farm_cli  # noqa: E402
from lightloop.farm import dask_cli  # noqa: E402
from lightloop.bundle import UserError  # noqa: E402


def _parser() -> argparse.ArgumentParser:
    """The real ``lightloop bake`` and ``lightloop farm`` parsers (farm/cli.py)."""
    top = argparse.ArgumentParser(prog="lightloop")
    sub = top.add_subparsers(dest="command")
    farm_cli.add_commands(sub)
    return top


def test_no_dask_option_keeps_the_local_pool():
    args = _parser().parse_args(["bake", "tiny", "--out", "x"])
    assert dask_cli.executor_from_args(args) is None


@pytest.mark.parametrize("argv, match", [
    (["--scheduler", "tcp://127.0.0.1:1", "--cluster", "local"], "only one of"),
    (["--scheduler", "127.0.0.1:8786"], "tcp://HOST"),
    (["--scheduler", "tcp://127.0.0.1"], "tcp://HOST:8786"),
    (["--cluster", "local", "--tls-cert", "c.pem"], "--tls-ca-file"),
    (["--cluster", "local", "--render-threads", "0"], "at least 1"),
    (["--cluster", "local", "--render-threads", "many"], "positive integer"),
])
def test_bad_dask_options_are_user_errors(argv, match):
    args = _parser().parse_args(["bake", "tiny", "--out", "x", *argv])
    with pytest.raises(dask_cli.DaskOptionError, match=match):
        dask_cli.executor_from_args(args)
    assert issubclass(dask_cli.DaskOptionError, UserError)


def test_scheduler_option_connects_to_the_running_cluster(cluster):
    cluster.ensure(2)
    args = _parser().parse_args(["bake", "tiny", "--out", "x", "--scheduler", cluster.address, "--quiet"])
    ex = dask_cli.executor_from_args(args)
    try:
        assert ex.parallelism == 2 and ex.cluster is None
        assert ex.client.scheduler.address == cluster.address
    finally:
        ex.close()
    assert cluster.client.nthreads(), "closing the executor must not stop someone else's cluster"


def test_cluster_local_option_starts_a_loopback_cluster():
    args = _parser().parse_args(["bake", "tiny", "--out", "x", "--cluster", "local",
                                 "--cluster-workers", "1", "--dashboard-address", "127.0.0.1:0", "--quiet"])
    ex = dask_cli.executor_from_args(args)
    try:
        assert ex.parallelism == 1
        assert ex.client.scheduler.address.startswith("tcp://127.0.0.1:")
    finally:
        ex.close()


def _doctor(argv, capsys):
    args = _parser().parse_args(["farm", "doctor", *argv, "--json"])
    rc = args.func(args)
    return rc, json.loads(capsys.readouterr().out)


def test_doctor_on_this_machine(tmp_path, capsys):
    rc, reps = _doctor(["--path", str(tmp_path)], capsys)
    assert list(reps) == ["local"]
    r = reps["local"]
    assert r["python"] == platform.python_version()
    try:
        bpy_version = importlib.metadata.version("bpy")
    except importlib.metadata.PackageNotFoundError:
        bpy_version = None
    if bpy_version:
        assert r["bpy"]["available"] and r["bpy"]["version"].startswith(bpy_version)
        assert "CPU" in {d["type"] for d in r["bpy"]["devices"]}
        assert rc == 0 and r["problems"] == []
    assert r["paths"] == [{"path": str(tmp_path), "exists": True, "writable": True}]
    assert list(tmp_path.iterdir()) == [], "the check must leave no files behind"


@pytest.mark.parametrize("addr", ["notaurl", "tcp://"])
def test_doctor_refuses_a_malformed_scheduler_address(addr, capsys):
    with pytest.raises(dask_cli.DaskOptionError, match=r"expected an address like tcp://HOST:8786"):
        _doctor(["--scheduler", addr], capsys)


def test_doctor_flags_a_missing_path(tmp_path, capsys):
    rc, reps = _doctor(["--path", str(tmp_path / "nope")], capsys)
    assert rc == 1 and any("does not exist" in p for p in reps["local"]["problems"])


def test_doctor_checks_every_worker(cluster, tmp_path, capsys):
    cluster.ensure(2)
    rc, reps = _doctor(["--scheduler", cluster.address, "--path", str(tmp_path)], capsys)
    pids = cluster.pid_by_address()
    assert set(reps) == set(pids)
    for addr, r in reps.items():
        assert r["pid"] == pids[addr]
        assert r["paths"][0]["sees_client_file"] and r["paths"][0]["writable"]
        assert r["python"] == platform.python_version()
    assert rc == (0 if all(r["bpy"]["available"] for r in reps.values()) else 1)
    assert list(tmp_path.iterdir()) == [], "the check must leave no files behind"


def test_bake_and_farm_doctor_are_wired_in_the_one_parser():
    """``lightloop bake`` carries the Dask options and ``lightloop farm doctor`` exists."""
    from lightloop.cli import build_parser

    top = build_parser()
    args = top.parse_args(["bake", "tiny", "--out", "x", "--cluster", "local"])
    assert args.cluster == "local" and args.func.__name__ == "_bake"
    assert top.parse_args(["farm", "doctor"]).func.__name__ == "_doctor"


FAKE_BLENDER = """#!{python}
# Stands in for `blender -b --factory-startup --python-exit-code 1 --python-expr EXPR`
# using this venv's bpy module. With FAIL set it behaves like a broken install.
import os, sys
a = sys.argv[1:]
if {fail}:
    sys.exit("blender: error while loading shared libraries")
assert a[:2] == ["-b", "--factory-startup"] and "--python-expr" in a, a
os.execv(sys.executable, [sys.executable, "-c", a[a.index("--python-expr") + 1]])
"""


def test_doctor_probes_a_blender_binary(tmp_path):
    pytest.importorskip("bpy")
    import sys

    from lightloop.farm.doctor import worker_report

    good, bad = tmp_path / "blender", tmp_path / "broken-blender"
    for exe, fail in ((good, False), (bad, True)):
        exe.write_text(FAKE_BLENDER.format(python=sys.executable, fail=fail))
        exe.chmod(0o755)
    r = worker_report(blender=str(good), import_bpy=False)
    assert not r["bpy"]["available"]
    bb = r["blender_binary"]
    assert bb["path"] == str(good) and bb["version"].startswith(importlib.metadata.version("bpy"))
    assert "CPU" in {d["type"] for d in bb["devices"]}
    assert r["problems"] == []  # a working binary is enough
    r = worker_report(blender=str(bad), import_bpy=False)
    assert "shared libraries" in r["blender_binary"]["error"]
    assert any("no bpy module and no working Blender binary" in p for p in r["problems"])
