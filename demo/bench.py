"""The demo's bench section: the example controllers drive conference-60 through a real server.

Issue 18's acceptance, run by the demo: ``lightloop serve`` starts as a child process on a
free loopback port with one test case, the paper's recommended design (Exp-1e, aUb =
0.001, daylight on: :data:`EXPERIMENT`, the row of ``scenario/paper.py`` that
``demo/scenarios/exp1e-0.001.toml`` is written from), and the bench's built-in controllers
(:data:`CONTROLLERS`: the paper's law as an external HTTP client, the PI dimmer per
fixture, on/off with a deadband, and the accelerated law ``law = "apg"``) each run the
whole day over HTTP, one request per tick of the law (the bench's default step:
``K + 1 = 31`` readings per 10-minute daylight step). The machinery is ``lightloop bench``'s
own (:func:`lightloop.bench.cli.run_bench`, :func:`lightloop.bench.leaderboard.write_leaderboard`).

Saved in ``out/runs/bench/``: the leaderboard (``index.html``, ``leaderboard.json`` with every
KPI of every run, ``<case>.png``), the scenario file the server read, ``steps.npz`` (for the
paper's law and the accelerated law through the server, every command and reading at each
daylight step's end: ``<name>_t`` (T,), ``<name>_u`` (T, 3N), ``<name>_y`` (T, 3M)) and
``meta.json`` (written last). The report recomputes its table from ``leaderboard.json`` and
compares ``paper_law_u`` / ``paper_law_y`` with the demo's in-process run of
:data:`EXPERIMENT` (``out/runs/exp1e-0.001/trace.npz``, ``scenario.simulate``).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..bench.cli import run_bench
from ..bench.controllers import BUILTIN
from ..bench.leaderboard import write_leaderboard
from ..bundle import Bundle, atomic_write_text, save_bundle
from ..scenario import paper
from . import experiments as X
from . import metrics, pipeline

#: The day the controllers run: the paper's recommended design.
EXPERIMENT = "exp1e-0.001"
#: The bench's built-in controllers, in the leaderboard's order.
CONTROLLERS = ("paper_law", "pi", "onoff", "apg")
#: Controllers whose step-end commands and readings are kept (compared with ``simulate``).
STEP_TRACES = ("paper_law", "apg")
#: Seconds the server may take to print its address (it loads the bundle first).
START_TIMEOUT_S = 120.0
#: The paper's law through the server equals ``simulate`` when the largest command
#: difference is at most this (commands are in [0, 1]; float rounding is ~1e-15 per
#: operation, the fast linear path of ``simulate`` sums in another order).
MATCH_TOL = 1e-9


def run_bench_demo(bundle: Bundle, out_dir: Path, *, source: str, note: str,
                   progress: Callable[[str], None] = print,
                   start_timeout: float = START_TIMEOUT_S) -> str:
    """Serve ``bundle`` with :data:`EXPERIMENT`'s scenario, run :data:`CONTROLLERS` through
    it, save everything in ``out_dir``; return the one-line status."""
    t0 = time.perf_counter()
    exp = X.BY_KEY[EXPERIMENT]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "meta.json").unlink(missing_ok=True)  # incomplete until written again
    scn = out_dir / f"{EXPERIMENT}.toml"
    # the table's scenario file; its bundle line is replaced by the server's BUNDLE argument
    atomic_write_text(scn, paper.scenario_toml(exp))
    with tempfile.TemporaryDirectory(prefix="lightloop-bench-") as tmp:
        bdir = Path(bundle.path) if bundle.path else save_bundle(bundle, Path(tmp) / "bundle")
        progress(f"  bench: lightloop serve {bdir.name} --scenario {scn.name}; controllers "
                 f"{', '.join(CONTROLLERS)}, a day each, one request per tick")
        results = run_bench([str(bdir), "--scenario", str(scn)], [BUILTIN[c] for c in CONTROLLERS],
                            steps_of=STEP_TRACES, start_timeout=start_timeout,
                            progress=lambda s: progress("  " + s))
    write_leaderboard(out_dir, results, note=f"Demo run: {exp.name} on {bundle.room}.")
    arrays: dict[str, np.ndarray] = {}
    for r in results:
        if "u_steps" in r.series:
            arrays.update({f"{r.controller}_t": r.series["t_steps"],
                           f"{r.controller}_u": r.series["u_steps"],
                           f"{r.controller}_y": r.series["y_steps"]})
    pipeline.save_npz(out_dir / "steps.npz", arrays)
    seconds = time.perf_counter() - t0
    pipeline.write_meta(out_dir, {
        "key": "bench", "experiment": EXPERIMENT, "room": bundle.room, "bundle_source": source,
        "bundle_note": note, "bundle_path": str(bundle.path) if bundle.path else None,
        "scenario": scn.name, "controllers": list(CONTROLLERS), "iterations": exp.iterations,
        "n_steps": bundle.n_times, "n_fixtures": bundle.n_fixtures, "n_sensors": bundle.n_sensors,
        "step": "tick", "seconds": round(seconds, 2),
        "server": f"lightloop serve BUNDLE --scenario {scn.name} --port 0 (loopback)"})
    return (f"{len(results)} controllers x {results[0].n_advances if results else 0} advances "
            f"over HTTP in {seconds:.0f} s")


def load_bench(out_dir: Path) -> tuple[dict[str, Any], dict[str, Any], dict[str, np.ndarray]] | None:
    """(leaderboard.json, meta.json, steps.npz) of a complete save, or None."""
    d = Path(out_dir)
    got = metrics.load_saved(d, "steps.npz")
    if got is None or not (d / "leaderboard.json").is_file():
        return None
    steps, meta = got
    return metrics.read_json(d / "leaderboard.json"), meta, steps


def law_vs_simulate(steps: dict[str, np.ndarray], run: metrics.Run | None) -> dict[str, Any] | None:
    """The paper's law through the server against the in-process run: the largest command
    difference, the largest reading difference relative to the largest reading, and the
    number of steps compared (None without both)."""
    if run is None or "paper_law_u" not in steps:
        return None
    U, Y = np.asarray(steps["paper_law_u"], float), np.asarray(steps["paper_law_y"], float)
    u, y = np.asarray(run.trace["u"], float), np.asarray(run.trace["y"], float)
    if U.shape != u.shape or Y.shape != y.shape:
        return {"steps": 0, "shape": f"server {U.shape}, in-process {u.shape}"}
    return {"steps": int(U.shape[0]), "du": float(np.abs(U - u).max()),
            "dy_rel": float(np.abs(Y - y).max() / max(float(np.abs(y).max()), 1e-300)),
            "match": bool(np.abs(U - u).max() <= MATCH_TOL)}


__all__ = ["EXPERIMENT", "CONTROLLERS", "MATCH_TOL", "run_bench_demo", "load_bench",
           "law_vs_simulate"]
