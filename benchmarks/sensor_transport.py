"""Sensor transport at a fixed noise: the farm's sensor rows against Radiance's rcontrib.

    python benchmarks/sensor_transport.py                       # conference-60, 1 % noise
    python benchmarks/sensor_transport.py --noise 0.02 --single 4 --room conference-60

Prints, for the room's sensor rows of ``C`` (every sensor x every fixture, the sensors'
own model -- ``floor_disc`` for the built-in rooms), the CPU seconds per fixture basis
needed to reach a fixed noise (``--noise``: relative rms noise of the own-fixture entries,
the reading of each sensor from the fixture above it, green channel, from two independent
estimates: ``rms((a - b) / mean) / sqrt 2``), for

* **ours**: ``farm/sensor_render.py`` as the ``sensor_c`` task runs it -- per sensor one
  render of its disc's window, one light group per fixture;
* **ours, one render per fixture** (no light groups; ``--single`` fixtures, scaled to all),
  two ways: per sensor one window render per fixture, and one render of the whole floor
  plan per fixture (the cheaper way without light groups); the light-group speed-up at
  EQUAL noise is the ratio of the cheaper one to the light-group renders;
* **rcontrib** (Radiance, via pyradiance) on the same room exported by
  ``farm/validation/radiance_room.py`` (the same surfaces and reflectances), each sensor's
  rays sent down onto the same disc pixels (jittered within them), one modifier per
  fixture, the same number of bounces, unbiased settings (path tracing: ``-ad 1 -aa 0``;
  every source sampled at every hit: ``-dt 0 -ds 0 -dj 1``).

The same scene for both: Radiance ends every indirect ray at a light source, so it cannot
hold the farm's panel model (a transparent emitter before a reflecting diffuser;
``radiance_room`` says what was measured); the comparison runs on the scene both can
hold, the lamps as opaque emitters (Cycles without transparent bounces, Radiance
``light``), where the two agree. The farm's own setting (transparent bounces) is then timed
at the same samples and reported as a ratio.

Printed: each method's CPU seconds per fixture basis at the target noise, and the ratio
ours / rcontrib (target: ours no slower). Each method first runs a pilot, then the
sample count that its pilot's noise says reaches the target, and its time is scaled by
``(measured noise / target)^2`` to the target exactly. Also: the daylight rows (one time)
and the fixture rows at equal samples, windows against one render of the whole floor
plan (the previous method; equal samples on the same pixels = equal noise).

CPU seconds are the process's own (Cycles, 1 thread) and rcontrib's (getrusage of the
child), measured on whatever machine runs this: on the shared 2-core machine they vary
with load; the ratios, measured in one run, are what to compare.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def build(room: str, cache: Path) -> tuple[dict, Path]:
    """The room's stage-1 build (room.blend + room.json) in ``cache``, made if missing."""
    from lightloop.farm import plan, worker
    from lightloop.farm.quality import get_quality
    from lightloop.farm.roomspec import load_room
    import tomllib

    spec = load_room(room)
    t1 = plan.stage1(spec, tomllib.loads(Path(spec.source).read_text()), get_quality("draft"), cache)
    if not all(Path(o).exists() for o in t1["outputs"]):
        worker.run_task(t1)
    return json.loads(Path(t1["outputs"][1]).read_text()), Path(t1["outputs"][0])


