"""Bake-farm benchmark: seconds per basis per quality preset and noise per basis.

    python benchmarks/bake.py                         # tiny room, draft + preview (~1-2 min)
    python benchmarks/bake.py --room conference-60 --presets draft --workers 2

Prints, per preset: wall time, task-seconds per basis kind (from the farm's sidecars), and
the relative noise of one fixture lightmap (per texel, where that fixture gives >= 10 % of
its peak), of the sensor rows C and the cosine readings C_cos (own-fixture readings), of
C_by_angle and of D and D_cos at noon; each from two bakes/renders with different seeds
through the worker's own code: rms(a - b) / sqrt(2) / mean. The light-group speed-up at
equal noise and the comparison with Radiance's rcontrib are in
``benchmarks/sensor_transport.py``.

Targets (issue 3, this 2-core machine): conference-60 at draft < 10 min, preview < 40 min.
Runs a real bake: it uses the CPU fully for its duration.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path


def _bake(room: str, preset: str, workers: int, root: Path) -> tuple[float, dict]:
    from lightloop.farm import bake

    out = root / f"{room}-{preset}"
    t0 = time.perf_counter()
    bake(room, out, quality=preset, workers=workers, progress=sys.stderr)
    wall = time.perf_counter() - t0
    rep = json.loads((Path(str(out) + ".farm") / "timings.json").read_text())
    return wall, rep


def _noise(room_dir: Path, preset: str) -> dict:
    """In-process noise measurements on a baked room's cache (needs bpy), through the
    worker's own set-up and ``farm/sensor_render.py``: two seeds each."""
    import numpy as np

    from lightloop.farm import render as R, readout as S, sensor_render as SR, worker
    from lightloop.farm.plan import ortho_setup
    from lightloop.farm.quality import get_quality

    cache = Path(str(room_dir) + ".farm")
    room = json.loads((cache / "room.json").read_text())
    q = get_quality(preset)
    objs = [f["object"] for f in room["fixtures"]]
    res: dict = {}

    def scene(seed, samples, threshold=0.0, on=(), sun=None):
        task = {"blend": str(cache / "room.blend"), "quality": q.to_json(), "seed": seed, "threads": 1}
        sc = worker._open(task)
        worker._configure(sc, task, samples=samples, threshold=threshold)
        worker._set_state(sc, room, on=list(on), sun=sun)
        return sc

    def rel(a, b, sel=None):
        a, b = (np.asarray(x, float) if sel is None else np.asarray(x, float)[sel] for x in (a, b))
        return float(np.sqrt(np.mean((a - b) ** 2) / 2) / np.mean((a + b) / 2))

    # lightmap noise: fixture 0 baked with two seeds
    bakes = []
    for seed in (1, 2):
        sc = scene(seed, q.bake_samples, q.bake_adaptive_threshold, on=objs[:1])
        t0 = time.perf_counter()
        bakes.append(worker._bake(sc, room, q.to_json())[0].astype(float))
        res["lightmap_bake_s"] = time.perf_counter() - t0
    a, b = bakes
    lit = (a + b) / 2 > 0.1 * ((a + b) / 2).max()  # the texels this fixture lights (>= 10 % of its peak)
    res["lightmap_noise_rel"] = rel(a[lit], b[lit])

    # sensor rows and cosine readings (all fixtures on, light groups), two seeds
    frame, z = ortho_setup(room, q)
    idx = {f["id"]: n for n, f in enumerate(room["fixtures"])}
    own = [(m, idx[s["fixture"]]) for m, s in enumerate(room["sensors"]) if s.get("fixture") in idx]
    sel = (np.array([m for m, _ in own]), np.array([n for _, n in own])) if own else None
    reads = []
    for seed in (1, 2):
        sc = scene(seed, q.sensor_samples, on=objs)
        reads.append(SR.read_sensors(sc, room["sensors"], frame=frame, z_cam=z, groups=worker._fixture_groups(sc, room),
                                     disc=(q.sensor_samples, 0.0), probe=(q.probe_samples, 0.0)))
    if sel is not None:
        res["sensor_C_noise_rel"] = rel(reads[0].row[..., 1], reads[1].row[..., 1], sel)
        res["sensor_C_cos_noise_rel"] = rel(reads[0].cos[..., 1], reads[1].cos[..., 1], sel)

    # C_by_angle noise: the first sensor's fisheye, all fixtures on, two seeds
    bw, _ = S.fisheye_weights(q.fisheye_px, [float(x) for x in range(0, 91, 10)])
    s0 = room["sensors"][0]
    fis = []
    for seed in (1, 2):
        sc = scene(seed, q.fisheye_samples, on=objs)
        worker._fisheye_bounces(sc, q.to_json())
        R.fisheye_camera(sc, s0["position"], s0["direction"], q.fisheye_px)
        fis.append(bw @ R.render_passes(sc)["Combined"].astype(float).reshape(-1, 3))
    f0, f1 = fis
    big = f0[:, 1] + f1[:, 1] > 0.2 * (f0[:, 1] + f1[:, 1]).max()
    res["angles_noise_rel"] = rel(f0[big, 1], f1[big, 1])

    # D and D_cos noise at the daylight time nearest noon, two seeds
    from lightloop.farm.plan import sun_for_times
    from lightloop.farm.roomspec import load_room

    try:
        spec = load_room(room_dir.name.rsplit("-", 1)[0])
        suns = [x for x in sun_for_times(spec, room) if x is not None]
    except Exception:  # noqa: BLE001 - a room without daylight
        suns = []
    if suns:
        sun = max(suns, key=lambda x: x["elevation_deg"])
        ds = []
        for seed in (1, 2):
            sc = scene(seed, q.daylight_sensor_samples, q.sensor_adaptive_threshold, sun=sun)
            R.clear_lightgroups(sc)
            ds.append(SR.read_sensors(sc, room["sensors"], frame=frame, z_cam=z, groups=None,
                                      disc=(q.daylight_sensor_samples, q.sensor_adaptive_threshold),
                                      probe=(q.daylight_probe_samples, q.sensor_adaptive_threshold)))
        res["sensor_D_noise_rel"] = rel(ds[0].row, ds[1].row)
        res["sensor_D_cos_noise_rel"] = rel(ds[0].cos, ds[1].cos)
    return res


