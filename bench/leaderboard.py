"""The leaderboard: every controller's KPIs on every test case, as a report page.

``write_leaderboard(out_dir, results)`` writes ``index.html`` (a KPI table per test case,
the best value of each column in bold, and its plot), ``leaderboard.json`` (every KPI of
every run) and one PNG per test case (power and relative setpoint error over time, and
energy against tracking error), all as one set (``bundle.atomic_write_files``: a failed
rewrite leaves the previous page whole).
"""

from __future__ import annotations

import html
import io
import json
import math
from pathlib import Path

import numpy as np

from .. import __version__
from ..bundle import atomic_write_files
from .runner import RunResult

#: (KPI key, column title, format, lower is better)
COLUMNS = [
    ("energy_kwh", "energy (kWh)", "{:.3f}"),
    ("energy_pct_full", "% of full output", "{:.1f}"),
    ("rms_rel_error", "RMS rel. setpoint error", "{:.4f}"),
    ("hours_below_max", "hours below (worst sensor)", "{:.2f}"),
    ("brightness_spread", "neighbour brightness spread", "{:.4f}"),
    ("colour_spread", "neighbour colour spread", "{:.4f}"),
    ("slew_max", "largest command jump", "{:.3f}"),
    ("slew_jumps", "jumps > 0.1", "{:d}"),
    ("ctrl_time_mean_s", "controller time / step (ms)", "ms"),
]


def _fmt(v, f: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "&ndash;"
    if f == "ms":
        return f"{1e3 * v:.2f}"
    return f.format(int(v)) if f == "{:d}" else f.format(v)


def _plot_png(case: str, runs: list[RunResult]) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(13, 3.6))
    for r in runs:
        s = r.series
        if not s:
            continue
        h = np.asarray(s["time"], float) / 3600.0
        ax[0].plot(h, s["power_w"], label=r.label, lw=1)
        ax[1].plot(h, s["rel_error"], label=r.label, lw=1)
        k = r.kpi
        if k.get("energy_pct_full") is not None and k.get("rms_rel_error") is not None:
            ax[2].scatter(k["rms_rel_error"], k["energy_pct_full"], s=30)
            ax[2].annotate(r.controller, (k["rms_rel_error"], k["energy_pct_full"]), fontsize=8,
                           xytext=(3, 3), textcoords="offset points")
    ax[0].set(xlabel="hours since start", ylabel="electric power (W)", title="power")
    ax[1].set(xlabel="hours since start", ylabel="||y - y_des|| / ||y_des||",
              title="relative setpoint error")
    ax[2].set(xlabel="RMS relative setpoint error", ylabel="% of full output",
              title="energy vs tracking")
    ax[2].margins(0.25)
    ax[0].legend(fontsize=7)
    fig.suptitle(case)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return buf.getvalue()


def leaderboard_json(results: list[RunResult]) -> dict:
    return {"version": __version__,
            "columns": [{"key": k, "title": t} for k, t, _ in COLUMNS],
            "runs": [{"testcase": r.testcase, "controller": r.controller, "label": r.label,
                      "n_advances": r.n_advances, "wall_s": r.wall_s, "kpi": r.kpi}
                     for r in results]}


def runs_from_json(data: dict) -> list[RunResult]:
    """The runs of a ``leaderboard.json`` (as :func:`leaderboard_json` wrote them; no series)."""
    return [RunResult(testcase=r["testcase"], controller=r["controller"], label=r["label"],
                      kpi=dict(r["kpi"]), n_advances=int(r["n_advances"]), wall_s=float(r["wall_s"]))
            for r in data["runs"]]


def kpi_table(runs: list[RunResult]) -> str:
    """The HTML KPI table of one test case's runs, formatted from their numbers (best in bold)."""
    best = {}
    for k, _, _ in COLUMNS:
        vals = [r.kpi.get(k) for r in runs if r.kpi.get(k) is not None]
        best[k] = min(vals) if vals else None
    head = "".join(f"<th>{html.escape(t)}</th>" for _, t, _ in COLUMNS)
    rows = []
    for r in runs:
        cells = []
        for k, _, f in COLUMNS:
            v = r.kpi.get(k)
            s = _fmt(v, f)
            cells.append(f"<td><b>{s}</b></td>" if v is not None and v == best[k] and len(runs) > 1
                         else f"<td>{s}</td>")
        rows.append(f"<tr><td>{html.escape(r.label)}</td>{''.join(cells)}</tr>")
    return f"<table><tr><th>controller</th>{head}</tr>{''.join(rows)}</table>"


def render_html(results: list[RunResult], pngs: dict[str, str], note: str = "") -> str:
    cases = list(dict.fromkeys(r.testcase for r in results))
    parts = [f"<h2>{html.escape(c)}</h2>" + kpi_table([r for r in results if r.testcase == c])
             + f'<p><img src="{html.escape(pngs[c])}" alt="{html.escape(c)} plots"></p>'
             for c in cases]
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>lightloop bench leaderboard</title>
<style>body{{font-family:sans-serif;margin:2em;max-width:80em}}
table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:.25em .5em;text-align:right}}
td:first-child,th:first-child{{text-align:left}}</style></head><body>
<h1>lightloop bench: leaderboard</h1>
<p>Every controller ran each test case through the bench's HTTP API (<code>lightloop serve</code>,
docs/serve.md), one test run each. Lower is better in every column; the best value is bold.
KPI definitions: docs/serve.md, "KPIs". The controller time includes the HTTP round trip.
{html.escape(note)}</p>
{''.join(parts)}
<p>lightloop {html.escape(__version__)}; data: <a href="leaderboard.json">leaderboard.json</a></p>
</body></html>
"""


def write_leaderboard(out_dir, results: list[RunResult], note: str = "") -> Path:
    """Write the page, its JSON and plots into ``out_dir`` as one set; return the page."""
    out = Path(out_dir)
    files: dict[str, bytes | str] = {}
    pngs = {}
    for c in dict.fromkeys(r.testcase for r in results):
        name = f"{c}.png"
        files[name] = _plot_png(c, [r for r in results if r.testcase == c])
        pngs[c] = name
    files["leaderboard.json"] = json.dumps(leaderboard_json(results), indent=1) + "\n"
    files["index.html"] = render_html(results, pngs, note)
    atomic_write_files(out, files)
    return out / "index.html"
