"""The demo's "annual" section: a year in a room under the default weather, and its report part.

:func:`run_annual_demo` runs ``scenario.annual.run_annual`` on the demo's conference-60 (its
spec bakes sky-patch and sun-patch daylight coefficients and the default workplane grid,
``[daylight] weather = "default"``, docs/farm.md) under pvlib's bundled Greensboro TMY3 (the
offline default), with the paper's recommended weights (Exp-1e, aUc = 1, aUb = 0.001), the
two reference strategies and the weight sweep, and saves everything under
``out/runs/annual`` (``summary.json``, ``monthly.csv``, ``hourly.npz``, the plots). A room
without coefficients (an injected bundle, as the tests use) is replaced by the analytic
window room (``window-toy`` 4 x 3, ``climate.analytic``: closed-form coefficients, no bake),
and the report says which room the year ran in. :func:`section_html` turns the saved run
into the report's section (numbers recomputed from ``summary.json``; plots copied next to
the report).
"""

from __future__ import annotations

import html
import json
import time
from pathlib import Path
from typing import Any, Callable

from ..bundle import Bundle, BundleError, atomic_write_bytes
from ..climate.weather import read_weather
from ..controller.core import Weights
from ..scenario.annual import AnnualSettings, run_annual, toy_annual_bundle, write_annual
from .annual_hours import hour_pictures, load_hours, patch_bases_note

ROOM_NAME = "conference-60"                 # the demo's room for the year (its coefficients)
ROOM = (4, 3)                               # the analytic stand-in's fixtures, nx x ny
WEIGHTS = Weights(1.0, 0.001, 0.0)        # the paper's recommended design (Exp-1e, aUb = 0.001)
PLOTS = ("monthly_energy", "heatmap_daylight_share", "heatmap_power", "workplane_map", "sweep")
TITLE = "A year in the room: annual energy, daylight metrics, reference strategies"


def room_note(b: Bundle) -> str:
    """What the year's room is, in one phrase for the report."""
    wp = b.daylight.workplane if b.daylight is not None else None
    grid = (f", a workplane grid of {wp.n_points} points at {wp.height_m:g} m, {wp.spacing_m:g} m "
            "apart" if wp is not None else ", no workplane grid")
    if b.extra.get("farm"):
        return (f"the built-in {b.room}, baked by the farm: daylight coefficients per Reinhart "
                f"MF:{b.daylight.sky_mf} sky patch and MF:{b.daylight.sun_mf} sun patch, "
                f"interreflection included{grid}")
    return ("analytic window room (climate.analytic): closed-form daylight coefficients, no "
            f"interreflection, no bake{grid}")


def run_annual_demo(out_dir: Path, *, bundle: Bundle | None = None,
                    progress: Callable[[str], None] = print, sweep: bool = True) -> str:
    """Run the year and save it in ``out_dir``; returns the one-line status. ``bundle``: the
    demo's room when it carries daylight coefficients (the built-in conference-60 does);
    otherwise (an injected room without them) the analytic window room stands in, and the
    report says which room it was."""
    t0 = time.perf_counter()
    w = read_weather()
    if bundle is not None and bundle.daylight is not None:
        b = bundle
        progress(f"  annual: {b.room} (baked coefficients), weather {w.identity()['source']} "
                 f"({w.site.name})")
    else:
        progress(f"  annual: window room {ROOM[0]}x{ROOM[1]}"
                 + (f" ({bundle.room} has no daylight coefficients)" if bundle is not None else "")
                 + f", weather {w.identity()['source']} ({w.site.name})")
        b = toy_annual_bundle(*ROOM, weather=w)
    res = run_annual(b, weather=w, settings=AnnualSettings(sweep=sweep), weights=WEIGHTS,
                     progress=progress)
    hours = {"note": patch_bases_note(b)}
    if not hours["note"]:                     # the room at chosen hours (per-patch bases)
        t1 = time.perf_counter()
        try:
            recs = hour_pictures(res, b, Path(out_dir) / "hours")
        except (BundleError, OSError) as e:   # a listed basis missing: the numbers still stand
            hours = {"note": f"the pictures failed: {e}"}
            progress(f"  annual: no pictures of hours ({e})")
        else:
            hours = {"pictures": [r["key"] for r in recs], "seconds": round(time.perf_counter() - t1, 1)}
            progress(f"  annual: pictures of {len(recs)} hours ({hours['seconds']} s)")
    res.summary["demo"] = {"seconds": round(time.perf_counter() - t0, 1), "room_note": room_note(b),
                           "hours": hours}
    write_annual(res, out_dir)
    s = res.summary
    return (f"law {s['strategies']['law']['energy_kwh']:.0f} kWh/yr, "
            f"{100 * s['savings'].get('law_vs_fixed', float('nan')):.0f} % below fixed output, "
            f"{100 * s['savings'].get('law_vs_harvesting', float('nan')):.0f} % below the dimmer")


