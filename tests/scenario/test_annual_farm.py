"""A farm-baked room through a year (issue 16): ``tiny`` with the default weather bakes its
sensors' and its workplane grid's daylight coefficients (bundle version 2), and
``lightloop annual`` gives the workplane's annual metrics on it. The workplane rows are
checked against physics the farm does not use: a uniform sky through the window, direct
light alone, is a closed form (the window's configuration factor from each point), and the
room's white walls and ceiling can only add to it; direct sun alone is at most all of it;
each fixture lights the point below it most; and Radiance's two-phase method (rfluxmtx on
the same room exported, interreflection included) gives the same coefficients."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.bpy
pytest.importorskip("bpy")

from lightloop import cli  # noqa: E402
from lightloop.bundle import load_bundle  # noqa: E402
from lightloop.farm import bake  # noqa: E402
from lightloop.farm.roomspec import load_room  # noqa: E402
from lightloop.farm.validation.closed_forms import F_polygon  # noqa: E402


@pytest.fixture(scope="module")
def baked(tmp_path_factory):
    d = tmp_path_factory.mktemp("tinyw")
    text = Path(load_room("tiny").source).read_text()
    assert "\ncount = 2\n" in text
    spec = d / "tinyw.toml"
    # no ground outside: the Radiance export below has none (the ground patch is then the
    # ground's glow, in both)
    spec.write_text(text.replace("\ncount = 2\n", '\ncount = 2\nweather = "default"\nground = false\n'))
    data = tomllib.loads(spec.read_text())
    path = bake(spec, d / "b", quality="draft", workers=2, progress=False)
    return load_bundle(path), data


def test_the_bundle_carries_the_default_workplane_grid(baked):
    b, data = baked
    wp = b.daylight.workplane
    W, L, _ = data["room"]["size"]
    assert wp is not None and wp.height_m == 0.76 and wp.spacing_m == 0.6
    G = int(W // 0.6) * int(L // 0.6)
    assert wp.points.shape == (G, 3)
    P, S, N = b.daylight.n_patches, b.daylight.n_suns, b.n_fixtures
    assert wp.D_patch.shape == (P, 3 * G) and wp.D_sun.shape == (S, 3 * G)
    assert wp.D_sun_direct.shape == (S, 3 * G) and wp.C.shape == (3 * G, 3 * N)


def test_a_uniform_sky_gives_at_least_the_windows_closed_form(baked):
    """Unit radiance from every sky patch: the direct part through the window (tau x pi x
    the window's configuration factor from the upward point) is a lower bound, and the
    interreflection of a small white room adds less than the direct part itself."""
    b, data = baked
    wp = b.daylight.workplane
    w = data["windows"][0]
    assert w["wall"] == "+x"
    W = data["room"]["size"][0]
    (c, z), (sw, sh) = w["center"], w["size"]
    verts = [(W, c - sw / 2, z - sh / 2), (W, c + sw / 2, z - sh / 2),
             (W, c + sw / 2, z + sh / 2), (W, c - sw / 2, z + sh / 2)]
    raw = wp.D_patch[1:, 1::3].sum(axis=0) * b.lux_per_unit / 683.0       # W/m^2, green
    for g, p in enumerate(wp.points):
        direct = w["transmittance"] * math.pi * F_polygon(p, (0.0, 0.0, 1.0), verts)
        assert raw[g] >= 0.97 * direct, (g, raw[g], direct)
        assert raw[g] <= 2.5 * direct + 0.02 * raw.max(), (g, raw[g], direct)


def test_direct_sun_is_at_most_all_of_the_sun_and_fixtures_light_the_point_below(baked):
    b, _ = baked
    wp = b.daylight.workplane
    tot, direct = wp.D_sun[:, 1::3], wp.D_sun_direct[:, 1::3]
    assert np.all(direct <= tot + 0.03 * tot.max())
    lit = tot.max(axis=1) > 0.05 * tot.max()
    assert lit.sum() > 10 and np.mean(direct[lit] < tot[lit]) > 0.9     # reflections add
    Cg = wp.C[1::3, 1::3]                                                # (G, N) green
    for n, f in enumerate(b.fixtures):
        d = np.hypot(*(wp.points[:, :2] - np.asarray(f.position[:2])).T)
        assert int(np.argmax(Cg[:, n])) == int(np.argmin(d))


def test_lightloop_annual_on_the_baked_room_reports_the_workplane_metrics(baked, tmp_path):
    b, _ = baked
    scn = tmp_path / "year.toml"
    scn.write_text(f'bundle = "{b.path}"\n[weights]\nalpha_Uc = 1.0\nalpha_Ub = 0.001\n'
                   '[annual]\nsweep = false\n')
    assert cli.main(["annual", str(scn), "--out", str(tmp_path / "out"), "-q"]) == 0
    import json

    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    m = s["workplane"]
    assert m["points"] == b.daylight.workplane.n_points
    assert 0.0 <= m["sDA_300_50"] <= 1.0 and 0.0 <= m["ASE_1000_250h"] <= 1.0
    law, fixed = s["strategies"]["law"], s["strategies"]["fixed"]
    assert law["energy_kwh"] < fixed["energy_kwh"]


def test_the_workplane_coefficients_match_rfluxmtx_on_the_exported_room(baked, tmp_path):
    """The farm's room exported to Radiance without its emitters (the daylight bases' own
    panel model: lamps off and transparent, the diffusers behind them reflect), rfluxmtx
    with Reinhart MF:1 and ground senders at the workplane points (-ab 5): per point the
    uniform sky (the sum over patches) and, patch by patch, the bright coefficients agree
    within the two Monte Carlo estimates' measured spread (docs/validation.md)."""
    import json
    import os
    import subprocess

    import bpy

    pr = pytest.importorskip("pyradiance")
    from lightloop.farm.validation.radiance_room import export_scene

    b, _ = baked
    farm = Path(str(b.path) + ".farm")
    bpy.ops.wm.open_mainfile(filepath=str(farm / "room.blend"))
    room = json.loads((farm / "room.json").read_text())
    (tmp_path / "room.rad").write_text(export_scene(bpy.context.scene, room, lamps="none"))
    (tmp_path / "sky.rad").write_text(
        "#@rfluxmtx h=u u=Y\nvoid glow groundglow\n0\n0\n4 1 1 1 0\n\n"
        "groundglow source ground\n0\n0\n4 0 0 -1 180\n\n"
        "#@rfluxmtx h=r1 u=Y\nvoid glow skyglow\n0\n0\n4 1 1 1 0\n\n"
        "skyglow source skydome\n0\n0\n4 0 0 1 180\n")
    wp = b.daylight.workplane
    env = dict(os.environ, RAYPATH=str(pr.BINPATH.parent / "lib"),
               PATH=str(pr.BINPATH) + os.pathsep + os.environ.get("PATH", ""))
    out = subprocess.run([str(pr.BINPATH / "rfluxmtx"), "-I+", "-ab", "5", "-ad", "50000", "-lw",
                          "1e-6", "-", "sky.rad", "room.rad"],
                         input="\n".join(f"{x} {y} {z} 0 0 1" for x, y, z in wp.points),
                         capture_output=True, text=True, env=env, cwd=tmp_path, check=True).stdout
    rad = np.array(out.split("\n\n", 1)[1].split(), float).reshape(wp.n_points, -1, 3)[:, :, 1].T
    ours = wp.D_patch[:, 1::3] * b.lux_per_unit / 683.0                   # W/m^2 per W/m^2/sr
    assert rad.shape == ours.shape == (b.daylight.n_patches, wp.n_points)
    ratio = ours.sum(axis=0) / rad.sum(axis=0)
    assert np.median(np.abs(ratio - 1)) < 0.03 and np.all(np.abs(ratio - 1) < 0.12), ratio
    big = rad > 0.05 * rad.max()
    assert big.sum() > 50 and np.median(np.abs(ours[big] / rad[big] - 1)) < 0.06


