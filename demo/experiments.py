"""The paper's experiment series as one Python table: the single source of truth for the demo.

Every run the demo makes is an :class:`Experiment` here: which built-in room, which weights
(``alpha_Uc, alpha_Ub, alpha_E``, possibly a schedule), daylight on or off, the per-fixture
setpoint, and which earlier run its energy is normalised against. The paper's own numbers
(section 5 of the reference paper) sit beside each run in ``paper`` so the report can print
them next to ours.

Why Python and not the scenario TOMLs in ``demo/scenarios/``: the demo runs the same
experiments on bundles it bakes (or that a test injects) under ``out/bundles/<room>``, and
it needs extra facts the scenario format does not carry (which fixtures to plot, which run
is the baseline, the paper's figures). The TOMLs ship the same weights for ``lightloop
simulate`` users; ``tests/demo/test_experiments.py`` checks the two agree where both exist.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

#: The paper's uniform per-fixture setpoint (sections 5.1, 5.2).
UNIFORM_SETPOINT = (0.48, 0.50, 0.52)
#: Initial LED command of every run ("a darkened room", section 5.1).
INITIAL_U = (0.1, 0.1, 0.1)
#: Controller iterations between daylight steps (section 4.3).
ITERATIONS = 30
#: Working-hours window over which energy is averaged (section 5.1).
ENERGY_WINDOW = ("08:00", "20:00")

#: Experiment 3: fixtures above the seated occupants at full white, the rest dimmed.
OCCUPIED_FIXTURES = ("22", "27", "28", "29", "34")
OCCUPIED_U = (1.0, 1.0, 1.0)
AMBIENT_U = (0.04, 0.04, 0.04)

#: Experiment 4 (section 5.4): 60 s run, 144 frames.
EXP4_SECONDS = 60.0
EXP4_STEPS = 144
EXP4_SETPOINT = (0.3, 0.3, 0.4)
EXP4_SWITCH_S = 30.0          # alpha_E = 0 before, 0.04 from here on
EXP4_ALPHA_E = 0.04
EXP4_TWIN_EFFECTS = ("crosstalk", "angular_response")


@dataclass(frozen=True)
class Experiment:
    """One controller run of the series.

    ``weights`` is ``(alpha_Uc, alpha_Ub, alpha_E)``; ``setpoint`` is ``"uniform"`` (every
    fixture at :data:`UNIFORM_SETPOINT`) or ``"occupancy"`` (Experiment 3's pools of light).
    ``baseline`` names the run whose working-hours energy is 100 %; ``paper`` holds the
    paper's figures: ``pct_baseline`` (percent of that baseline) and ``pct_full`` (percent of
    every fixture fully on), ``pct_other`` (percent of ``other_baseline``).
    ``focus`` are the paper's fixture numbers plotted over the day.
    """

    key: str
    group: str
    room: str
    title: str
    weights: tuple[float, float, float]
    daylight: bool
    setpoint: str = "uniform"
    baseline: str | None = None
    other_baseline: str | None = None
    paper: dict[str, float] = field(default_factory=dict)
    focus: tuple[str, ...] = ("35", "33")
    note: str = ""

    @property
    def label(self) -> str:
        a_uc, a_ub, a_e = self.weights
        return f"aUc={_g(a_uc)}, aUb={_g(a_ub)}, aE={_g(a_e)}, daylight {'on' if self.daylight else 'off'}"


def _g(x: float) -> str:
    return f"{x:g}"


EXPERIMENTS: tuple[Experiment, ...] = (
    # ---- Experiment 1: conference-60 -------------------------------------------------
    Experiment("exp1a", "exp1", "conference-60", "Exp-1a: no daylight, no energy weight",
               (0.0, 0.0, 0.0), daylight=False),
    Experiment("exp1b", "exp1", "conference-60", "Exp-1b: no daylight, aE = 0.1",
               (0.0, 0.0, 0.1), daylight=False, baseline="exp1a", paper={"pct_baseline": 78}),
    Experiment("exp1c", "exp1", "conference-60", "Exp-1c: daylight, no uniformity weights",
               (0.0, 0.0, 0.0), daylight=True, baseline="exp1a"),
    Experiment("exp1d", "exp1", "conference-60", "Exp-1d: daylight, aUc = 1",
               (1.0, 0.0, 0.0), daylight=True, baseline="exp1a"),
    Experiment("exp1e-0.001", "exp1", "conference-60", "Exp-1e: daylight, aUc = 1, aUb = 0.001",
               (1.0, 0.001, 0.0), daylight=True, baseline="exp1a",
               paper={"pct_baseline": 79, "pct_full": 39}),
    Experiment("exp1e-0.01", "exp1", "conference-60", "Exp-1e: daylight, aUc = 1, aUb = 0.01",
               (1.0, 0.01, 0.0), daylight=True, baseline="exp1a", paper={"pct_baseline": 83}),
    Experiment("exp1e-0.1", "exp1", "conference-60", "Exp-1e: daylight, aUc = 1, aUb = 0.1",
               (1.0, 0.1, 0.0), daylight=True, baseline="exp1a", paper={"pct_baseline": 84}),
    Experiment("exp1e-1", "exp1", "conference-60", "Exp-1e: daylight, aUc = 1, aUb = 1",
               (1.0, 1.0, 0.0), daylight=True, baseline="exp1a", paper={"pct_baseline": 85}),
    Experiment("exp1f", "exp1", "conference-60", "Exp-1f: daylight, aUc = 1, aUb = 0.001, aE = 0.1",
               (1.0, 0.001, 0.1), daylight=True, baseline="exp1a",
               paper={"pct_baseline": 63, "pct_full": 31}),
    # ---- Experiment 2: conference-16 -------------------------------------------------
    Experiment("exp2-base", "exp2", "conference-16",
               "Exp-2 baseline: no daylight (converged setpoint inputs)",
               (1.0, 0.001, 0.0), daylight=False, focus=("14", "13"),
               note="the paper normalises Exp-2 'with respect to the converged LED inputs "
                    "without disturbance'; this is that run"),
    Experiment("exp2a", "exp2", "conference-16", "Exp-2a: daylight, aUc = 1, aUb = 0.001",
               (1.0, 0.001, 0.0), daylight=True, baseline="exp2-base",
               paper={"pct_baseline": 50}, focus=("14", "13")),
    Experiment("exp2b", "exp2", "conference-16", "Exp-2b: daylight, aUc = 1, aUb = 0.05",
               (1.0, 0.05, 0.0), daylight=True, baseline="exp2-base",
               paper={"pct_baseline": 55}, focus=("14", "13")),
    # ---- Experiment 3: occupancy pools on conference-60 ------------------------------
    Experiment("exp3-base", "exp3", "conference-60",
               "Exp-3 baseline: occupancy setpoint, no daylight (the constant input of Fig. 14)",
               (1.0, 0.001, 0.0), daylight=False, setpoint="occupancy",
               focus=("22", "34", "45")),
    Experiment("exp3", "exp3", "conference-60", "Exp-3: occupancy pools, daylight, aUc = 1, aUb = 0.001",
               (1.0, 0.001, 0.0), daylight=True, setpoint="occupancy", baseline="exp3-base",
               other_baseline="exp1a",
               paper={"pct_baseline": 82, "pct_other": 19, "pct_full": 9},
               focus=("22", "34", "45")),
)

BY_KEY: dict[str, Experiment] = {e.key: e for e in EXPERIMENTS}

#: Experiment 4 runs three traces from one controller design (see demo/exp4.py).
EXP4 = {
    "key": "exp4", "room": "smart-space",
    "title": "Exp-4: smart-space testbed, measured vs calibrated vs uncalibrated",
    "weights_before": (1.0, 0.01, 0.0), "weights_after": (1.0, 0.01, EXP4_ALPHA_E),
}

#: Sections of the demo, in the order they run (see docs/demo.md, "Order").
SECTIONS = ("exp4", "exp1", "exp3", "video", "sweep", "shade", "exp2")
#: Which built-in room each section needs.
SECTION_ROOMS = {"exp4": "smart-space", "exp1": "conference-60", "exp3": "conference-60",
                 "video": "conference-60", "sweep": "conference-60", "shade": "conference-60",
                 "exp2": "conference-16"}
SECTION_TITLES = {
    "exp1": "Experiment 1: conference room, 60 panels",
    "exp2": "Experiment 2: conference room, 16 troffers",
    "exp3": "Experiment 3: occupancy-specific lighting",
    "exp4": "Experiment 4: smart-space testbed, calibration",
    "video": "Day-long video (fixed camera)",
    "sweep": "Weight sweep: energy vs non-uniformity vs setpoint error",
    "shade": "Daylight what-if: Exp-1e with the daylight scaled",
}
#: The experiment the video shows (the paper's recommended design, Exp-1e with aUb = 0.001).
VIDEO_EXPERIMENT = "exp1e-0.001"

#: Weight sweep grid (alpha_Uc fixed at 1 as in Exp-1d..1f).
SWEEP_A_UB = (0.0, 0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0)
SWEEP_A_E = (0.0, 0.01, 0.03, 0.1, 0.3)
SWEEP_A_UC = 1.0


def experiments_in(section: str) -> list[Experiment]:
    """The runs of one section (Exp-3 also needs Exp-1a as its second baseline)."""
    runs = [e for e in EXPERIMENTS if e.group == section]
    if section == "exp3":
        runs = [BY_KEY["exp1a"]] + runs
    return runs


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


def to_json(e: Experiment) -> dict[str, Any]:
    return {"key": e.key, "group": e.group, "room": e.room, "title": e.title,
            "weights": list(e.weights), "daylight": e.daylight, "setpoint": e.setpoint,
            "baseline": e.baseline, "other_baseline": e.other_baseline, "paper": dict(e.paper),
            "focus": list(e.focus), "note": e.note}