class Ours:
    """The farm's sensor renders on the built room, in this process (1 Cycles thread)."""

    def __init__(self, room: dict, blend: Path, preset: str = "draft", transparent_bounces: int | None = None):
        from lightloop.farm import plan
        from lightloop.farm.quality import get_quality

        self.room, self.blend = room, blend
        self.q = get_quality(preset)
        if transparent_bounces is not None:
            self.q = self.q.with_(transparent_bounces=transparent_bounces)
        self.frame, self.z_cam = plan.ortho_setup(room, self.q)

    def _scene(self, seed: int, on: list[str], sun=None):
        from lightloop.farm import worker

        task = {"blend": str(self.blend), "quality": self.q.to_json(), "seed": seed, "threads": 1}
        sc = worker._open(task)
        worker._configure(sc, task, samples=self.q.sensor_samples, threshold=0.0)
        worker._set_state(sc, self.room, on=on, sun=sun)
        return sc

    def _read(self, sc, groups, spp: int, sensors=None):
        from lightloop.farm import sensor_render

        return sensor_render.read_sensors(sc, sensors or self.room["sensors"], frame=self.frame,
                                          z_cam=self.z_cam, groups=groups, disc=(spp, 0.0),
                                          probe=(spp * 64, 0.0), cosine=False).row[:, :, 1]

    def groups(self, seed: int, spp: int) -> tuple[np.ndarray, float]:
        """(M, N) raw readings from one light-group render per sensor, CPU seconds."""
        from lightloop.farm import worker

        sc = self._scene(seed, [f["object"] for f in self.room["fixtures"]])
        names = worker._fixture_groups(sc, self.room)
        self._read(sc, names, 1, self.room["sensors"][:1])  # warm-up: BVH, kernels
        t0 = time.process_time()
        r = self._read(sc, names, spp)
        return r, time.process_time() - t0

    def single(self, fixtures: list[int], seed: int, spp: int) -> tuple[np.ndarray, float]:
        """(M, K) raw readings with each listed fixture alone on, CPU seconds."""
        from lightloop.farm import render as R, worker

        sc = self._scene(seed, [self.room["fixtures"][fixtures[0]]["object"]])  # (no light at all
        R.clear_lightgroups(sc)  # crashes Cycles 4.5: a fixture basis always has one)
        self._read(sc, None, 1, self.room["sensors"][:1])
        cols, cpu = [], 0.0
        for n in fixtures:
            worker._set_state(sc, self.room, on=[self.room["fixtures"][n]["object"]], sun=None)
            t0 = time.process_time()
            cols.append(self._read(sc, None, spp)[:, 0])
            cpu += time.process_time() - t0
        return np.stack(cols, axis=1), cpu

    def single_full(self, fixtures: list[int], seed: int, spp: int) -> tuple[np.ndarray, float]:
        """(M, K) raw readings, each listed fixture alone on, each one render of the whole
        floor plan (the same pixels as the windows), CPU seconds."""
        from lightloop.farm import readout as S, render as R, worker
        from lightloop.farm.photometry import radiance_to_raw

        sc = self._scene(seed, [self.room["fixtures"][fixtures[0]]["object"]])
        R.clear_lightgroups(sc)
        sc.cycles.samples = spp
        R.ortho_camera(sc, self.frame, self.z_cam)
        masks = S.disc_masks(self.frame, np.array([s["position"][:2] for s in self.room["sensors"]]),
                             np.array([s.get("disc_radius", 0.15) for s in self.room["sensors"]]))
        cols, cpu = [], 0.0
        for n in fixtures:
            worker._set_state(sc, self.room, on=[self.room["fixtures"][n]["object"]], sun=None)
            t0 = time.process_time()
            img = R.render_passes(sc)["Combined"].astype(np.float64)
            cpu += time.process_time() - t0
            cols.append(radiance_to_raw(S.disc_means(img, masks))[:, 1])
        return np.stack(cols, axis=1), cpu

    def full_frame(self, seed: int, spp: int, sun=None, groups: bool = True) -> float:
        """CPU seconds of one render of the whole floor plan (the previous method)."""
        from lightloop.farm import render as R, worker

        sc = self._scene(seed, [] if sun else [f["object"] for f in self.room["fixtures"]], sun)
        if groups and not sun:
            worker._fixture_groups(sc, self.room)
        else:
            R.clear_lightgroups(sc)
        sc.cycles.samples = spp
        sc.cycles.use_adaptive_sampling = False
        R.ortho_camera(sc, self.frame, self.z_cam)
        t0 = time.process_time()
        R.render_passes(sc)
        return time.process_time() - t0

    def windows(self, seed: int, spp: int, sun=None) -> float:
        """CPU seconds of the per-sensor windows (daylight: no groups)."""
        from lightloop.farm import worker

        sc = self._scene(seed, [] if sun else [f["object"] for f in self.room["fixtures"]], sun)
        names = None if sun else worker._fixture_groups(sc, self.room)
        self._read(sc, names, 1, self.room["sensors"][:1])
        t0 = time.process_time()
        self._read(sc, names, spp)
        return time.process_time() - t0


