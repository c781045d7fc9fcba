"""A year in the room: speed of the annual run and of the annual metrics.

Targets (issue 16, on the 2-core machine):
  * an annual controlled run of a conference-60-sized room (60 fixtures, 60 sensors),
    8,760 hours x 30 iterations per step                        under 10 s
  * annual metrics (DA, sDA, ASE, UDI) on a 500-point grid       under 1 s

The room is the analytic window room (``scenario.annual.toy_annual_bundle(10, 6)``: 60
ceiling fixtures, a sensor under each, the default weather's sky and sun patches), so the
numbers need no bake; ``--bundle PATH`` runs the same on a baked bundle with coefficients
(the demo's ``out/bundles/conference-60``). Printed: seconds, throughput and the ratio to the target, plus a
reference run in the same process (a plain NumPy 180 x 180 mat-vec loop of the same count)
so that runs on a loaded machine can be compared by ratio.

The coefficient bake (``--bake ROOM``, needs bpy): the room's stage 1 (build) and a
fraction of its daylight-coefficient tasks (one sky-patch task of 16 patches and one
sun-patch task of 32 suns: per patch each sensor read by its model and each point of the
default workplane grid by its probe, the points again by direct sun) run in this process; the
bake's coefficient part is extrapolated from their seconds per patch to every patch, and the
wall time at 2 workers is task-seconds / 2 (the farm's local pool), said as an estimate.

Run:  python benchmarks/annual.py [--quick] [--bundle PATH] [--bake conference-60]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from lightloop.climate.metrics import annual_metrics, lm83_hours
from lightloop.climate.sky import SunPatches, annual_sky
from lightloop.climate.weather import read_weather
from lightloop.controller.core import Weights, energy_weights
from lightloop.controller.loop import LinearPlant, run
from lightloop.scenario.annual import AnnualSettings, run_annual, toy_annual_bundle

RUN_TARGET_S = 10.0
METRICS_TARGET_S = 1.0


def line(label, seconds, work, unit, target=None):
    msg = f"{label:<58s} {seconds:8.3f} s  {work / seconds:12,.0f} {unit}/s"
    if target:
        msg += f"   {seconds / target:6.3f} x target ({target:g} s)"
    print(msg, flush=True)


def reference_matvecs(n: int, steps: int) -> float:
    """``steps`` mat-vecs of an (n, n) matrix with a clip: the law's inner loop, bare."""
    A = np.eye(n) * 0.9
    u = np.full(n, 0.5)
    b = np.empty(n)
    t = time.perf_counter()
    for _ in range(steps):
        np.dot(A, u, out=b)
        np.clip(b, 0.0, 1.0, out=b)
        u, b = b, u
    return time.perf_counter() - t


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one repetition, smaller metrics grid check")
    ap.add_argument("--bake", metavar="ROOM", help="time a fraction of ROOM's coefficient bake (bpy)")
    ap.add_argument("--quality", default="draft")
    ap.add_argument("--bundle", metavar="PATH",
                    help="a baked bundle with daylight coefficients and a workplane grid (e.g. "
                    "out/bundles/conference-60 after the demo) instead of the window room")
    args = ap.parse_args(argv)
    if args.bake:
        return bake_fraction(args.bake, args.quality)
    print(f"lightloop annual benchmark (cpus: {os.cpu_count()}, numpy {np.__version__}; "
          "a shared machine: compare ratios)")
    t = time.perf_counter()
    w = read_weather()
    if args.bundle:
        from lightloop.bundle import load_bundle
        b = load_bundle(args.bundle)
        if b.daylight is None or b.daylight.workplane is None:
            raise SystemExit(f"{args.bundle}: no daylight coefficients with a workplane grid "
                             "(bake a room whose spec sets [daylight] weather)")
        name = f"{b.room} (baked)"
    else:
        b = toy_annual_bundle(10, 6, weather=w)
        name = "window room 10 x 6"
    print(f"{name} ready in {time.perf_counter() - t:.1f} s ({b.n_fixtures} fixtures, "
          f"{b.n_sensors} sensors, {b.daylight.n_suns} sun patches, "
          f"{b.daylight.workplane.n_points} workplane points)")
    t = time.perf_counter()
    sky = annual_sky(w, suns=SunPatches(mf=b.daylight.sun_mf, indices=b.daylight.sun_indices))
    line("annual sky (8760 h, 146 patches + sun)", time.perf_counter() - t, 8760, "hours")
    t = time.perf_counter()
    D = sky.daylight(b.daylight.D_patch, b.daylight.D_sun)
    line("daylight of every hour (d_t = D_patch s_t + D_sun sun_t)", time.perf_counter() - t, 8760, "hours")

    K = 30
    N = b.n_fixtures
    u_sp = np.tile([0.48, 0.50, 0.52], N)
    y_des = b.C @ u_sp
    e = energy_weights(b.power_w, N)
    ref = reference_matvecs(3 * N, 8760 * K)
    line(f"reference: 8760 x {K} bare {3 * N}x{3 * N} mat-vec + clip", ref, 8760 * K, "iter")
    for label, W in (("law, 8760 h x 30 it (aUc=1, aUb=0.01)", Weights(1.0, 0.01, 0.0)),
                     ("law, 8760 h x 30 it (aUc=1, aUb=0.01, aE=0.1)", Weights(1.0, 0.01, 0.1))):
        t = time.perf_counter()
        tr = run(b.C, y_des, LinearPlant(b.C, D), 8760, adjacency=b.adjacency_index, e=e,
                 weights=W, iterations=K, u0=np.full(3 * N, 0.1), power_w=b.power_w)
        dt = time.perf_counter() - t
        line(label, dt, 8760, "steps", RUN_TARGET_S)
        print(f"    {dt / ref:.2f} x the bare reference; exact jumps {tr.jumps} of 8760 steps")
    t = time.perf_counter()
    r = run_annual(b, weather=w, settings=AnnualSettings(sweep=False))
    line("run_annual: sky + law + fixed + harvesting + workplane (2610 occupied h)",
         time.perf_counter() - t, 2610, "hours")
    print(f"    timing {r.summary['timing']}")

    # annual metrics on a 500-point grid (hourly lux from the workplane coefficients)
    rng = np.random.default_rng(0)
    wp = b.daylight.workplane
    cols = rng.integers(0, wp.n_points, 500)

    def at_cols(M):  # the (rows, 3 x points) coefficients of the drawn points
        return M.reshape(M.shape[0], -1, 3)[:, cols].reshape(M.shape[0], 1500)
    Dp, Ds = at_cols(wp.D_patch), at_cols(wp.D_sun)
    Dd = at_cols(wp.D_sun_direct if wp.D_sun_direct is not None else wp.D_sun)  # LM-83: direct only
    t = time.perf_counter()
    lux = b.lux_per_unit * (sky.daylight(Dp, Ds).reshape(8760, 500, 3) @ [0.2126, 0.7152, 0.0722])
    sun = b.lux_per_unit * (sky.daylight(np.zeros_like(Dp), Dd).reshape(8760, 500, 3) @ [0.2126, 0.7152, 0.0722])
    t_lux = time.perf_counter() - t
    _, _, _, hour = w.local_clock()
    reps = 1 if args.quick else 3
    best = float("inf")
    for _ in range(reps):
        t = time.perf_counter()
        m = annual_metrics(lux, sun, lm83_hours(hour))
        best = min(best, time.perf_counter() - t)
    line("annual metrics, 500 points x 8760 h (DA, sDA, ASE, UDI)", best, 500 * 8760, "pt-h",
         METRICS_TARGET_S)
    line("  (+ hourly lux and direct-sun lux from the coefficients)", t_lux, 500 * 8760, "pt-h")
    print(f"    sDA {m.sda:.2f}, ASE {m.ase:.2f} (500 of the room's {wp.n_points} points, drawn "
          "with replacement)")
    return 0


