"""What the demo runs: the paper's experiments (from ``scenario.paper``) and the demo's own parts.

The paper's runs -- weights, daylight, setpoints, baselines and the paper's figures -- are
the table in ``scenario/paper.py``, the single source of truth that the add-on's presets,
the Experiment-4 protocol and the scenario files in ``demo/scenarios/`` are derived from
as well. This module only adds what belongs to the demo: the order of its sections, their
titles, which room each needs, the experiment the video shows and the weight-sweep grid.
"""

from __future__ import annotations

from ..scenario import paper
from .annual import TITLE as ANNUAL_TITLE
from ..scenario.paper import (ENERGY_WINDOW, EXP4, EXP4_TWIN_EFFECTS, ITERATIONS,  # noqa: F401
                              UNIFORM_SETPOINT)
from ..scenario.paper import DARK_ROOM as INITIAL_U  # noqa: F401
from ..scenario.paper import Run as Experiment

#: The runs of Experiments 1-3 (Experiment 4 runs three traces from one design: demo/exp4.py).
EXPERIMENTS: tuple[Experiment, ...] = tuple(r for r in paper.RUNS if r.group != "exp4")
BY_KEY: dict[str, Experiment] = {e.key: e for e in EXPERIMENTS}

#: Sections of the demo, in the order they run (see docs/demo.md, "Order").
SECTIONS = ("exp4", "annual", "exp1", "exp3", "video", "sweep", "shade", "exp2", "bench")
#: The experiment the video shows (the paper's recommended design, Exp-1e with aUb = 0.001).
VIDEO_EXPERIMENT = "exp1e-0.001"
SECTION_TITLES = {
    **{g.key: g.title for g in paper.GROUPS.values()},
    "video": "Day-long video (fixed camera)",
    "sweep": "Weight sweep: energy vs non-uniformity vs setpoint error",
    "shade": "Daylight what-if: Exp-1e with the daylight scaled",
    "annual": ANNUAL_TITLE,
    "bench": "Test bench: the example controllers through lightloop serve",
}

#: Weight sweep grid (alpha_Uc fixed at 1 as in Exp-1d..1f).
SWEEP_A_UB = (0.0, 0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0)
SWEEP_A_E = (0.0, 0.01, 0.03, 0.1, 0.3)
SWEEP_A_UC = 1.0


def experiments_in(section: str) -> list[Experiment]:
    """The runs of one section (Exp-3 also needs its second baseline, Exp-1a)."""
    runs = [e for e in EXPERIMENTS if e.group == section]
    others = dict.fromkeys(e.other_baseline for e in runs if e.other_baseline)
    return [BY_KEY[k] for k in others] + runs


def parse_only(only: str | list[str] | tuple[str, ...] | None) -> tuple[str, ...]:
    """``--only exp1,sweep`` -> the sections to run, in the demo's fixed order."""
    if only is None or only == "" or only == []:
        return SECTIONS
    items = only.split(",") if isinstance(only, str) else list(only)
    items = [s.strip().lower() for s in items if s.strip()]
    bad = [s for s in items if s not in SECTIONS]
    if bad:
        raise ValueError(f"--only: unknown part(s) {', '.join(bad)}; choose from "
                         f"{','.join(SECTIONS)}")
    return tuple(s for s in SECTIONS if s in items)
