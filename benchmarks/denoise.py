"""Denoising benchmark: per-texel noise before/after OpenImageDenoise, bias of surface
means, superposition of denoised bases, and the denoiser's cost (docs/farm.md, "Denoising").

    python benchmarks/denoise.py                      # tiny room, draft (~3-4 min, 2 cores)
    python benchmarks/denoise.py --quality preview --ref-factor 16

For each display basis kind of the ``tiny`` room (a fixture lightmap, the noon daylight
lightmap, one fixture's camera view, the noon daylight view) at the preset's settings:

* ``raw noise``: rms(a - b) / sqrt(2) / mean from two seeds, over every surface texel
  (lightmaps: every atlas texel inside a face; views: every pixel with a surface);
* ``raw err`` / ``den err``: rms(x - ref) / mean(ref) over the same texels, against a
  reference with ``--ref-factor`` times the samples (the reference's own noise, ~raw noise /
  sqrt(factor), is included in both); ``... hi``: the same over the bright texels only
  (>= 10 % of the peak: the sun patch of a daylight basis, the area under a fixture);
* ``den noise``: the same two-seed measure after denoising (what is left of the noise);
* ``bias``: per surface (atlas face; view pixels grouped by normal direction), the mean of
  the denoised basis against the raw mean, in standard errors of the raw mean (max |z|)
  and relatively (max |rel|, surfaces >= 16 texels); and the whole-image mean ratio;
* ``superposition``: rms(den(F01) + den(F02) - den(F01 and F02 on)) / mean over every
  surface texel, against the same for the raw bases (fixture kinds only);
* ``oidn s``: seconds for one denoiser call.

Runs real bakes and renders: it uses the CPU fully for its duration.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quality", default="draft")
    ap.add_argument("--ref-factor", type=int, default=64, help="reference samples = factor x preset")
    ap.add_argument("--cache", default=None, help="where to build the tiny room (default: a temp dir)")
    ap.add_argument("--kinds", default="fixture lightmap,daylight lightmap,fixture view,daylight view",
                    help="comma-separated subset of the four basis kinds")
    ap.add_argument("--save", default=None, help="folder for raw/denoised/reference arrays (npz)")
    args = ap.parse_args(argv)

    import bpy
    import numpy as np

    from lightloop.farm import denoise as DN
    from lightloop.farm import render as R
    from lightloop.farm import worker
    from lightloop.farm.plan import sun_for_times
    from lightloop.farm.quality import get_quality
    from lightloop.farm.roomspec import load_room
    from lightloop.farm.runner import plan_bake

    q = get_quality(args.quality)
    qj = q.to_json()
    cache = Path(args.cache or tempfile.mkdtemp(prefix="lightloop-denoise-"))
    spec, _, _, _, t1 = plan_bake("tiny", cache / "bundle", q, cache=cache)
    if not Path(t1["outputs"][0]).exists():
        worker.run_task(t1)
    room = json.loads(Path(t1["outputs"][1]).read_text())
    sun = next(s for s in sun_for_times(load_room("tiny"), room) if s is not None)
    fx = [f["object"] for f in room["fixtures"]]

    def scene(on, daylight, samples, thr, seed):
        bpy.ops.wm.open_mainfile(filepath=str(cache / "room.blend"))
        sc = bpy.context.scene
        R.configure_cycles(sc, samples=samples, adaptive_threshold=thr, max_bounces=q.max_bounces,
                           diffuse_bounces=q.diffuse_bounces,
                           transparent_bounces=q.transparent_bounces,  # every basis (docs/farm.md)
                           seed=seed, threads=None)
        worker._set_state(sc, room, on=on, sun=sun if daylight else None)
        return sc

    def lightmap(on, daylight, seed, factor=1):
        sc = scene(on, daylight, q.bake_samples * factor, q.bake_adaptive_threshold if factor == 1 else 0.0, seed)
        img, proxy = worker._bake(sc, room, qj)
        t = time.perf_counter()
        den = DN.denoise_lightmap(img, proxy, margin=q.margin_px)
        dt = time.perf_counter() - t
        polys, _ = DN.atlas_faces(proxy)
        return img.astype(float), den.astype(float), DN.rasterize_faces(polys, q.lightmap_px), dt

    def view(on, daylight, seed, factor=1):
        spp = q.view_samples * factor
        sc = scene(on, daylight, spp, 0.0, seed)
        worker._view_setup(sc, room["views"][0], qj)
        if daylight:
            p = worker._render_display(sc, qj, "daylight_view")
            img = p["Combined"]
        else:  # F01 (and F02) as light groups, as view_fixtures renders them
            p, names = worker._render_groups(sc, {"fixtures": [f for f in room["fixtures"] if f["object"] in on]}, qj)
            img = sum(p[f"Combined_{g}"].astype(np.float64) for g in names)
        t = time.perf_counter()
        den = DN.denoise_view(img, p["Denoising Albedo"], p["Denoising Normal"])
        dt = time.perf_counter() - t
        return np.asarray(img, float), den.astype(float), DN.orientation_labels(p["Denoising Normal"]), dt

    rows = []
    for name, fn, daylight in (("fixture lightmap", lightmap, False), ("daylight lightmap", lightmap, True),
                               ("fixture view", view, False), ("daylight view", view, True)):
        if name not in args.kinds.split(","):
            continue
        on = [] if daylight else fx[:1]
        a, da, lab, dt = fn(on, daylight, 1)
        b, db, _, _ = fn(on, daylight, 2)
        t0 = time.perf_counter()
        ref, _, _, _ = fn(on, daylight, 3, args.ref_factor)
        t_ref = time.perf_counter() - t0
        valid = lab >= 0
        m = valid & (ref >= 0.1 * ref.max()).all(-1)
        r = DN.region_bias(a, da, lab, a, b)
        row = {"basis": name, "shape": list(a.shape[:2]), "raw noise": DN.relative_noise(a, b, valid),
               "raw err": DN.relative_rms_error(a, ref, valid), "den err": DN.relative_rms_error(da, ref, valid),
               "raw err hi": DN.relative_rms_error(a, ref, m), "den err hi": DN.relative_rms_error(da, ref, m),
               "hi texels": int(m.sum()), "den noise": DN.relative_noise(da, db, valid), "bias max|z|": r["max_abs_z"],
               "bias max|rel|": r["max_abs_rel_bias"], "mean den/raw-1": float(da[valid].mean() / a[valid].mean() - 1),
               "oidn s": dt, "ref s": t_ref}
        if not daylight:
            a2, da2, _, _ = fn(fx[1:2], False, 4)
            ab, dab, _, _ = fn(fx[:2], False, 5)
            row["superpos raw"] = DN.superposition_error([a, a2], ab, valid)
            row["superpos den"] = DN.superposition_error([da, da2], dab, valid)
        rows.append(row)
        if args.save:
            np.savez_compressed(Path(args.save) / f"{name.replace(' ', '_')}.npz", raw=a, den=da, ref=ref, labels=lab)
        print(json.dumps(row), file=sys.stderr, flush=True)
    # a final-size atlas: the denoiser's cost at 1024 px
    rng = np.random.default_rng(0)
    big = rng.gamma(4.0, 0.025, size=(1024, 1024, 3)).astype(np.float32)
    lab = np.repeat(np.repeat(np.arange(64).reshape(8, 8), 128, 0), 128, 1).astype(np.int32)
    alb, nrm = DN.atlas_aux(lab, np.tile([0.0, 0.0, 1.0], (64, 1)))
    t = time.perf_counter()
    DN.oidn_denoise(big, albedo=alb, normal=nrm, prefilter="NONE")
    t_big = time.perf_counter() - t

    keys = ["raw noise", "raw err", "den err", "raw err hi", "den err hi", "den noise", "bias max|z|",
            "bias max|rel|", "mean den/raw-1", "superpos raw", "superpos den", "oidn s"]
    print(f"\ndenoising, tiny room, quality {q.name}, reference = {args.ref_factor} x samples")
    print(f"{'basis':18s} {'px':>9s} " + " ".join(f"{k:>13s}" for k in keys) + "  hi texels")
    for row in rows:
        cells = []
        for k in keys:
            v = row.get(k)
            cells.append(f"{'-':>13s}" if v is None else f"{v:13.2f}" if k in ("bias max|z|", "oidn s")
                         else f"{100 * v:12.2f}%")
        print(f"{row['basis']:18s} {'x'.join(map(str, row['shape'])):>9s} " + " ".join(cells)
              + f"  {row['hi texels']}")
    print(f"OIDN on a 1024 x 1024 atlas with guides: {t_big:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