def bake_fraction(room: str, quality: str) -> int:
    """Build ROOM, run one sky-patch and one sun-patch task, extrapolate (module doc)."""
    import dataclasses
    import json
    import tempfile
    from pathlib import Path

    from lightloop.farm.plan import stage2
    from lightloop.farm.roomspec import WorkplaneSpec, load_room
    from lightloop.farm.runner import plan_bake
    from lightloop.farm.worker import run_task

    spec = load_room(room)
    # as a spec with [daylight] weather reads: the default workplane grid comes with it
    spec = spec.with_(daylight=dataclasses.replace(spec.daylight, weather="default"),
                      workplane=WorkplaneSpec())
    tmp = Path(tempfile.mkdtemp(prefix="lightloop-annual-bench-"))
    spec_, data, q, cache, t1 = plan_bake(spec, tmp / "bundle", quality)
    t = time.perf_counter()
    t1["params"]["spec_data"] = data
    run_task(t1)
    print(f"{room}: stage 1 (build) {time.perf_counter() - t:.1f} s")
    tasks = stage2(spec, json.loads(Path(t1["outputs"][1]).read_text()), q, cache)
    sky = [x for x in tasks if x["kind"] == "sky_patches"]
    sun = [x for x in tasks if x["kind"] == "sun_patches"]
    n_sky = sum(len(x["params"]["patches"]) for x in sky)
    n_sun = sum(len(x["params"]["suns"]) for x in sun)
    print(f"  {len(spec.sensors)} sensors, {len(spec.workplane.points(spec.size))} workplane points")
    per = {}
    for kind, group, key in (("sky", sky, "patches"), ("sun", sun, "suns")):
        x = group[0]
        t = time.perf_counter()
        run_task(x)
        dt = time.perf_counter() - t
        per[kind] = dt / len(x["params"][key])
        print(f"  one {kind}-patch task: {len(x['params'][key])} patches in {dt:.1f} s "
              f"({per[kind]:.2f} s per patch, scene load included)")
    other = [x for x in tasks if x["kind"] not in ("sky_patches", "sun_patches", "patch_bases")]
    total = per["sky"] * n_sky + per["sun"] * n_sun
    print(f"  coefficients: {n_sky} sky patches ({len(sky)} tasks) + {n_sun} sun patches "
          f"({len(sun)} tasks): ~{total / 60:.1f} min of task-seconds, ~{total / 120:.1f} min wall "
          f"at 2 workers (extrapolated from the 2 tasks above; target < 30 min); the room's other "
          f"{len(other)} tasks are the ordinary bake (docs/farm.md)")
    bases = [x for x in tasks if x["kind"] == "patch_bases"]
    if bases:                      # [daylight] patch_bases: the pictures per patch
        cost = 0.0
        for kind, n in (("sky", n_sky), ("sun", n_sun)):
            x = next(b for b in bases if b["params"]["kind"] == kind)
            t = time.perf_counter()
            run_task(x)
            dt = time.perf_counter() - t
            each = dt / len(x["params"]["items"])
            cost += each * n
            print(f"  one {kind} patch-bases task ({len(x['params']['views'])} view(s)"
                  f"{', the atlas' if x['params']['lightmap'] else ''}): {each:.2f} s per patch")
        print(f"  patch bases: ~{cost / 60:.1f} min of task-seconds for {n_sky + n_sun} patches "
              f"({len(bases)} tasks), {cost / max(total, 1e-9):.2f}x the coefficients' (docs/farm.md, "
              "\"Patch bases\")")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
