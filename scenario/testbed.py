"""The paper's testbed experiment (Experiment 4) as a reusable run, and its comparison figure.

Protocol: the ``exp4`` row of the table of the paper's experiments (``scenario.paper``,
section 5.4): a dark room, every fixture's setpoint u_sp = [0.3, 0.3, 0.4], no daylight,
weights alpha_Uc = 1, alpha_Ub = 0.01 and alpha_E = 0 for the first 30 s, then 0.04;
144 controller frames over 60 s, one iteration (one sensor reading) per frame. The
controller's model is the bundle's ideal transport C_hat = C and y_des = C_hat u_sp; the
plant is whatever measures the room (the twin, a calibrated plant, or the ideal linear
plant).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..bundle import atomic_write_bytes
from ..controller.core import energy_weights
from ..controller.loop import run
from .paper import EXP4
from .schedule import weights_per_step


@dataclass
class Exp4:
    """The Experiment-4 protocol; the defaults are the paper's (``scenario.paper.EXP4``)."""

    setpoint: tuple[float, float, float] = EXP4.setpoint_u
    frames: int = EXP4.steps
    seconds: float = EXP4.duration_s
    switch_s: float = EXP4.changes[0]["at_s"]
    alpha_Uc: float = EXP4.alpha_Uc
    alpha_Ub: float = EXP4.alpha_Ub
    alpha_E: float = EXP4.changes[0]["alpha_E"]   # from ``switch_s`` on; 0 before
    iterations: int = EXP4.iterations              # per frame: one sensor reading each
    initial_u: tuple[float, float, float] = EXP4.initial_u

    def weights(self) -> np.ndarray:
        """(frames, 3) schedule: alpha_E is 0 before ``switch_s`` and ``alpha_E`` after."""
        t = np.arange(self.frames) * self.seconds / self.frames
        return weights_per_step((self.alpha_Uc, self.alpha_Ub, 0.0),
                                [{"at_s": self.switch_s, "alpha_E": self.alpha_E}], t)

    @property
    def step_seconds(self) -> float:
        return self.seconds / self.frames

    def simulate_kwargs(self) -> dict:
        """The same experiment as keyword arguments of ``scenario.simulate.simulate``."""
        return {"setpoint_u": self.setpoint, "weights": self.weights(), "iterations": self.iterations,
                "initial_u": self.initial_u, "daylight": False, "steps": self.frames,
                "step_seconds": self.step_seconds}

    def run(self, bundle, plant, t0: float = 0.0):
        """Run this protocol against ``plant`` from time ``t0`` (the twin's closed-loop part,
        ``sensor_models.twin.ClosedLoop``); returns the controller Trace."""
        return run_exp4(bundle, plant, self, t0=t0)

    def to_json(self) -> dict:
        return {"setpoint": list(self.setpoint), "frames": self.frames, "seconds": self.seconds,
                "switch_s": self.switch_s, "alpha_Uc": self.alpha_Uc, "alpha_Ub": self.alpha_Ub,
                "alpha_E": self.alpha_E, "iterations": self.iterations,
                "initial_u": list(self.initial_u)}


class TimeShift:
    """A Plant wrapper adding ``t0`` seconds to the time the controller passes."""

    def __init__(self, plant, t0: float):
        self.plant, self.t0 = plant, float(t0)

    def measure(self, u, t, step):
        return self.plant.measure(u, self.t0 + float(t), step)


def run_exp4(bundle, plant, exp: Exp4 | None = None, *, t0: float = 0.0, C_hat=None):
    """Run the Experiment-4 controller protocol against ``plant``; returns the controller Trace.

    Same run as ``scenario.simulate.simulate(bundle, plant=plant, **exp.simulate_kwargs())``
    on a bundle without daylight times (the smart-space testbed; ``simulate`` refuses
    ``step_seconds`` where the bundle has its own clock). ``t0`` shifts the plant's clock,
    e.g. to continue a log.
    """
    exp = exp or Exp4()
    N = bundle.n_fixtures
    C_hat = np.asarray(bundle.C if C_hat is None else C_hat, float)
    u_sp = np.tile(np.asarray(exp.setpoint, float), N)
    y_des = C_hat @ u_sp
    return run(C_hat, y_des, TimeShift(plant, t0), exp.frames,
               adjacency=bundle.adjacency_index, e=energy_weights(bundle.power_w, N),
               weights=exp.weights(), iterations=exp.iterations,
               u0=np.tile(np.asarray(exp.initial_u, float), N),
               step_seconds=exp.step_seconds, noise_std=0.0, seed=None,
               power_w=bundle.power_w)


def normalised_power(u: np.ndarray, bundle) -> np.ndarray:
    """Electrical power per frame as a fraction of all fixtures at full white."""
    pw = bundle.power_w.reshape(-1)
    return (np.asarray(u, float) @ pw) / max(float(pw.sum()), 1e-12)


def plot_comparison(traces: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]], bundle,
                    path: str | Path, *, title: str = "Testbed experiment") -> Path:
    """Figure like the paper's Fig. 18: one column per trace (label -> (t, u, y)); top row
    sensor readings (r, g, b colours), middle LED inputs, bottom normalised energy."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    labels = list(traces)
    fig = Figure(figsize=(4.2 * len(labels), 8.5))
    FigureCanvasAgg(fig)
    axs = fig.subplots(3, len(labels), squeeze=False, sharex=True)
    cols = ("tab:red", "tab:green", "tab:blue")
    ymax = max(float(np.nanmax(v[2])) for v in traces.values()) * 1.05
    for j, lab in enumerate(labels):
        t, u, y = (np.asarray(a, float) for a in traces[lab])
        for k in range(3):
            axs[0, j].plot(t, y[:, k::3], color=cols[k], lw=0.6, alpha=0.7)
            axs[1, j].plot(t, u[:, k::3], color=cols[k], lw=0.6, alpha=0.7)
        axs[2, j].plot(t, normalised_power(u, bundle), color="k", lw=1.2)
        axs[0, j].set_title(lab)
        axs[0, j].set_ylim(0, ymax)
        axs[1, j].set_ylim(0, 1.02)
        axs[2, j].set_ylim(0, 1.02)
        axs[2, j].set_xlabel("t (s)")
    axs[0, 0].set_ylabel("sensor reading (normalised)")
    axs[1, 0].set_ylabel("LED input u")
    axs[2, 0].set_ylabel("energy (fraction of full on)")
    fig.suptitle(title)
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    atomic_write_bytes(path, buf.getvalue())
    return Path(path)
