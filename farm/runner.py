"""The farm runner: plan, skip what is done, run the rest in parallel, retry, assemble.

``bake(room, out, quality, workers, executor, progress)`` is the one entry point (the CLI's
``lightloop bake`` and the demo call it). Guarantees (``docs/farm.md``):

* **resumable**: a task is done iff its outputs and a ``<output>.done.json`` sidecar with
  the task's content hash exist; a rerun after a crash or Ctrl-C runs only the rest;
* **incremental**: a changed room or quality changes the hashes of exactly the tasks it
  affects (``farm/plan.py``), so only those re-run; an unchanged rerun runs nothing;
* **atomic**: every output is written to a temporary sibling and renamed; the bundle is
  assembled beside ``out`` and swapped in with a rename;
* **failures**: a failed task is retried (``retries`` times), then reported with the tail
  of its log; everything else still runs and finished work is never lost. A failure that
  cannot pass on a retry (a file the operating system refuses to write: permission
  denied, a read-only or full disk) is not retried and is reported in one line;
* **checked first**: before any worker starts, the output paths are claimed
  (``bundle.outputs``: ``--out`` is absent, empty or a bundle the farm made, not inside
  another bundle; ``--cache`` is absent, empty or a farm cache; both writable) and the
  bake's memory is estimated (``farm/memory.py``) and refused when it cannot fit.

Task outputs live in a cache directory beside the bundle (``<out>.farm/`` unless given),
so the bundle itself stays a clean, self-contained directory.
"""

from __future__ import annotations

import json
import os
import sys
import time
import tomllib
from pathlib import Path
from typing import Any, Callable, TextIO

from ..bundle import UserError
from ..bundle.outputs import claim_folder, ensure_writable_folder, is_bundle, refuse_inside_bundle
from ..bundle.progress import clock
from .executors import TASK_FN, Executor, WorkerStartError, default_executor, lasting_os_error
from .plan import bundle_key, estimate_seconds, stage1, stage2
from .quality import Quality, get_quality
from .roomspec import RoomSpec, load_room
from .worker import sidecar_path


class FarmError(UserError, RuntimeError):
    """A bake could not complete (failed tasks are named with their logs)."""


