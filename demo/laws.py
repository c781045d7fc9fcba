"""The paper's feedback law against the accelerated one (``law="apg"``) on a run's own problem.

A run saved by ``lightloop simulate`` (or the demo) holds everything its control problem
needs: the bundle's ``C`` and ``D``, the setpoint ``y_des``, the weight schedule, the number
of iterations ``K`` and the law it used. :func:`compare_run_laws` runs both laws on that
problem against the model plant ``y = C u + d_t`` and computes each step's optimum
``J*_t = min_u J_t(u)`` over the box (``controller.compare.law_cost_gaps``), and reports
per law

* ``day_ratio`` = sum_t J_t / sum_t J*_t: the day's cost against the best possible one (the
  headline: a ratio per step is meaningless where ``J*_t`` is ~0, e.g. a reachable setpoint
  at night);
* ``median_ratio`` over the steps with ``J*_t`` clearly above zero, and the share of steps
  within 1 % of the optimum (``J_t <= 1.01 J*_t``, or an excess below ``1e-9 (1 + |y_des|^2)``
  where the optimum is ~0);
* ``mean_excess`` = mean_t (J_t - J*_t), in the cost's own units.

As a check that the recomputation *is* the run, the run's own law recomputed here must give
the trace's ``J`` (to float rounding) when the run's plant was its bundle without noise;
``self_check`` holds the largest relative difference, and the report prints it. The result is
``laws.json`` (the demo writes it beside its run; ``lightloop report`` computes it once and keeps
it in its own folder). Formulas: docs/controller.md ("Accelerated law").
"""

from __future__ import annotations

import html
import json
from pathlib import Path
from typing import Any

import numpy as np

from ..bundle import Bundle, atomic_write_text
from ..controller.compare import law_cost_gaps
from ..controller.core import energy_weights
from ..controller.loop import LAWS

FILE = "laws.json"
WITHIN = 0.01          # "within 1 % of the optimum"


def _law_figures(J: np.ndarray, J_opt: np.ndarray, positive: np.ndarray, zero_tol: float) -> dict:
    excess = J - J_opt
    near = np.where(positive, J <= (1.0 + WITHIN) * J_opt, excess <= zero_tol)
    tot = float(J_opt.sum())
    return {"day_ratio": float(J.sum() / tot) if tot > 0 else None,
            "median_ratio": float(np.median(J[positive] / J_opt[positive])) if positive.any() else None,
            "within_1pct": float(np.mean(near)),
            "mean_excess": float(np.mean(excess)),
            "sum_J": float(J.sum())}


def compare_run_laws(bundle: Bundle, summary: dict, trace: dict[str, np.ndarray], *,
                     run_dir: str | Path | None = None) -> dict[str, Any]:
    """Both laws on the run's problem, against each step's optimum (module docstring);
    written to ``run_dir/laws.json`` when ``run_dir`` is given."""
    n = int(summary.get("n_steps") or len(trace["J"]))
    daylight = bool(summary.get("daylight", True)) and bundle.n_times >= n
    y_des = np.asarray(trace["y_des"], dtype=float)
    W = np.asarray(trace["weights"], dtype=float)
    u0 = summary.get("initial_u")
    if u0 is not None and len(u0) == 3:
        u0 = np.tile(np.asarray(u0, dtype=float), bundle.n_fixtures)
    g = law_cost_gaps(bundle.C, y_des, bundle.D if daylight else None, n,
                      adjacency=bundle.adjacency_index, e=energy_weights(bundle.power_w, bundle.n_fixtures),
                      weights=W, iterations=int(summary.get("iterations", 30)),
                      u0=None if u0 is None else np.asarray(u0, dtype=float), laws=LAWS)
    J_opt = g["J_opt"]
    y2 = float(y_des @ y_des)
    zero_tol = 1e-9 * (1.0 + y2)
    positive = J_opt > zero_tol
    own = str(summary.get("law") or "paper")
    res: dict[str, Any] = {
        "format": "lightloop-laws", "steps": n, "iterations": int(summary.get("iterations", 30)),
        "run_law": own, "daylight": daylight, "sum_J_opt": float(J_opt.sum()),
        "positive_steps": int(positive.sum()),
        "laws": {law: _law_figures(g[law]["J"], J_opt, positive, zero_tol) for law in LAWS},
    }
    plain = summary.get("plant") == "bundle" and not float(summary.get("noise_std") or 0.0) \
        and summary.get("model", "bundle") == "bundle" and own in g
    if plain:
        Jr = np.asarray(trace["J"], dtype=float)[:n]
        res["self_check"] = float(np.max(np.abs(g[own]["J"] - Jr) / np.maximum(np.abs(Jr), 1e-300)))
    else:
        res["self_check"] = None
        res["self_check_note"] = ("not checked: the run's plant was not its bundle's own transport "
                                  "without noise, so its J differs from the model's by design")
    res["per_step"] = {"J_opt": J_opt.tolist(), **{law: g[law]["J"].tolist() for law in LAWS}}
    if run_dir is not None:
        atomic_write_text(Path(run_dir) / FILE, json.dumps(res, indent=1, allow_nan=False) + "\n")
    return res


def load_laws(run_dir: str | Path) -> dict[str, Any] | None:
    p = Path(run_dir) / FILE
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return d if isinstance(d, dict) and d.get("format") == "lightloop-laws" else None


def _f(x: float | None, fmt: str) -> str:
    return "&ndash;" if x is None else format(x, fmt)


def laws_html(d: dict[str, Any], label: str = "") -> str:
    """The comparison as a table and one sentence (numbers from ``d``, i.e. laws.json)."""
    e = html.escape
    rows = []
    for law, f in d["laws"].items():
        mark = " (this run)" if law == d.get("run_law") else ""
        rows.append(f"<tr><td class='l'>{e(law)}{e(mark)}</td><td>{_f(f['day_ratio'], '.4f')}</td>"
                    f"<td>{_f(f['median_ratio'], '.4f')}</td><td>{100 * f['within_1pct']:.0f}</td>"
                    f"<td>{f['mean_excess']:.4g}</td></tr>")
    p, a = d["laws"].get("paper"), d["laws"].get("apg")
    sentence = ""
    if p and a and p["day_ratio"] and a["day_ratio"]:
        sentence = (f"With K = {d['iterations']} iterations per step the paper's law ends the day at "
                    f"{p['day_ratio']:.4f}x the optimal total cost, the accelerated law at "
                    f"{a['day_ratio']:.4f}x; its mean excess cost per step is "
                    f"{(p['mean_excess'] / a['mean_excess']) if a['mean_excess'] > 0 else float('inf'):.1f}x "
                    "smaller. ")
    chk = d.get("self_check")
    check = (f"Recomputing this run's own law reproduces its trace's cost to a relative "
             f"{chk:.1e}." if chk is not None else e(d.get("self_check_note", "")))
    head = ("<tr><th class='l'>law</th><th>day's cost / optimum</th><th>median J/J* per step</th>"
            "<th>% of steps within 1 % of J*</th><th>mean J - J*</th></tr>")
    return (f"<p>{e(label + ': ') if label else ''}{sentence}</p><table>{head}{''.join(rows)}</table>"
            f"<p class='note'>Both laws run the same {d['iterations']} iterations and sensor reads per "
            f"step on this run's model (its bundle's C{' and D' if d['daylight'] else ''}, setpoint "
            f"and weight schedule); J* is each step's optimum over the box (controller.compare; "
            f"the median counts the {d['positive_steps']} of {d['steps']} steps with J* clearly "
            f"above zero). {check} (docs/controller.md)</p>")
