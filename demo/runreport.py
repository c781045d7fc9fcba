"""``lightloop report RUN_DIR...``: the report page for any ``lightloop simulate`` run, or several.

Everything is read from what ``simulate`` wrote (``trace.npz``, ``summary.json``,
``trace.csv``; ``scenario/spec.py``'s ``write_outputs``) and from the room bundle the
summary names (``--bundle`` when it has moved): traces of commands and readings, energy,
neighbour spreads, setpoint error, the daylight verdict (``scenario/daylight.py``), the
ceiling plan over the day, room pictures from the bundle's views (Hable's filmic curve, one
exposure for the page), false-colour luminance on one fixed log scale and isolux plans of
the floor and desk tops (EN 12464-1 figures) from its lightmaps. Several runs are shown side
by side, section by section; every picture is a PNG with its scale burnt in plus the NPZ of
its numbers, linked from the page.

Extending: a section is a :class:`Section` (an id, a title and ``render(page) -> html``);
:func:`register_section` adds one (e.g. annual heat maps) without touching the others, and
:meth:`Page.figure` / :meth:`Page.picture` write and link its files.
"""

from __future__ import annotations

import html
import json
import os
import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .. import __version__
from ..bundle import (Bundle, BundleError, UserError, atomic_write_text, load_bundle, reading_luminance,
                      sensor_models_note)
from ..pictures import bases, canvas, falsecolor, isolux, tonemap
from ..scenario.daylight import daylight_verdict
from . import images, laws, metrics, plots

MARKER = ".lightloop-report"          # marks a folder this command wrote (so it may rewrite it)
RUN_FILES = ("trace.npz", "summary.json")
#: fixed scales of every run page: two pages, two runs, two times compare colour for colour
LUMINANCE_SCALE = falsecolor.LUMINANCE_LOG
ILLUMINANCE_SCALE = falsecolor.ILLUMINANCE_LOG


class ReportError(UserError, ValueError):
    """A run folder or an output folder the report cannot use: names it and the fix."""


def esc(x: Any) -> str:
    return html.escape(str(x))


def fmt(x: Any, nd: int = 1, unit: str = "") -> str:
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "&ndash;"
    return f"{float(x):.{nd}f}{unit}"


# ---------------------------------------------------------------------------------------
# one saved run
# ---------------------------------------------------------------------------------------
@dataclass
class RunData:
    dir: Path
    label: str
    trace: dict[str, np.ndarray]
    summary: dict[str, Any]
    bundle: Bundle | None
    bundle_note: str
    verdict: Any = None
    hours: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def times(self) -> list[str]:
        return [str(t) for t in self.trace.get("times", [])]

    @property
    def n_steps(self) -> int:
        return int(len(self.trace["u"]))

    def xaxis(self) -> tuple[np.ndarray, str]:
        if self.hours.size and not np.all(np.isnan(self.hours)):
            return self.hours, "local time (h)"
        return np.asarray(self.trace.get("t_seconds", np.arange(self.n_steps)), float) / 3600.0, "hours from start"

    def window(self) -> tuple[str, str] | None:
        w = (self.summary.get("energy") or {}).get("window")
        return (str(w[0]), str(w[1])) if w else None

    def in_window(self) -> np.ndarray:
        w = self.window()
        return metrics.window_mask(self.hours, w) if w else np.ones(self.n_steps, bool)

    def picture_steps(self, k: int = 3) -> list[int]:
        """``k`` steps spread over the working window (the whole run without one)."""
        idx = np.flatnonzero(self.in_window())
        if not idx.size:
            idx = np.arange(self.n_steps)
        q = np.linspace(0.1, 0.9, k) if k > 1 else [0.5]
        return sorted({int(idx[int(round(x * (len(idx) - 1)))]) for x in q})

    def when(self, t: int) -> str:
        c = metrics.clock(self.hours[t]) if self.hours.size else ""
        return c or f"step {t}"


