"""Executors: where farm tasks run. The runner only ever calls :meth:`Executor.map`.

The protocol (documented in ``docs/farm.md`` so a Dask executor can plug in)::

    class Executor:
        parallelism: int                      # how many tasks run at once (for the ETA)
        def map(self, fn: str, tasks: list[dict], on_done) -> None: ...
        def close(self) -> None: ...

``fn`` is the dotted name of the task function, always ``"lightloop.farm.worker:run_task"``
today; ``tasks`` are JSON-serialisable dicts (``farm/plan.py``); ``map`` returns when every
task has finished, calling ``on_done(task, outcome)`` once per task as it finishes, from the
calling thread, in completion order. ``outcome`` is::

    {"ok": True,  "result": {...small dict from run_task...}}
    {"ok": False, "error": "RuntimeError: ...", "traceback": "...", "log": "/path/task.log"}

A task function writes its outputs itself (atomically, to paths named in the task), so an
executor never moves images, only these small dicts. Retries, caching and progress are the
runner's business, not the executor's. An executor must survive a task that crashes its
worker process (report it as failed) and must stop its workers on ``KeyboardInterrupt``.
"""

from __future__ import annotations

import json
import os
import queue
import shutil
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any, Callable, Protocol

from ..bundle.lifetime import child_env

TASK_FN = "lightloop.farm.worker:run_task"
OnDone = Callable[[dict[str, Any], dict[str, Any]], None]


#: operating-system errors that a retry cannot mend (the same write fails the same way)
_LASTING_OS_ERRORS = ("PermissionError", "IsADirectoryError", "NotADirectoryError",
                      "FileExistsError")
_LASTING_ERRNO = ("[Errno 13]", "[Errno 1]", "[Errno 28]", "[Errno 30]", "[Errno 36]",
                  "[Errno 122]")  # EACCES, EPERM, ENOSPC, EROFS, ENAMETOOLONG, EDQUOT


def lasting_os_error(error: str) -> bool:
    """True when an outcome's ``error`` text is an operating-system refusal that a retry
    cannot mend (permission denied, a read-only or full disk, a name too long): the runner
    and Dask do not retry those."""
    return error.split(":", 1)[0].strip() in _LASTING_OS_ERRORS or any(e in error for e in _LASTING_ERRNO)


class WorkerStartError(RuntimeError):
    """Worker processes keep dying before they are ready (e.g. ``--blender`` is not Blender).

    The message names the command, the exit code, the worker log and its last lines; the
    runner reports it as a :class:`~.runner.FarmError` (no traceback)."""


def resolve_blender(blender: str) -> str:
    """The absolute path of the Blender binary ``blender`` (a path or a name on PATH).

    Raises FileNotFoundError naming the option when it is missing or not executable, so
    a typo fails before anything is built, with a message instead of a traceback.
    """
    exe = shutil.which(blender)
    if exe is None:
        raise FileNotFoundError(
            f"Blender binary {blender!r} (--blender / LIGHTLOOP_BLENDER) not found or not executable: "
            "give the path of a Blender 4.5 executable, or leave the option out to use the bpy module")
    return os.path.abspath(exe)


def _tail(path: Path, n: int = 5) -> str:
    try:
        lines = path.read_text(encoding="utf-8", errors="replace").strip().splitlines()
    except OSError:
        return "(no log)"
    return " | ".join(lines[-n:]) or "(empty log)"


class Executor(Protocol):
    parallelism: int

    def map(self, fn: str, tasks: list[dict[str, Any]], on_done: OnDone) -> None: ...

    def close(self) -> None: ...


def resolve_fn(fn: str | Callable) -> Callable[[dict[str, Any]], dict[str, Any]]:
    """``"pkg.mod:func"`` -> the function (imports the module)."""
    if callable(fn):
        return fn
    import importlib

    mod, _, name = fn.partition(":")
    return getattr(importlib.import_module(mod), name)


class InlineExecutor:
    """Runs tasks one after another in this process (for debugging and bpy-free tests)."""

    parallelism = 1

    def map(self, fn: str | Callable, tasks: list[dict[str, Any]], on_done: OnDone) -> None:
        import traceback

        f = resolve_fn(fn)
        for t in tasks:
            try:
                on_done(t, {"ok": True, "result": f(t)})
            except Exception as e:  # noqa: BLE001 - reported to the runner
                on_done(t, {"ok": False, "error": f"{type(e).__name__}: {e}",
                            "traceback": traceback.format_exc(), "log": t.get("log")})

    def close(self) -> None:
        pass


class _Worker:
    """One long-lived worker process speaking the ``--serve`` protocol."""

    def __init__(self, cmd: list[str], env: dict[str, str], log_path: Path, results: "queue.Queue"):
        r, w = os.pipe()
        env = child_env(env)  # the worker exits if this process dies (bundle/lifetime.py)
        env["LIGHTLOOP_RESULT_FD"] = str(w)
        log_path.parent.mkdir(parents=True, exist_ok=True)
        self.log_path = log_path
        self._log = open(log_path, "ab")
        try:
            self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=self._log, stderr=subprocess.STDOUT,
                                         pass_fds=(w,), env=env, start_new_session=True)
        except OSError:
            self._log.close()
            os.close(r)
            raise
        finally:
            os.close(w)
        self.task: dict[str, Any] | None = None
        self.ready = False
        self._r = os.fdopen(r, "r", encoding="utf-8")
        self._thread = threading.Thread(target=self._read, args=(results,), daemon=True)
        self._thread.start()

    def _read(self, results: "queue.Queue") -> None:
        for line in self._r:
            line = line.strip()
            if not line:
                continue
            try:
                msg = json.loads(line)
            except json.JSONDecodeError:
                continue
            results.put((self, msg))
        rc = self.proc.wait()
        results.put((self, {"dead": True, "returncode": rc}))

    def send(self, task: dict[str, Any]) -> None:
        self.task = task
        assert self.proc.stdin is not None
        try:
            self.proc.stdin.write((json.dumps(task) + "\n").encode("utf-8"))
            self.proc.stdin.flush()
        except OSError:
            pass  # the process died; its reader thread reports it and the task fails

    def stop(self, kill: bool = False) -> None:
        try:
            if self.proc.stdin and not self.proc.stdin.closed:
                self.proc.stdin.close()
        except OSError:
            pass
        if kill and self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, 9)
            except (ProcessLookupError, PermissionError):
                pass
        try:
            self.proc.wait(timeout=None if not kill else 10)
        except subprocess.TimeoutExpired:  # pragma: no cover
            self.proc.kill()
        self._log.close()


