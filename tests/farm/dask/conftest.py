"""A real Dask cluster for the farm-on-Dask tests: a ``dask scheduler`` process and worker
processes (``dask worker --nthreads 1 --no-nanny``) on 127.0.0.1, shared by the session.

``--no-nanny`` so that killing a worker's pid kills that worker for good (no restart):
the kill test then proves the scheduler reran its task elsewhere. Tests that need N
live workers call ``cluster.ensure(N)``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed")

from lightloop.farm import plan  # noqa: E402
from lightloop.farm.quality import get_quality  # noqa: E402

DASK = str(Path(sys.executable).with_name("dask"))


class SubprocessCluster:
    def __init__(self, root: Path):
        self.root = root
        root.mkdir(parents=True, exist_ok=True)
        self.sched_file = root / "scheduler.json"
        env = dict(os.environ)
        env.pop("LIGHTLOOP_BLENDER", None)
        env["PYTHONUNBUFFERED"] = "1"
        self.env = env
        self.scheduler = subprocess.Popen(
            [DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--dashboard-address", "127.0.0.1:0",
             "--scheduler-file", str(self.sched_file)],
            stdout=open(root / "scheduler.log", "ab"), stderr=subprocess.STDOUT, env=env,
            start_new_session=True)
        t0 = time.monotonic()
        while not self.sched_file.exists():
            if self.scheduler.poll() is not None or time.monotonic() - t0 > 60:
                raise RuntimeError(f"dask scheduler did not start; see {root / 'scheduler.log'}")
            time.sleep(0.1)
        time.sleep(0.1)
        self.address = json.loads(self.sched_file.read_text())["address"]
        self.workers: list[subprocess.Popen] = []
        self._n = 0
        from distributed import Client

        self.client = Client(self.address, timeout=30)

    def add_worker(self) -> subprocess.Popen:
        self._n += 1
        name = f"w{self._n}"
        p = subprocess.Popen(
            [DASK, "worker", self.address, "--nthreads", "1", "--nworkers", "1", "--no-nanny",
             "--host", "127.0.0.1", "--no-dashboard", "--dashboard-address", "127.0.0.1:0", "--name", name, "--death-timeout", "60",
             "--local-directory", str(self.root / "worker-space")],
            stdout=open(self.root / f"{name}.log", "ab"), stderr=subprocess.STDOUT, env=self.env,
            start_new_session=True)
        self.workers.append(p)
        return p

    def alive(self) -> list[subprocess.Popen]:
        return [w for w in self.workers if w.poll() is None]

    def ensure(self, n: int, timeout: float = 90) -> None:
        """At least ``n`` live worker processes, all registered with the scheduler."""
        for _ in range(n - len(self.alive())):
            self.add_worker()
        self.client.wait_for_workers(n, timeout=timeout)
        t0 = time.monotonic()  # a just-killed worker may still be listed for a moment
        while len(self.client.nthreads()) != len(self.alive()) and time.monotonic() - t0 < 30:
            time.sleep(0.1)

    def pid_by_address(self) -> dict[str, int]:
        return self.client.run(os.getpid)

    def close(self) -> None:
        try:
            self.client.close()
        except Exception:
            pass
        for p in self.workers + [self.scheduler]:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        for p in self.workers + [self.scheduler]:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


@pytest.fixture(scope="session")
def cluster(tmp_path_factory):
    c = SubprocessCluster(tmp_path_factory.mktemp("dask"))
    try:
        c.ensure(2)
        yield c
    finally:
        c.close()


def selftest_tasks(d: Path, n: int, params: dict[int, dict] | None = None) -> list[dict]:
    """``n`` cheap bpy-free tasks (farm/worker.py's ``selftest`` kind: sleep, optionally
    fail, write a small JSON file atomically)."""
    params = params or {}
    q = get_quality("draft").to_json()
    out = []
    for i in range(n):
        p = dict(params.get(i, {}))
        p.setdefault("value", i)
        out.append({"id": f"t{i:02d}", "kind": "selftest", "hash": plan.content_hash({"i": i, "p": p}),
                    "outputs": [str(d / "out" / f"t{i:02d}.json")], "params": p, "quality": q,
                    "log": str(d / "logs" / f"t{i:02d}.log"), "blend": ""})
    return out


def headers(log: str | Path) -> list[str]:
    """The Dask executor's header lines of a task log, ``--- lightloop task ID on ADDRESS
    ...``, one per attempt (the serving child's own ``--- lightloop task ID (pid N)``
    lines are not counted)."""
    p = Path(log)
    if not p.exists():
        return []
    return [ln for ln in p.read_text(errors="replace").splitlines()
            if ln.startswith("--- lightloop task") and " on " in ln]


@pytest.fixture
def make_tasks():
    """The :func:`selftest_tasks` factory."""
    return selftest_tasks


@pytest.fixture
def log_headers():
    """The :func:`headers` helper."""
    return headers
