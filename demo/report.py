"""The HTML report, ``out/report/index.html``, rebuilt from the saved runs alone.

Every number and figure on the page is computed here from ``out/runs/**`` (trace.npz,
demo.npz, sweep.npz, meta.json) with :mod:`.metrics`; nothing is carried over from the run in
memory, so ``lightloop report --out out`` reproduces the page exactly. The demo calls
:func:`build_report` at the start (every section "pending") and after each experiment; the
page is written atomically, so a browser never sees half a file.

Each section has a status line (pending / running / done / skipped / failed / not run)
from ``out/demo_state.json``; without that file a section is "done" when its runs exist.
"""

from __future__ import annotations

import html
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..bundle import BundleError, atomic_write_text, load_bundle, reading_luminance, sensor_models_note
from ..pictures import bases, falsecolor, isolux
from ..scenario.daylight import daylight_verdict
from . import experiments as X
from ..bench.leaderboard import kpi_table, runs_from_json
from . import annual, bench, images, laws, metrics, plots
from .shade import SHADE_A_UB, load_shade, shade_objectives
from .state import load_state
from .sweep import load_sweep, sweep_objectives

W = X.ENERGY_WINDOW


def esc(x: Any) -> str:
    return html.escape(str(x))


def fmt(x: float | None, nd: int = 0, unit: str = "") -> str:
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "&ndash;"
    return f"{x:.{nd}f}{unit}"


# ---------------------------------------------------------------------------------------
# numbers, all from saved runs
# ---------------------------------------------------------------------------------------
def load_runs(out: Path) -> dict[str, metrics.Run]:
    runs = {}
    for e in X.EXPERIMENTS:
        r = metrics.load_run(out / "runs" / e.key)
        if r is not None:
            runs[e.key] = r
    return runs


def energy_rows(keys: list[str], runs: dict[str, metrics.Run]) -> list[dict[str, Any]]:
    """One row per run: ours and the paper's energy figures plus uniformity and error."""
    rows = []
    for k in keys:
        if k not in runs:
            continue
        e, r = X.BY_KEY[k], runs[k]
        fig = metrics.run_figures(r, W)
        row: dict[str, Any] = {"key": k, "label": k, "title": e.title, "weights": e.weights,
                               "daylight": e.daylight, **fig}
        base = runs.get(e.baseline) if e.baseline else None
        row["pct_baseline"] = metrics.pct_of(r, base, W) if base is not None else None
        other = runs.get(e.other_baseline) if e.other_baseline else None
        row["pct_other"] = metrics.pct_of(r, other, W) if other is not None else None
        row["paper"] = dict(e.paper)
        row["darkest_label"] = darkest_label(r, fig["darkest"])
        row["daylight_alone"] = run_verdict(r) if e.daylight else None
        rows.append(row)
    return rows


def run_verdict(run: metrics.Run):
    """``scenario.daylight.daylight_verdict`` of a demo run (its saved daylight ``d``)."""
    d = run.demo.get("d")
    if d is None or not np.size(d) or "y_des" not in run.demo:
        return None
    return daylight_verdict(run.demo["y_des"], d, times=[str(t) for t in run.trace.get("times", [])],
                            t_seconds=run.trace.get("t_seconds"), window=W,
                            power_w=run.trace["power_w"], full_on_w=float(run.demo["full_on_w"]))


def verdict_cell(v) -> str:
    """``"3 of 12 h"`` (+ ``", lights off"``) for the energy tables."""
    if v is None:
        return "&ndash;"
    if not v.steps_above:
        return "0 h"
    off = v.lights_pct_when_above is not None and v.lights_pct_when_above <= 1.0
    return (f"{v.hours_above:.0f} of {v.working_hours:.0f} h" + (", lights off" if off else "")
            + (" <b>(most)</b>" if v.most else ""))


def darkest_label(run: metrics.Run, dk: dict[str, Any] | None) -> str:
    """``"51 % (S60, 10:00)"``: the darkest sensor's share of its setpoint illuminance."""
    if dk is None:
        return "n/a"
    ids = run.meta.get("sensor_ids") or []
    sid = ids[dk["sensor"]] if dk["sensor"] < len(ids) else f"sensor {dk['sensor'] + 1}"
    when = f", {metrics.clock(dk['hour'])}" if math.isfinite(dk["hour"]) else ""
    return f"{100 * dk['fraction']:.0f} % ({sid}{when})"


def setpoint_lux(run: metrics.Run) -> str:
    """``". Setpoint illuminance at the sensors: median 180 lux (120-260)"`` from the run's
    ``y_des`` and its bundle's ``lux_per_unit``; empty when the run does not record it."""
    lpu = run.meta.get("lux_per_unit")
    if not lpu:
        return ""
    E = reading_luminance(run.demo["y_des"]) * float(lpu)
    return (f". {run.key}'s setpoint illuminance at the sensors: median {np.median(E):.0f} lux "
            f"({E.min():.0f}-{E.max():.0f} lux)")


def brightness_at(run: metrics.Run, n: int, hour: float) -> float | None:
    t = metrics.nearest_step(run.hours, hour)
    if t is None:
        return None
    return float(metrics.brightness(run.trace["u"][t])[n])