def load_annual(out_dir: Path) -> dict[str, Any] | None:
    p = Path(out_dir) / "summary.json"
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _f(x, nd=1, pct=False):
    if x is None:
        return "&ndash;"
    return f"{100 * x:.{nd}f} %" if pct else f"{x:.{nd}f}"


def section_html(out_dir: Path, report_dir: Path, *, heading: bool = True) -> tuple[str, str, str]:
    """(HTML of the section, status, key figure) from the saved run in ``out_dir``; the
    plots are copied into ``report_dir`` (``annual_<name>.png``). ``heading=False`` leaves
    the ``<h2>`` to the caller (the report's own section heading and status badge)."""
    s = load_annual(out_dir)
    head = f"<h2 id='annual'>{html.escape(TITLE)}</h2>" if heading else ""
    if s is None:
        return head + "<p class='note'>Not run yet (<code>lightloop demo --only annual</code>).</p>", \
            "pending", ""
    imgs = []
    for name in PLOTS:
        src = Path(out_dir) / f"{name}.png"
        if src.is_file():
            atomic_write_bytes(Path(report_dir) / f"annual_{name}.png", src.read_bytes())
            imgs.append(f"<img src='annual_{name}.png' alt='{name}'>")
    st = s["strategies"]
    rows = "".join(
        f"<tr><td class='l'>{html.escape(k)}</td><td>{_f(v['energy_kwh'])}</td>"
        f"<td>{_f(v['energy_kwh_m2'], 2)}</td><td>{_f(v['hours_below_setpoint_mean'], 0)}</td>"
        f"<td>{v['hours_below_setpoint_max']}</td><td>{_f(v.get('shortfall_when_below_mean'), 1, True)}</td>"
        f"<td>{_f(v.get('workplane_target_met_mean'), 0, True)}</td></tr>"
        for k, v in st.items())
    sav = s["savings"]
    wp = s.get("workplane") or {}
    w = s["weather"]
    note = (f"<p class='note'>Room: {html.escape(s['room'])} &mdash; "
            f"{html.escape(s.get('demo', {}).get('room_note', ''))}. Weather: "
            f"{html.escape(w['source'])} ({html.escape(w['site']['name'])}, pvlib's bundled TMY3, "
            f"sha256 {w['sha256'][:12]}&hellip;), {s['schedule']['occupied_hours']} occupied hours "
            f"({', '.join(s['schedule']['days'])} {'-'.join(s['schedule']['hours'])} standard time). "
            f"Sky: Perez all-weather, Reinhart MF:{s['sky']['mf']} ({s['sky']['patches']} patches), "
            f"sun in {s['sky']['sun_patches']} MF:{s['sky']['sun_mf']} sun patches (mean "
            f"{_f(s['sky']['sun_error_deg_mean'], 2)} deg from the sun). Law: aUc "
            f"{s['controller']['weights']['alpha_Uc']:g}, aUb {s['controller']['weights']['alpha_Ub']:g}, "
            f"aE {s['controller']['weights']['alpha_E']:g}, {s['controller']['iterations']} iterations "
            f"per hour. {s.get('demo', {}).get('seconds', '')} s.</p>")
    table = ("<table><tr><th class='l'>strategy</th><th>kWh/yr</th><th>kWh/m&sup2;</th>"
             "<th>hours below setpoint (mean per sensor)</th><th>(worst sensor)</th>"
             "<th>mean shortfall then</th>"
             f"<th>workplane points at their design level</th></tr>{rows}</table>")
    savings = ("<p class='note'>An hour is below the setpoint when a sensor's photopic reading is "
               "more than 2 % under its setpoint's. The law minimises the summed squared error of "
               "all sensors, so where the window row is over-lit by daylight it dims the fixtures "
               "that also light that row, leaving the back of the room a little under; the dimmer "
               "holds every sensor at or above its setpoint and spends more.</p>"
               "<p>Savings: law vs fixed output " + _f(sav.get("law_vs_fixed"), 1, True)
               + ", law vs the harvesting dimmer " + _f(sav.get("law_vs_harvesting"), 1, True)
               + ", dimmer vs fixed " + _f(sav.get("harvesting_vs_fixed"), 1, True) + ".</p>")
    metrics = (f"<p>Workplane ({wp.get('points')} points, 0.6 m grid at 0.76 m; IES LM-83 hours): "
               f"sDA<sub>300/50%</sub> {_f(wp.get('sDA_300_50'), 0, True)} (no shades modelled), "
               f"ASE<sub>1000,250h</sub> {_f(wp.get('ASE_1000_250h'), 0, True)} (direct sun only), "
               f"mean DA<sub>300</sub> {_f(wp.get('DA_300_mean'), 0, True)}; UDI "
               + ", ".join(f"{k} {_f(v, 0, True)}" for k, v in (wp.get("UDI_mean") or {}).items())
               + ".</p>") if wp else ""
    pics = _hours_html(s, Path(out_dir), Path(report_dir))
    figure = (f"law {_f(st['law']['energy_kwh'], 0)} kWh/yr = {_f(sav.get('law_vs_fixed'), 0, True)} "
              f"saved vs fixed, {_f(sav.get('law_vs_harvesting'), 0, True)} vs dimmer; "
              f"sDA {_f(wp.get('sDA_300_50'), 0, True)}, ASE {_f(wp.get('ASE_1000_250h'), 0, True)}"
              if "law" in st else "")
    return "\n".join([head, note, table, savings, metrics] + imgs + [pics]), "done", figure


