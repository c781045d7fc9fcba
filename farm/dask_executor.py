"""Run the bake farm's tasks on a Dask distributed cluster (``DaskExecutor``).

The runner (``farm/runner.py``) plans the tasks, skips the done ones, retries and shows
progress; an executor only runs tasks (protocol in ``farm/executors.py``). This one hands
each task to a Dask scheduler with ``client.submit(run_task_in_worker, task, ...)`` and
reports the futures to the runner as they finish (``as_completed``). Because every task
writes its own outputs atomically to paths named in the task -- a cache directory on
storage that the client and every worker share -- only small result dicts (paths, hash,
seconds, a few statistics) travel back through the scheduler, never images.

Where the cluster comes from (exactly one):

* ``client=``: a ``distributed.Client`` you made;
* ``scheduler="tcp://HOST:PORT"`` (or ``tls://...``) or ``scheduler_file=``: a running
  scheduler (``dask scheduler``, dask-jobqueue, dask-kubernetes, a cloud deployer...);
* ``cluster="local"`` (the default): a ``LocalCluster`` of ``n_workers`` single-threaded
  worker processes that we start, listening on 127.0.0.1 unless ``host`` says otherwise;
* ``cluster=<a Dask Cluster object>`` (e.g. ``dask_jobqueue.SLURMCluster(...)``).

Failure behaviour (``docs/farm-dask.md``):

* a task that raises -- or crashes the serving child process that runs it (the default
  ``serve`` isolation, see :func:`run_task_in_worker`) -- is retried by Dask ``retries``
  times (on any worker), then reported to the runner as failed with its log; the runner
  may retry it again and reports it with the tail of the log, while every other task
  completes;
* a worker that dies mid-task: the scheduler reruns its tasks on other workers (Dask's
  ``distributed.scheduler.allowed-failures``, 3 by default, bounds how many workers one
  task may kill before it is reported as ``KilledWorker``);
* no worker connected for ``no_workers_timeout`` seconds (when set): the remaining
  tasks are reported as failed instead of waiting forever;
* the client dying: finished outputs and their sidecars are on disk, so a rerun of
  ``lightloop bake`` resumes from them.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
import traceback
import uuid
from pathlib import Path
from typing import Any, Callable, TextIO

from ..bundle import UserError
from .executors import TASK_FN, OnDone, lasting_os_error, resolve_fn
from ..bundle.lifetime import child_env

# One bpy per process: tasks in one worker process must not overlap (bpy has one global
# scene state and we redirect the process's stdout/stderr into the task's log).
_BPY_LOCK = threading.Lock()

LOOPBACK = "127.0.0.1"


#: the key of the result a task returns (instead of raising, which Dask would retry) when
#: the operating system refused one of its writes (executors.lasting_os_error)
LASTING_FAILURE = "lightloop_lasting_failure"


class FarmTaskError(RuntimeError):
    """A task failed on a Dask worker. ``args = (message, log_path)``; picklable."""

    def __init__(self, message: str, log: str | None = None):
        super().__init__(message, log)

    @property
    def message(self) -> str:
        return str(self.args[0])

    @property
    def log(self) -> str | None:
        return self.args[1]

    def __str__(self) -> str:
        return self.message


class DaskSetupError(UserError, RuntimeError):
    """The Dask cluster could not be reached or started (user-facing)."""


# ---------------------------------------------------------------------------------------
# the worker side
# ---------------------------------------------------------------------------------------
def _cores() -> int:
    """Cores this process may use (respects Slurm/cgroup CPU affinity)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _dask_worker() -> Any | None:
    try:
        from distributed import get_worker

        return get_worker()
    except (ImportError, ValueError):
        return None