def exp1_findings(runs: dict[str, metrics.Run]) -> list[tuple[str, bool]]:
    """The paper's qualitative findings, each checked on our traces: (sentence, holds)."""
    f: list[tuple[str, bool]] = []
    g = {k: metrics.run_figures(r, W) for k, r in runs.items()}
    if "exp1a" in g:
        err = g["exp1a"]["final_setpoint_error"]
        f.append((f"Without daylight the controller reaches the setpoint (Exp-1a): final relative "
                  f"error {100 * err:.2f} %.", err < 0.02))
    if "exp1a" in runs and "exp1b" in runs:
        p = metrics.pct_of(runs["exp1b"], runs["exp1a"], W)
        f.append((f"An energy weight dims the room: Exp-1b uses {p:.1f} % of Exp-1a "
                  f"(paper 78 %), at a setpoint error of {100 * g['exp1b']['final_setpoint_error']:.1f} %.",
                  p < 100))
    if "exp1e-0.001" in runs and "exp1f" in runs and "exp1a" in runs:
        pe = metrics.pct_of(runs["exp1e-0.001"], runs["exp1a"], W)
        pf = metrics.pct_of(runs["exp1f"], runs["exp1a"], W)
        f.append((f"With daylight too, energy falls with aE: Exp-1f {pf:.1f} % vs Exp-1e(aUb=0.001) "
                  f"{pe:.1f} % of Exp-1a (paper 63 % vs 79 %).", pf < pe))
    if "exp1c" in g and "exp1d" in g:
        c, d = g["exp1c"]["colour_spread"], g["exp1d"]["colour_spread"]
        f.append((f"With daylight and no uniformity weight the fixtures' colours scatter "
                  f"(Exp-1c neighbour colour spread {c:.3f}); aUc = 1 removes it (Exp-1d {d:.3f}).",
                  d < 0.5 * c))
    series = [k for k in ("exp1d", "exp1e-0.001", "exp1e-0.01", "exp1e-0.1", "exp1e-1") if k in g]
    if len(series) >= 3 and "exp1a" in runs:
        sp = [g[k]["brightness_spread"] for k in series]
        en = [metrics.pct_of(runs[k], runs["exp1a"], W) for k in series]
        falls = all(b <= a * 1.02 + 1e-6 for a, b in zip(sp, sp[1:])) and sp[-1] < sp[0]
        rises = en[-1] >= en[0] and all(b >= a - 1.0 for a, b in zip(en, en[1:]))
        why = ("" if rises else
               " Ours does not rise: the brightness term's gradient sums to zero over the "
               "fixtures, so it only moves light between them, and in this room's transport that "
               "leaves the total almost unchanged (the Daylight what-if section tests it at other "
               "daylight levels and at the optimum; docs/demo.md, \"Uniformity and energy\", "
               "derives it and lists what else was tried).")
        f.append(("As aUb rises (" + ", ".join(series) + ") the neighbour brightness spread falls ("
                  + " \u2192 ".join(f"{s:.3f}" for s in sp) + ") and, in the paper, energy rises "
                  "(79 \u2192 85 % of Exp-1a); ours: " + " \u2192 ".join(f"{e:.1f} %" for e in en)
                  + "." + why, falls and rises))
    if "exp1e-0.001" in runs and "exp1a" in runs:
        r = runs["exp1e-0.001"]
        sf = (r.meta.get("sun_fixture_07") or {})
        if sf:
            b = brightness_at(r, sf["index"], 7.0)
            b0 = brightness_at(runs["exp1a"], sf["index"], 7.0)
            if b is not None and b0 is not None:
                f.append((f"The fixture above the morning sun patch ({sf['id']}, the one whose sensor "
                          f"sees most daylight at 07:00) dims at 07:00 in Exp-1e(aUb=0.001): "
                          f"brightness {b:.2f} against {b0:.2f} without daylight.", b < b0 - 0.05))
    return f


def shade_findings(obj: dict[str, np.ndarray], n_ub: int) -> list[tuple[str, bool]]:
    """Findings of the daylight what-if: lag or cost function, and where energy rises with aUb."""
    f: list[tuple[str, bool]] = []
    # the controller's trend with aUb against the optimum's, at the same steps
    ctrl = obj["energy_at_opt_steps_pct"][:, :n_ub]
    opt = obj["energy_opt_pct"][:, :n_ub]
    d_ctrl, d_opt = ctrl[:, -1] - ctrl[:, 0], opt[:, -1] - opt[:, 0]
    same = bool(np.all((np.sign(d_ctrl) == np.sign(d_opt)) | (np.maximum(abs(d_ctrl), abs(d_opt)) < 0.5)))
    gap = ctrl - opt
    f.append(("From aUb = 0.001 to 1 the converged optimum of J changes energy by "
              + ", ".join(f"{x:+.1f}" for x in d_opt) + " points (daylight "
              + ", ".join(obj["labels"]) + ") and the paper's law (30 iterations per "
              "step) by " + ", ".join(f"{x:+.1f}" for x in d_ctrl) + "; on the steps where the "
              "optimum is computed (every third working-hours step) the law's energy is "
              f"{gap.min():+.1f} to {gap.max():+.1f} points from the optimum's at every aUb "
              "(the table's figures outside the brackets average all steps). "
              + ("Same direction: the trend is the cost function's in this room, not controller lag."
                 if same else "The directions differ: controller lag shapes the trend here."), same))
    for k in range(len(obj["taus"])):
        en = obj["energy_pct"][k, :n_ub]
        opt = obj["energy_opt_pct"][k, :n_ub]
        sp = obj["brightness_spread"][k, :n_ub]
        rises = bool(en[-1] > en[0] + 0.5 and np.all(np.diff(en) > -0.5))
        f.append((f"Daylight {obj['labels'][k]} ({obj['daylight_share'][k]:.0f} % of the setpoint reading): "
                  "as aUb rises the brightness spread "
                  + ("falls" if sp[-1] < sp[0] else "does not fall") + " (" + " -> ".join(f"{x:.3f}" for x in sp)
                  + ") and energy " + ("rises" if rises else "does not rise") + " ("
                  + " -> ".join(f"{x:.1f}" for x in en) + " % of Exp-1a's inputs; optimum "
                  + " -> ".join(f"{x:.1f}" for x in opt) + "); paper: 79 -> 85 %.", rises))
    return f


def exp3_findings(runs: dict[str, metrics.Run]) -> list[tuple[str, bool]]:
    f = []
    if "exp3" in runs and "exp1e-0.001" in runs:
        p3 = metrics.mean_power_w(runs["exp3"], W)
        pe = metrics.mean_power_w(runs["exp1e-0.001"], W)
        f.append((f"Occupancy setpoints save energy against uniform lighting with the same weights "
                  f"(Exp-3 {p3:.1f} W vs Exp-1e(aUb=0.001) {pe:.1f} W mean over working hours).",
                  p3 < pe))
    elif "exp3" in runs and "exp1a" in runs:
        p = metrics.pct_of(runs["exp3"], runs["exp1a"], W)
        f.append((f"Occupancy setpoints save energy against uniform lighting: Exp-3 uses {p:.0f} % of "
                  "Exp-1a.", p < 100))
    return f


def exp2_findings(runs: dict[str, metrics.Run]) -> list[tuple[str, bool]]:
    f = []
    if "exp2a" in runs and "exp2b" in runs:
        a, b = (metrics.run_figures(runs[k], W) for k in ("exp2a", "exp2b"))
        f.append((f"A larger aUb evens out neighbouring troffers: brightness spread {a['brightness_spread']:.3f} "
                  f"(Exp-2a) -> {b['brightness_spread']:.3f} (Exp-2b).",
                  b["brightness_spread"] < a["brightness_spread"]))
        if "exp2-base" in runs:
            pa = metrics.pct_of(runs["exp2a"], runs["exp2-base"], W)
            pb = metrics.pct_of(runs["exp2b"], runs["exp2-base"], W)
            why = ("" if pb > pa else
                   " Ours has no such cost, for the reason given under Experiment 1: the brightness "
                   "term only moves light between fixtures (docs/demo.md, \"Uniformity and energy\").")
            f.append((f"... at an energy cost (paper 50 % -> 55 % of the no-daylight baseline): ours "
                      f"{pa:.1f} % -> {pb:.1f} %." + why, pb > pa))
    return f