def test_the_patch_sky_against_each_hours_continuous_sky(baked):
    """The discretisation error of the patch sky in a Cycles room (docs/validation.md): the
    bake's own sky-patch task reads the sensors and workplane points under each picked
    hour's *continuous* Perez sky (clear, intermediate, overcast; low and high sun) as the
    World, against ``(sky[t] / 683) D_patch``. A uniform sky (Perez with a = ... = e = 0)
    has no discretisation error at all, so it measures the two estimates' noise and any
    difference between a World render and a patch sum; the hours may differ by more (the
    circumsolar peak inside its patch), and are held to the bounds measured for MF:1."""
    from lightloop.climate.sky import annual_sky
    from lightloop.climate.weather import read_weather
    from lightloop.farm.validation.sky_hours import hour_sky, pick_hours, read_hours, sky_task

    b, _ = baked
    task = sky_task(Path(b.path).parent / "tinyw.toml", b.path)
    north = task["params"]["north_deg"]
    asky = annual_sky(read_weather(), mf=b.daylight.sky_mf)
    hours = pick_hours(asky)
    assert len(hours) >= 5
    uniform = {"coefficients": [0.0] * 5, "sun_room": [0.0, 0.0, 1.0], "scale": 1.0,
               "ground": 1.0}
    rows = read_hours(task, [uniform] + [hour_sky(asky, t, north) for t in hours])
    wp = b.daylight.workplane
    D = np.hstack([b.daylight.D_patch, wp.D_patch]) * b.lux_per_unit / 683.0  # raw, per W/m^2/sr
    assert rows.shape[1] == D.shape[1]
    green = slice(1, None, 3)
    lit = D[:, green].sum(axis=0) > 0.05 * D[:, green].sum(axis=0).max()
    ratio_u = rows[0, green][lit] / D[:, green].sum(axis=0)[lit]
    assert np.median(np.abs(ratio_u - 1)) < 0.03 and np.all(np.abs(ratio_u - 1) < 0.12), ratio_u
    ours = (asky.sky[hours] / 683.0) @ D                                   # (H, 3S) raw
    ratio = rows[1:, green][:, lit] / ours[:, green][:, lit]
    room = rows[1:, green][:, lit].sum(axis=1) / ours[:, green][:, lit].sum(axis=1)
    print("uniform: median |r-1|", np.median(np.abs(ratio_u - 1)), "max", np.abs(ratio_u - 1).max())
    for h, t in enumerate(hours):
        print(asky.times[t], f"eps {asky.condition.epsilon[t]:.2f} el {asky.sun_elevation_deg[t]:.0f}",
              f"room {room[h]:.4f} median |r-1| {np.median(np.abs(ratio[h] - 1)):.4f} "
              f"max {np.abs(ratio[h] - 1).max():.4f}")
    # measured (docs/validation.md): room totals 0.6-3.2 % above the patch sky, per-point
    # medians 1.4-3.9 %, single points up to 11 % (the uniform sky's noise: 1.3 %, 3.4 %)
    assert np.all(np.abs(room - 1) < 0.05), room
    assert np.all(np.median(np.abs(ratio - 1), axis=1) < 0.06), ratio
    assert np.all(np.abs(ratio - 1) < 0.2), ratio