def _hours_html(s: dict[str, Any], out_dir: Path, report_dir: Path) -> str:
    """The room at the chosen hours (copied next to the report), or why there are none."""
    h = (s.get("demo") or {}).get("hours") or {}
    recs = load_hours(out_dir / "hours") if h.get("pictures") else None
    if not recs:
        why = h.get("note") or "not pictured in this run"
        return f"<h3>The room at four hours of the year</h3><p class='note'>No pictures: {html.escape(why)}.</p>"
    figs = []
    for r in recs:
        for kind in ("view", "plan"):
            if r.get(kind):
                src = out_dir / "hours" / r[kind]
                if src.is_file():
                    atomic_write_bytes(report_dir / f"annual_{r[kind]}", src.read_bytes())
                    figs.append(f"<figure><img src='annual_{r[kind]}' alt='{html.escape(r['key'])} "
                                f"{kind}'><figcaption>{html.escape(r['what'])}: "
                                f"{html.escape(r['caption'])}</figcaption></figure>")
    return ("<h3>The room at four hours of the year</h3><p class='note'>Each picture is the "
            "weighted sum of the bundle's per-patch bases with that hour's sky-patch luminances "
            "and sun (the weights the controller's daylight uses), plus the fixtures at the law's "
            "commands for that hour; camera view in Hable's filmic curve at the setpoint room's "
            "exposure, floor plan in lux (docs/pictures.md, \"Any hour of a year\").</p>"
            + "".join(figs))


__all__ = ["ROOM", "WEIGHTS", "TITLE", "run_annual_demo", "load_annual", "section_html"]