def compare_sentence(rows: list[dict[str, Any]], what: str = "pct_baseline",
                     base_label: str = "Exp-1a", context: bool = True) -> str:
    """A sentence on where and why our energy figures differ from the paper's, from the numbers.

    ``context`` adds the daylight share, the like-for-like saving (daylight runs without an
    energy weight, so that the saving is daylight's), the ordering of the runs and the darkest
    sensor; a second comparison of the same runs against another baseline gives the gap only.
    """
    used = [r for r in rows if r.get(what) is not None and r["paper"].get(what) is not None]
    if not used:
        return ""
    pairs = [(r["key"], r[what], r["paper"][what]) for r in used]
    diffs = np.array([o - p for _, o, p in pairs])
    worst = pairs[int(np.argmax(np.abs(diffs)))]
    if np.all(np.abs(diffs) <= 5):
        s = (f"Our energy figures are within 5 points of the paper's (largest gap {worst[0]}: "
             f"{worst[1]:.0f} % vs {worst[2]:.0f} % of {base_label}).")
    else:
        lo, hi = int(np.sum(diffs < 0)), int(np.sum(diffs > 0))
        s = (f"Our energy figures differ from the paper's by {np.abs(diffs).mean():.0f} points on "
             f"average ({lo} of {len(pairs)} lower, {hi} higher; largest gap {worst[0]}: "
             f"{worst[1]:.0f} % vs {worst[2]:.0f} % of {base_label}).")
    if not context:
        return s
    day = [r["daylight_share"] for r in rows if r["daylight"]]
    if day:
        s += (f" During 08:00-20:00 daylight supplies on average {100 * float(np.mean(day)):.0f} % "
              "of the setpoint reading at our sensors.")
    free = [r for r in used if r["daylight"] and r["weights"][2] == 0]
    if free:
        ours = 100 - min(r[what] for r in free)
        paper = 100 - min(r["paper"][what] for r in free)
        s += (f" Like for like (daylight, no energy weight) our best saving is {ours:.0f} % against "
              f"the paper's {paper:.0f} %, so our room gets {'more' if ours > paper else 'less'} "
              "useful daylight than theirs.")
    s += (" The paper does not give its glazing, sky model, wall reflectances or sensor field of "
          "view, so the absolute figures are expected to differ")
    if len(pairs) >= 2:
        o = [x for _, x, _ in pairs]
        p = [x for _, _, x in pairs]
        same = all((o[i] - o[j]) * (p[i] - p[j]) >= -1e-9 for i in range(len(o)) for j in range(i))
        s += ("; the ordering of the runs agrees with the paper's." if same
              else "; the ordering of the runs differs from the paper's too (see the findings below).")
    else:
        s += "."
    lit = [r for r in rows if r["daylight"] and r.get("darkest")]
    if lit:
        low = min(lit, key=lambda r: r["darkest"]["fraction"])
        fr = [round(100 * r["darkest"]["fraction"]) for r in lit]
        got = f"{min(fr)} %" if min(fr) == max(fr) else f"{min(fr)}-{max(fr)} %"
        s += (f" Not all of the saving is free light: the quality term is a least-squares fit, so "
              f"sensors that daylight over-lights pull the fixtures down for their neighbours too. "
              f"With daylight the darkest sensor got {got} of its setpoint illuminance (lowest "
              f"{low['darkest_label']} in {low['key']}; the darkest-sensor column), where the paper "
              "reports its two plotted sensors at the setpoint.")
    return s


# ---------------------------------------------------------------------------------------
# HTML
# ---------------------------------------------------------------------------------------
CSS = """
body{font-family:system-ui,sans-serif;max-width:1100px;margin:1em auto;padding:0 1em;color:#222}
h1{font-size:1.6em} h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
table{border-collapse:collapse;font-size:.85em;margin:.5em 0} td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}
th{background:#f3f3f3} td.l,th.l{text-align:left}
.status{display:inline-block;padding:1px 8px;border-radius:8px;font-size:.85em;font-weight:600}
.pending{background:#eee;color:#666} .running{background:#fff3c4;color:#805b00}
.done{background:#d4f4d4;color:#1d6b1d} .failed{background:#fbd5d5;color:#8b1a1a}
.skipped,.notrun{background:#e1e8f7;color:#2c4a8a}
.ok{color:#1d6b1d} .bad{color:#8b1a1a} img{max-width:100%} .imgs img{max-width:49%}
.note{color:#555;font-size:.9em}
"""


def status_badge(status: str, message: str = "") -> str:
    cls = {"not run": "notrun"}.get(status, status)
    m = f" <span class='note'>{esc(message)}</span>" if message else ""
    return f"<p>Status: <span class='status {cls}'>{esc(status)}</span>{m}</p>"


def _rel(out: Path, p: Path) -> str:
    return "../" + p.relative_to(out).as_posix()


