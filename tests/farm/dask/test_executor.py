"""DaskExecutor with the farm runner on a real Dask cluster, using farm/worker.py's cheap
bpy-free ``selftest`` tasks (sleep, fail on purpose, crash the process, write a file)."""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import pytest

pytest.importorskip("distributed")

from lightloop.farm.dask_executor import DaskExecutor, FarmTaskError, run_task_in_worker  # noqa: E402
from lightloop.farm.runner import failure_report, run_tasks  # noqa: E402


def test_tasks_spread_over_both_workers_and_rerun_submits_nothing(cluster, tmp_path, make_tasks):
    cluster.ensure(2)
    tasks = make_tasks(tmp_path, 6, {i: {"sleep": 0.4} for i in range(6)})
    outcomes = {}
    with DaskExecutor(scheduler=cluster.address, stream=None) as ex:
        assert ex.parallelism == 2
        ran, fails = run_tasks(tasks, ex, retries=0, stream=None,
                               on_result=lambda t, o: outcomes.__setitem__(t["id"], o))
        assert fails == [] and len(ran) == 6 and ex.submitted == 6
        for i, t in enumerate(tasks):  # the files on disk, not the returned dicts
            assert json.loads(Path(t["outputs"][0]).read_text())["value"] == i
        pids = set(cluster.pid_by_address().values())
        used = {o["result"]["pid"] for o in outcomes.values()}
        assert used == pids, "both worker processes should have run tasks"
        # only small dicts come back through the scheduler
        assert max(len(json.dumps(o)) for o in outcomes.values()) < 4096
        # a rerun: every task is done on disk, so nothing reaches the scheduler
        ran2, fails2 = run_tasks(tasks, ex, retries=0, stream=None)
        assert ran2 == [] and fails2 == [] and ex.submitted == 6


def test_failing_task_is_reported_with_its_log_and_the_rest_completes(cluster, tmp_path, make_tasks,
                                                                      log_headers):
    cluster.ensure(2)
    tasks = make_tasks(tmp_path, 5, {2: {"fail": True}})
    with DaskExecutor(scheduler=cluster.address, retries=1, stream=None) as ex:
        ran, fails = run_tasks(tasks, ex, retries=1, stream=None)
    assert sorted(t["id"] for t in ran) == ["t00", "t01", "t03", "t04"]
    assert all(Path(t["outputs"][0]).exists() for t in ran)
    assert [t["id"] for t, _ in fails] == ["t02"]
    t, outcome = fails[0]
    assert "failed on purpose" in outcome["error"]
    assert outcome["log"] == t["log"]
    log = Path(t["log"]).read_text()
    # (1 + 1 Dask retry) x (1 + 1 runner retry) attempts, each with its own header and traceback
    assert len(log_headers(t["log"])) == 4
    assert log.count("Traceback (most recent call last)") == 4
    assert "selftest: failing on purpose" in log
    assert not Path(t["outputs"][0]).exists()
    rep = failure_report(fails)
    assert t["log"] in rep and "failing on purpose" in rep


def test_worker_that_cannot_see_the_cache_refuses_the_task(tmp_path, make_tasks):
    t = make_tasks(tmp_path, 1)[0]
    with pytest.raises(FarmTaskError, match="shared by the client and every worker"):
        run_task_in_worker(t, probe=str(tmp_path / "missing-probe.tmp"))
    assert not Path(t["outputs"][0]).exists()
    (tmp_path / "probe.tmp").write_text("x")
    res = run_task_in_worker(t, probe=str(tmp_path / "probe.tmp"), render_threads=None, isolation="thread")
    assert res["pid"] == os.getpid() and Path(t["outputs"][0]).exists()


