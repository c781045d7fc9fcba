"""The add-on's presets: the rows of the table of the paper's experiments (pure Python, no bpy).

Each preset loads the controller settings of one run of the reference paper (weights
``alpha_Uc, alpha_Ub, alpha_E`` and their change points, setpoint, initial state, daylight,
iterations). The runs, their numbers and the paper's energy figures shown beside ours are
``scenario.paper.RUNS``, the one table the demo and the scenario files come from too; a
preset's identifier is the run's key (``exp1e-0.01``), the same in a scenario file's name
and in ``out/runs/<key>/``.
"""

from __future__ import annotations

from ..scenario.paper import BY_KEY, RUNS, Run, paper_figures

PRESETS: tuple[Run, ...] = RUNS
#: the preset list's first entry: the user's own settings
CUSTOM = "CUSTOM"

__all__ = ["BY_KEY", "CUSTOM", "PRESETS", "enum_items", "paper_figures", "panel_switch"]


def enum_items() -> list[tuple[str, str, str]]:
    """``(identifier, name, description)`` triples for a Blender EnumProperty."""
    items = [(CUSTOM, "Custom", "Your own settings")]
    items += [(p.key, p.name, f"{p.description} (paper section {p.section})") for p in PRESETS]
    return items


def panel_switch(run: Run) -> tuple[float, float] | None:
    """``(switch_seconds, alpha_E after)`` of a run's weight changes, in the terms of the
    panel's one "Switch aE" control; None when its weights never change.

    :class:`ValueError` for changes the panel cannot show (more than one, or of another
    weight): the table would then need a richer control.
    """
    if not run.changes:
        return None
    if len(run.changes) > 1 or set(run.changes[0]) != {"at_s", "alpha_E"}:
        raise ValueError(f"preset {run.key}: weight changes {run.changes} do not fit the "
                         "panel's single aE switch")
    return float(run.changes[0]["at_s"]), float(run.changes[0]["alpha_E"])