class Page:
    def __init__(self, out: Path):
        self.out = Path(out)
        self.rep = self.out / "report"
        self.plots = self.rep / "plots"
        self.plots.mkdir(parents=True, exist_ok=True)
        self.state = load_state(self.out)
        self.runs = load_runs(self.out)
        self.parts: list[str] = []
        self.summary: list[tuple[str, str, str]] = []  # (section, status, key figure)
        self._bundles: dict[str, Any] = {}

    # ---- helpers ----------------------------------------------------------------------
    def section_status(self, name: str, has_data: bool) -> tuple[str, str]:
        sec = (self.state.get("sections") or {}).get(name)
        if sec:
            return sec.get("status", "pending"), sec.get("message", "")
        return ("done", "rebuilt from saved runs") if has_data else ("pending", "no saved runs")

    def plot(self, name: str, sources: list[Path], draw) -> str:
        png = self.plots / name
        if not plots.fresh(png, *sources):
            draw(png)
        return f"plots/{name}"

    def bundle_of(self, r: metrics.Run):
        """The run's bundle (``meta.bundle_path``), loaded once per page; None if gone."""
        p = r.meta.get("bundle_path")
        if not p:
            return None
        if p not in self._bundles:
            try:
                self._bundles[p] = load_bundle(p)
            except (BundleError, OSError):
                self._bundles[p] = None
        return self._bundles[p]

    def designer_pictures(self, r: metrics.Run) -> str:
        """False-colour luminance of the view and the isolux plan of the floor and desk tops at
        07:00 and 14:00 (fixed log scales for the whole page), beside the room images."""
        b = self.bundle_of(r)
        if b is None:
            return ""
        srcs = self.run_sources(r)
        day = bool(r.meta.get("daylight", True))
        out, notes = [], []
        try:
            view = bases.load_basis(b, "view", denoised=False)
            plan, why = images.plan_faces(b)
            atlas = bases.load_basis(b, "lightmap", denoised=False) if plan is not None else None
        except (BundleError, OSError, ImportError) as e:
            return f"<p class='note'>No false-colour pictures: {esc(e)}</p>"
        if plan is None:
            notes.append(f"no isolux plan ({why})")
        for h in (7.0, 14.0):
            t = metrics.nearest_step(r.hours, h)
            if t is None:
                continue
            u, tt, hh = r.trace["u"][t], (t if day else None), f"{int(h):02d}:00"
            if view is not None:
                png = self.plots / f"{r.key}_luminance_{int(h):02d}.png"
                if not plots.fresh(png, *srcs):
                    falsecolor.render_falsecolor(b, u, tt, kind="view", scale=falsecolor.LUMINANCE_LOG,
                                                 caption=f"{r.key} {hh}: luminance").write(png)
                out.append(f"<img src='plots/{png.name}' alt='{esc(r.key)} luminance {hh}'>")
            if atlas is not None and atlas.stride == 1:
                png = self.plots / f"{r.key}_isolux_{int(h):02d}.png"
                if not plots.fresh(png, *srcs):
                    g = images.floor_plan(b, atlas, plan, u, tt)
                    isolux.isolux_plan(g, marks=images.plan_marks(b, plan), scale=falsecolor.ILLUMINANCE_LOG,
                                       title=f"{r.key} at {hh}").write(png)
                out.append(f"<img src='plots/{png.name}' alt='{esc(r.key)} isolux {hh}'>")
        if not out:
            return ""
        return (f"<div class='imgs'>{''.join(out)}</div><p class='note'>False colour: luminance of the "
                f"camera view ({esc(falsecolor.LUMINANCE_LOG.describe())}) and illuminance on the floor and "
                f"desk tops ({esc(falsecolor.ILLUMINANCE_LOG.describe())}) with EN 12464-1's Emin, Emean, "
                "Emax and U0; from the raw bases, the numbers in the NPZ beside each PNG (docs/pictures.md)"
                + ("; " + esc("; ".join(notes)) if notes else "") + ".</p>")

    def run_sources(self, r: metrics.Run) -> list[Path]:
        return [r.dir / "trace.npz", r.dir / "demo.npz", r.dir / "meta.json"]

    def findings_html(self, items: list[tuple[str, bool]],
                      title: str = "The paper's findings, checked on our traces") -> str:
        if not items:
            return ""
        li = "".join(f"<li class='{'ok' if ok else 'bad'}'>{'&#10003;' if ok else '&#10007;'} "
                     f"{esc(t)}</li>" for t, ok in items)
        return f"<h3>{esc(title)}</h3><ul>{li}</ul>"

    def run_block(self, r: metrics.Run) -> str:
        """Images at 07:00 / 14:00 (room superposition + ceiling plan) and the focus plot."""
        parts = [f"<h4>{esc(r.meta.get('title', r.key))}</h4>"]
        for n in r.meta.get("notes", []):
            parts.append(f"<p class='note'>{esc(n)}</p>")
        imgs = []
        room_imgs = r.meta.get("images") or {}
        for hh in ("07:00", "14:00"):
            if hh in room_imgs:
                imgs.append(f"<img src='{_rel(self.out, r.dir / room_imgs[hh])}' "
                            f"alt='{esc(r.key)} room {hh}'>")
        for h in (7.0, 14.0):
            t = metrics.nearest_step(r.hours, h)
            if t is None:
                continue
            name = f"{r.key}_plan_{int(h):02d}.png"
            src = self.plot(name, self.run_sources(r),
                            lambda p, t=t, h=h: plots.plot_plan(r, t, p, f"{r.key} at {int(h):02d}:00"))
            imgs.append(f"<img src='{src}' alt='{esc(r.key)} ceiling plan {int(h):02d}:00'>")
        if not room_imgs:
            parts.append("<p class='note'>No room images: the bundle has no camera-view bases or "
                         "lightmaps (ceiling plans of the fixture commands shown instead).</p>")
        parts.append(f"<div class='imgs'>{''.join(imgs)}</div>")
        parts.append(self.designer_pictures(r))
        src = self.plot(f"{r.key}_focus.png", self.run_sources(r), lambda p: plots.plot_focus(r, p))
        parts.append(f"<img src='{src}' alt='{esc(r.key)} readings and inputs'>")
        return "\n".join(parts)

    def energy_table(self, rows: list[dict[str, Any]], base_label: str,
                     other_label: str | None = None) -> str:
        head = (f"<tr><th class='l'>run</th><th class='l'>weights (aUc, aUb, aE)</th><th>daylight</th>"
                f"<th>energy % of {esc(base_label)}</th><th>paper</th>")
        if other_label:
            head += f"<th>% of {esc(other_label)}</th><th>paper</th>"
        head += ("<th>% of fully on</th><th>paper</th><th>mean W</th><th>brightness spread</th>"
                 "<th>colour spread</th><th>setpoint error %</th><th>daylight alone &ge; setpoint</th>"
                 "<th>darkest sensor</th></tr>")
        body = []
        for r in rows:
            p = r["paper"]
            cells = (f"<td class='l'>{esc(r['key'])}</td><td class='l'>{', '.join(f'{w:g}' for w in r['weights'])}</td>"
                     f"<td>{'on' if r['daylight'] else 'off'}</td><td>{fmt(r['pct_baseline'], 1)}</td>"
                     f"<td>{fmt(p.get('pct_baseline'))}</td>")
            if other_label:
                cells += f"<td>{fmt(r['pct_other'], 1)}</td><td>{fmt(p.get('pct_other'))}</td>"
            cells += (f"<td>{fmt(r['pct_full'], 1)}</td><td>{fmt(p.get('pct_full'))}</td>"
                      f"<td>{fmt(r['mean_power_w'], 1)}</td><td>{fmt(r['brightness_spread'], 3)}</td>"
                      f"<td>{fmt(r['colour_spread'], 3)}</td><td>{fmt(100 * r['setpoint_error'], 2)}</td>"
                      f"<td>{verdict_cell(r.get('daylight_alone'))}</td><td>{esc(r['darkest_label'])}</td>")
            body.append(f"<tr>{cells}</tr>")
        return (f"<table>{head}{''.join(body)}</table><p class='note'>Energy: mean electrical "
                f"power over {W[0]}-{W[1]} local time (steps with {W[0]} &le; t &lt; {W[1]}), "
                "computed from each run's trace.npz. Spreads: RMS difference between neighbouring "
                "fixtures' brightness / chromatic part, working-hours mean. Setpoint error: "
                "||y - y_des|| / ||y_des||, working-hours mean. Darkest sensor: the least illuminance "
                "any sensor got in working hours, as % of its setpoint's (luminance-weighted r, g, b), "
                "with the sensor and the time; the paper gives no such figure. Daylight alone &ge; "
                "setpoint: the working hours in which daylight by itself gives every sensor at least "
                "its setpoint's luminance (docs/demo.md, \"Daylight alone\").</p>"
                + "".join(f"<p class='note'><b>{esc(r['key'])}</b>: {esc(r['daylight_alone'].sentence)}.</p>"
                          for r in rows if r.get("daylight_alone") is not None and r["daylight_alone"].most))

    def room_note(self, keys: list[str]) -> str:
        first: dict[tuple[str, str, str], metrics.Run] = {}
        for k in keys:
            if k in self.runs:
                r = self.runs[k]
                first.setdefault((r.meta.get("room_name", ""), r.meta.get("bundle_note", ""),
                                  r.meta.get("bundle_source", "")), r)
        out = []
        for (room, note, src), r in sorted(first.items(), key=lambda kv: kv[0]):
            b = self.bundle_of(r)
            model = f" The {sensor_models_note(b)}." if b is not None else ""
            out.append(f"<p class='note'>Room <b>{esc(room)}</b>: {esc(note)}{esc(setpoint_lux(r))}"
                       f"{esc(model)}</p>")
        return "".join(out)

    # ---- sections ---------------------------------------------------------------------
    def sec_experiments(self, name: str, keys: list[str], base_label: str,
                        other_label: str | None, findings, extra_text: str = "") -> str:
        have = [k for k in keys if k in self.runs]
        st, msg = self.section_status(name, bool(have))
        h = [f"<h2 id='{name}'>{esc(X.SECTION_TITLES[name])}</h2>", status_badge(st, msg)]
        if not have:
            self.summary.append((name, st, ""))
            return "\n".join(h)
        h.append(self.room_note(have))
        rows = energy_rows(have, self.runs)
        show_rows = [r for r in rows if X.BY_KEY[r["key"]].group == name]
        h.append(self.energy_table(show_rows, base_label, other_label))
        chart_rows = [{"label": r["key"], "ours": r["pct_baseline"], "paper": r["paper"].get("pct_baseline")}
                      for r in show_rows if r["pct_baseline"] is not None]
        if chart_rows:
            srcs = [p for k in have for p in self.run_sources(self.runs[k])]
            src = self.plot(f"{name}_energy.png", srcs,
                            lambda p: plots.plot_energy_bars(chart_rows, p, f"energy (% of {base_label})"))
            h.append(f"<img src='{src}' alt='{name} energy'>")
        sent = compare_sentence(show_rows, "pct_baseline", base_label)
        if name == "exp3":
            sent = " ".join(x for x in (sent, compare_sentence(show_rows, "pct_other", other_label or "",
                                                               context=False),
                                        self.full_sentence(show_rows)) if x)
        elif name == "exp1":
            sent = " ".join(x for x in (sent, self.full_sentence(show_rows),
                                        self.energy_weight_sentence()) if x)
            if "shade" in X.SECTIONS:
                sent += (" The section \"" + X.SECTION_TITLES["shade"] + "\" below re-runs Exp-1e "
                         "and Exp-1f at other daylight levels, and checks whether "
                         "the energy trend with aUb is the controller's lag or the cost function's.")
        if sent:
            h.append(f"<p><b>Ours against the paper:</b> {esc(sent)}</p>")
        if extra_text:
            h.append(extra_text)
        if name == "exp1" and X.VIDEO_EXPERIMENT in self.runs:
            d = laws.load_laws(self.runs[X.VIDEO_EXPERIMENT].dir)
            if d is not None:
                h.append(f"<h3>The paper's law and the accelerated one ({esc(X.VIDEO_EXPERIMENT)})</h3>"
                         + laws.laws_html(d))
        h.append(self.findings_html(findings(self.runs)))
        day_runs = [self.runs[k] for k in have if X.BY_KEY[k].daylight and X.BY_KEY[k].group == name]
        if day_runs:
            srcs = [p for r in day_runs for p in self.run_sources(r)]
            src = self.plot(f"{name}_spreads.png", srcs, lambda p: plots.plot_spreads(day_runs, p))
            h.append(f"<img src='{src}' alt='{name} spreads'>")
        for k in have:
            if X.BY_KEY[k].group == name:
                h.append(self.run_block(self.runs[k]))
        key_fig = ", ".join(f"{r['key']} {r['pct_baseline']:.0f}%" for r in show_rows
                            if r["pct_baseline"] is not None and r["paper"])[:70]
        self.summary.append((name, st, key_fig))
        return "\n".join(h)

    def energy_weight_sentence(self) -> str:
        """Why Exp-1b (no daylight) differs: the energy weight against the quality term's
        curvature for an equal dimming of every fixture (``metrics.equal_dimming_curvature``)."""
        if "exp1b" not in self.runs or "exp1a" not in self.runs:
            return ""
        r = self.runs["exp1b"]
        lam = r.demo.get("equal_dimming_curvature")
        ctc = r.demo.get("ctc_diag_mean")
        if lam is None or ctc is None:
            return ("(The Exp-1b explanation needs the run's equal_dimming_curvature, which this "
                    "saved run predates: re-run it with lightloop demo --only exp1.)")
        lam, ctc = float(lam), float(ctc)
        a_e = X.BY_KEY["exp1b"].weights[2]
        du = metrics.equal_dimming_shift(lam, a_e)
        b1 = float(metrics.brightness(r.trace["u"][-1]).mean())
        b0 = float(metrics.brightness(self.runs["exp1a"].trace["u"][-1]).mean())
        paper_du = float(np.mean(X.UNIFORM_SETPOINT)) - float(np.mean((0.35, 0.40, 0.42)))
        paper_lam = a_e * (1 / 3) / (2 * paper_du)
        return (f"Exp-1b has no daylight, so its saving is set only by the energy weight against the "
                f"light-quality term. Dimming every fixture by the same amount costs quality with "
                f"curvature lambda_1 = ||C 1||^2 / 3N = {lam:.3g} here (each sensor sees much of the "
                f"ceiling; one fixture alone has diag C^T C = {ctc:.3g}), so aE = {a_e:g} stops an "
                f"equal dimming at aE e / (2 lambda_1) = {du:.4f} per channel (our mean brightness "
                f"{b0:.3f} -> {b1:.3f}: the rest comes from dimming some fixtures more than others, "
                f"which costs less). The paper's LED-35 moved by {paper_du:.2f}, which needs lambda_1 "
                f"of about {paper_lam:.2f}: readings about {math.sqrt(lam / paper_lam):.0f}x smaller "
                "per unit of command than ours (the paper does not give its normalisation; ours "
                "scales the largest entry of C to 1), so the paper's aE weighs much more against "
                "light quality than the same number does here.")

    def full_sentence(self, rows: list[dict[str, Any]]) -> str:
        pairs = [(r["key"], r["pct_full"], r["paper"]["pct_full"]) for r in rows
                 if r["paper"].get("pct_full") is not None]
        if not pairs:
            return ""
        return ("Against a fully-on, non-dimmable system: " +
                "; ".join(f"{k} uses {o:.0f} % (paper {p:.0f} %)" for k, o, p in pairs) + ".")

    def sec_exp4(self) -> str:
        d = self.out / "runs" / "exp4"
        meta_p = d / "meta.json"
        st, msg = self.section_status("exp4", meta_p.exists())
        h = [f"<h2 id='exp4'>{esc(X.SECTION_TITLES['exp4'])}</h2>", status_badge(st, msg)]
        if not meta_p.exists():
            self.summary.append(("exp4", st, ""))
            return "\n".join(h)
        meta = metrics.read_json(meta_p)
        traces = {}
        for name in ("measured", "calibrated", "uncalibrated"):
            tp = d / name / "trace.npz"
            if tp.exists():
                traces[name] = metrics.load_npz(tp)
        demo = metrics.load_npz(d / "demo.npz")
        full = float(demo["full_on_w"])
        src_paths = [d / n / "trace.npz" for n in traces] + [meta_p]
        src = self.plot("exp4_traces.png", src_paths, lambda p: plots.plot_exp4(
            traces, int(meta["sensor_index"]), int(meta["fixture_index"]), full, demo["y_des"], p,
            (meta.get("protocol") or {}).get("switch_s")))
        h.append(f"<p class='note'>Room <b>{esc(meta.get('room_name', ''))}</b>: "
                 f"{esc(meta.get('bundle_note', ''))}. 'Measured' is the synthetic testbed: the bundle "
                 f"seen through a sensor twin with {esc(', '.join(meta.get('twin_effects', [])))} "
                 f"(parameters hidden from the calibrator) plus noise; 'calibrated' simulates with the "
                 "bundle that lightloop calibrate fitted to an identification log of that twin; "
                 "'uncalibrated' uses the ideal orthographic sensor of Experiments 1-3.</p>")
        rows = []
        meas = traces.get("measured")
        for name, tr in traces.items():
            y_rms = (float(np.sqrt(np.mean((tr["y"] - meas["y"]) ** 2))) if meas is not None else None)
            u_max = (float(np.max(np.abs(tr["u"] - meas["u"]))) if meas is not None else None)
            e = 100 * float(np.mean(tr["power_w"])) / full
            rows.append(f"<tr><td class='l'>{name}</td><td>{fmt(e, 1)}</td><td>{fmt(y_rms, 4)}</td>"
                        f"<td>{fmt(u_max, 3)}</td></tr>")
        h.append("<table><tr><th class='l'>trace</th><th>mean energy, % of fully on</th>"
                 "<th>RMS reading difference from measured</th><th>max |u - u_measured|</th></tr>"
                 + "".join(rows) + "</table>")
        cal = meta.get("calibration") or {}
        if cal:
            eff = ", ".join(f"{e.get('name')}" for e in cal.get("effects", [])) or "none"
            scale = {"rmse": (1.0, 4, "RMSE (normalised readings)"), "cv_rmse": (100.0, 2, "CV(RMSE), %"),
                     "nmbe": (100.0, 2, "NMBE (normalised mean bias), %")}
            cal_rows = "".join(
                f"<tr><td class='l'>{scale[k][2]}</td>"
                f"<td>{fmt(None if cal.get(k + '_before') is None else scale[k][0] * cal[k + '_before'], scale[k][1])}</td>"
                f"<td>{fmt(None if cal.get(k + '_after') is None else scale[k][0] * cal[k + '_after'], scale[k][1])}</td></tr>"
                for k in ("rmse", "cv_rmse", "nmbe") if (k + "_before") in cal)
            detail = str(cal.get("unexplained_detail") or "")
            if detail.startswith("None: "):  # the calibrator's "None: <why>" for nothing left
                detail = detail[len("None: "):]
            left = ("yes" if cal.get("unexplained") else "none") + (f" ({detail})" if detail else "")
            h.append("<table><tr><th class='l'>calibration, held-out data</th><th>before</th><th>after</th></tr>"
                     + cal_rows + f"</table><p>Effects found: <b>{esc(eff)}</b>. "
                     f"Unexplained structure left: {esc(left)}</p>")
        pr = meta.get("protocol") or {}
        h.append(f"<img src='{src}' alt='exp4 traces'><p class='note'>Sensor "
                 f"{esc(meta.get('sensor_id', meta['sensor_index']))} and fixture "
                 f"{esc(meta.get('fixture_id', meta['fixture_index']))}; dashed: setpoint "
                 "readings; dotted: aE switches from 0 to 0.04. Protocol: setpoint "
                 f"{pr.get('setpoint')}, aUc = {pr.get('alpha_Uc')}, aUb = {pr.get('alpha_Ub')}, "
                 f"aE = 0 then {pr.get('alpha_E')} from {pr.get('switch_s')} s, {pr.get('frames')} frames "
                 f"over {pr.get('seconds')} s from a dark room, {pr.get('iterations')} controller "
                 "iteration(s) per frame, each reading the plant. Calibration details: "
                 f"<a href='{_rel(self.out, d / 'calibration' / 'report.md')}'>report.md</a>.</p>")
        if meas is not None and "calibrated" in traces and "uncalibrated" in traces:
            rc = float(np.sqrt(np.mean((traces["calibrated"]["y"] - meas["y"]) ** 2)))
            ru = float(np.sqrt(np.mean((traces["uncalibrated"]["y"] - meas["y"]) ** 2)))
            h.append(self.findings_html([(
                f"The calibrated simulation matches the measured traces (RMS reading difference "
                f"{rc:.4f}) far better than the uncalibrated one ({ru:.4f}), as in the paper's Fig. 18.",
                rc < 0.5 * ru)]))
        self.summary.append(("exp4", st, f"cal RMSE {fmt(cal.get('rmse_before'), 3)} -> "
                                         f"{fmt(cal.get('rmse_after'), 3)}" if cal else ""))
        return "\n".join(h)

    def sec_video(self) -> str:
        d = self.out / "runs" / "video"
        mp = d / "meta.json"
        st, msg = self.section_status("video", mp.exists())
        h = [f"<h2 id='video'>{esc(X.SECTION_TITLES['video'])}</h2>", status_badge(st, msg)]
        if mp.exists():
            m = metrics.read_json(mp)
            h.append(f"<p>{esc(m['experiment'])}, {m['frames']} frames: the room ({esc(m['source'])}"
                     + (f"; {esc(m['views_from'])}" if m.get("views_from") else "")
                     + "), the ceiling plan in the commanded colours and the paper's two traces (the "
                     "focus sensor's readings, its LED's inputs) with a cursor at the frame's time. "
                     + (f"{esc(m['tone'])}. " if m.get("tone") else "")
                     + f"{esc(m.get('why_schematic') or '')}</p>")
            if m.get("mp4"):
                h.append(f"<video controls loop src='{_rel(self.out, d / m['mp4'])}' style='max-width:100%'></video>")
            else:
                h.append("<p class='note'>No MP4: no video encoder is installed (optional package "
                         "imageio-ffmpeg); an animated GIF and a frame viewer are written instead.</p>")
            h.append(f"<img src='{_rel(self.out, d / m['gif'])}' alt='day video'>")
            h.append(f"<p><a href='{_rel(self.out, d / m['viewer'])}'>frame-by-frame viewer</a> "
                     f"(frames in {esc(_rel(self.out, d / 'frames'))}/)</p>")
        self.summary.append(("video", st, ""))
        return "\n".join(h)

    def batch_head(self, name: str, has_data: bool) -> tuple[list[str], str]:
        """Heading and status of a one-batch section; records an empty summary row if no data."""
        st, msg = self.section_status(name, has_data)
        if not has_data:
            self.summary.append((name, st, ""))
        return [f"<h2 id='{name}'>{esc(X.SECTION_TITLES[name])}</h2>", status_badge(st, msg)], st

    def sec_sweep(self) -> str:
        d = self.out / "runs" / "sweep"
        got = load_sweep(d)
        h, st = self.batch_head("sweep", got is not None)
        if got is None:
            return "\n".join(h)
        npz, meta = got
        obj = sweep_objectives(npz, W)
        src = self.plot("sweep_pareto.png", [d / "sweep.npz", d / "meta.json"],
                        lambda p: plots.plot_pareto(obj, p))
        h.append(f"<p class='note'>Room <b>{esc(meta.get('room', ''))}</b>: {esc(meta.get('bundle_note', ''))}. "
                 f"{meta['n_settings']} weight settings (aUc = 1, grid of aUb x aE), daylight on, "
                 f"one vectorised batch run in {meta['seconds']:.1f} s.</p>")
        h.append(f"<img src='{src}' alt='Pareto plot'>")
        par = np.flatnonzero(obj["pareto"])
        rows = "".join(f"<tr><td>{obj['weights'][i, 1]:g}</td><td>{obj['weights'][i, 2]:g}</td>"
                       f"<td>{obj['energy_pct'][i]:.1f}</td><td>{obj['brightness_spread'][i]:.3f}</td>"
                       f"<td>{100 * obj['setpoint_error'][i]:.2f}</td></tr>"
                       for i in par[np.argsort(obj["energy_pct"][par])])
        h.append("<h3>Pareto-optimal settings</h3><table><tr><th>aUb</th><th>aE</th>"
                 "<th>energy % of Exp-1a inputs</th><th>brightness spread</th><th>setpoint error %</th>"
                 f"</tr>{rows}</table>")
        self.summary.append(("sweep", st, f"{len(par)} of {meta['n_settings']} settings on the front"))
        return "\n".join(h)

    def sec_shade(self) -> str:
        d = self.out / "runs" / "shade"
        got = load_shade(d)
        h, st = self.batch_head("shade", got is not None)
        if got is None:
            return "\n".join(h)
        npz, meta = got
        obj = shade_objectives(npz, W)
        n_ub = len(SHADE_A_UB)
        paper = [X.BY_KEY[f"exp1e-{ub:g}"].paper.get("pct_baseline") for ub in SHADE_A_UB]
        paper_f = X.BY_KEY["exp1f"].paper.get("pct_baseline")
        src = self.plot("shade_energy.png", [d / "shade.npz", d / "meta.json"],
                        lambda p: plots.plot_shade(obj, n_ub, [float(x) for x in paper], p))
        h.append(f"<p class='note'>Room <b>{esc(meta.get('room', ''))}</b>: {esc(meta.get('bundle_note', ''))}. "
                 "Each row scales every daylight basis of the bundle as baked by a factor (a further "
                 "neutral filter on the glazing, or raising the room's own screens where those are "
                 "plain filters: light transport is linear, so this is exact and needs no re-bake). "
                 "Each row "
                 "runs the Exp-1e aUb series and Exp-1f with the paper's law (30 iterations per step); "
                 "in brackets, the converged optimum of J at every third working-hours step (no "
                 f"controller lag). {meta['seconds']:.1f} s in all.</p>")
        h.append(f"<img src='{src}' alt='energy vs aUb per screen'>")
        head = ("<tr><th>daylight vs the bake</th><th>daylight, % of setpoint reading</th>"
                + "".join(f"<th>Exp-1e aUb={ub:g}</th>" for ub in SHADE_A_UB)
                + "<th>Exp-1f</th><th>brightness spread aUb=0.001 &rarr; 1</th></tr>")
        rows = []
        for k, tau in enumerate(obj["taus"]):
            cells = "".join(f"<td>{obj['energy_pct'][k, s]:.1f} ({obj['energy_opt_pct'][k, s]:.1f})</td>"
                            for s in range(n_ub + 1))
            rows.append(f"<tr><td>{esc(obj['labels'][k])}</td><td>{obj['daylight_share'][k]:.0f}</td>{cells}"
                        f"<td>{obj['brightness_spread'][k, 0]:.3f} &rarr; "
                        f"{obj['brightness_spread'][k, n_ub - 1]:.3f}</td></tr>")
        rows.append("<tr><td>paper</td><td>&ndash;</td>" + "".join(f"<td>{fmt(p)}</td>" for p in paper)
                    + f"<td>{fmt(paper_f)}</td><td>&ndash;</td></tr>")
        h.append(f"<table>{head}{''.join(rows)}</table><p class='note'>Energy: % of Exp-1a's inputs "
                 f"(the setpoint u_sp held constant), mean over {W[0]}-{W[1]}; computed from "
                 "shade.npz. Why uniformity can move energy either way: docs/demo.md, "
                 "\"Uniformity and energy\".</p>")
        h.append(self.findings_html(shade_findings(obj, n_ub)))
        self.summary.append(("shade", st, "Exp-1e(aUb=0.001): " + ", ".join(
            f"{lb} {obj['energy_pct'][k, 0]:.0f} %" for k, lb in enumerate(obj["labels"]))))
        return "\n".join(h)

    def sec_annual(self) -> str:
        d = self.out / "runs" / "annual"
        h, st = self.batch_head("annual", annual.load_annual(d) is not None)
        if annual.load_annual(d) is None:
            return "\n".join(h)
        body, _, figure = annual.section_html(d, self.rep, heading=False)
        self.summary.append(("annual", st, figure))
        return "\n".join(h + [body])

    def sec_bench(self) -> str:
        d = self.out / "runs" / "bench"
        got = bench.load_bench(d)
        h, st = self.batch_head("bench", got is not None)
        if got is None:
            return "\n".join(h)
        board, meta, steps = got
        runs = runs_from_json(board)
        phi = next((r.kpi["below_fraction"] for r in runs if r.kpi.get("below_fraction") is not None), None)
        per = "; ".join(f"{esc(r.label)} {r.n_advances} advances in {r.wall_s:.1f} s" for r in runs)
        h.append(f"<p class='note'>Room <b>{esc(meta.get('room', ''))}</b>: {esc(meta.get('bundle_note', ''))}. "
                 f"<code>{esc(meta.get('server', 'lightloop serve'))}</code> served one test case, "
                 f"the paper's recommended design ({esc(X.BY_KEY[meta['experiment']].name)}, scenario "
                 f"<a href='{_rel(self.out, d / meta['scenario'])}'>{esc(meta['scenario'])}</a>, "
                 "from the paper's table), and each controller drove the whole day through its HTTP "
                 f"API from a separate process, one request per tick of the law ({meta['iterations']} "
                 f"updates and one end-of-step reading per daylight step, {meta['n_steps']} steps): "
                 f"{per}; {meta['seconds']:.0f} s in all on this machine.</p>")
        for case in dict.fromkeys(r.testcase for r in runs):
            h.append(kpi_table([r for r in runs if r.testcase == case]))
            png = d / f"{case}.png"
            if png.is_file():
                h.append(f"<img src='{_rel(self.out, png)}' alt='{esc(case)} power and setpoint error'>")
        h.append("<p class='note'>Lower is better in every column; the best is bold. Energy over the "
                 "day (kWh, and % of every fixture at full); RMS relative setpoint error "
                 "||y - y_des|| / ||y_des|| over the readings; hours the worst sensor reads below "
                 f"{fmt(100 * phi if phi is not None else None)} % of its setpoint's luminance; neighbour brightness and colour spreads; the largest command jump "
                 "between two requests and the number above 0.1 (flicker-like switching); the "
                 "controller's time per step includes the HTTP round trip. Formulas: docs/serve.md, "
                 "\"KPIs\". Computed from "
                 f"<a href='{_rel(self.out, d / 'leaderboard.json')}'>leaderboard.json</a>; the bench's "
                 f"own page: <a href='{_rel(self.out, d / 'index.html')}'>leaderboard</a>.</p>")
        cmp = bench.law_vs_simulate(steps, self.runs.get(meta["experiment"]))
        if cmp is None:
            h.append(f"<p class='note'>No in-process run of {esc(meta['experiment'])} to compare with "
                     "(run the demo's Experiment 1).</p>")
        elif not cmp["steps"]:
            h.append(self.findings_html([(f"The paper's law through the server and the in-process run of "
                                          f"{meta['experiment']} differ in shape ({cmp['shape']}).", False)],
                                        "Checked on the saved runs"))
        else:
            h.append(self.findings_html([(
                f"The paper's law through the server (an external client, {meta['iterations'] + 1} HTTP "
                f"requests per daylight step) equals the demo's own in-process run of "
                f"{meta['experiment']} (scenario.simulate) to float rounding: over {cmp['steps']} steps the "
                f"largest command difference is {cmp['du']:.1e} and the largest reading difference "
                f"{cmp['dy_rel']:.1e} of the largest reading.", cmp["match"])],
                "Checked on the saved runs"))
        by = {r.controller: r.kpi for r in runs}
        self.summary.append(("bench", st, ", ".join(
            f"{c} {by[c]['energy_pct_full']:.0f} % of full, RMS err {by[c]['rms_rel_error']:.3f}"
            for c in ("paper_law", "pi", "onoff") if c in by and by[c].get("energy_pct_full") is not None
            and by[c].get("rms_rel_error") is not None)
            + (f"; law = simulate to {cmp['du']:.0e}" if cmp and cmp.get("steps") else "")))
        return "\n".join(h)

    def header(self) -> str:
        s = self.state
        li = []
        rooms = s.get("rooms") or {}
        for room, r in rooms.items():
            li.append(f"<li>room {esc(room)}: {esc(r.get('status', ''))} &mdash; "
                      f"{esc(r.get('note', ''))}"
                      + (f" ({r['seconds']:.0f} s)" if isinstance(r.get("seconds"), (int, float)) else "")
                      + "</li>")
        fin = s.get("finished")
        when = (f"started {esc(s.get('started'))}, " +
                (f"finished {esc(fin)}" if fin else "<b>still running</b> (reload to update)")
                if s else "rebuilt from saved runs")
        toc = " | ".join(f"<a href='#{k}'>{esc(X.SECTION_TITLES[k])}</a>" for k in X.SECTIONS)
        glance = "".join(f"<tr><td class='l'><a href='#{esc(a)}'>{esc(X.SECTION_TITLES.get(a, a))}</a></td>"
                         f"<td class='l'>{esc(b)}</td><td class='l'>{esc(c)}</td></tr>"
                         for a, b, c in self.summary)
        glance = (f"<table><tr><th class='l'>section</th><th class='l'>status</th>"
                  f"<th class='l'>key figure</th></tr>{glance}</table>" if glance else "")
        q = s.get("quality", "draft")
        only = [str(x) for x in (s.get("only") or [])]
        if set(X.SECTIONS) <= set(only):
            only = []
        cmd = "lightloop demo" + (f" --quality {q}" if q != "draft" else "") + (
            f" --only {','.join(only)}" if only else "")
        repro = (f"<p class='note'>Reproduce: <code>{esc(cmd)}</code> (lightloop {esc(__version__)}"
                 f"{esc(source_revision())}). Quality {esc(q)}: draft bakes are noisy (a few % per "
                 "basis; docs/validation.md), preview and final trade time for less noise. Weights: "
                 "aUc colour uniformity, aUb brightness uniformity, aE energy, in the paper's cost "
                 "J = muQ + aUc muUc + aUb muUb + aE muE; readings are normalised (the largest entry "
                 "of the transport C is 1; each room note gives lux) and commands run from 0 (off) to "
                 "1 (full).</p>")
        refresh = "" if (not s or fin) else "<meta http-equiv='refresh' content='15'>"
        return (f"<!doctype html><html lang='en'><head><meta charset='utf-8'><link rel=\"icon\" href=\"data:,\">{refresh}<title>lightloop demo report"
                f"</title><style>{CSS}</style></head><body><h1>lightloop demo: the paper's experiments, "
                f"re-run in our rooms</h1><p>Quality <b>{esc(s.get('quality', '?'))}</b>; {when}.</p>"
                f"{glance}{repro}<ul>{''.join(li)}</ul><p>{toc}</p>")