def render_threads_here(slots_by_host: dict[str, dict[str, int]] | None = None, *,
                        in_process: bool = True) -> int:
    """Cycles threads for one task on this worker: this machine's cores shared among the
    tasks that run on it at once -- one per worker process when tasks run inside the
    worker (bpy: one task per process at a time), one per worker thread when each task
    runs in its own child process."""
    w = _dask_worker()
    slots = 1
    if w is not None:
        from distributed.comm import get_address_host

        here = (slots_by_host or {}).get(get_address_host(w.address))
        if here:
            slots = here["procs"] if in_process else here["threads"]
        else:
            slots = 1 if in_process else w.state.nthreads
    return max(1, _cores() // max(1, int(slots)))


def _header(task: dict[str, Any], how: str) -> str:
    w = _dask_worker()
    where = w.address if w is not None else "no dask worker"
    return (f"--- lightloop task {task.get('id')} on {where} host {socket.gethostname()} "
            f"pid {os.getpid()} ({how}) {time.strftime('%Y-%m-%d %H:%M:%S')}\n")


def _append(log: str | None, text: str) -> None:
    if log:
        Path(log).parent.mkdir(parents=True, exist_ok=True)
        with open(log, "a", encoding="utf-8") as fh:
            fh.write(text)


def _pick_blender(blender: str | None) -> str | None:
    """An explicit Blender binary, else ``LIGHTLOOP_BLENDER``, else ``blender`` on PATH
    when this worker has no bpy module."""
    import importlib.util
    import shutil

    if blender:
        return shutil.which(blender) or blender
    env = os.environ.get("LIGHTLOOP_BLENDER")
    if env:
        return shutil.which(env) or env
    if importlib.util.find_spec("bpy") is None:
        return shutil.which("blender")
    return None


def _run_subprocess(task: dict[str, Any], cmd: list[str]) -> dict[str, Any]:
    """Run one task in a child process (``cmd`` + TASK.json); its output goes to the log;
    the result is read back from the task's sidecar."""
    log = task.get("log")
    fd, path = tempfile.mkstemp(prefix="lightloop-task-", suffix=".json")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(task, fh)
        out = open(log, "ab") if log else subprocess.DEVNULL
        try:
            rc = subprocess.run(cmd + [path], stdout=out, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, env=child_env()).returncode
        finally:
            if log:
                out.close()  # type: ignore[union-attr]
    finally:
        os.unlink(path)
    if rc != 0:
        raise FarmTaskError(f"{' '.join(cmd[:1])} exited with status {rc} running {task['id']}; "
                            f"see its log {log}", log)
    return _result_from_sidecar(task)


def _result_from_sidecar(task: dict[str, Any], already_done: bool = False) -> dict[str, Any]:
    from .worker import sidecar_path

    rec = json.loads(sidecar_path(task["outputs"][0]).read_text(encoding="utf-8"))
    out = {"id": task["id"], "kind": task["kind"], "hash": rec["hash"], "outputs": task["outputs"],
           "seconds": rec.get("seconds", 0.0), "stats": rec.get("stats", {})}
    if already_done:
        out["already_done"] = True
    return out


# One long-lived serving child per Dask worker thread (the local pool's own ``--serve``
# protocol): bpy then runs in the main thread of a process of its own, exactly as with
# the local farm, and a crash inside Blender/Cycles kills only that child.
_POOLS: dict[tuple[int, str | None], Any] = {}
_POOLS_LOCK = threading.Lock()


def _pool_for_this_thread(blender: str | None) -> Any:
    from .executors import LocalPoolExecutor

    key = (threading.get_ident(), blender)
    with _POOLS_LOCK:
        pool = _POOLS.get(key)
        if pool is None:
            w = _dask_worker()
            log_dir = Path(w.local_directory) if w is not None else Path(tempfile.gettempdir())
            pool = _POOLS[key] = LocalPoolExecutor(1, blender=blender, log_dir=log_dir / "lightloop-serve")
            if len(_POOLS) == 1:
                import atexit

                atexit.register(close_serving_children)
    return pool


def close_serving_children() -> None:
    """Stop this process's serving children (atexit; also safe to call by hand)."""
    with _POOLS_LOCK:
        pools = list(_POOLS.values())
        _POOLS.clear()
    for p in pools:
        with contextlib.suppress(Exception):
            p.close()


def _run_served(task: dict[str, Any], blender: str | None) -> dict[str, Any]:
    got: list[dict[str, Any]] = []
    _pool_for_this_thread(blender).map(TASK_FN, [task], lambda t, o: got.append(o))
    if not got:  # pragma: no cover - map always reports
        raise FarmTaskError(f"no outcome for {task['id']}", task.get("log"))
    o = got[0]
    if not o.get("ok"):
        raise FarmTaskError(o.get("error", "unknown error"), task.get("log"))
    return o["result"]


ISOLATIONS = ("serve", "process", "thread")


def _resolve_isolation(isolation: str) -> str:
    mode = "serve" if isolation == "auto" else isolation
    if mode not in ISOLATIONS:
        raise ValueError(f"isolation must be one of auto, {', '.join(ISOLATIONS)}; not {isolation!r}")
    return mode


def run_task_in_worker(task: dict[str, Any], *, fn: str = TASK_FN, render_threads: int | str | None = "auto",
                       slots_by_host: dict[str, dict[str, int]] | None = None, probe: str | None = None,
                       blender: str | None = None, isolation: str = "auto",
                       skip_done: bool = True) -> dict[str, Any]:
    """Run one farm task on a Dask worker; returns the task's small result dict.

    * ``probe``: a file the client wrote into the cache; if this worker cannot see it,
      the cache is not on shared storage and the task fails with that explanation
      (instead of writing outputs the client would never see);
    * ``skip_done``: a task whose outputs and sidecar (with its hash) are already on disk
      returns at once (Dask recomputes tasks whose results lived on a worker that died);
    * ``isolation`` (how the task runs; ``auto`` = ``serve``):

      - ``serve``: in a long-lived child process per worker thread speaking farm/worker.py's
        ``--serve`` protocol (``python -m lightloop.farm.worker --serve``, or
        ``blender -b -P farm/worker.py -- --serve`` with a Blender binary): bpy is imported
        once, runs in that child's main thread, and a Cycles crash kills only the child
        (reported as a failed task; a fresh child takes the next one);
      - ``process``: a fresh child per task (``python -m lightloop.farm.worker TASK.json``
        or ``blender -b -P farm/worker.py -- TASK.json``);
      - ``thread``: inside the Dask worker process, in its task thread (bpy imported there;
        one task per process at a time; for debugging and cheap tasks);

      the Blender binary is ``blender``, else the worker's ``LIGHTLOOP_BLENDER``, else
      ``blender`` on its PATH when it has no bpy module; none = the bpy module;
    * ``render_threads``: ``"auto"`` = this machine's cores / tasks running on it at once
      (:func:`render_threads_here`), an int, or None to keep the task's own ``threads``.

    Everything the task prints goes to ``task["log"]`` (on the shared storage), after a
    header line naming the Dask worker; a failure raises :class:`FarmTaskError`.
    """
    log = task.get("log")
    mode = _resolve_isolation(isolation)
    if probe is not None and not Path(probe).exists():
        raise FarmTaskError(
            f"worker {socket.gethostname()} cannot see {probe}: the bake cache must be on storage "
            f"shared by the client and every worker, under the same path (docs/farm-dask.md)", log)
    task = dict(task)
    if fn == TASK_FN and skip_done:
        from .runner import is_done

        if is_done(task):  # Dask recomputes a task whose small result died with a worker
            _append(log, _header(task, "already done on disk: not rerun"))
            return _result_from_sidecar(task, already_done=True)
    if fn != TASK_FN:
        mode = "thread"  # only the farm's task function speaks the child protocols
    exe = _pick_blender(blender) if mode != "thread" else None
    if render_threads == "auto":
        task["threads"] = render_threads_here(slots_by_host, in_process=mode == "thread")
    elif render_threads is not None:
        task["threads"] = int(render_threads)
    how = {"serve": "serving child", "process": "child per task", "thread": "in worker thread"}[mode]
    how += f", blender {exe}" if exe else ""
    try:
        if mode == "serve":
            _append(log, _header(task, how))
            res = _run_served(task, exe)
        elif mode == "process":
            from . import worker as W

            _append(log, _header(task, how))
            cmd = ([exe, "-b", "--factory-startup", "--python-exit-code", "1", "-P",
                    str(Path(W.__file__).resolve()), "--"] if exe
                   else [sys.executable, "-m", "lightloop.farm.worker"])
            res = _run_subprocess(task, cmd)
        else:
            from .worker import redirect_fds

            f = resolve_fn(fn)
            with _BPY_LOCK, redirect_fds(log):
                print(_header(task, how), end="", flush=True)
                res = f(task)
    except FarmTaskError as e:
        if lasting_os_error(e.message):  # returned, not raised: Dask would retry a raise
            return {LASTING_FAILURE: e.message, "log": log}
        raise FarmTaskError(_bpy_hint(e.message), log) from None
    except BaseException as e:
        _append(log, traceback.format_exc())
        msg = f"{type(e).__name__}: {e}"
        if lasting_os_error(msg):
            return {LASTING_FAILURE: msg, "log": log}
        raise FarmTaskError(_bpy_hint(msg), log) from None
    w = _dask_worker()
    res = dict(res)
    res.update({"worker": w.address if w is not None else None, "host": socket.gethostname(),
                "pid": os.getpid()})
    return res


def _bpy_hint(msg: str) -> str:
    if "No module named 'bpy'" in msg:
        msg += (" -- this worker has no bpy module: install bpy (pip install 'bpy==4.5.*') in the "
                "worker's Python, or give the workers a Blender binary (LIGHTLOOP_BLENDER or "
                "--worker-blender); check with `lightloop farm doctor --scheduler ...`")
    return msg


# ---------------------------------------------------------------------------------------
# the client side
# ---------------------------------------------------------------------------------------
def _loopback(host: str | None) -> bool:
    return host in (None, "", "localhost") or str(host).startswith("127.") or host == "::1"


class DaskExecutor:
    """The farm's Executor on Dask distributed (see the module docstring).

    ``retries``: Dask's own extra attempts for a task that raises (the runner retries on
    top of that). ``blender``/``isolation``/``render_threads``: how workers run a task
    (:func:`run_task_in_worker`). ``stream``: where the dashboard link and notes go.
    """

    def __init__(self, client: Any = None, *, scheduler: str | None = None,
                 scheduler_file: str | os.PathLike | None = None, cluster: Any = "local",
                 n_workers: int = 2, host: str = LOOPBACK, dashboard_address: str | None = None,
                 security: Any = None, retries: int = 1, blender: str | None = None,
                 isolation: str = "auto", render_threads: int | str | None = "auto",
                 stream: TextIO | None = sys.stderr, timeout: float = 60.0,
                 no_workers_timeout: float | None = None):
        from distributed import Client

        mode = _resolve_isolation(isolation)
        if mode == "thread" and blender:
            raise ValueError("isolation='thread' runs bpy inside the Dask worker; a Blender binary "
                             "needs isolation 'serve' or 'process'")
        if scheduler and scheduler_file:
            raise DaskSetupError("give either a scheduler address or a scheduler file, not both")
        self.retries = max(0, int(retries))
        self.blender = blender
        self.isolation = isolation
        self.render_threads = render_threads
        self.stream = stream
        self.submitted = 0  # tasks handed to the scheduler by this executor (all map calls)
        self._token = uuid.uuid4().hex[:8]
        self._attempt: dict[str, int] = {}
        self._warned_threads = False
        self.no_workers_timeout = no_workers_timeout
        self._starved = False
        self._own_client = client is None
        self._own_cluster = False
        self.cluster = None
        if client is not None:
            self.client = client
        elif scheduler or scheduler_file:
            try:
                if scheduler_file:
                    self.client = Client(scheduler_file=str(scheduler_file), security=security,
                                         timeout=timeout)
                else:
                    self.client = Client(scheduler, security=security, timeout=timeout)
            except (OSError, TimeoutError) as e:
                raise DaskSetupError(f"cannot connect to the Dask scheduler "
                                     f"{scheduler or scheduler_file}: {e}") from e
        elif cluster == "local" or cluster is None:
            from distributed import LocalCluster

            if not _loopback(host) and security is None:
                self._note(f"warning: the local Dask scheduler listens on {host} without TLS; "
                           f"anyone who can reach it can run code as you (docs/farm-dask.md, TLS)")
            # the dashboard has no authentication: loopback unless asked (ssh -L to reach it)
            dash = dashboard_address or f"{LOOPBACK}:8787"
            kw: dict[str, Any] = {}
            if security is not None:
                kw.update(security=security, protocol="tls://")
            try:
                self.cluster = LocalCluster(n_workers=max(1, int(n_workers)), threads_per_worker=1,
                                            processes=True, host=host, dashboard_address=dash, **kw)
                self._own_cluster = True
                self.client = Client(self.cluster, security=security)
                self.client.wait_for_workers(max(1, int(n_workers)), timeout=timeout)
            except (OSError, RuntimeError, TimeoutError) as e:
                self.close()
                raise DaskSetupError(f"could not start a local Dask cluster on {host}: {e}") from e
        else:  # a Dask Cluster object (dask-jobqueue, dask-kubernetes, ...): we do not own it
            self.cluster = cluster
            self.client = Client(cluster, security=security)
        self._note(f"scheduler {self.client.scheduler.address}, "
                   f"{len(self.client.nthreads())} worker(s); dashboard: {self.dashboard_link}")

    # -- information ----------------------------------------------------------------------
    @property
    def dashboard_link(self) -> str | None:
        try:
            return self.client.dashboard_link
        except (KeyError, AttributeError):
            return None

    @property
    def parallelism(self) -> int:
        """Tasks the cluster runs at once now (for the ETA); at least 1: worker threads, or
        worker processes with isolation 'thread' (one bpy task per process at a time)."""
        try:
            nt = self.client.nthreads()
        except Exception:  # noqa: BLE001 - only an ETA hint
            return 1
        in_process = _resolve_isolation(self.isolation) == "thread"
        return max(1, len(nt) if in_process else sum(nt.values()))

    def slots_by_host(self) -> dict[str, dict[str, int]]:
        """Per machine (IP): worker processes and worker threads on it."""
        from distributed.comm import get_address_host

        out: dict[str, dict[str, int]] = {}
        for addr, n in self.client.nthreads().items():
            h = out.setdefault(get_address_host(addr), {"procs": 0, "threads": 0})
            h["procs"] += 1
            h["threads"] += int(n)
        return out

    def _note(self, msg: str) -> None:
        if self.stream is not None:
            self.stream.write(f"[dask] {msg}\n")
            self.stream.flush()

    # -- running --------------------------------------------------------------------------
    def _key(self, task: dict[str, Any]) -> str:
        n = self._attempt[task["id"]] = self._attempt.get(task["id"], 0) + 1
        # id + content hash (readable on the dashboard); run token + attempt keep keys unique
        # so a runner retry or another client's bake never attaches to an old/foreign task
        return f"{task['id']}-{task['hash'][:16]}-{self._token}{n}"

    @staticmethod
    def _write_probe(tasks: list[dict[str, Any]]) -> Path | None:
        """A file in the cache's log dir that every worker must see (shared storage check);
        named ``.*.tmp`` so the runner's cleanup removes it if we are killed."""
        log = tasks[0].get("log")
        if not log:
            return None
        d = Path(log).parent
        d.mkdir(parents=True, exist_ok=True)
        p = d / f".dask-shared-probe-{uuid.uuid4().hex[:12]}.tmp"
        p.write_text("lightloop shared-storage probe\n", encoding="utf-8")
        return p

    def map(self, fn: str | Callable, tasks: list[dict[str, Any]], on_done: OnDone) -> None:
        from distributed import as_completed

        if not tasks:
            return
        fn_name = fn if isinstance(fn, str) else f"{fn.__module__}:{fn.__qualname__}"
        probe = self._write_probe(tasks)
        nthreads = self.client.nthreads()
        if not nthreads:
            self._note("no workers yet: tasks wait on the scheduler until workers join")
        elif (max(nthreads.values()) > 1 and _resolve_isolation(self.isolation) == "thread"
              and not self._warned_threads):
            self._warned_threads = True
            self._note("some workers have several threads: with --task-isolation thread, tasks in one "
                       "worker process take turns (one bpy per process), so extra threads only queue; "
                       "start workers with --nthreads 1 or use the default isolation (serve)")
        kw = {"fn": fn_name, "probe": str(probe) if probe else None, "blender": self.blender,
              "isolation": self.isolation, "render_threads": self.render_threads,
              "slots_by_host": self.slots_by_host()}
        futures: dict[Any, dict[str, Any]] = {}
        stop = threading.Event()
        self._starved = False
        if self.no_workers_timeout is not None:
            threading.Thread(target=self._watch_workers, args=(futures, stop), daemon=True).start()
        try:
            for t in tasks:
                fut = self.client.submit(run_task_in_worker, t, key=self._key(t), pure=False,
                                         retries=self.retries, **kw)
                futures[fut] = t
                self.submitted += 1
            for fut in as_completed(list(futures)):
                t = futures.pop(fut)
                outcome = self._outcome(fut, t)
                fut.release()
                on_done(t, outcome)
        except BaseException:
            with contextlib.suppress(Exception):
                self.client.cancel(list(futures), force=True)
            if self._own_cluster:
                self.close()
            raise
        finally:
            stop.set()
            if probe is not None:
                with contextlib.suppress(OSError):
                    probe.unlink()

    def _watch_workers(self, futures: dict[Any, dict[str, Any]], stop: threading.Event) -> None:
        """Cancel what is left when no worker has been connected for ``no_workers_timeout``
        seconds (all died, or none ever started): those tasks are reported as failed instead
        of waiting forever."""
        since: float | None = None
        while not stop.wait(1.0):
            try:
                n = len(self.client.nthreads())
            except Exception:  # noqa: BLE001 - connection trouble: try again
                continue
            if n:
                since = None
                continue
            since = since or time.monotonic()
            if time.monotonic() - since >= float(self.no_workers_timeout or 0):
                self._starved = True
                with contextlib.suppress(Exception):
                    self.client.cancel(list(futures), force=True)
                return

    def _outcome(self, fut: Any, task: dict[str, Any]) -> dict[str, Any]:
        """A finished future -> the runner's outcome dict (small; never images)."""
        if fut.status == "finished":
            try:
                res = fut.result()
                if isinstance(res, dict) and LASTING_FAILURE in res:
                    return {"ok": False, "error": res[LASTING_FAILURE], "traceback": "",
                            "log": task.get("log")}
                return {"ok": True, "result": res}
            except Exception as e:  # noqa: BLE001 - e.g. the worker holding it just died
                return {"ok": False, "error": f"result lost: {type(e).__name__}: {e}",
                        "traceback": "", "log": task.get("log")}
        if fut.status == "error":
            exc = fut.exception()
            tb = "".join(traceback.format_tb(fut.traceback())) if fut.traceback() else ""
            name = type(exc).__name__
            if isinstance(exc, FarmTaskError):
                err = exc.message
            elif name == "KilledWorker":
                err = (f"KilledWorker: every Dask worker that ran {task['id']} died while running it "
                       f"(a crash in Blender/Cycles or out of memory?); the task's log may tell")
            else:
                err = f"{name}: {exc}"
            return {"ok": False, "error": err, "traceback": tb, "log": task.get("log")}
        if self._starved:
            return {"ok": False, "error": f"not run: no Dask worker was connected for "
                    f"{self.no_workers_timeout:g} s (rerun when workers are up)", "traceback": "",
                    "log": task.get("log")}
        return {"ok": False, "error": f"Dask future {fut.key} ended as {fut.status!r} "
                f"(scheduler connection lost?)", "traceback": "", "log": task.get("log")}

    # -- lifetime -------------------------------------------------------------------------
    def close(self) -> None:
        """Close our client and, if we started it, our LocalCluster (its workers stop)."""
        client = getattr(self, "client", None)
        if client is not None and self._own_client:
            with contextlib.suppress(Exception):
                client.close()
        if self._own_cluster and self.cluster is not None:
            with contextlib.suppress(Exception):
                self.cluster.close()
            self.cluster = None

    def __enter__(self) -> "DaskExecutor":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