def _find_bundle(summary: dict, run_dir: Path, override: str | Path | None) -> tuple[Bundle | None, str]:
    if override is not None:
        try:
            return load_bundle(override), f"bundle {override} (--bundle)"
        except BundleError as e:
            raise ReportError(f"--bundle {override}: {e}") from None
    named = summary.get("bundle")
    if not named:
        return None, ("the run's room has no bundle folder (a toy room): pictures need baked "
                      "views or lightmaps")
    cands = [Path(named)]
    if not Path(named).is_absolute():
        scn = (summary.get("scenario") or {}).get("path")
        cands += [run_dir / named, run_dir.parent / named] + ([Path(scn).parent / named] if scn else [])
    for c in cands:
        if (c / "manifest.json").is_file():
            try:
                return load_bundle(c), f"bundle {c}"
            except BundleError as e:
                return None, f"its bundle {c} cannot be read ({e})"
    return None, (f"its bundle {named} is not there any more (looked in {', '.join(str(c) for c in cands)}); "
                  "pass --bundle DIR for the pictures")


def load_run_dir(path: str | Path, bundle: str | Path | None = None) -> RunData:
    """A ``lightloop simulate`` output folder, with its bundle when it can be found."""
    d = Path(path)
    if not d.is_dir():
        raise ReportError(f"{d}: no such folder; give the --out folder of 'lightloop simulate'")
    missing = [f for f in RUN_FILES if not (d / f).is_file()]
    if missing:
        raise ReportError(f"{d}: no {' or '.join(missing)} here, so this is not a 'lightloop simulate' "
                          "output folder; give the folder that simulate's --out named")
    trace = metrics.load_npz(d / "trace.npz")
    for k in ("u", "y", "power_w"):
        if k not in trace:
            raise ReportError(f"{d / 'trace.npz'}: has no array '{k}'; rerun lightloop simulate")
    summary = metrics.read_json(d / "summary.json")
    if not isinstance(summary, dict):
        raise ReportError(f"{d / 'summary.json'}: not a JSON object; rerun lightloop simulate")
    b, note = _find_bundle(summary, d, bundle)
    if b is not None and (3 * b.n_fixtures != trace["u"].shape[1] or 3 * b.n_sensors != trace["y"].shape[1]):
        b, note = None, (f"{note} has {b.n_fixtures} fixtures and {b.n_sensors} sensors, the run "
                         f"{trace['u'].shape[1] // 3} and {trace['y'].shape[1] // 3}; pass the run's "
                         "own bundle with --bundle")
    times = [str(t) for t in trace.get("times", [])]
    hours = metrics.hours_of(times) if times else np.full(len(trace["u"]), np.nan)
    name = (summary.get("scenario") or {}).get("name") or d.resolve().name
    run = RunData(d, str(name), trace, summary, b, note, hours=hours)
    run.verdict = summary.get("daylight_alone") or _verdict(run)
    return run


def _verdict(run: RunData) -> dict | None:
    """The daylight verdict of a run saved before simulate kept it (needs the bundle's D)."""
    if run.bundle is None or not run.summary.get("daylight", True) or run.bundle.n_times < run.n_steps:
        return None
    if "y_des" not in run.trace:
        return None
    en = run.summary.get("energy") or {}
    v = daylight_verdict(run.trace["y_des"], run.bundle.D[:run.n_steps], times=run.times,
                         t_seconds=run.trace.get("t_seconds"), window=en.get("window"),
                         power_w=run.trace["power_w"], full_on_w=en.get("full_on_power_w"))
    return v.to_json()


# ---------------------------------------------------------------------------------------
# the page and its sections
# ---------------------------------------------------------------------------------------
@dataclass
class Section:
    id: str
    title: str
    render: Callable[["Page"], str]


SECTIONS: list[Section] = []


def register_section(section: Section, before: str | None = None) -> None:
    """Add a section to every run page (before the section with id ``before``, else last);
    a section with the same id is replaced."""
    global SECTIONS
    SECTIONS = [s for s in SECTIONS if s.id != section.id]
    ids = [s.id for s in SECTIONS]
    SECTIONS.insert(ids.index(before) if before in ids else len(SECTIONS), section)