# ---------------------------------------------------------------------------------------
# done-ness and cleanup
# ---------------------------------------------------------------------------------------
def is_done(task: dict[str, Any]) -> bool:
    """True iff every output exists and the sidecar records this task's hash."""
    if not all(Path(o).exists() for o in task["outputs"]):
        return False
    sc = sidecar_path(task["outputs"][0])
    try:
        rec = json.loads(sc.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return False
    return rec.get("hash") == task["hash"]


def clean_temporaries(cache: Path) -> int:
    """Remove temporary files a killed run left behind (``.*.tmp*``); returns how many."""
    n = 0
    if not cache.exists():
        return 0
    for p in cache.rglob(".*.tmp*"):
        try:
            p.unlink()
            n += 1
        except OSError:
            pass
    return n


# ---------------------------------------------------------------------------------------
# progress
# ---------------------------------------------------------------------------------------
_fmt = clock


class Progress:
    """Counts, elapsed time and an ETA from measured per-kind task times."""

    def __init__(self, tasks: list[dict[str, Any]], parallelism: int, stream: TextIO | None,
                 label: str = "bake"):
        self.total = len(tasks)
        self.done = 0
        self.failed = 0
        self.parallelism = max(1, parallelism)
        self.stream = stream
        self.label = label
        self.t0 = time.monotonic()
        self.remaining = {t["id"]: t for t in tasks}
        self.seconds: dict[str, list[float]] = {}
        self._last_print = 0.0
        self.tty = bool(stream is not None and hasattr(stream, "isatty") and stream.isatty())

    def estimate(self, t: dict[str, Any]) -> float:
        xs = self.seconds.get(t["kind"])
        return sum(xs) / len(xs) if xs else estimate_seconds(t)

    def eta(self) -> float:
        return sum(self.estimate(t) for t in self.remaining.values()) / self.parallelism

    def update(self, task: dict[str, Any], outcome: dict[str, Any]) -> None:
        self.remaining.pop(task["id"], None)
        if outcome.get("ok"):
            self.done += 1
            sec = float(outcome.get("result", {}).get("seconds", 0.0))
            self.seconds.setdefault(task["kind"], []).append(sec)
        else:
            self.failed += 1
        self.show(task, outcome)

    def show(self, task: dict[str, Any] | None = None, outcome: dict[str, Any] | None = None,
             force: bool = False) -> None:
        if self.stream is None:
            return
        now = time.monotonic()
        n = self.done + self.failed
        last = n == self.total
        if not (force or last or self.tty or now - self._last_print > 5.0 or
                (outcome is not None and not outcome.get("ok"))):
            return
        self._last_print = now
        pct = 100.0 * n / max(self.total, 1)
        what = ""
        if task is not None:
            what = task["id"] if outcome and outcome.get("ok") else f"FAILED {task['id']}"
        line = (f"[{self.label}] {n}/{self.total} ({pct:3.0f}%) elapsed {_fmt(now - self.t0)} "
                f"ETA {_fmt(self.eta()) if not last else '0:00'}  {what}")
        if self.tty:
            self.stream.write("\r" + line[:120].ljust(120))
            if last:
                self.stream.write("\n")
        else:
            self.stream.write(line + "\n")
        self.stream.flush()


# ---------------------------------------------------------------------------------------
# running tasks
# ---------------------------------------------------------------------------------------
def run_tasks(tasks: list[dict[str, Any]], executor: Executor, *, retries: int = 1,
              stream: TextIO | None = sys.stderr, label: str = "bake",
              on_result: Callable[[dict[str, Any], dict[str, Any]], None] | None = None
              ) -> tuple[list[dict[str, Any]], list[tuple[dict[str, Any], dict[str, Any]]]]:
    """Run the tasks that are not done. Returns (ran, failures) where ``failures`` is a
    list of (task, last outcome) after ``retries`` extra attempts."""
    todo = [t for t in tasks if not is_done(t)]
    if stream is not None and len(todo) < len(tasks):
        stream.write(f"[{label}] {len(tasks) - len(todo)} of {len(tasks)} tasks already done (cached)\n")
    if not todo:
        return [], []
    prog = Progress(todo, getattr(executor, "parallelism", 1), stream, label)
    ran: list[dict[str, Any]] = []
    final: list[dict[str, Any]] = []  # failed in a way no retry can mend
    attempt = 0
    pending = todo
    last: dict[str, dict[str, Any]] = {}
    while pending:
        failed: list[dict[str, Any]] = []

        def on_done(task: dict[str, Any], outcome: dict[str, Any]) -> None:
            if outcome.get("ok") and not is_done(task):
                outcome = {"ok": False, "error": "task reported success but its outputs/sidecar "
                           "are missing", "log": task.get("log"), "traceback": ""}
            if outcome.get("ok"):
                ran.append(task)
                prog.update(task, outcome)
            else:
                failed.append(task)
                last[task["id"]] = outcome
                if attempt >= retries or not retryable(outcome):
                    prog.update(task, outcome)
                elif stream is not None:
                    stream.write(f"[{label}] {task['id']} failed ({outcome.get('error')}); "
                                 f"retrying\n")
            if on_result is not None:
                on_result(task, outcome)

        executor.map(TASK_FN, pending, on_done)
        final += [t for t in failed if not retryable(last[t["id"]])]
        again = [t for t in failed if retryable(last[t["id"]])]
        if not again or attempt >= retries:
            return ran, [(t, last[t["id"]]) for t in final + again]
        attempt += 1
        pending = again
    return ran, [(t, last[t["id"]]) for t in final]


def os_failure(outcome: dict[str, Any]) -> bool:
    """True when a task failed because the operating system refused a file operation in a
    way that a retry cannot mend (permission denied, read-only or full disk, ...)."""
    return lasting_os_error(str(outcome.get("error") or ""))


def retryable(outcome: dict[str, Any]) -> bool:
    """Whether a failed task may pass on another attempt (a crash, a flaky render: yes; a
    refused write: no)."""
    return not os_failure(outcome)


def _log_tail(path: str | None, n: int = 15) -> str:
    if not path or not Path(path).exists():
        return "(no log)"
    lines = Path(path).read_text(encoding="utf-8", errors="replace").splitlines()
    return "\n".join("    " + x for x in lines[-n:])


def failure_report(failures: list[tuple[dict[str, Any], dict[str, Any]]]) -> str:
    """What failed: one line when every failure is a refused file operation (the same fix
    for all), else each task's error and the tail of its log."""
    if failures and all(os_failure(o) for _, o in failures):
        t, o = failures[0]
        more = f" ({len(failures)} tasks failed the same way)" if len(failures) > 1 else ""
        return (f"{t['id']}: {o.get('error')}{more}; the operating system refused the write, so "
                "it was not retried: check that --out and --cache are writable and the disk "
                "has room, then rerun (finished work is kept)")
    parts = [f"{len(failures)} task(s) failed after retries (finished work is kept; rerun to retry):"]
    for t, o in failures[:10]:
        parts.append(f"  {t['id']}: {o.get('error')}\n  log: {t.get('log')}\n{_log_tail(t.get('log'))}")
    if len(failures) > 10:
        parts.append(f"  ... and {len(failures) - 10} more")
    return "\n".join(parts)


# ---------------------------------------------------------------------------------------
# bake
# ---------------------------------------------------------------------------------------
def default_cache(out: Path) -> Path:
    return out.with_name(out.name + ".farm")


def plan_bake(room: str | os.PathLike | RoomSpec, out: str | os.PathLike, quality: str | Quality = "draft",
              cache: str | os.PathLike | None = None) -> tuple[RoomSpec, dict[str, Any] | None, Quality, Path, dict]:
    spec = room if isinstance(room, RoomSpec) else load_room(room)
    data = tomllib.loads(Path(spec.source).read_text(encoding="utf-8")) if spec.source.endswith(".toml") else None
    q = get_quality(quality)
    out = Path(out).resolve()
    cache_p = Path(cache).resolve() if cache else default_cache(out)
    t1 = stage1(spec, data, q, cache_p)
    return spec, data, q, cache_p, t1


def bake(room: str | os.PathLike | RoomSpec, out: str | os.PathLike, quality: str | Quality = "draft",
         workers: int = 2, executor: Executor | None = None, progress: bool | TextIO = True, *,
         cache: str | os.PathLike | None = None, retries: int = 1, blender: str | None = None,
         threads: int | None = None, force: bool = False,
         max_memory_gb: float | None = None) -> Path:
    """Bake ``room`` (built-in name, .toml spec or .blend) into the bundle directory ``out``.

    Plans one task per basis, runs the missing ones on ``executor`` (a local pool of
    ``workers`` processes by default), assembles the bundle and returns its path. An
    unchanged rerun does no work. Raises :class:`FarmError` if tasks still fail after
    ``retries``; everything that finished stays in the cache for the next run.

    Before any work: the output paths are checked (:func:`check_outputs`; ``force`` lets a
    bake replace a bundle that ``calibrate`` made or a foreign cache folder) and, on the
    local pool, the memory estimate must fit ``max_memory_gb`` (default: what the machine
    has available; ``farm/memory.py``).
    """
    stream: TextIO | None = sys.stderr if progress is True else (progress or None)  # type: ignore[assignment]
    spec, data, q, cache_p, t1 = plan_bake(room, out, quality, cache)
    if spec.blend is None and data is None:
        raise FarmError(f"{spec.source}: a spec room must come from a .toml file")
    out_p = Path(out).resolve()
    cache_claim = check_outputs(out_p, cache_p, force=force)
    local = executor is None
    if local and spec.blend is None:
        check_memory(spec.source, _spec_extent(spec), q, workers, max_memory_gb)
    cache_p.mkdir(parents=True, exist_ok=True)
    cache_claim.record()
    clean_temporaries(cache_p)
    own = executor is None
    ex = executor or default_executor(workers, blender)
    par = max(1, getattr(ex, "parallelism", workers))
    th = threads or max(1, (os.cpu_count() or 2) // par)
    t_start = time.monotonic()
    try:
        t1["threads"] = th
        if stream is not None:
            stream.write(f"[bake] {spec.name}: quality {q.name}, {par} worker(s), cache {cache_p}\n")
        _, fails = run_tasks([t1], ex, retries=retries, stream=stream, label="build")
        if fails:
            raise FarmError(failure_report(fails))
        room_desc = json.loads(Path(t1["outputs"][1]).read_text(encoding="utf-8"))
        if local and spec.blend is not None:  # a .blend's size is known once it is scanned
            check_memory(spec.source, _desc_extent(room_desc, spec), q, par, max_memory_gb)
        try:
            tasks = stage2(spec, room_desc, q, cache_p)
        except ValueError as e:  # a room the basis plan cannot serve (no fixtures, clashing ids)
            raise FarmError(str(e)) from None
        for t in tasks:
            t["threads"] = th
        key = bundle_key(t1, tasks, spec)
        if _bundle_current(out_p, key) and all(is_done(t) for t in tasks):
            if stream is not None:
                stream.write(f"[bake] {out_p} is up to date ({len(tasks)} tasks cached); nothing to do\n")
            return out_p
        ran, fails = run_tasks(tasks, ex, retries=retries, stream=stream, label="bake")
        if fails:
            raise FarmError(failure_report(fails))
    except WorkerStartError as e:
        raise FarmError(str(e)) from None
    finally:
        if own:
            ex.close()
    from .assemble import assemble

    assemble(spec, room_desc, tasks, q, cache_p, out_p, key)
    _write_report(cache_p, tasks, time.monotonic() - t_start)
    if stream is not None:
        stream.write(f"[bake] wrote {out_p} ({len(ran)} task(s) run, "
                     f"{len(tasks) - len(ran)} cached) in {_fmt(time.monotonic() - t_start)}\n")
    return out_p


def check_outputs(out: Path, cache: Path, *, force: bool = False):
    """Refuse, before any work, an ``--out`` or ``--cache`` the bake must not write.

    ``out`` must be absent, an empty folder, or a bundle the farm made (``force`` also lets
    it replace a bundle ``calibrate`` made, or one with no farm record), not inside another
    bundle, in a writable folder. ``cache`` must not be inside a bundle (nor inside ``out``,
    which a rebake swaps away), and must be absent, empty or a farm cache unless ``force``.
    Returns the cache's claim (:func:`bundle.outputs.claim_folder`) to record."""
    refuse_inside_bundle(out.parent, "--out", shown=out)
    if out.exists():
        if not out.is_dir() or (not is_bundle(out) and any(out.iterdir())):
            raise FarmError(f"--out {out}: exists and is not a lightloop bundle; refusing to "
                            "replace it (choose another --out or remove it)")
        if is_bundle(out) and not force:
            try:
                man = json.loads((out / "manifest.json").read_text(encoding="utf-8"))
            except (OSError, ValueError):
                man = {}
            maker = ("lightloop calibrate (its fitted sensor effects would be lost)"
                     if isinstance(man, dict) and "calibration" in man else
                     None if isinstance(man, dict) and "farm" in man else "something other than the farm")
            if maker is not None:
                raise FarmError(f"--out {out}: is a bundle made by {maker}; refusing to replace "
                                "it with a bake: choose another --out, or pass --force")
    ensure_writable_folder(out.parent, "--out", shown=str(out))
    if cache == out or out in cache.parents:
        raise FarmError(f"--cache {cache}: is inside --out {out}, which a rebake replaces; put "
                        "the cache beside the bundle (the default is BUNDLE.farm)")
    return claim_folder(cache, command="bake", flag="--cache", force=force,
                        marker=("room.json", "logs"))


def _spec_extent(spec: RoomSpec) -> dict[str, Any]:
    """What ``farm.memory.estimate`` needs, from a room spec."""
    return {"width_m": spec.size[0], "length_m": spec.size[1], "n_fixtures": len(spec.fixtures),
            "n_sensors": len(spec.sensors), "n_times": len(spec.times()),
            "views": [tuple(v.resolution) for v in spec.views]}


def _desc_extent(room: dict[str, Any], spec: RoomSpec) -> dict[str, Any]:
    """The same from a built or scanned room's description (``room.json``)."""
    lo, hi = room["bounds"]
    return {"width_m": hi[0] - lo[0], "length_m": hi[1] - lo[1],
            "n_fixtures": len(room["fixtures"]), "n_sensors": len(room["sensors"]),
            "n_times": len(spec.times()),
            "views": [tuple(v.get("resolution", (960, 540))) for v in room.get("views", [])]}


def check_memory(source: str, extent: dict[str, Any], q: Quality, workers: int,
                 max_memory_gb: float | None) -> None:
    from .memory import check

    check(extent, q, workers, limit_gb=max_memory_gb, source=source)


def _bundle_current(out: Path, key: str) -> bool:
    try:
        man = json.loads((out / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return False
    return man.get("farm", {}).get("bundle_key") == key


def _write_report(cache: Path, tasks: list[dict[str, Any]], wall: float) -> None:
    """``<cache>/timings.json``: seconds per task kind (from the sidecars), for docs/farm.md."""
    from ..bundle import atomic_write_text

    per: dict[str, list[float]] = {}
    for t in tasks:
        try:
            rec = json.loads(sidecar_path(t["outputs"][0]).read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            continue
        per.setdefault(t["kind"], []).append(float(rec.get("seconds", 0)))
    rep = {"wall_seconds_last_run": round(wall, 2),
           "per_kind": {k: {"n": len(v), "mean_s": round(sum(v) / len(v), 3), "total_s": round(sum(v), 2)}
                        for k, v in sorted(per.items())}}
    atomic_write_text(cache / "timings.json", json.dumps(rep, indent=1) + "\n")
