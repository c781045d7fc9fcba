"""The reference paper's experiments (section 5) as one table: the single source of truth.

Every run of the paper's series is one :class:`Run` in :data:`RUNS`: its room, weights
``(alpha_Uc, alpha_Ub, alpha_E)`` and their change points, daylight on or off, setpoint,
initial state, iterations, time axis, the run its energy is normalised against, and the
paper's own figures beside it (``paper``). Everything else is derived from this table:

* ``lightloop demo`` runs the rows of Experiments 1-3 (``demo/experiments.py`` adds only
  the demo's own parts: the order of its sections, the sweep grid, the video);
* Experiment 4's protocol (``scenario.testbed.Exp4``) is the ``exp4`` row;
* the add-on's presets (``addon/presets.py``) are the rows;
* the scenario files ``demo/scenarios/<key>.toml`` that ``lightloop simulate`` runs are
  written from the rows by :func:`scenario_toml`, and the table in docs/demo.md by
  :func:`markdown_table`; ``python -m lightloop.scenario`` rewrites both, and a test
  checks that rewriting changes nothing.

A run's ``key`` (``exp1e-0.01``) is its one spelling: the scenario file is ``<key>.toml``,
the demo saves the run in ``out/runs/<key>/``, the add-on's preset identifier is the key.

Numbers not stated by the paper: Exp-1a/1b/1c do not state aUc and aUb; they are 0 (the
uniformity terms are introduced in Exp-1d and 1e). The baselines the paper describes in
words ("the converged LED inputs without disturbance", "the constant LED input of
Fig. 14") are explicit no-daylight runs (``exp2-base``, ``exp3-base``), so every
percentage is a ratio of two runs. Experiment 4 runs one controller iteration per frame,
not the 30 of section 4.3: docs/demo.md, "Experiment 4", says why.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..bundle import atomic_write_files, atomic_write_text
from .schedule import WEIGHT_KEYS

#: The paper's uniform per-fixture setpoint u_sp (sections 5.1, 5.2).
UNIFORM_SETPOINT = (0.48, 0.50, 0.52)
#: The initial LED command of Experiments 1-3: "a darkened room" (section 5.1).
DARK_ROOM = (0.1, 0.1, 0.1)
#: Controller iterations between daylight time steps (section 4.3).
ITERATIONS = 30
#: Working hours over which energy is averaged (section 5.1).
ENERGY_WINDOW = ("08:00", "20:00")
#: Experiment 3 (section 5.3): the fixtures above the seated occupants, at full white ...
OCCUPIED_FIXTURES = ("22", "27", "28", "29", "34")
OCCUPIED_U = (1.0, 1.0, 1.0)
#: ... and every other fixture dimmed to low-level ambient light.
AMBIENT_U = (0.04, 0.04, 0.04)
#: Experiment 4's calibration (section 4.1) measured the sensors' angular sensitivity and a
#: 3x3 colour transform: the effects the demo's synthetic testbed hides from the calibrator.
EXP4_TWIN_EFFECTS = ("crosstalk", "angular_response")

#: the folder of the shipped scenario files, and where their bundles are, relative to it
SCENARIO_DIR = Path(__file__).resolve().parents[1] / "demo" / "scenarios"
BUNDLES_FROM_SCENARIOS = "../../out/bundles"


@dataclass(frozen=True)
class Group:
    """One experiment of the paper (a section of the demo's report)."""

    key: str
    section: str
    room: str
    title: str


GROUPS: dict[str, Group] = {g.key: g for g in (
    Group("exp1", "5.1", "conference-60", "Experiment 1: conference room, 60 panels"),
    Group("exp2", "5.2", "conference-16", "Experiment 2: conference room, 16 troffers"),
    Group("exp3", "5.3", "conference-60", "Experiment 3: occupancy-specific lighting"),
    Group("exp4", "5.4", "smart-space", "Experiment 4: smart-space testbed, calibration"),
)}


@dataclass(frozen=True)
class Run:
    """One controller run of the paper's series.

    ``weights`` are ``(alpha_Uc, alpha_Ub, alpha_E)`` at the start; ``changes`` are change
    points ``{"at_s": seconds, "alpha_E": value, ...}`` (``scenario.schedule``).
    ``setpoint_u`` is every fixture's LED setpoint, ``bright_fixtures`` (the paper's fixture
    numbers) get ``bright_u`` instead (Experiment 3). ``steps``/``duration_s`` give the time
    axis of a room without daylight times (else one step per daylight time).
    ``energy_window`` is the clock window energy is averaged over (None: the whole run).
    ``baseline`` is the key of the run whose energy is 100 % (``other_baseline``: a second
    one); ``paper`` holds the paper's figures: ``pct_baseline`` (percent of the baseline),
    ``pct_other`` (of the other baseline), ``pct_full`` (of every fixture fully on).
    ``focus``: the paper's fixture numbers it plots over the day.
    """

    key: str
    group: str
    name: str
    title: str
    description: str
    weights: tuple[float, float, float]
    daylight: bool
    changes: tuple[dict[str, float], ...] = ()
    setpoint_u: tuple[float, float, float] = UNIFORM_SETPOINT
    bright_fixtures: tuple[str, ...] = ()
    bright_u: tuple[float, float, float] = OCCUPIED_U
    initial_u: tuple[float, float, float] = DARK_ROOM
    iterations: int = ITERATIONS
    steps: int | None = None
    duration_s: float | None = None
    energy_window: tuple[str, str] | None = ENERGY_WINDOW
    baseline: str | None = None
    other_baseline: str | None = None
    paper: dict[str, float] = field(default_factory=dict)
    focus: tuple[str, ...] = ("35", "33")
    note: str = ""

    @property
    def room(self) -> str:
        return GROUPS[self.group].room

    @property
    def section(self) -> str:
        return GROUPS[self.group].section

    @property
    def alpha_Uc(self) -> float:
        return self.weights[0]

    @property
    def alpha_Ub(self) -> float:
        return self.weights[1]

    @property
    def alpha_E(self) -> float:
        return self.weights[2]

    @property
    def step_seconds(self) -> float | None:
        """Step length of a run on its own time axis (``duration_s / steps``), else None."""
        return None if self.duration_s is None else self.duration_s / self.steps

    @property
    def weights_label(self) -> str:
        a_uc, a_ub, a_e = self.weights
        return (f"aUc={a_uc:g}, aUb={a_ub:g}, aE={a_e:g}"
                + "".join(f" then aE={c['alpha_E']:g} from {c['at_s']:g} s"
                          for c in self.changes if "alpha_E" in c)
                + f", daylight {'on' if self.daylight else 'off'}")


RUNS: tuple[Run, ...] = (
    # ---- Experiment 1 (section 5.1): conference-60 ----------------------------------------
    Run("exp1a", "exp1", "Exp-1a", "Exp-1a: no daylight, no energy weight",
        "No disturbance (daylight off), no energy weight: the lights converge to the setpoint; "
        "the energy baseline of Exp-1b..1f and 3",
        (0.0, 0.0, 0.0), daylight=False),
    Run("exp1b", "exp1", "Exp-1b", "Exp-1b: no daylight, aE = 0.1",
        "No disturbance, energy weight 0.1: darker than the setpoint; the paper measured 78 % "
        "of Exp-1a's energy",
        (0.0, 0.0, 0.1), daylight=False, baseline="exp1a", paper={"pct_baseline": 78}),
    Run("exp1c", "exp1", "Exp-1c", "Exp-1c: daylight, no uniformity weights",
        "Daylight, no uniformity or energy weights: the paper saw colourful, non-uniform, "
        "time-varying panels",
        (0.0, 0.0, 0.0), daylight=True, baseline="exp1a"),
    Run("exp1d", "exp1", "Exp-1d", "Exp-1d: daylight, aUc = 1",
        "Daylight, colour-uniformity weight 1: panels are grey, but neighbouring intensities "
        "still differ sharply",
        (1.0, 0.0, 0.0), daylight=True, baseline="exp1a"),
    Run("exp1e-0.001", "exp1", "Exp-1e (aUb = 0.001)", "Exp-1e: daylight, aUc = 1, aUb = 0.001",
        "Daylight, aUc = 1, aUb = 0.001: the paper's choice; 79 % of Exp-1a's energy, 39 % of "
        "fully on",
        (1.0, 0.001, 0.0), daylight=True, baseline="exp1a",
        paper={"pct_baseline": 79, "pct_full": 39}),
    Run("exp1e-0.01", "exp1", "Exp-1e (aUb = 0.01)", "Exp-1e: daylight, aUc = 1, aUb = 0.01",
        "Daylight, aUc = 1, aUb = 0.01: paper 83 % of Exp-1a",
        (1.0, 0.01, 0.0), daylight=True, baseline="exp1a", paper={"pct_baseline": 83}),
    Run("exp1e-0.1", "exp1", "Exp-1e (aUb = 0.1)", "Exp-1e: daylight, aUc = 1, aUb = 0.1",
        "Daylight, aUc = 1, aUb = 0.1: paper 84 % of Exp-1a",
        (1.0, 0.1, 0.0), daylight=True, baseline="exp1a", paper={"pct_baseline": 84}),
    Run("exp1e-1", "exp1", "Exp-1e (aUb = 1)", "Exp-1e: daylight, aUc = 1, aUb = 1",
        "Daylight, aUc = 1, aUb = 1: the ceiling acts as one dimmable fixture; paper 85 % of "
        "Exp-1a",
        (1.0, 1.0, 0.0), daylight=True, baseline="exp1a", paper={"pct_baseline": 85}),
    Run("exp1f", "exp1", "Exp-1f", "Exp-1f: daylight, aUc = 1, aUb = 0.001, aE = 0.1",
        "Daylight, aUc = 1, aUb = 0.001, aE = 0.1: paper 63 % of Exp-1a, 31 % of fully on",
        (1.0, 0.001, 0.1), daylight=True, baseline="exp1a",
        paper={"pct_baseline": 63, "pct_full": 31}),
    # ---- Experiment 2 (section 5.2): conference-16 ----------------------------------------
    Run("exp2-base", "exp2", "Exp-2 baseline",
        "Exp-2 baseline: no daylight (converged setpoint inputs)",
        "16 troffers, no daylight: the converged LED inputs without disturbance that the paper "
        "normalises Exp-2a/2b by",
        (1.0, 0.001, 0.0), daylight=False, focus=("14", "13"),
        note="the paper normalises Exp-2 'with respect to the converged LED inputs without "
             "disturbance'; this is that run"),
    Run("exp2a", "exp2", "Exp-2a", "Exp-2a: daylight, aUc = 1, aUb = 0.001",
        "16 troffers, daylight, aUc = 1, aUb = 0.001: LED-14 dims under the sun, LED-13 "
        "brightens; paper 50 % of the baseline",
        (1.0, 0.001, 0.0), daylight=True, baseline="exp2-base", paper={"pct_baseline": 50},
        focus=("14", "13")),
    Run("exp2b", "exp2", "Exp-2b", "Exp-2b: daylight, aUc = 1, aUb = 0.05",
        "16 troffers, daylight, aUc = 1, aUb = 0.05: more uniform; paper 55 % of the baseline",
        (1.0, 0.05, 0.0), daylight=True, baseline="exp2-base", paper={"pct_baseline": 55},
        focus=("14", "13")),
    # ---- Experiment 3 (section 5.3): occupancy pools on conference-60 ---------------------
    Run("exp3-base", "exp3", "Exp-3 baseline",
        "Exp-3 baseline: occupancy setpoint, no daylight (the constant input of Fig. 14)",
        "Occupancy setpoint without daylight: the constant LED input of the paper's Fig. 14 "
        "that Exp-3's energy is normalised by",
        (1.0, 0.001, 0.0), daylight=False, setpoint_u=AMBIENT_U,
        bright_fixtures=OCCUPIED_FIXTURES, focus=("22", "34", "45")),
    Run("exp3", "exp3", "Exp-3", "Exp-3: occupancy pools, daylight, aUc = 1, aUb = 0.001",
        "Occupancy-specific pools of light: fixtures 22, 27, 28, 29, 34 at full white, the rest "
        "at 0.04; daylight; aUc = 1, aUb = 0.001. Paper: 82 % of the baseline, 19 % of Exp-1a, "
        "9 % of fully on",
        (1.0, 0.001, 0.0), daylight=True, setpoint_u=AMBIENT_U,
        bright_fixtures=OCCUPIED_FIXTURES, baseline="exp3-base", other_baseline="exp1a",
        paper={"pct_baseline": 82, "pct_other": 19, "pct_full": 9}, focus=("22", "34", "45")),
    # ---- Experiment 4 (section 5.4): the smart-space testbed ------------------------------
    Run("exp4", "exp4", "Exp-4",
        "Exp-4: smart-space testbed, measured vs calibrated vs uncalibrated",
        "Smart Space Testbed, no windows: 60 s in 144 frames from a dark room, setpoint "
        "[0.3, 0.3, 0.4], aUc = 1, aUb = 0.01, aE = 0 for t < 30 s then 0.04; one controller "
        "iteration per frame",
        (1.0, 0.01, 0.0), daylight=False, changes=({"at_s": 30.0, "alpha_E": 0.04},),
        setpoint_u=(0.3, 0.3, 0.4), initial_u=(0.0, 0.0, 0.0), iterations=1, steps=144,
        duration_s=60.0, energy_window=None, focus=(),
        note="the paper runs 30 iterations per time step in Experiments 1-3 (section 4.3); "
             "the testbed runs one per frame, each a new sensor reading (docs/demo.md)"),
)

BY_KEY: dict[str, Run] = {r.key: r for r in RUNS}
EXP4 = BY_KEY["exp4"]


def runs_in(group: str) -> list[Run]:
    """The rows of one experiment, in table order."""
    return [r for r in RUNS if r.group == group]


def paper_figures(run: Run) -> list[str]:
    """The paper's figures for ``run`` as text: ``["79 % of Exp-1a", "39 % of fully on"]``."""
    out = []
    for k, other in (("pct_baseline", run.baseline), ("pct_other", run.other_baseline)):
        if k in run.paper and other:
            out.append(f"{run.paper[k]:g} % of {BY_KEY[other].name}")
    if "pct_full" in run.paper:
        out.append(f"{run.paper['pct_full']:g} % of fully on")
    return out


def to_json(run: Run) -> dict[str, Any]:
    """The row as plain JSON (the demo saves it with each run)."""
    return {"key": run.key, "group": run.group, "section": run.section, "room": run.room,
            "name": run.name, "title": run.title, "description": run.description,
            "weights": list(run.weights), "changes": [dict(c) for c in run.changes],
            "daylight": run.daylight, "setpoint_u": list(run.setpoint_u),
            "bright_fixtures": list(run.bright_fixtures), "bright_u": list(run.bright_u),
            "initial_u": list(run.initial_u), "iterations": run.iterations, "steps": run.steps,
            "duration_s": run.duration_s,
            "energy_window": list(run.energy_window) if run.energy_window else None,
            "baseline": run.baseline, "other_baseline": run.other_baseline,
            "paper": dict(run.paper), "focus": list(run.focus), "note": run.note}


# ---------------------------------------------------------------------------------------
# the scenario files
# ---------------------------------------------------------------------------------------
def _num(x: float) -> str:
    """A TOML float that reads back as the same number (``0.0``, ``0.001``, ``60.0``)."""
    return repr(float(x))


def _rgb(v) -> str:
    return "[" + ", ".join(_num(x) for x in v) + "]"


def _text(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def scenario_toml(run: Run, bundles: str = BUNDLES_FROM_SCENARIOS) -> str:
    """The scenario file of ``run`` (the format of ``scenario.spec``, docs/controller.md).

    ``bundles`` is the folder of the baked rooms relative to the file's folder: the shipped
    files in ``demo/scenarios/`` point at ``out/bundles/<room>``, where ``lightloop demo``
    and ``lightloop bake <room> --out out/bundles/<room>`` put them.
    """
    L = [f"# The reference paper's {run.name} (section {run.section}).",
         "# Written from the table of the paper's experiments, scenario/paper.py: change the",
         "# table, then run 'python -m lightloop.scenario' (a test checks that the two agree).",
         f"# Run: lightloop simulate demo/scenarios/{run.key}.toml --out out/simulate/{run.key}",
         f"# after baking the room: lightloop bake {run.room} --out out/bundles/{run.room}",
         f"name = {_text(run.name)}",
         f"description = {_text(run.description)}",
         f"bundle = {_text(bundles + '/' + run.room)}",
         "",
         "[setpoint]",
         f"u = {_rgb(run.setpoint_u)}"]
    if run.bright_fixtures:
        L += ["", "# the paper's fixture numbers (or fixture ids) with their own setpoint",
              "[setpoint.fixtures]"]
        L += [f"{_text(n)} = {_rgb(run.bright_u)}" for n in run.bright_fixtures]
    L += ["", "[weights]"] + [f"{k} = {_num(v)}" for k, v in zip(WEIGHT_KEYS, run.weights)]
    for c in run.changes:
        L += ["", "# from at_s seconds after the start of the run on", "[[weights.schedule]]"]
        L += [f"{k} = {_num(v)}" for k, v in c.items()]
    L += ["", "[run]", f"iterations = {run.iterations}", f"initial_u = {_rgb(run.initial_u)}",
          f"daylight = {'true' if run.daylight else 'false'}"]
    if run.steps is not None:
        L.append(f"steps = {run.steps}")
    if run.duration_s is not None:
        L.append(f"duration_s = {_num(run.duration_s)}")
    L += ["", "[energy]"]
    if run.energy_window is None:
        L.append('window = "all"')
    else:
        L.append(f"window = [{_text(run.energy_window[0])}, {_text(run.energy_window[1])}]")
    if run.baseline:
        L.append(f"baseline = {_text(run.baseline + '.toml')}")
    return "\n".join(L) + "\n"


def scenario_files() -> dict[str, str]:
    """``{file name: text}`` of every shipped scenario file."""
    return {f"{r.key}.toml": scenario_toml(r) for r in RUNS}


def write_scenarios(folder: Path = SCENARIO_DIR) -> list[Path]:
    """(Re)write the scenario files into ``folder``, removing ``.toml`` files no row makes."""
    folder = Path(folder)
    files = scenario_files()
    atomic_write_files(folder, files)
    for old in folder.glob("*.toml"):
        if old.name not in files:
            old.unlink()
    return [folder / n for n in files]


# ---------------------------------------------------------------------------------------
# the table in the docs
# ---------------------------------------------------------------------------------------
DOC = Path(__file__).resolve().parents[1] / "docs" / "demo.md"
DOC_BEGIN, DOC_END = "<!-- paper table: written by scenario/paper.py -->", "<!-- end of paper table -->"


def markdown_table() -> str:
    """The table as Markdown, for docs/demo.md (between :data:`DOC_BEGIN` and :data:`DOC_END`)."""
    def weights(r: Run) -> str:
        w = ", ".join(f"{x:g}" for x in r.weights)
        return w + "".join(f"; {k} = {v:g} from {c['at_s']:g} s" for c in r.changes
                           for k, v in c.items() if k != "at_s")

    def setpoint(r: Run) -> str:
        sp = "[" + ", ".join(f"{x:g}" for x in r.setpoint_u) + "]"
        if r.bright_fixtures:
            sp += f"; {', '.join(r.bright_fixtures)} at [" + ", ".join(f"{x:g}" for x in r.bright_u) + "]"
        return sp

    rows = ["| key | room | aUc, aUb, aE | daylight | setpoint u_sp | start u, iterations | "
            "normalised against | paper |", "|---|---|---|---|---|---|---|---|"]
    for r in RUNS:
        base = ", ".join(BY_KEY[k].name for k in (r.baseline, r.other_baseline) if k)
        steps = (f"; {r.steps} steps in {r.duration_s:g} s" if r.duration_s else "")
        rows.append(f"| `{r.key}` | {r.room} | {weights(r)} | {'on' if r.daylight else 'off'} | "
                    f"{setpoint(r)} | [{', '.join(f'{x:g}' for x in r.initial_u)}], "
                    f"{r.iterations}{steps} | {base} | {'; '.join(paper_figures(r))} |")
    return "\n".join(rows) + "\n"


def write_doc_table(doc: Path = DOC) -> Path:
    """Replace the table between the markers in ``doc`` with :func:`markdown_table`."""
    text = Path(doc).read_text(encoding="utf-8")
    a, b = text.index(DOC_BEGIN) + len(DOC_BEGIN), text.index(DOC_END)
    atomic_write_text(doc, text[:a] + "\n" + markdown_table() + text[b:])
    return Path(doc)


def renamed(stem: str) -> str | None:
    """The key of a scenario file's old name (``exp-1e-0.01`` -> ``exp1e-0.01``), else None."""
    s = stem.lower()
    if s.startswith("exp-") and "exp" + s[4:] in BY_KEY:
        return "exp" + s[4:]
    return None