def estimate(room: str, preset: str, workers: int, root: Path) -> dict:
    """Time ONE task of each kind at ``preset`` (in this process, 1 thread each, as a
    worker of a ``workers``-process pool would run) and extrapolate the whole bake:
    sum over kinds of count x seconds / workers. For presets too slow to run whole here."""
    import tomllib

    from lightloop.farm import plan, worker
    from lightloop.farm.quality import get_quality
    from lightloop.farm.roomspec import load_room

    spec = load_room(room)
    q = get_quality(preset)
    cache = root / f"{room}-{preset}-sample.farm"
    t1 = plan.stage1(spec, tomllib.loads(Path(spec.source).read_text()), q, cache)
    worker.run_task(t1)
    desc = json.loads(Path(t1["outputs"][1]).read_text())
    tasks = plan.stage2(spec, desc, q, cache)
    kinds: dict[str, list] = {}
    for t in tasks:
        kinds.setdefault(t["kind"], []).append(t)
    out = {}
    for k, ts in kinds.items():
        t = ts[len(ts) // 2]  # a middle one (for daylight: around noon)
        t["threads"] = 1
        t0 = time.perf_counter()
        worker.run_task(t)
        out[k] = {"n": len(ts), "sample_s": time.perf_counter() - t0, "sample": t["id"]}
    total = sum(v["n"] * v["sample_s"] for v in out.values())
    return {"per_kind": out, "task_seconds": total, "wall_estimate_s": total / max(1, workers)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--room", default="tiny")
    ap.add_argument("--presets", default="draft,preview")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--keep", default=None, help="bake into this directory (kept) instead of a temp dir")
    ap.add_argument("--noise-only", action="store_true",
                    help="with --keep DIR of an earlier run: only re-measure noise (no bake)")
    ap.add_argument("--estimate", default=None, metavar="PRESET",
                    help="only time one task per kind at PRESET and extrapolate the bake")
    a = ap.parse_args(argv)
    root = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="lightloop-bench-"))
    root.mkdir(parents=True, exist_ok=True)
    presets = [p.strip() for p in a.presets.split(",") if p.strip()]
    if a.estimate:
        try:
            est = estimate(a.room, a.estimate, a.workers, root)
        finally:
            if not a.keep:
                shutil.rmtree(root, ignore_errors=True)
        print(f"\nroom {a.room}, preset {a.estimate}: one sample task per kind (1 thread each)")
        for k, v in est["per_kind"].items():
            print(f"  {k:<16}{v['n']:>5} tasks x {v['sample_s']:7.2f} s  (sample {v['sample']})")
        print(f"  estimated: {est['task_seconds']:.0f} task-seconds -> {est['wall_estimate_s'] / 60:.1f} min "
              f"wall with {a.workers} workers")
        return 0
    rows = []
    if a.noise_only:
        for preset in presets:
            print(f"{preset}: {_noise(root / f'{a.room}-{preset}', preset)}")
        return 0
    try:
        for preset in presets:
            wall, rep = _bake(a.room, preset, a.workers, root)
            extra = _noise(root / f"{a.room}-{preset}", preset)
            rows.append((preset, wall, rep, extra))
    finally:
        if not a.keep:
            shutil.rmtree(root, ignore_errors=True)
    print(f"\nroom {a.room}, {a.workers} worker(s)")
    for preset, wall, rep, extra in rows:
        print(f"\n== {preset}: bundle in {wall:.1f} s wall")
        print(f"  {'basis kind':<16}{'tasks':>6}{'mean s':>9}{'total s':>9}")
        for k, v in rep["per_kind"].items():
            print(f"  {k:<16}{v['n']:>6}{v['mean_s']:>9.2f}{v['total_s']:>9.1f}")
        print(f"  lightmap noise per texel (rms/mean where one fixture gives >= 10 % of its peak): "
              f"{extra['lightmap_noise_rel']:.3f}  "
              f"({extra['lightmap_bake_s']:.2f} s per bake)")
        if "sensor_C_noise_rel" in extra:
            print(f"  sensor rows C noise (own fixture, rms/mean): {extra['sensor_C_noise_rel']:.4f}, "
                  f"C_cos {extra['sensor_C_cos_noise_rel']:.4f}")
        print(f"  C_by_angle noise (one sensor, bands with >= 10 % of the peak band, rms/mean): "
              f"{extra['angles_noise_rel']:.4f}")
        if "sensor_D_noise_rel" in extra:
            print(f"  sensor rows D noise (noon, rms/mean): {extra['sensor_D_noise_rel']:.4f}, "
                  f"D_cos {extra['sensor_D_cos_noise_rel']:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