def section(id: str, title: str):
    def deco(fn):
        register_section(Section(id, title, fn))
        return fn
    return deco


class Page:
    """The output folder, the runs, and helpers that write a section's files."""

    def __init__(self, runs: list[RunData], out: Path):
        self.runs, self.out = runs, Path(out)
        self.files: list[str] = []
        self._exposure: float | None = None

    def rel(self, p: Path) -> str:
        return Path(os.path.relpath(Path(p).resolve(), self.out.resolve())).as_posix()

    def tag(self, i: int) -> str:
        return f"run{i + 1}"

    def figure(self, name: str, draw: Callable[[Path], None], alt: str) -> str:
        """Draw a matplotlib figure into ``plots/NAME`` and return its ``<img>``."""
        p = self.out / "plots" / name
        p.parent.mkdir(parents=True, exist_ok=True)
        draw(p)
        self.files.append(f"plots/{name}")
        return f"<img src='plots/{esc(name)}' alt='{esc(alt)}'>"

    def picture(self, name: str, png: bytes, data: dict | None, alt: str) -> str:
        """Write ``pictures/NAME.png`` (+ ``.npz``) and return the linked ``<img>``."""
        p = self.out / "pictures" / f"{name}.png"
        canvas.write_picture(p, png, data)
        self.files.append(f"pictures/{name}.png")
        link = (f"<br><a href='pictures/{esc(name)}.npz'>numbers ({esc(name)}.npz)</a>"
                if data is not None else "")
        if data is not None:
            self.files.append(f"pictures/{name}.npz")
        return f"<figure><img src='pictures/{esc(name)}.png' alt='{esc(alt)}'>{link}</figure>"

    def exposure(self, basis: bases.BasisStack, u_ref: np.ndarray) -> float:
        """One filmic exposure for every room picture on the page (the first run's mean
        working-hours commands, without daylight, at display mid-grey)."""
        if self._exposure is None:
            self._exposure = tonemap.auto_exposure(bases.compose(basis, u_ref))
        return self._exposure

    def columns(self, cells: list[str]) -> str:
        """One cell per run, side by side."""
        heads = "".join(f"<div class='col'><h4>{esc(r.label)}</h4>{c}</div>"
                        for r, c in zip(self.runs, cells))
        return f"<div class='cols'>{heads}</div>"


CSS = """
body{font-family:system-ui,sans-serif;max-width:1200px;margin:1em auto;padding:0 1em;color:#222}
h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
table{border-collapse:collapse;font-size:.85em;margin:.5em 0} td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}
th{background:#f3f3f3} td.l,th.l{text-align:left} img{max-width:100%} figure{margin:.3em 0}
.cols{display:flex;flex-wrap:wrap;gap:1em} .col{flex:1 1 340px;min-width:300px}
.note{color:#555;font-size:.9em} .verdict{background:#fff3c4;padding:.4em .7em;border-radius:6px}
"""


def _lux_per_unit(run: RunData) -> tuple[float, str]:
    if run.bundle is not None:
        return float(run.bundle.lux_per_unit), "lx"
    return 1.0, "reading units"


