"""Validation results: rows (ours, reference, ratio, tolerance), cases, and the report.

A :class:`Row` is one comparison. Its tolerance comes from :func:`tolerance`:

* at ``final`` quality the acceptance number of issue 6 (e.g. 0.5 % for direct light);
* at ``draft`` quality (what CI runs) ``K_SIGMA`` times the measured 1-sigma noise of the
  comparison plus a stated allowance for known non-noise effects, capped by ``cap``: a
  draft run so noisy that its tolerance would exceed the cap fails instead of passing
  vacuously.

The markdown report (:func:`write_report`) lists every row with sample counts and times,
and embeds the plots each case drew (matplotlib, Agg backend).
"""

from __future__ import annotations

import math
import os
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

K_SIGMA = 4.0  # draft tolerance = K_SIGMA * sigma + allowance


def tolerance(quality: str, *, final: float, sigma: float, allowance: float = 0.0,
              cap: float | None = None) -> tuple[float, str]:
    """The tolerance for one comparison and a short statement of where it comes from."""
    if quality == "final":
        return final, "final spec"
    tol = K_SIGMA * sigma + allowance
    how = f"{K_SIGMA:g} sigma + {allowance:.2g}"
    if cap is not None and tol > cap:
        return float("nan"), f"noise too high: {K_SIGMA:g} sigma + allowance = {tol:.3g} > cap {cap:.3g}"
    return tol, how


@dataclass
class Row:
    """One comparison. ``mode='rel'``: pass when ``|ours/ref - 1| <= tol``;
    ``mode='abs'``: pass when ``|ours - ref| <= tol`` (angles, zeros);
    ``mode='factor'``: pass when ``max(r, 1/r) <= 1 + tol`` with ``r = ours/ref`` (sanity
    bounds on documented model differences);
    ``mode='info'``: measured and reported, not asserted (documented differences)."""

    label: str
    ours: float
    ref: float
    tol: float
    unit: str = "lux"
    mode: str = "rel"
    sigma: float = 0.0      # 1-sigma noise of the ratio (rel) or of the difference (abs)
    ref_name: str = ""
    tol_how: str = ""

    @property
    def ratio(self) -> float:
        return self.ours / self.ref if self.ref else float("nan")

    @property
    def error(self) -> float:
        if self.mode == "abs":
            return self.ours - self.ref
        return self.ratio - 1.0

    @property
    def passed(self) -> bool:
        if self.mode == "info":
            return True
        if not math.isfinite(self.tol) or not math.isfinite(self.ours):
            return False
        if self.mode == "factor":
            r = self.ratio
            return r > 0 and max(r, 1.0 / r) <= 1.0 + self.tol
        return abs(self.error) <= self.tol

    def line(self) -> str:
        if self.mode == "abs":
            err = f"diff {self.error:+.4g} {self.unit}"
            tol = f"tol {self.tol:.3g} {self.unit}"
        elif self.mode == "factor":
            err = f"ratio {self.ratio:.5f}"
            tol = f"within x{1 + self.tol:.3g}"
        else:
            err = f"ratio {self.ratio:.5f}"
            tol = "info" if self.mode == "info" else f"tol {self.tol * 100:.3g} %"
        flag = "ok  " if self.passed else "FAIL"
        return (f"{flag} {self.label:<44s} ours {self.ours:12.6g}  ref {self.ref:12.6g} "
                f"{self.unit:<4s} {err}  {tol}  (sigma {self.sigma:.2g}; {self.tol_how})")


@dataclass
class CaseResult:
    name: str
    title: str
    quality: str
    rows: list[Row] = field(default_factory=list)
    settings: dict = field(default_factory=dict)   # sample counts, resolutions, ...
    timings: dict = field(default_factory=dict)    # seconds per component
    seconds: float = 0.0
    notes: list[str] = field(default_factory=list)  # measured findings, in words
    plot: Callable[[Path], list[str]] | None = None  # draws figures, returns file names

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.rows)

    def failures(self) -> list[Row]:
        return [r for r in self.rows if not r.passed]

    def summary(self) -> str:
        lines = [f"== {self.name}: {self.title} [{self.quality}] {self.seconds:.1f} s"]
        lines += ["   " + r.line() for r in self.rows]
        lines += ["   note: " + n for n in self.notes]
        return "\n".join(lines)


# --------------------------------------------------------------------------- markdown
def _fmt(v: float) -> str:
    if v == 0 or not math.isfinite(v):
        return f"{v:g}"
    return f"{v:.6g}"


