"""Bake-farm benchmark: seconds per basis per quality preset, noise per basis, and the
speed ratio of light-group sensor extraction against one render per fixture.

    python benchmarks/bake.py                         # tiny room, draft + preview (~1-2 min)
    python benchmarks/bake.py --room conference-60 --presets draft --workers 2
    python benchmarks/bake.py --ratio-only --room conference-60

Prints, per preset: wall time, task-seconds per basis kind (from the farm's sidecars), and
the relative noise of one fixture lightmap (per texel, where that fixture gives >= 10 % of
its peak) and of the ideal-sensor C (own-fixture readings); both from two bakes/renders with
different seeds: rms(a - b) / sqrt(2) / mean. Then, for the room at draft, the time
of ONE orthographic render with one light group per fixture against N renders with one
fixture on each, and their ratio (the issue's light-group speed-up).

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


def _noise_and_ratio(room_dir: Path, preset: str, ratio: bool) -> dict:
    """In-process measurements on a baked room's cache (needs bpy)."""
    import bpy
    import numpy as np

    from lightloop.farm import render as R, sensors as S, worker
    from lightloop.farm.plan import ortho_setup
    from lightloop.farm.quality import get_quality
    from lightloop.farm.photometry import radiance_to_raw

    cache = Path(str(room_dir) + ".farm")
    room = json.loads((cache / "room.json").read_text())
    q = get_quality(preset)
    blend = str(cache / "room.blend")
    objs = [f["object"] for f in room["fixtures"]]
    res: dict = {}

    def open_():
        bpy.ops.wm.open_mainfile(filepath=blend)
        return bpy.context.scene

    # lightmap noise: fixture 0 baked with two seeds
    bakes = []
    for seed in (1, 2):
        sc = open_()
        R.configure_cycles(sc, samples=q.bake_samples, adaptive_threshold=q.bake_adaptive_threshold,
                           max_bounces=q.max_bounces, diffuse_bounces=q.diffuse_bounces, seed=seed)
        worker._set_state(sc, room, on=[objs[0]], sun=None)
        proxy = R.join_copies(sc, [sc.objects[n] for n in room["atlas_objects"]])
        t0 = time.perf_counter()
        bakes.append(R.bake_diffuse(sc, [proxy], q.lightmap_px).astype(float))
        res["lightmap_bake_s"] = time.perf_counter() - t0
    a, b = bakes
    m = 0.5 * (a + b)
    lit = m > 0.1 * m.max()  # the texels this fixture lights (>= 10 % of its peak)
    res["lightmap_noise_rel"] = float(np.sqrt(np.mean((a - b)[lit] ** 2) / 2) / np.mean(m[lit]))

    # ideal-sensor noise (all fixtures on, light groups), two seeds
    frame, z = ortho_setup(room, q)
    xy = np.array([s["position"][:2] for s in room["sensors"]])
    masks = S.disc_masks(frame, xy, np.array([s.get("disc_radius", 0.15) for s in room["sensors"]]))
    names = [f"g{i:03d}" for i in range(len(objs))]
    Cs, t_groups = [], 0.0
    for seed in (1, 2):
        sc = open_()
        R.configure_cycles(sc, samples=q.sensor_samples, adaptive_threshold=0.0,
                           max_bounces=q.max_bounces, diffuse_bounces=q.diffuse_bounces, seed=seed)
        worker._set_state(sc, room, on=objs, sun=None)
        R.ortho_camera(sc, frame, z)
        R.set_lightgroups(sc, {g: [sc.objects[o]] for g, o in zip(names, objs)})
        t0 = time.perf_counter()
        passes = R.render_passes(sc)
        t_groups = time.perf_counter() - t0
        Cs.append(np.stack([radiance_to_raw(S.disc_means(passes[f"Combined_{g}"].astype(float), masks))
                            for g in names], axis=2))  # (M, 3, N)
    own = [(Cs[0][m, 1, n], Cs[1][m, 1, n]) for m, s in enumerate(room["sensors"])
           for n, f in enumerate(room["fixtures"]) if s.get("fixture") == f["id"]] or \
          [(Cs[0][m, 1, :].max(), Cs[1][m, 1, :].max()) for m in range(len(room["sensors"]))]
    own = np.array(own)
    res["sensor_C_noise_rel"] = float(np.sqrt(np.mean((own[:, 0] - own[:, 1]) ** 2) / 2) / own.mean())
    res["lightgroup_render_s"] = t_groups

    # C_by_angle noise: the first sensor's fisheye, all fixtures on, two seeds
    bw, _ = S.fisheye_weights(q.fisheye_px, [float(x) for x in range(0, 91, 10)])
    s0 = room["sensors"][0]
    fis = []
    for seed in (1, 2):
        sc = open_()
        R.configure_cycles(sc, samples=q.fisheye_samples, max_bounces=q.max_bounces,
                           diffuse_bounces=q.diffuse_bounces, seed=seed)
        worker._set_state(sc, room, on=objs, sun=None)
        R.fisheye_camera(sc, s0["position"], s0["direction"], q.fisheye_px)
        fis.append(bw @ R.render_passes(sc)["Combined"].astype(float).reshape(-1, 3))
    f0, f1 = fis
    big = f0[:, 1] + f1[:, 1] > 0.2 * (f0[:, 1] + f1[:, 1]).max()
    res["angles_noise_rel"] = float(np.sqrt(np.mean(((f0 - f1)[big, 1]) ** 2) / 2) / np.mean(f0[big, 1]))

    # D noise: the ideal sensors at the daylight time nearest noon, two seeds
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
            sc = open_()
            R.configure_cycles(sc, samples=q.daylight_sensor_samples, adaptive_threshold=q.sensor_adaptive_threshold,
                               max_bounces=q.max_bounces, diffuse_bounces=q.diffuse_bounces,
                               transparent_bounces=q.daylight_transparent_bounces, seed=seed)
            worker._set_state(sc, room, on=[], sun=sun)
            R.ortho_camera(sc, frame, z)
            ds.append(S.disc_means(R.render_passes(sc)["Combined"].astype(float), masks))
        d0, d1 = ds
        res["sensor_D_noise_rel"] = float(np.sqrt(np.mean((d0 - d1) ** 2) / 2) / np.mean(d0))
    if ratio:
        sc = open_()
        R.configure_cycles(sc, samples=q.sensor_samples, adaptive_threshold=0.0,
                           max_bounces=q.max_bounces, diffuse_bounces=q.diffuse_bounces, seed=1)
        R.clear_lightgroups(sc)
        R.ortho_camera(sc, frame, z)
        t0 = time.perf_counter()
        for o in objs:  # one render per fixture (same process, persistent data: a fair best case)
            worker._set_state(sc, room, on=[o], sun=None)
            R.render_passes(sc)
        res["per_fixture_renders_s"] = time.perf_counter() - t0
        res["lightgroup_speedup"] = res["per_fixture_renders_s"] / t_groups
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
    ap.add_argument("--ratio-only", action="store_true", help="skip the bakes' timing table")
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
            print(f"{preset}: {_noise_and_ratio(root / f'{a.room}-{preset}', preset, ratio=a.ratio_only)}")
        return 0
    try:
        for i, preset in enumerate(presets):
            wall, rep = _bake(a.room, preset, a.workers, root)
            extra = _noise_and_ratio(root / f"{a.room}-{preset}", preset, ratio=(i == 0))
            rows.append((preset, wall, rep, extra))
            if a.ratio_only:
                break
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
        print(f"  ideal-sensor C noise (own fixture, rms/mean): {extra['sensor_C_noise_rel']:.4f}")
        print(f"  C_by_angle noise (one sensor, bands with >= 10 % of the peak band, rms/mean): "
              f"{extra['angles_noise_rel']:.4f}")
        if "sensor_D_noise_rel" in extra:
            print(f"  ideal-sensor D noise (noon, rms/mean): {extra['sensor_D_noise_rel']:.4f}")
        if "lightgroup_speedup" in extra:
            print(f"  light groups: one render for all fixtures {extra['lightgroup_render_s']:.2f} s vs "
                  f"one render per fixture {extra['per_fixture_renders_s']:.2f} s -> "
                  f"speed ratio {extra['lightgroup_speedup']:.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
