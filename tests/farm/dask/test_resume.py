"""Issue 7's remaining failure/progress items, through real Dask processes on 127.0.0.1:

* a rerun after the *client* dies (SIGKILL, mid-bake) resumes from what is on disk: the
  tasks finished before the kill are not rerun (their files and logs are untouched and
  the new client submits exactly the tasks that are not done), and the bundle equals a
  clean local-pool bake (the same exact criteria as ``test_bake.py``);
* a LocalCluster that ``DaskExecutor`` starts prints a dashboard link on 127.0.0.1 that
  answers HTTP 200 (bokeh installed), and by default the dashboard listens on loopback only.
"""

from __future__ import annotations

import io
import json
import os
import re
import signal
import socket
import subprocess
import sys
import textwrap
import time
import urllib.request
from pathlib import Path

import pytest

pytest.importorskip("distributed")

from lightloop.farm.dask_executor import DaskExecutor  # noqa: E402

CLIENT = textwrap.dedent("""
    import sys
    from lightloop.farm.dask_executor import DaskExecutor
    from lightloop.farm.runner import bake
    with DaskExecutor(scheduler=sys.argv[1], stream=sys.stderr, no_workers_timeout=60) as ex:
        bake("tiny", sys.argv[2], quality="draft", executor=ex, progress=sys.stderr, retries=0)
""")


def _test_bake():
    """``test_bake.py`` as a module (its bundle comparison; no package under importlib mode)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("_farm_dask_test_bake_module", Path(__file__).with_name("test_bake.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _stage2(out: Path) -> list[dict]:
    """The bake's stage-2 task dicts (needs the build task's room.json on disk)."""
    from lightloop.farm.plan import stage2
    from lightloop.farm.runner import plan_bake

    spec, _, q, cache, t1 = plan_bake("tiny", out, "draft")
    return stage2(spec, json.loads(Path(t1["outputs"][1]).read_text(encoding="utf-8")), q, cache)


def _files(task: dict) -> list[Path]:
    from lightloop.farm.worker import sidecar_path

    return [Path(o) for o in task["outputs"]] + [sidecar_path(task["outputs"][0]), Path(task["log"])]


@pytest.mark.bpy
def test_rerun_after_the_client_is_killed_resumes_from_disk(cluster, tmp_path, log_headers):
    pytest.importorskip("bpy")
    from lightloop.farm.runner import bake, is_done, plan_bake

    assert_same_bundle = _test_bake().assert_same_bundle

    cluster.ensure(2)
    out = tmp_path / "dask" / "tiny"
    cache = out.with_name("tiny.farm")
    client_log = tmp_path / "client.log"
    with open(client_log, "wb") as fh:
        client = subprocess.Popen([sys.executable, "-c", CLIENT, cluster.address, str(out)],
                                  stdout=fh, stderr=subprocess.STDOUT, env=cluster.env,
                                  start_new_session=True)
    try:
        # kill the client as soon as the first basis (stage-2) task has its sidecar
        t0 = time.monotonic()
        while time.monotonic() - t0 < 120 and client.poll() is None:
            if any(p.name != "room.blend.done.json" for p in cache.rglob("*.done.json")):
                break
            time.sleep(0.02)
        assert client.poll() is None, "the client ended before any basis task finished:\n" + \
            client_log.read_text(errors="replace")[-3000:]
        os.killpg(client.pid, signal.SIGKILL)
        assert client.wait(timeout=30) == -signal.SIGKILL
    finally:
        if client.poll() is None:
            os.killpg(client.pid, signal.SIGKILL)
            client.wait()

    tasks = _stage2(out)
    build = plan_bake("tiny", out, "draft")[4]
    # tasks a worker had already started go on after the client's death (Dask cannot stop
    # them); let them finish, so that "done before the rerun" is a fixed set
    t0 = time.monotonic()
    while time.monotonic() - t0 < 60:
        started = [t for t in tasks if log_headers(t["log"])]
        writing = [p for p in cache.rglob(".*.tmp*") if not p.name.startswith(".dask-shared-probe")]
        if all(is_done(t) for t in started) and not writing:
            break
        time.sleep(0.1)
    time.sleep(0.5)
    assert is_done(build)
    done = [t for t in tasks if is_done(t)]
    todo = [t for t in tasks if not is_done(t)]
    assert done and todo, f"the kill should leave some but not all of {len(tasks)} tasks done"
    assert not (out / "manifest.json").exists(), "no bundle may appear before the tasks are done"
    before = {str(p): p.stat().st_mtime_ns for t in done + [build] for p in _files(t)}
    headers_before = {t["id"]: len(log_headers(t["log"])) for t in done + [build]}

    stream = io.StringIO()
    with DaskExecutor(scheduler=cluster.address, stream=stream, no_workers_timeout=60) as ex:
        path = bake("tiny", out, quality="draft", executor=ex, progress=stream, retries=0)
        submitted = ex.submitted
    text = stream.getvalue()
    assert submitted == len(todo), text  # the build and every finished basis: not resubmitted
    assert f"({len(todo)} task(s) run, {len(done)} cached)" in text, text
    assert f"{len(done)} of {len(tasks)} tasks already done (cached)" in text, text
    assert {str(p): p.stat().st_mtime_ns for t in done + [build] for p in _files(t)} == before, \
        "a task finished before the kill was rewritten"
    assert {t["id"]: len(log_headers(t["log"])) for t in done + [build]} == headers_before
    assert all(is_done(t) for t in tasks) and "FAILED" not in text

    clean = bake("tiny", tmp_path / "local" / "tiny", quality="draft", workers=2, progress=False)
    assert_same_bundle(clean, path)


def _non_loopback_ip() -> str | None:
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(("192.0.2.1", 9))  # TEST-NET-1: no packet is sent (UDP connect)
            ip = s.getsockname()[0]
    except OSError:
        return None
    return None if ip.startswith("127.") else ip


def test_own_local_cluster_prints_a_loopback_dashboard_that_answers(tmp_path):
    """Default ``dashboard_address``: the link is printed, is on 127.0.0.1 and serves the
    dashboard's status page (HTTP 200); the dashboard's listening sockets are on 127.0.0.1
    only and it cannot be reached through this machine's other address."""
    pytest.importorskip("bokeh")
    import psutil

    buf = io.StringIO()
    with DaskExecutor(cluster="local", n_workers=1, stream=buf) as ex:
        link = ex.dashboard_link
        m = re.search(r"dashboard: (http://\S+)", buf.getvalue())
        assert m and m.group(1) == link, buf.getvalue()
        m = re.fullmatch(r"http://127\.0\.0\.1:(\d+)/status", link)
        assert m, link
        port = int(m.group(1))  # 8787, or another port where 8787 is taken
        with urllib.request.urlopen(link, timeout=20) as r:
            assert r.status == 200
            body = r.read().decode("utf-8", "replace")
        assert "bokeh" in body.lower() and "Dask needs bokeh" not in body
        listening = [c.laddr for c in psutil.Process().net_connections(kind="inet")
                     if c.status == psutil.CONN_LISTEN and c.laddr.port == port]
        assert listening and {a.ip for a in listening} == {"127.0.0.1"}, listening
        ip = _non_loopback_ip()
        if ip is not None:
            with pytest.raises(OSError):
                socket.create_connection((ip, port), timeout=3).close()