class Rcontrib:
    """rcontrib on the exported room: per sensor ``rays`` rays down onto its disc pixels."""

    PARAMS = ("-aa", "0", "-ad", "1", "-as", "0", "-aw", "0", "-av", "0", "0", "0", "-lw", "1e-6",
              "-dt", "0", "-dc", "1", "-ds", "0", "-dj", "1", "-dr", "0", "-dp", "0", "-ss", "0",
              "-st", "1", "-u+")

    def __init__(self, room: dict, blend: Path, ours: Ours, work: Path):
        import bpy
        import pyradiance as pr

        from lightloop.farm import readout as S
        from lightloop.farm.validation.radiance_room import export_scene, fixture_modifier

        bpy.ops.wm.open_mainfile(filepath=str(blend))
        rad = work / "room.rad"
        rad.write_text(export_scene(bpy.context.scene, room))
        self.oct = work / "room.oct"
        self.oct.write_bytes(pr.oconv(str(rad), warning=False))
        self.bin = str(pr.BINPATH / "rcontrib")
        self.mods = work / "mods.txt"
        self.mods.write_text("\n".join(fixture_modifier(n) for n in range(len(room["fixtures"]))) + "\n")
        self.N = len(room["fixtures"])
        self.bounces = ours.q.diffuse_bounces
        p = float(ours.frame["pixel_m"])
        self.pix = []  # per sensor: (K, 2) centres of its disc pixels
        for s in room["sensors"]:
            win, mask = S.disc_window(ours.frame, s["position"][:2], float(s.get("disc_radius", 0.15)))
            X, Y = S.ortho_pixel_centres(win)
            self.pix.append(np.c_[X[mask], Y[mask]])
        self.p, self.z = p, ours.z_cam

    def rows(self, rays: int, seed: int) -> tuple[np.ndarray, np.ndarray, float]:
        """Two independent (M, N) estimates (the two halves of each sensor's rays) and the
        CPU seconds of the run."""
        rng = np.random.default_rng(seed)
        half = max(1, rays // 2)
        lines = []
        for pix in self.pix:
            for _ in range(2):
                k = rng.integers(0, len(pix), half)
                xy = pix[k] + (rng.random((half, 2)) - 0.5) * self.p
                r = np.c_[xy, np.full(half, self.z), np.zeros((half, 2)), -np.ones(half)]
                lines.append(r)
        inp = "\n".join(" ".join(f"{v:.7g}" for v in row) for row in np.concatenate(lines)) + "\n"
        cmd = [self.bin, "-h", "-V+", "-I-", "-c", str(half), *self.PARAMS, "-ab", str(self.bounces),
               "-M", str(self.mods), str(self.oct)]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        out = subprocess.run(cmd, input=inp.encode(), capture_output=True, check=True).stdout
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        v = np.array(out.split(), float).reshape(len(self.pix), 2, self.N, 3)[..., 1] * math.pi
        return v[:, 0], v[:, 1], cpu


def own_pairs(room: dict) -> list[tuple[int, int]]:
    idx = {f["id"]: n for n, f in enumerate(room["fixtures"])}
    return [(m, idx[s["fixture"]]) for m, s in enumerate(room["sensors"]) if s.get("fixture") in idx]


def rel_noise(a: np.ndarray, b: np.ndarray) -> float:
    """One estimate's relative rms noise from two independent ones (per entry)."""
    mean = (a + b) / 2
    return float(np.sqrt(np.mean(((a - b) / mean) ** 2) / 2))


def at_noise(run, base: int, target: float, lo: int = 1) -> dict:
    """Pilot at ``base`` samples, then the count the pilot says reaches ``target``; returns
    the final run's samples, noise, CPU and the CPU scaled to the target noise exactly."""
    a, b, _ = run(base)
    s0 = rel_noise(a, b)
    n = max(lo, int(math.ceil(base * (s0 / target) ** 2)))
    a, b, cpu = run(n)
    s = rel_noise(a, b)
    return {"samples": n, "noise": s, "cpu": cpu, "cpu_at_target": cpu * (s / target) ** 2,
            "pilot_noise": s0, "mean": (a + b) / 2}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--room", default="conference-60")
    ap.add_argument("--noise", type=float, default=0.01, help="target relative noise (own-fixture entries)")
    ap.add_argument("--single", type=int, default=4, help="fixtures rendered one at a time (scaled to all)")
    ap.add_argument("--cache", default=None, help="keep the room build here")
    a = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="lightloop-st-"))
    cache = Path(a.cache) if a.cache else work / "cache"
    room, blend = build(a.room, cache)
    N, M = len(room["fixtures"]), len(room["sensors"])
    pairs = own_pairs(room)
    if not pairs:
        print("the room's sensors name no fixture they sit under: no own-fixture entries", file=sys.stderr)
        return 2
    sel = (np.array([m for m, _ in pairs]), np.array([n for _, n in pairs]))
    models = sorted({s.get("model", "plane") for s in room["sensors"]})
    if models != ["floor_disc"]:
        print("this benchmark sends rcontrib's rays onto floor discs: it needs a room of "
              f"floor_disc sensors (this one has {models})", file=sys.stderr)
        return 2
    ours = Ours(room, blend, transparent_bounces=0)  # the scene Radiance can hold (see above)
    farm_model = Ours(room, blend)  # the farm's transparent lamps, for the ratio
    t_all = time.perf_counter()

    def run_groups(spp):
        r1, c1 = ours.groups(1, spp)
        r2, c2 = ours.groups(2, spp)
        return r1[sel], r2[sel], (c1 + c2) / 2

    g = at_noise(run_groups, 64, a.noise)
    pick = sorted({n for _, n in pairs})[:: max(1, len({n for _, n in pairs}) // max(1, a.single))][:a.single]
    own_m = {n: m for m, n in pairs}

    def run_single(spp):
        r1, c1 = ours.single(pick, 3, spp)
        r2, c2 = ours.single(pick, 4, spp)
        rows = np.array([own_m[n] for n in pick])
        k = np.arange(len(pick))
        return r1[rows, k], r2[rows, k], (c1 + c2) / 2

    s = at_noise(run_single, 16, a.noise)

    def run_single_full(spp):
        r1, c1 = ours.single_full(pick, 3, spp)
        r2, c2 = ours.single_full(pick, 4, spp)
        rows = np.array([own_m[n] for n in pick])
        k = np.arange(len(pick))
        return r1[rows, k], r2[rows, k], (c1 + c2) / 2

    sf = at_noise(run_single_full, 16, a.noise)
    rc = Rcontrib(room, blend, ours, work)

    def run_rc(rays):  # each half of a run is one estimate: it costs half the run
        r1, r2, cpu = rc.rows(2 * rays, seed=rays)
        return r1[sel], r2[sel], cpu / 2

    r = at_noise(run_rc, 64, a.noise, lo=2)
    _, c_model = farm_model.groups(7, g["samples"])
    _, c_opaque = ours.groups(7, g["samples"])
    ours_pf = g["cpu_at_target"] / N
    single_pf = s["cpu_at_target"] / len(pick)
    single_full_pf = sf["cpu_at_target"] / len(pick)
    rc_pf = r["cpu_at_target"] / N
    agree = float(np.mean(g["mean"]) / np.mean(r["mean"]))

    # equal samples on the same pixels (= equal noise): windows vs the whole floor plan
    spp_eq = 64
    c_full = ours.full_frame(5, spp_eq)
    c_win = ours.windows(5, spp_eq)
    day = None
    try:
        from lightloop.farm.plan import sun_for_times
        from lightloop.farm.roomspec import load_room

        suns = [x for x in sun_for_times(load_room(a.room), room) if x is not None]
        if suns:
            sun = min(suns, key=lambda x: abs(x["elevation_deg"] - 16.0))  # a morning sun (~07:00)
            day = (sun["time"], ours.full_frame(6, ours.q.daylight_sensor_samples, sun=sun, groups=False),
                   ours.windows(6, ours.q.daylight_sensor_samples, sun=sun))
    except ValueError as e:  # no daylight for this room
        print(f"(no daylight rows: {e})", file=sys.stderr)

    print(f"\nsensor transport, {a.room}: {M} sensors ({', '.join(models)}), {N} fixtures; "
          f"noise target {100 * a.noise:g} % (own-fixture entries, rms/mean); "
          f"{time.perf_counter() - t_all:.0f} s wall")
    print(f"  {'method':<44}{'samples':>10}{'noise':>8}{'CPU s':>9}{'CPU s per fixture basis':>26}")
    print(f"  {'ours: disc windows, light groups':<44}{g['samples']:>10}{100 * g['noise']:>7.2f}%"
          f"{g['cpu']:>9.2f}{ours_pf:>26.4f}")
    print(f"  {f'ours: one render per fixture ({len(pick)} of {N})':<44}{s['samples']:>10}"
          f"{100 * s['noise']:>7.2f}%{s['cpu']:>9.2f}{single_pf:>26.4f}")
    print(f"  {f'ours: one floor-plan render per fixture ({len(pick)})':<44}{sf['samples']:>10}"
          f"{100 * sf['noise']:>7.2f}%{sf['cpu']:>9.2f}{single_full_pf:>26.4f}")
    print(f"  {'rcontrib (rays per sensor)':<44}{r['samples']:>10}{100 * r['noise']:>7.2f}%"
          f"{r['cpu']:>9.2f}{rc_pf:>26.4f}")
    print("  (samples: per pixel for ours, rays per sensor for rcontrib; CPU scaled to the target "
          "noise by (noise/target)^2)")
    print(f"  ratio ours / rcontrib at equal noise: {ours_pf / rc_pf:.2f} (target <= 1)")
    print(f"  light-group speed-up at equal noise (the cheaper one-render-per-fixture way / light "
          f"groups): {min(single_pf, single_full_pf) / ours_pf:.1f}x")
    print(f"  own-fixture readings, ours / rcontrib: {agree:.4f}")
    print(f"  the farm's panel model (transparent bounces {farm_model.q.transparent_bounces}) / opaque lamps, "
          f"CPU at {g['samples']} spp: {c_model / c_opaque:.2f}")
    print(f"  fixture rows at {spp_eq} spp, whole floor plan / disc windows: {c_full:.2f} s / {c_win:.2f} s "
          f"= {c_full / c_win:.1f}x")
    if day:
        print(f"  daylight row at {day[0]} ({ours.q.daylight_sensor_samples} spp): whole floor plan / "
              f"disc windows: {day[1]:.2f} s / {day[2]:.2f} s = {day[1] / day[2]:.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
