"""Cases 1-4 and 6 (panels) at draft quality: Cycles bakes (through the farm's own primitives) against
closed forms and Radiance. Each prints its table; a row outside tolerance fails."""

import numpy as np
import pytest

pytestmark = pytest.mark.bpy


def _run(name):
    pytest.importorskip("bpy")
    from lightloop.farm.validation.cases import case_module, missing_parts

    miss = missing_parts(name)
    if miss:
        pytest.skip(f"needs {miss}")
    res = case_module(name).run("draft")
    print(res.summary())
    assert res.rows, "a case must compare something"
    assert res.passed, "\n".join(r.line() for r in res.failures())
    return res


def test_direct_light_closed_forms():
    res = _run("direct")
    pts = [r for r in res.rows if r.label.startswith(("parallel", "perpendicular"))]
    assert len(pts) == 32
    # the draft tolerance comes from measured noise and is tighter than the final spec
    assert max(r.tol for r in pts) < 0.01


def test_sun_cosine_law():
    res = _run("sun")
    assert sum(r.mode == "rel" for r in res.rows) >= 4


def test_enclosure_flux_balance_and_radiance():
    res = _run("enclosure")
    labels = [r.label for r in res.rows]
    assert any("room average" in s for s in labels)
    assert sum("interreflected" in s for s in labels) == 5


def test_reflecting_panels_flux_balance():
    """The farm's luminaire model (issue 19): panels over 80 % of a grey box's ceiling, all
    on, every surface the same grey: the room average is the flux balance's, while the old
    rule (lamps ending the paths that reach them) read several per cent low."""
    res = _run("panels")
    new, old = res.rows
    assert new.mode == "rel" and "every surface" in new.label
    assert old.ratio < 1 - 5 * old.sigma - 0.03  # the old rule: clearly below the balance


def test_daylight_sun_patch_and_sky():
    res = _run("daylight")
    same_sky = [r for r in res.rows if "same Nishita sky" in r.label]
    assert len(same_sky) == 12 and all(r.mode == "rel" for r in same_sky)
    assert sum("sun patch" in r.label and "Cycles" in r.label for r in res.rows) >= 4


def test_bake_footprint_is_the_central_half_of_a_texel():
    """The documented bake-footprint model (measure.BAKE_FOOTPRINT): regress the bake's
    residual against the full-texel-average correction of the closed form."""
    pytest.importorskip("bpy")
    from lightloop.farm.validation import case_direct as C, measure as M, ours, scenes as S

    sc = S.reset()
    S.Sampling(samples=256, max_bounces=0).apply(sc)
    S.add_area_light("e", C.EMITTER_CENTER, *C.EMITTER_SIZE, ours.lumens_to_watts(C.PHI_LM))
    p = S.add_plane("p", res=(32, 32), **C.PARALLEL)
    S.bake_planes([p])
    lux = ours.bake_to_lux(p.values[..., 1])
    full = M.texel_average(C.reference_lux_parallel, p.center, p.U, p.V, p.res, footprint=1.0)
    cen = C.reference_lux_parallel(p.texel_centres())
    ok = p.diagonal_distance() >= 1
    x = ((full - cen) / cen)[ok]
    slope = np.polyfit(x, (lux / cen - 1)[ok], 1)[0]
    assert 0.18 < slope < 0.32     # a uniform half-width footprint gives 0.25


def test_all_visibility_off_is_dropped_from_the_bake():
    pytest.importorskip("bpy")
    from lightloop.farm.validation import scenes as S

    sc = S.reset()
    S.Sampling(samples=4).apply(sc)
    S.add_area_light("e", (0, 0, 1), 0.5, 0.5, 10.0)
    a = S.add_plane("a", (0, 0, 0), (1, 0, 0), (0, 1, 0), (4, 4))
    b = S.add_plane("b", (0, 0, 0.001), (1, 0, 0), (0, 1, 0), (4, 4))
    for f in ("visible_camera", "visible_diffuse", "visible_glossy", "visible_transmission",
              "visible_volume_scatter", "visible_shadow"):
        setattr(b.obj, f, False)
    S.bake_planes([a, b])
    assert a.values.mean() > 0.1 and b.values.max() == 0.0
