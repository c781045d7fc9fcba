"""Scenarios: a room bundle, a plant, weights and a schedule wired to the control law.

The floor above both the control law (``controller/``) and the sensor models
(``sensor_models/``): a run needs the law, and its plant may be a calibrated bundle's
effects or the synthetic twin, so the wiring sits here and neither of those packages
imports the other. ``paper`` (the table of the paper's experiments: the one source of
truth for the demo's runs, the add-on's presets, the Exp-4 protocol and the shipped
scenario files), ``spec`` (scenario TOML files and their outputs), ``schedule`` (weight
change points -> the law's per-step weights), ``simulate`` (one run on a bundle),
``testbed`` (the paper's Experiment-4 protocol), ``cli`` (``lightloop simulate`` and
``lightloop twin``). Never imports bpy. See docs/controller.md and docs/architecture.md.
"""

from .spec import Scenario, ScenarioError, load_scenario, run_scenario, write_outputs
from .testbed import Exp4, plot_comparison, run_exp4

# ``simulate`` is not re-exported here: the name is the module scenario/simulate.py, and a
# function of the same name on the package would hide it (import it from scenario.simulate)
__all__ = ["Scenario", "ScenarioError", "load_scenario", "run_scenario", "write_outputs",
           "Exp4", "plot_comparison", "run_exp4"]
