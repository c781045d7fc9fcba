"""How much memory a bake will need, estimated before any work starts.

A room that is well-formed but absurd (a millimetre typo makes a 6 m office 6 km wide) would
otherwise start a bake whose ideal-sensor render grows a worker until the kernel kills it.
:func:`estimate` adds up the buffers the largest tasks allocate, from the room's size and
the quality preset alone (pure arithmetic, no bpy); :func:`check` refuses a bake whose
estimate exceeds the memory this machine has available (``/proc/meminfo`` MemAvailable, or
a lower cgroup limit), naming the task, its size and the fixes. docs/farm.md, "Memory".

Per-pixel costs (float32 RGBA = 16 bytes per pass per pixel):

* Cycles keeps its render buffer and Blender a render result with every pass (the combined
  image and one light group per fixture), and the worker reads each pass into NumPy once:
  three copies, ``3 * 16 * (N + 1)`` bytes per pixel for a light-group render;
* the ideal-sensor disc masks hold a float64 distance and a boolean per sensor per pixel,
  and their means a float64 weight: ``17 * M`` bytes per pixel, plus 32 for the pixel
  coordinates.

A worker process with bpy and a room loaded takes about ``WORKER_BASE`` on its own (bpy's
import measured at 270 MB resident, plus the scene and Cycles' kernels).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .quality import Quality
from .readout import ortho_frame

PASS_BYTES = 16          # float32 RGBA
COPIES = 3               # Cycles' buffer, Blender's render result, the NumPy copy
WORKER_BASE = 400e6      # bytes: a worker with bpy imported and a room open
GB = 1e9


@dataclass(frozen=True)
class TaskMemory:
    kind: str
    what: str       # e.g. "ideal-sensor render of 120000 x 80000 px with 7 passes"
    bytes: float
    count: int      # how many tasks of this kind (they may run at once)


def _render(px: float, passes: int) -> float:
    return COPIES * PASS_BYTES * passes * px


def estimate(*, width_m: float, length_m: float, n_fixtures: int, n_sensors: int,
             n_times: int, views: list[tuple[int, int]], q: Quality) -> list[TaskMemory]:
    """Peak bytes of each kind of task (largest first), beyond a worker's base."""
    fr = ortho_frame(max(width_m, 1e-9), max(length_m, 1e-9), q.ortho_pixel_m)
    px = float(fr["res_x"]) * float(fr["res_y"])
    size = f"{fr['res_x']} x {fr['res_y']} px"
    masks = (17 * n_sensors + 32) * px
    out = [
        TaskMemory("sensor_c", f"ideal-sensor render of {size} with {n_fixtures + 1} passes "
                   f"and {n_sensors} sensor discs", _render(px, n_fixtures + 1) + masks, 1),
        TaskMemory("lightmap", f"lightmap bake of {q.lightmap_px} x {q.lightmap_px} px",
                   _render(q.lightmap_px ** 2, 2), n_fixtures + n_times),
        TaskMemory("angles", f"{q.angles_chunk} fisheye renders of {q.fisheye_px} px",
                   _render(q.fisheye_px ** 2 * q.angles_chunk, n_fixtures + 1),
                   math.ceil(n_sensors / max(1, q.angles_chunk))),
    ]
    if n_times:
        out.append(TaskMemory("daylight", f"daylight ideal-sensor render of {size}",
                              _render(px, 2) + masks, n_times))
    for w, h in views:
        vpx = max(1, round(w * q.view_scale)) * max(1, round(h * q.view_scale))
        out.append(TaskMemory("view_fixtures", f"camera view of {vpx:.0f} px with "
                              f"{n_fixtures + 1} passes (+ denoising)",
                              _render(vpx, n_fixtures + 4), 1))
    return sorted(out, key=lambda t: -t.bytes)


def peak(tasks: list[TaskMemory], workers: int) -> float:
    """Bytes when the ``workers`` largest tasks run at once, each in its own worker."""
    sizes = sorted((t.bytes for t in tasks for _ in range(min(t.count, workers))), reverse=True)
    return workers * WORKER_BASE + sum(sizes[:workers])


def available_bytes() -> float | None:
    """Memory this process may still use: MemAvailable, or a lower cgroup v2/v1 limit less
    what the cgroup uses; ``None`` where neither can be read (not Linux)."""
    avail = None
    try:
        with open("/proc/meminfo") as fh:
            for ln in fh:
                if ln.startswith("MemAvailable:"):
                    avail = float(ln.split()[1]) * 1024
    except OSError:
        pass
    for lim_p, use_p in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                         ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
                          "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        try:
            lim = open(lim_p).read().strip()
            use = float(open(use_p).read().strip())
        except (OSError, ValueError):
            continue
        if lim.isdigit() and float(lim) < 1 << 60:
            free = float(lim) - use
            avail = free if avail is None else min(avail, free)
        break
    return avail


def _fmt(b: float) -> str:
    return f"{b / 1e12:.3g} TB" if b >= 1e12 else f"{b / GB:.3g} GB"


def check(spec_desc: dict[str, Any], q: Quality, workers: int, *, limit_gb: float | None,
          source: str) -> list[TaskMemory]:
    """Refuse (``FarmError``) a bake whose estimate exceeds the memory available.

    ``spec_desc``: ``width_m``, ``length_m``, ``n_fixtures``, ``n_sensors``, ``n_times``,
    ``views`` (see :func:`estimate`); ``limit_gb``: the memory the bake may use (``None``:
    what this machine has available now).
    """
    from .runner import FarmError

    tasks = estimate(q=q, **spec_desc)
    have = limit_gb * GB if limit_gb is not None else available_bytes()
    if have is None:
        return tasks
    need = peak(tasks, workers)
    if need <= have:
        return tasks
    big = tasks[0]
    where = (f"this machine has {_fmt(have)} available" if limit_gb is None
             else f"--max-memory is {limit_gb:g} GB")
    one = WORKER_BASE + big.bytes
    if one > have:
        fix = (f"check the room's size and its unit ({spec_desc['width_m']:.4g} x "
               f"{spec_desc['length_m']:.4g} m floor in {source}) or bake at a lower --quality")
    else:
        fix = f"use fewer --workers (1 worker needs about {_fmt(one)})"
    raise FarmError(f"{source}: the bake would need about {_fmt(need)} of memory with "
                    f"{workers} worker(s) (largest task: {big.kind}, {big.what}: about "
                    f"{_fmt(big.bytes)}), but {where}; {fix}, or pass --max-memory GB if the "
                    "estimate is wrong for this machine (nothing was started)")