@section("summary", "Runs at a glance")
def sec_summary(pg: Page) -> str:
    rows = []
    for r in pg.runs:
        s, en = r.summary, r.summary.get("energy") or {}
        w = s.get("weights") or {}
        win = r.in_window()
        err = metrics.setpoint_error(r.trace["y"], r.trace["y_des"]) if "y_des" in r.trace else None
        v = r.verdict or {}
        sentence = v.get("sentence") or ("daylight alone never meets the setpoint at every sensor"
                                         if v else "&ndash;")
        rows.append(
            f"<tr><td class='l'>{esc(r.label)}</td><td class='l'>{esc(s.get('room', ''))}</td>"
            f"<td>{s.get('n_fixtures', '')}</td><td>{s.get('n_sensors', '')}</td><td>{r.n_steps}</td>"
            f"<td>{w.get('alpha_Uc', '')}/{w.get('alpha_Ub', '')}/{w.get('alpha_E', '')}</td>"
            f"<td>{fmt(en.get('mean_power_w'))}</td><td>{fmt(en.get('pct_of_full_on'))}</td>"
            f"<td>{fmt(en.get('pct_of_baseline'))}</td><td>{fmt(en.get('energy_kwh'), 3)}</td>"
            f"<td>{fmt(None if err is None else 100 * float(err[win].mean()), 2)}</td>"
            f"<td class='l'>{esc(sentence) if v.get('sentence') else sentence}</td></tr>")
    head = ("<tr><th class='l'>run</th><th class='l'>room</th><th>fixtures</th><th>sensors</th>"
            "<th>steps</th><th>aUc/aUb/aE</th><th>mean power (W)</th><th>% of fully on</th>"
            "<th>% of baseline</th><th>kWh</th><th>setpoint error (%)</th>"
            "<th class='l'>daylight alone</th></tr>")
    verdicts = "".join(f"<p class='verdict'><b>{esc(r.label)}</b>: {esc(r.verdict['sentence'])}.</p>"
                       for r in pg.runs if r.verdict and r.verdict.get("most"))
    notes = "".join(f"<li>{esc(r.label)}: {esc(r.dir)}; {esc(r.bundle_note)}"
                    + (f"; {esc(sensor_models_note(r.bundle))}" if r.bundle is not None else "")
                    + "</li>" for r in pg.runs)
    return (verdicts + f"<table>{head}{''.join(rows)}</table><p class='note'>Energy and setpoint "
            "error over each run's energy window (its working hours); setpoint error = "
            "||y - y_des|| / ||y_des|| per step, averaged. \"Daylight alone\": the working hours in "
            "which the daylight reading alone reaches the setpoint's luminance at every sensor "
            "(docs/demo.md, Daylight alone).</p><ul class='note'>" + notes + "</ul>")


@section("traces", "Commands and readings")
def sec_traces(pg: Page) -> str:
    cells = []
    for i, r in enumerate(pg.runs):
        x, xl = r.xaxis()
        lpu, unit = _lux_per_unit(r)
        lux = reading_luminance(r.trace["y"]) * lpu
        des = reading_luminance(r.trace["y_des"]) * lpu if "y_des" in r.trace else np.zeros(lux.shape[1])
        sids = [str(s) for s in r.trace.get("sensor_ids", [])]
        cells.append(pg.figure(f"{pg.tag(i)}_traces.png", lambda p, r=r, x=x, xl=xl, lux=lux, des=des, sids=sids:
                               plots.plot_run_traces(x, xl, r.trace["u"], lux, des, r.label, p, sids),
                               f"{r.label} traces"))
    return pg.columns(cells) + ("<p class='note'>Sensor illuminance = lux_per_unit x the Rec.709 "
                                "luminance of the reading (docs/bundle.md, Units).</p>")


@section("energy", "Energy, spreads and setpoint error")
def sec_energy(pg: Page) -> str:
    power, err, sb, sc = [], [], [], []
    for r in pg.runs:
        x, xl = r.xaxis()
        power.append((r.label, x, np.asarray(r.trace["power_w"], float)))
        if "y_des" in r.trace:
            err.append((r.label, x, 100 * metrics.setpoint_error(r.trace["y"], r.trace["y_des"])))
        if r.bundle is not None:
            adj = r.bundle.adjacency_index
            sb.append((r.label, x, metrics.neighbour_brightness_spread(r.trace["u"], adj)))
            sc.append((r.label, x, metrics.neighbour_colour_spread(r.trace["u"], adj)))
    h = [pg.figure("power.png", lambda p: plots.plot_runs_series(power, xl, "electrical power (W)",
                                                                 "lighting power", p), "power")]
    if err:
        h.append(pg.figure("setpoint_error.png", lambda p: plots.plot_runs_series(
            err, xl, "||y - y_des|| / ||y_des|| (%)", "setpoint error", p), "setpoint error"))
    if sb:
        h.append(pg.figure("spread_brightness.png", lambda p: plots.plot_runs_series(
            sb, xl, "sigma_b", "neighbour brightness spread (RMS over adjacent pairs)", p), "spread b"))
        h.append(pg.figure("spread_colour.png", lambda p: plots.plot_runs_series(
            sc, xl, "sigma_c", "neighbour colour spread (RMS chromatic difference)", p), "spread c"))
    else:
        h.append("<p class='note'>Neighbour spreads need the bundle's adjacency: "
                 + esc("; ".join(r.bundle_note for r in pg.runs)) + ".</p>")
    return "<div class='cols'>" + "".join(f"<div class='col'>{x}</div>" for x in h) + "</div>"


