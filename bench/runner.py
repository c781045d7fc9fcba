"""Run one controller through one test case over HTTP, as any client would.

The loop is BOPTEST's (its example ``interface.py`` does the same): select the test case,
read its points, initialize, set the step, then ``advance`` with the controller's inputs
until the answer is empty (the test period is over), read the KPIs and the results, stop.

With ``steps=True`` the result also holds every command and reading at each daylight
step's end (the bench's last tick of the step, where ``simulate``'s trace records them):
``series["t_steps"]`` (T,), ``series["u_steps"]`` (T, 3N), ``series["y_steps"]`` (T, 3M),
so a run of the paper's law can be compared with ``simulate`` entry by entry.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..bundle import Bundle
from ..serve.law import TickGrid
from .client import BenchClient
from .controllers import CaseInfo


@dataclass
class RunResult:
    testcase: str
    controller: str
    label: str
    kpi: dict
    n_advances: int
    wall_s: float
    series: dict = field(default_factory=dict)  # time, power_w, rel_error (per returned
    #                                               reading); t_steps, u_steps, y_steps


def step_end_rows(times, baseline: dict) -> np.ndarray:
    """Row of each daylight step's end (tick ``K`` of the step) in a results time column."""
    grid = TickGrid(baseline["step_times"], baseline["step_durations"], baseline["iterations"])
    ends = np.array([grid.time(t * (grid.K + 1) + grid.K) for t in range(grid.T)])
    t = np.asarray(times, dtype=float)
    idx = np.searchsorted(t, ends - grid.tol)
    if idx.size and (idx[-1] >= t.size or np.abs(t[idx] - ends).max() > grid.tol):
        raise ValueError("the results do not hold a reading at every daylight step's end "
                         "(the run did not advance one tick at a time)")
    return idx


def run_controller(client: BenchClient, testcase: str, factory: Callable[[CaseInfo], object], *,
                   start_time: float = 0.0, warmup_period: float = 0.0, step: float | None = None,
                   bundle: Bundle | None = None, max_advances: int = 1_000_000,
                   results: bool = True, steps: bool = False) -> RunResult:
    """Drive ``factory(info)``'s ``compute`` through a fresh test run of ``testcase``."""
    run = client.select(testcase)
    t0 = time.perf_counter()
    try:
        info = CaseInfo.fetch(run, bundle)
        ctl = factory(info)
        state = run.initialize(start_time, warmup_period)
        run.set_step(step or getattr(ctl, "step", None) or info.tick)
        n = 0
        while state and n < max_advances:
            state = run.advance(ctl.compute(state))
            n += int(bool(state))
        kpi = run.kpi()
        series = {}
        if results:
            end = run.scenario()["end_time"]
            names = ["P_el_y"] + info.names.y_names + (info.names.u_names if steps else [])
            res = run.results(names, start_time, end)
            Y = np.array([res[k] for k in info.names.y_names], dtype=float).T
            r = Y - info.y_des
            series = {"time": res["time"], "power_w": res["P_el_y"],
                      "rel_error": (np.linalg.norm(r, axis=1)
                                    / max(float(np.linalg.norm(info.y_des)), 1e-300)).tolist()}
            if steps:
                i = step_end_rows(res["time"], info.baseline)
                U = np.array([res[k] for k in info.names.u_names], dtype=float).T
                series.update(t_steps=np.asarray(res["time"], float)[i], u_steps=U[i], y_steps=Y[i])
        return RunResult(testcase=testcase, controller=getattr(ctl, "name", type(ctl).__name__),
                         label=getattr(ctl, "label", type(ctl).__name__), kpi=kpi, n_advances=n,
                         wall_s=time.perf_counter() - t0, series=series)
    finally:
        run.stop()