def source_revision() -> str:
    """``", commit abc1234"`` (``+ local changes`` when the tree is dirty) when the package is a
    git checkout, else ``""``: which code made the page."""
    import subprocess

    here = Path(__file__).resolve().parent.parent
    try:
        rev = subprocess.run(["git", "-C", str(here), "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True, timeout=10)
        if rev.returncode != 0:
            return ""
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return ""
    return f", commit {rev.stdout.strip()}" + (" + local changes" if dirty.stdout.strip() else "")


def build_report(out: str | Path) -> Path:
    """(Re)build ``out/report/index.html`` from the saved runs; returns its path."""
    out = Path(out)
    pg = Page(out)
    body = []
    for sec in X.SECTIONS:
        if sec == "exp1":
            body.append(pg.sec_experiments("exp1", [e.key for e in X.experiments_in("exp1")],
                                           "Exp-1a", None, exp1_findings))
        elif sec == "exp2":
            body.append(pg.sec_experiments("exp2", [e.key for e in X.experiments_in("exp2")],
                                           "Exp-2 baseline", None, exp2_findings))
        elif sec == "exp3":
            body.append(pg.sec_experiments("exp3", [e.key for e in X.experiments_in("exp3")],
                                           "Exp-3 baseline (constant occupancy input)", "Exp-1a",
                                           exp3_findings))
        elif sec == "exp4":
            body.append(pg.sec_exp4())
        elif sec == "video":
            body.append(pg.sec_video())
        elif sec == "sweep":
            body.append(pg.sec_sweep())
        elif sec == "shade":
            body.append(pg.sec_shade())
        elif sec == "annual":
            body.append(pg.sec_annual())
        elif sec == "bench":
            body.append(pg.sec_bench())
    text = pg.header() + "\n".join(body) + "\n</body></html>\n"
    path = pg.rep / "index.html"
    atomic_write_text(path, text)
    atomic_write_text(pg.rep / "summary.json", json.dumps(
        {"sections": [{"section": a, "status": b, "figure": c} for a, b, c in pg.summary]}, indent=1))
    return path
