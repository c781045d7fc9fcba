"""The built-in ``tiny`` room baked at draft quality through a real Dask cluster (a
``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1) equals the local-pool
bake; a rerun submits nothing; killing a worker mid-bake still completes the bundle.

Cycles with a fixed seed on the CPU is deterministic (also across thread counts), so the
comparison is exact on pixels and arrays; only timestamps (EXR ``DateTime``, manifest
``created``) and the ``room.blend`` bytes (Blender writes run-specific pointers) differ
between any two bakes, Dask or not.
"""

from __future__ import annotations

import contextlib
import io
import json
import signal
import threading
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

pytest.importorskip("distributed")
pytest.importorskip("bpy")

from lightloop.farm.dask_executor import DaskExecutor  # noqa: E402
from lightloop.farm.runner import bake  # noqa: E402

pytestmark = pytest.mark.bpy

VOLATILE_KEYS = {"created"}


def _exr(path: Path) -> tuple[np.ndarray, dict]:
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, path
    px = inp.read_image("float")
    meta = {a.name: a.value for a in inp.spec().extra_attribs if a.name != "DateTime"}
    inp.close()
    return np.asarray(px), meta


def _strip(obj):
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if k not in VOLATILE_KEYS}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def assert_same_bundle(a: Path, b: Path) -> None:
    files_a = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    files_b = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert files_a == files_b
    assert any(str(f).endswith(".exr") for f in files_a) and Path("transport.npz") in files_a
    for rel in files_a:
        pa, pb = a / rel, b / rel
        if rel.suffix == ".exr":
            (xa, ma), (xb, mb) = _exr(pa), _exr(pb)
            assert xa.shape == xb.shape and np.array_equal(xa, xb), rel
            assert ma == mb, rel  # includes each basis' content hash
        elif rel.suffix == ".npz":
            with np.load(pa) as za, np.load(pb) as zb:
                assert sorted(za.files) == sorted(zb.files), rel
                for k in za.files:
                    assert np.array_equal(za[k], zb[k]), (rel, k)
        elif rel.suffix == ".json":
            assert _strip(json.loads(pa.read_text())) == _strip(json.loads(pb.read_text())), rel
        elif rel.suffix == ".blend":
            assert pa.stat().st_size > 0 and pb.stat().st_size > 0
        else:
            assert pa.read_bytes() == pb.read_bytes(), rel


def _workers_in_logs(cache: Path) -> set[str]:
    addrs = set()
    for log in (cache / "logs").glob("*.log"):
        for ln in log.read_text(errors="replace").splitlines():
            if ln.startswith("--- lightloop task") and " on tcp://" in ln:
                addrs.add(ln.split(" on ", 1)[1].split()[0])
    return addrs


@pytest.fixture(scope="module")
def local_bundle(tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "tiny"
    return bake("tiny", out, quality="draft", workers=2, progress=False)


@pytest.fixture(scope="module")
def dask_bundle(tmp_path_factory, cluster):
    cluster.ensure(2)
    out = tmp_path_factory.mktemp("dask") / "tiny"
    stream = io.StringIO()
    with DaskExecutor(scheduler=cluster.address, stream=stream, no_workers_timeout=60) as ex:
        path = bake("tiny", out, quality="draft", executor=ex, progress=stream)
        submitted = ex.submitted
    return path, submitted, stream.getvalue()


def test_dask_bake_equals_local_pool_bake(local_bundle, dask_bundle, cluster):
    path, submitted, text = dask_bundle
    assert_same_bundle(local_bundle, path)
    cache = path.with_name(path.name + ".farm")
    assert submitted == len(list(cache.rglob("*.done.json")))  # one Dask task per basis + the build
    assert len(_workers_in_logs(cache)) == 2, "both workers should have baked"
    assert "[dask] scheduler tcp://127.0.0.1:" in text and "(100%)" in text


def test_rerun_through_dask_submits_nothing(dask_bundle, cluster):
    path, _, _ = dask_bundle
    cache = path.with_name(path.name + ".farm")

    def snapshot():
        return {str(p): (p.stat().st_mtime_ns, p.stat().st_size)
                for root in (path, cache) for p in root.rglob("*") if p.is_file()}

    before = snapshot()
    stream = io.StringIO()
    with DaskExecutor(scheduler=cluster.address, stream=stream, no_workers_timeout=60) as ex:
        bake("tiny", path, quality="draft", executor=ex, progress=stream)
        assert ex.submitted == 0
    assert snapshot() == before, "an unchanged rerun must not touch the bundle or the cache"
    assert "up to date" in stream.getvalue()


def test_killing_a_worker_mid_bake_still_completes_the_bundle(local_bundle, cluster, tmp_path, log_headers):
    """Kill one of the two workers (SIGKILL to it and its serving child; no nanny to restart
    it) while it runs a basis task; the scheduler reruns that task on the other worker and
    the bundle completes."""
    cluster.ensure(2)
    pids = cluster.pid_by_address()
    victim_addr = sorted(pids)[0]
    victim = next(w for w in cluster.alive() if w.pid == pids[victim_addr])
    victim_ps = psutil.Process(victim.pid)
    out = tmp_path / "tiny"
    logs = tmp_path / "tiny.farm" / "logs"
    killed: dict[str, str] = {}

    def watch() -> None:  # kill the victim as soon as it starts a stage-2 task
        t0 = time.monotonic()
        while not killed and time.monotonic() - t0 < 300:
            for log in logs.glob("*.log") if logs.exists() else []:
                if log.stem == "build":
                    continue
                if any(f" on {victim_addr} " in h for h in log_headers(log)):
                    # the whole worker, as when its machine dies: the Dask worker process and
                    # the serving child rendering for it
                    for p in [victim_ps] + victim_ps.children(recursive=True):
                        with contextlib.suppress(psutil.NoSuchProcess):
                            p.kill()
                    killed["task"] = log.stem
                    return
            time.sleep(0.02)

    th = threading.Thread(target=watch, daemon=True)
    stream = io.StringIO()
    with DaskExecutor(scheduler=cluster.address, stream=stream, no_workers_timeout=60) as ex:
        th.start()
        path = bake("tiny", out, quality="draft", executor=ex, progress=stream, retries=0)
    th.join(timeout=5)
    assert killed, "the victim worker never started a basis task"
    assert victim.wait(timeout=30) == -signal.SIGKILL
    hs = log_headers(logs / f"{killed['task']}.log")
    assert f" on {victim_addr} " in hs[0]
    assert any(" on tcp://" in h and f" on {victim_addr} " not in h for h in hs[1:]), (
        f"{killed['task']} was not rerun on another worker: {hs}")
    assert "already done" not in hs[-1], "the victim had finished the task: not a mid-task kill"
    assert "FAILED" not in stream.getvalue()
    assert_same_bundle(local_bundle, path)