@section("plan", "The ceiling plan over the day")
def sec_plan(pg: Page) -> str:
    cells = []
    for i, r in enumerate(pg.runs):
        if r.bundle is None:
            cells.append(f"<p class='note'>No plan: {esc(r.bundle_note)}.</p>")
            continue
        b = r.bundle
        steps = r.picture_steps(6)
        pos = np.array([f.position for f in b.fixtures], float)
        size = np.array([f.size for f in b.fixtures], float)
        frames = [r.trace["u"][t] for t in steps]
        cells.append(pg.figure(f"{pg.tag(i)}_plan.png", lambda p, r=r, b=b, pos=pos, size=size, frames=frames, steps=steps:
                               plots.plot_ceiling_over_day(pos, size, b.fixture_ids, frames,
                                                           [r.when(t) for t in steps], r.label, p),
                               f"{r.label} ceiling plan"))
    return pg.columns(cells)


def _u_ref(r: RunData) -> np.ndarray:
    return np.asarray(r.trace["u"], float)[r.in_window()].mean(axis=0)


@section("room", "The room")
def sec_room(pg: Page) -> str:
    cells, ok = [], False
    for i, r in enumerate(pg.runs):
        basis = None
        why = r.bundle_note
        if r.bundle is not None:
            try:
                basis = bases.load_basis(r.bundle, "view")
                why = "" if basis is not None else "the bundle has no camera views (a room spec's [[views]])"
            except (BundleError, OSError, ImportError) as e:
                why = str(e)
        if basis is None:
            cells.append(f"<p class='note'>No room pictures: {esc(why)}; the isolux plans below come "
                         "from the lightmaps.</p>")
            continue
        ok = True
        e = pg.exposure(basis, _u_ref(r))  # set by the first run with views, kept for the page
        day = bool(r.summary.get("daylight", True))
        parts = []
        for t in r.picture_steps(3):
            img = bases.compose(basis, r.trace["u"][t], t if day else None)
            cap = (f"{r.label}, {r.when(t)} ({basis.name}, filmic, exposure {e:.3g}"
                   + (", denoised display" if basis.denoised else "") + ")")
            parts.append(pg.picture(f"{pg.tag(i)}_room_{t:03d}", canvas.png_bytes(tonemap.filmic8(img, e), cap),
                                    {"radiance": img.astype(np.float32), "unit": "W/m^2/sr (x683 = cd/m^2)",
                                     "exposure": e, "tone": "Hable filmic, white 11.2 -> 1.0, then sRGB"},
                                    cap))
        cells.append("".join(parts))
    note = ("<p class='note'>Superposition of the bundle's camera-view bases for each step's commands and "
            "daylight; Hable's filmic curve at one exposure for the whole page (docs/pictures.md), "
            "so brighter means brighter across runs and times.</p>") if ok else ""
    return pg.columns(cells) + note