class LocalPoolExecutor:
    """A pool of ``workers`` long-lived worker processes on this machine.

    Each runs ``python -m lightloop.farm.worker --serve`` (the bpy module), or
    ``blender -b --factory-startup -P farm/worker.py -- --serve`` when ``blender`` (a path
    to a Blender binary) is given. One process serves many tasks (bpy is imported once);
    each task reopens its .blend, so no state leaks between tasks. A task that kills its
    process is reported as failed and a fresh process takes the next task.
    """

    def __init__(self, workers: int = 2, *, blender: str | None = None, python: str | None = None,
                 log_dir: str | os.PathLike | None = None, env: dict[str, str] | None = None):
        self.parallelism = max(1, int(workers))
        self.blender = resolve_blender(blender) if blender else None
        self.python = python or sys.executable
        self.log_dir = Path(log_dir) if log_dir else None
        self.env = dict(os.environ if env is None else env)
        self._workers: list[_Worker] = []
        self._results: "queue.Queue" = queue.Queue()
        self._n = 0

    def _cmd(self) -> list[str]:
        if self.blender:
            script = Path(__file__).resolve().with_name("worker.py")
            return [self.blender, "-b", "--factory-startup", "--python-exit-code", "1", "-P", str(script),
                    "--", "--serve"]
        return [self.python, "-m", "lightloop.farm.worker", "--serve"]

    def _spawn(self, log_dir: Path) -> _Worker:
        self._n += 1
        cmd = self._cmd()
        try:
            w = _Worker(cmd, self.env, log_dir / f"worker-{os.getpid()}-{self._n}.log", self._results)
        except OSError as e:  # e.g. not an executable format, permission denied
            raise WorkerStartError(f"cannot start a farm worker: {' '.join(cmd)}: {e}") from None
        self._workers.append(w)
        return w

    def map(self, fn: str | Callable, tasks: list[dict[str, Any]], on_done: OnDone) -> None:
        if fn not in (TASK_FN,) and getattr(fn, "__name__", None) != "run_task":
            raise ValueError(f"LocalPoolExecutor runs {TASK_FN} only, not {fn!r}")
        if not tasks:
            return
        log_dir = self.log_dir or Path(tasks[0].get("log") or Path.cwd() / "x").parent
        pending = list(tasks)
        inflight = 0
        start_failures = 0
        try:
            while pending or inflight:
                # keep every live worker busy
                idle = [w for w in self._workers if w.ready and w.task is None and w.proc.poll() is None]
                starting = [w for w in self._workers if not w.ready and w.proc.poll() is None]
                while pending and idle:
                    w = idle.pop()
                    w.send(pending.pop(0))
                    inflight += 1
                alive = len([w for w in self._workers if w.proc.poll() is None])
                while pending and alive < self.parallelism and len(starting) < len(pending):
                    starting.append(self._spawn(log_dir))
                    alive += 1
                w, msg = self._results.get()
                if msg.get("ready"):
                    w.ready = True
                    start_failures = 0
                    continue
                if msg.get("dead"):
                    if w in self._workers:
                        self._workers.remove(w)
                    if w.task is not None:
                        t, w.task = w.task, None
                        inflight -= 1
                        on_done(t, {"ok": False, "log": t.get("log"),
                                    "error": f"worker process died (exit code {msg.get('returncode')}) "
                                             f"while running {t['id']}; its log: {w.log_path}",
                                    "traceback": ""})
                    elif not w.ready:
                        start_failures += 1
                        if start_failures > 2 * self.parallelism:
                            raise WorkerStartError(
                                f"farm worker failed to start {start_failures} times (exit code "
                                f"{msg.get('returncode')}): {' '.join(self._cmd())}\n  its log: "
                                f"{w.log_path}\n  last lines: {_tail(w.log_path)}")
                    continue
                if w.task is None:
                    continue
                t, w.task = w.task, None
                inflight -= 1
                if msg.get("ok"):
                    on_done(t, {"ok": True, "result": msg.get("result", {})})
                else:
                    on_done(t, {"ok": False, "error": msg.get("error", "unknown error"),
                                "traceback": msg.get("traceback", ""), "log": t.get("log")})
        except BaseException:
            self.close(kill=True)
            raise

    def close(self, kill: bool = False) -> None:
        for w in list(self._workers):
            w.stop(kill=kill)
        self._workers.clear()

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close(kill=True)
        except Exception:
            pass


def default_executor(workers: int = 2, blender: str | None = None) -> LocalPoolExecutor:
    """The local process pool (``LIGHTLOOP_BLENDER`` names a Blender binary to use)."""
    return LocalPoolExecutor(workers, blender=blender or os.environ.get("LIGHTLOOP_BLENDER") or None)