def case_markdown(res: CaseResult, figs: list[str]) -> str:
    out = [f"## {res.name}: {res.title}", "",
           f"Quality `{res.quality}`, {res.seconds:.1f} s wall clock; "
           f"result: **{'PASS' if res.passed else 'FAIL'}** "
           f"({sum(r.passed for r in res.rows if r.mode != 'info')}"
           f"/{sum(r.mode != 'info' for r in res.rows)} rows within tolerance).", ""]
    if res.settings:
        out.append("Settings: " + ", ".join(f"{k} = `{v}`" for k, v in res.settings.items()))
        out.append("")
    if res.timings:
        out.append("Times: " + ", ".join(f"{k} {v:.2f} s" for k, v in res.timings.items()))
        out.append("")
    out += ["| # | check | ours | reference | unit | ratio / diff | tolerance | 1-sigma noise | pass |",
            "|---|---|---|---|---|---|---|---|---|"]
    for i, r in enumerate(res.rows, 1):
        if r.mode == "abs":
            err, tol = f"{r.error:+.3g}", f"{r.tol:.3g} ({r.tol_how})"
            sig = f"{r.sigma:.2g}"
        elif r.mode == "factor":
            err, tol = f"{r.ratio:.5f}", f"within x{1 + r.tol:.3g} ({r.tol_how})"
            sig = f"{r.sigma * 100:.2g} %"
        else:
            err = f"{r.ratio:.5f}"
            tol = "info" if r.mode == "info" else f"{r.tol * 100:.3g} % ({r.tol_how})"
            sig = f"{r.sigma * 100:.2g} %"
        out.append(f"| {i} | {r.label} ({r.ref_name}) | {_fmt(r.ours)} | {_fmt(r.ref)} | {r.unit} | "
                   f"{err} | {tol} | {sig} | {'yes' if r.passed else '**NO**'} |")
    out.append("")
    for n in res.notes:
        out.append(f"- {n}")
    if res.notes:
        out.append("")
    for f in figs:
        out.append(f"![{res.name}]({f})")
        out.append("")
    return "\n".join(out)


def write_report(results: list[CaseResult], out_dir: str | os.PathLike, *, quality: str,
                 total_seconds: float) -> Path:
    """Write ``validation.md`` and the plots into ``out_dir`` (atomic per file)."""
    from ...bundle import atomic_write_text

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    parts = ["# lightloop physical validation", "",
             f"Quality `{quality}`; {len(results)} case(s); total {total_seconds:.1f} s on "
             f"{platform.node()} ({os.cpu_count()} CPUs), {time.strftime('%Y-%m-%d %H:%M')}.",
             f"Overall: **{'PASS' if all(r.passed for r in results) else 'FAIL'}**.", "",
             "Draft tolerances are "
             f"{K_SIGMA:g} x the measured 1-sigma noise of each comparison plus a stated "
             "allowance; final tolerances are the acceptance numbers of issue 6. "
             "See docs/validation.md for the method and the known effects.", ""]
    for res in results:
        figs: list[str] = []
        for fn in ([res.plot] if res.plot is not None else []) + [plot_rows]:
            try:
                figs += fn(out) if fn is res.plot else fn(res, out)
            except Exception as e:  # a broken plot must not hide the numbers
                res.notes.append(f"plot failed: {e!r}")
        parts.append(case_markdown(res, figs))
    path = out / "validation.md"
    atomic_write_text(path, "\n".join(parts))
    return path


def plot_rows(res: CaseResult, out: Path) -> list[str]:
    """One bar per asserted relative row: error (%) with its tolerance band; absolute
    rows (angles, counts) in a second panel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    num = {id(r): i for i, r in enumerate(res.rows, 1)}   # the table's row numbers
    rel = [r for r in res.rows if r.mode in ("rel", "factor")]
    ab = [r for r in res.rows if r.mode == "abs"]
    if not rel and not ab:
        return []
    n = 2 if rel and ab else 1
    fig, axes = plt.subplots(n, 1, figsize=(10, 3.2 * n), squeeze=False)
    k = 0
    if rel:
        ax = axes[k][0]
        k += 1
        x = range(len(rel))
        err = [100 * (r.ratio - 1) for r in rel]
        tol = [100 * r.tol if r.mode == "rel" else 100 * r.tol for r in rel]
        ax.bar(x, err, color=["C2" if r.passed else "C3" for r in rel])
        ax.errorbar(x, err, yerr=[200 * r.sigma for r in rel], fmt="none", ecolor="k", lw=0.8)
        ax.plot(x, tol, "k_", ms=10)
        ax.plot(x, [-t for t in tol], "k_", ms=10)
        ax.set_ylabel("ours/ref - 1 (%)")
        ax.set_title(f"{res.name}: relative rows by table # (bars: error, 2-sigma whiskers; "
                     "dashes: tolerance)")
        ax.set_xticks(list(x))
        ax.set_xticklabels([str(num[id(r)]) for r in rel], fontsize=7)
        lim = max([abs(e) for e in err] + [t for t in tol if t == t] + [0.1])
        ax.set_ylim(-1.3 * lim, 1.3 * lim)
    if ab:
        ax = axes[k][0]
        x = range(len(ab))
        ax.bar(x, [abs(r.error) for r in ab], color=["C2" if r.passed else "C3" for r in ab])
        ax.plot(x, [r.tol for r in ab], "k_", ms=10)
        ax.set_yscale("symlog", linthresh=1e-6)
        ax.set_ylabel("|ours - ref| (row unit)")
        ax.set_title(f"{res.name}: absolute rows (dashes: tolerance)")
        ax.set_xticks(list(x))
        ax.set_xticklabels([str(num[id(r)]) for r in ab], fontsize=7)
    fig.tight_layout()
    return [savefig(fig, out / f"{res.name}_rows.png")]


def savefig(fig, path: Path) -> str:
    """Save a matplotlib figure atomically; return its file name."""
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    os.replace(tmp, path)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path.name