@section("falsecolor", "False colour and isolux plans")
def sec_falsecolor(pg: Page) -> str:
    cells, stats_rows = [], []
    for i, r in enumerate(pg.runs):
        if r.bundle is None:
            cells.append(f"<p class='note'>No false colour: {esc(r.bundle_note)}.</p>")
            continue
        b, day, parts = r.bundle, bool(r.summary.get("daylight", True)), []
        steps = r.picture_steps(3)
        try:
            view = bases.load_basis(b, "view", denoised=False)
        except (BundleError, OSError, ImportError) as e:
            view, parts = None, [f"<p class='note'>Views unreadable: {esc(e)}</p>"]
        for t in steps if view is not None else []:
            fc = falsecolor.render_falsecolor(b, r.trace["u"][t], t if day else None, kind="view",
                                              scale=LUMINANCE_SCALE, caption=f"{r.label}, {r.when(t)}: luminance")
            parts.append(pg.picture(f"{pg.tag(i)}_luminance_{t:03d}", fc.png(),
                                    {"values": fc.values.astype(np.float32), "unit": "cd/m^2",
                                     "edges": fc.scale.edges}, f"{r.label} luminance"))
        plan, why = images.plan_faces(b)
        atlas = None
        if plan is not None:
            try:
                atlas = bases.load_basis(b, "lightmap", denoised=False)
            except (BundleError, OSError, ImportError) as e:
                why = str(e)
        if atlas is None or atlas.stride != 1:
            parts.append(f"<p class='note'>No isolux plan: {esc(why or 'the atlas is too large to map whole')}.</p>")
        else:
            for t in steps:
                g = images.floor_plan(b, atlas, plan, r.trace["u"][t], t if day else None)
                ip = isolux.isolux_plan(g, marks=images.plan_marks(b, plan), scale=ILLUMINANCE_SCALE,
                                        title=f"{r.label}, {r.when(t)}")
                name = f"{pg.tag(i)}_isolux_{t:03d}"
                ip.write(pg.out / "pictures" / f"{name}.png")
                pg.files += [f"pictures/{name}.png", f"pictures/{name}.npz"]
                parts.append(f"<figure><img src='pictures/{name}.png' alt='{esc(r.label)} isolux'>"
                             f"<br><a href='pictures/{name}.npz'>numbers ({name}.npz)</a></figure>")
                st = ip.stats
                stats_rows.append(f"<tr><td class='l'>{esc(r.label)}</td><td>{esc(r.when(t))}</td>"
                                  f"<td>{st.Emin:.0f}</td><td>{st.Emean:.0f}</td><td>{st.Emax:.0f}</td>"
                                  f"<td>{st.U0:.2f}</td></tr>")
        cells.append("".join(parts))
    table = ("<table><tr><th class='l'>run</th><th>time</th><th>Emin (lx)</th><th>Emean (lx)</th>"
             "<th>Emax (lx)</th><th>U0 = Emin/Emean</th></tr>" + "".join(stats_rows) + "</table>"
             if stats_rows else "")
    return (pg.columns(cells) + table + "<p class='note'>Luminance (cd/m^2) from the camera views, "
            f"{esc(LUMINANCE_SCALE.describe())}; illuminance on the floor and desk tops from the "
            f"lightmaps, {esc(ILLUMINANCE_SCALE.describe())}, isolines at EN 12464-1's steps; "
            "U0 over the floor less a 0.5 m wall band (EN 12464-1). Both from the raw bases "
            "(draft bakes are noisy per pixel). Each picture's numbers are in the NPZ beside it.</p>")


@section("laws", "The paper's law and the accelerated one")
def sec_laws(pg: Page) -> str:
    """Both feedback laws on each run's own problem against each step's optimum
    (:mod:`.laws`): the demo's runs bring ``laws.json``; otherwise it is computed once here
    and kept in this report's folder."""
    out = []
    for i, r in enumerate(pg.runs):
        d = laws.load_laws(r.dir) or laws.load_laws(pg.out / f"{pg.tag(i)}_laws")
        if d is None and r.bundle is not None and "J" in r.trace and "weights" in r.trace:
            try:
                d = laws.compare_run_laws(r.bundle, r.summary, r.trace,
                                          run_dir=_mkdir(pg.out / f"{pg.tag(i)}_laws"))
                pg.files.append(f"{pg.tag(i)}_laws/{laws.FILE}")
            except (ValueError, np.linalg.LinAlgError) as e:
                out.append(f"<p class='note'>{esc(r.label)}: not compared ({esc(e)}).</p>")
                continue
        if d is None:
            out.append(f"<p class='note'>{esc(r.label)}: not compared: {esc(r.bundle_note)}.</p>")
        else:
            out.append(laws.laws_html(d, r.label))
    return "".join(out)