def test_own_local_cluster_is_loopback_only_and_survives_crashing_tasks(tmp_path, make_tasks):
    """Our LocalCluster listens on 127.0.0.1 only. A task that kills its process is reported
    as failed with its log, and the rest still runs: with the default isolation only the
    serving child dies; with isolation 'thread' the Dask worker dies (KilledWorker, here
    after one death) and its nanny restarts it."""
    import dask
    import psutil

    buf = io.StringIO()
    me = psutil.Process()
    before = {p.pid for p in me.children(recursive=True)}  # e.g. the session's dask cluster
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        ex = DaskExecutor(cluster="local", n_workers=1, dashboard_address="127.0.0.1:0", stream=buf)
    try:
        assert ex.client.scheduler.address.startswith("tcp://127.0.0.1:")
        assert all(a.startswith("tcp://127.0.0.1:") for a in ex.client.nthreads())
        assert "dashboard: http://127.0.0.1:" in buf.getvalue()
        procs = [me] + [p for p in me.children(recursive=True) if p.pid not in before]
        listening = [c.laddr for p in procs for c in p.net_connections(kind="inet")
                     if c.status == psutil.CONN_LISTEN]
        assert listening, "the scheduler and worker should be listening somewhere"
        assert {a.ip for a in listening} == {"127.0.0.1"}, listening
        worker_pid = next(iter(ex.client.run(os.getpid).values()))

        tasks = make_tasks(tmp_path / "serve", 4, {1: {"crash": True}})
        ran, fails = run_tasks(tasks, ex, retries=0, stream=None)
        assert sorted(t["id"] for t in ran) == ["t00", "t02", "t03"]
        assert [t["id"] for t, _ in fails] == ["t01"]
        assert "worker process died (exit code 3)" in fails[0][1]["error"]
        assert fails[0][1]["log"] == tasks[1]["log"]
        assert next(iter(ex.client.run(os.getpid).values())) == worker_pid, "the Dask worker survived"

        thread = DaskExecutor(client=ex.client, isolation="thread", stream=None)
        tasks = make_tasks(tmp_path / "thread", 3, {2: {"crash": True}})
        ran, fails = run_tasks(tasks[:2], thread, retries=0, stream=None)
        assert len(ran) == 2 and fails == []
        # alone, so that no other task shares the dying worker (allowed-failures=0 would fail it too)
        ran, fails = run_tasks(tasks[2:], thread, retries=0, stream=None)
        assert ran == [] and [t["id"] for t, _ in fails] == ["t02"]
        assert "KilledWorker" in fails[0][1]["error"] and fails[0][1]["log"] == tasks[2]["log"]
        # the nanny restarts the worker; the executor keeps working
        ran, fails = run_tasks(make_tasks(tmp_path / "more", 2), ex, retries=0, stream=None)
        assert len(ran) == 2 and fails == []
        pids = list(ex.client.run(os.getpid).values())  # (the nannies run in this process)
        workers = [psutil.Process(p) for p in pids]
        workers += [c for w in workers for c in w.children(recursive=True)]  # serving children
    finally:
        ex.close()
    gone, alive = psutil.wait_procs(workers, timeout=20)
    assert not alive, "closing our LocalCluster must stop its worker processes and their children"


FAKE_BLENDER = """#!{python}
# Stands in for `blender -b --factory-startup --python-exit-code 1 -P SCRIPT -- ARGS`:
# runs SCRIPT as a plain script (as Blender would, package bootstrap included).
import os, sys
a = sys.argv[1:]
assert a[:2] == ["-b", "--factory-startup"] and "-P" in a and "--" in a, a
os.execv(sys.executable, [sys.executable, a[a.index("-P") + 1]] + a[a.index("--"):])
"""


@pytest.mark.parametrize("how", ["blender", "process"])
def test_task_in_a_child_process_writes_outputs_and_reports_failures(tmp_path, make_tasks, how, log_headers):
    import sys

    kw = {"isolation": "process"}
    if how == "blender":
        exe = tmp_path / "blender"
        exe.write_text(FAKE_BLENDER.format(python=sys.executable))
        exe.chmod(0o755)
        kw = {"isolation": "process", "blender": str(exe)}
    ok, bad = make_tasks(tmp_path, 2, {1: {"fail": True}})
    res = run_task_in_worker(ok, render_threads=None, **kw)
    assert json.loads(Path(ok["outputs"][0]).read_text())["value"] == 0
    assert res["hash"] == ok["hash"] and res["pid"] == os.getpid()  # the child wrote; we report
    assert (f"(child per task, blender {exe})" if how == "blender" else "(child per task)") in \
        log_headers(ok["log"])[0]
    with pytest.raises(FarmTaskError, match="exited with status"):
        run_task_in_worker(bad, render_threads=None, **kw)
    assert "selftest: failing on purpose" in Path(bad["log"]).read_text()
    assert not Path(bad["outputs"][0]).exists()


def _openssl(*args, cwd):
    import subprocess

    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