def _mkdir(p: Path) -> Path:
    p.mkdir(parents=True, exist_ok=True)
    return p


@section("files", "Files")
def sec_files(pg: Page) -> str:
    li = []
    for r in pg.runs:
        links = " ".join(f"<a href='{esc(pg.rel(r.dir / f))}'>{f}</a>"
                         for f in ("trace.csv", "summary.json", "trace.npz") if (r.dir / f).is_file())
        li.append(f"<li>{esc(r.label)}: {links}</li>")
    return "<ul>" + "".join(li) + "</ul>"


# ---------------------------------------------------------------------------------------
# building the page
# ---------------------------------------------------------------------------------------
def _check_out(out: Path, runs: list[RunData], force: bool) -> None:
    if (out / "manifest.json").exists():
        raise ReportError(f"--out {out}: is a bundle; nothing but the farm writes inside a bundle, "
                          "choose another folder")
    if out.exists() and not out.is_dir():
        raise ReportError(f"--out {out}: exists and is not a folder; choose a folder for the report")
    if (out / "index.html").exists() and not (out / MARKER).exists() and not force:
        raise ReportError(f"--out {out}: holds an index.html this command did not write; choose "
                          "another folder, or pass --force to replace it")
    for r in runs:
        if out.resolve() == r.dir.resolve():
            raise ReportError(f"--out {out}: is the run folder itself; the report goes in a folder "
                              "of its own (default RUN_DIR/report)")


def build_run_report(run_dirs: list[str | Path], out: str | Path | None = None, *,
                     bundle: str | Path | None = None, force: bool = False) -> Path:
    """Write the report of the runs in ``run_dirs`` into ``out`` (default: the first run's
    ``report/`` folder); returns the path of ``index.html``."""
    if not run_dirs:
        raise ReportError("give at least one run folder (the --out of lightloop simulate)")
    runs = [load_run_dir(d, bundle) for d in run_dirs]
    labels = [r.label for r in runs]
    for i, r in enumerate(runs):  # two runs of one scenario: tell them apart by folder
        if labels.count(r.label) > 1:
            r.label = f"{r.label} ({r.dir.name})"
    out = Path(out) if out is not None else runs[0].dir / "report"
    _check_out(out, runs, force)
    out.mkdir(parents=True, exist_ok=True)
    pg = Page(runs, out)
    body = []
    for s in SECTIONS:
        body.append(f"<h2 id='{esc(s.id)}'>{esc(s.title)}</h2>\n{s.render(pg)}")
    toc = " | ".join(f"<a href='#{esc(s.id)}'>{esc(s.title)}</a>" for s in SECTIONS)
    cmd = "lightloop report " + " ".join(shlex.quote(str(r.dir)) for r in runs)
    title = "lightloop report: " + ", ".join(r.label for r in runs)
    text = (f"<!doctype html><html lang='en'><head><meta charset='utf-8'><link rel=\"icon\" href=\"data:,\"><title>{esc(title)}</title>"
            f"<style>{CSS}</style></head><body><h1>{esc(title)}</h1>"
            f"<p class='note'>Rebuild: <code>{esc(cmd)}</code> (lightloop {esc(__version__)}). "
            f"Every figure is computed from the run folders and their bundles.</p><p>{toc}</p>\n"
            + "\n".join(body) + "\n</body></html>\n")
    atomic_write_text(out / "index.html", text)
    atomic_write_text(out / MARKER, json.dumps({"runs": [str(r.dir) for r in runs],
                                                "files": pg.files}, indent=1))
    return out / "index.html"