def _make_certs(d: Path, name: str) -> tuple[str, str, str]:
    """A CA and one certificate it signed, with the commands docs/farm-dask.md gives."""
    d.mkdir(parents=True, exist_ok=True)
    _openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.pem",
             "-days", "30", "-subj", f"/CN={name}-ca", cwd=d)
    _openssl("req", "-newkey", "rsa:2048", "-nodes", "-keyout", "farm.key", "-out", "farm.csr",
             "-subj", f"/CN={name}", cwd=d)
    (d / "ext.cnf").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\n"
                               "extendedKeyUsage=serverAuth,clientAuth\n")
    _openssl("x509", "-req", "-in", "farm.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
             "-out", "farm.pem", "-days", "30", "-extfile", "ext.cnf", cwd=d)
    return str(d / "ca.pem"), str(d / "farm.pem"), str(d / "farm.key")


def test_tls_cluster_runs_tasks_and_refuses_strangers(tmp_path, make_tasks):
    import shutil

    if shutil.which("openssl") is None:
        pytest.skip("no openssl binary to make test certificates")
    from distributed import Client
    from distributed.security import Security

    from lightloop.farm import dask_cli

    ca, cert, key = _make_certs(tmp_path / "ours", "lightloop-farm")
    import argparse

    sec = dask_cli.security_from_args(argparse.Namespace(tls_ca_file=ca, tls_cert=cert, tls_key=key))
    with DaskExecutor(cluster="local", n_workers=1, security=sec, dashboard_address="127.0.0.1:0",
                      stream=None) as ex:
        addr = ex.client.scheduler.address
        assert addr.startswith("tls://127.0.0.1:")
        ran, fails = run_tasks(make_tasks(tmp_path, 2), ex, retries=0, stream=None)
        assert len(ran) == 2 and fails == []
        with pytest.raises(OSError):  # plain TCP to a TLS scheduler
            Client(addr.replace("tls://", "tcp://"), timeout=3)
        rca, rcert, rkey = _make_certs(tmp_path / "rogue", "rogue")  # signed by another CA
        rogue = Security(tls_ca_file=rca, tls_client_cert=rcert, tls_client_key=rkey, require_encryption=True)
        with pytest.raises(OSError):
            Client(addr, security=rogue, timeout=3)


def test_render_threads_share_the_workers_machine(cluster):
    from lightloop.farm.dask_executor import render_threads_here

    cluster.ensure(2)
    cores = len(os.sched_getaffinity(0))  # the workers run on this machine
    with DaskExecutor(scheduler=cluster.address, stream=None) as ex:
        slots = ex.slots_by_host()
        assert slots == {"127.0.0.1": {"procs": len(cluster.alive()), "threads": len(cluster.alive())}}
        got = ex.client.submit(render_threads_here, slots, in_process=True, pure=False).result()
        assert got == max(1, cores // len(cluster.alive()))
        fake = {"127.0.0.1": {"procs": 1, "threads": 3}}
        assert ex.client.submit(render_threads_here, fake, in_process=False, pure=False).result() == max(1, cores // 3)
        assert ex.client.submit(render_threads_here, fake, in_process=True, pure=False).result() == cores


def test_no_workers_for_too_long_fails_the_tasks_instead_of_hanging(tmp_path, make_tasks):
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=0, processes=True, host="127.0.0.1", dashboard_address="127.0.0.1:0") as lc, \
            Client(lc) as client:
        ex = DaskExecutor(client=client, no_workers_timeout=2.0, stream=None)
        tasks = make_tasks(tmp_path, 3)
        ran, fails = run_tasks(tasks, ex, retries=0, stream=None)
        assert ran == [] and len(fails) == 3
        assert all("no Dask worker was connected for 2 s" in o["error"] for _, o in fails)
        assert not any(Path(t["outputs"][0]).exists() for t in tasks)


def test_serving_child_can_be_a_blender_binary(tmp_path, make_tasks, log_headers):
    import sys

    from lightloop.farm.dask_executor import close_serving_children

    exe = tmp_path / "blender"
    exe.write_text(FAKE_BLENDER.format(python=sys.executable))
    exe.chmod(0o755)
    ok, bad = make_tasks(tmp_path, 2, {1: {"fail": True}})
    try:
        run_task_in_worker(ok, render_threads=None, blender=str(exe))
        with pytest.raises(FarmTaskError, match="failed on purpose"):
            run_task_in_worker(bad, render_threads=None, blender=str(exe))
    finally:
        close_serving_children()
    assert json.loads(Path(ok["outputs"][0]).read_text())["value"] == 0
    assert f"(serving child, blender {exe})" in log_headers(ok["log"])[0]
    assert "Traceback" in Path(bad["log"]).read_text() and not Path(bad["outputs"][0]).exists()
