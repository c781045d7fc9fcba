"""A bench test case: one room and one scenario, prepared once and shared by its test runs.

A :class:`TestCase` is what ``POST /testcases/{name}/select`` picks. It is built from a
scenario file (``scenario.spec``: the setpoint, the weights and their schedule, the
iterations, the initial commands, noise, the energy window, the plant and model bundles)
or from a bundle alone (the defaults of ``scenario.simulate``), and holds everything its
test runs read but never change: the controller's model ``C_hat``, the reading setpoint
``y_des = C_hat u_sp`` (or the scenario's ``setpoint.y``), the baseline law
(:class:`.law.SteppedLaw`: the scenario's weights per daylight step and their step sizes),
the tick grid and the point names. Each test run builds its own plant from it
(:meth:`TestCase.make_plant`), so runs never share state.

**The plant** is the one ``simulate`` uses: the bundle's light transport ``y = C u + d_t``
(``LinearPlant``), or, when the plant bundle is a calibrated one (its manifest carries
``fixture_effects``/``sensor_effects``) and the run's ``sensor_effects`` setting is on,
``sensor_models.plant.plant_from_bundle`` with its fitted effects.

**Weather hook.** A bundle holds daylight for one day (its ``times``). :meth:`TestCase.day`
is the one place a run's day comes from; today it accepts only that day (``date`` the
bundle's own, ``weather`` null). Annual runs plug in there: return the asked date's times,
daylight ``D`` and weight schedule, and every other part (tick grid, forecast, KPIs) takes
it unchanged (docs/serve.md, "Weather").
"""

from __future__ import annotations

import datetime as _dt
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..bundle import Bundle, BundleError
from ..controller.core import energy_weights
from ..controller.energy import parse_clock
from ..controller.loop import LinearPlant
from ..scenario.spec import (Scenario, ScenarioError, load_scenario, open_bundle, open_override,
                             setpoint_of, time_grid, weights_of, y_des_of)
from ..sensor_models.plant import plant_from_bundle
from .errors import RequestError
from .law import SteppedLaw, TickGrid
from .points import Points

_NAME = re.compile(r"[^A-Za-z0-9._-]+")


def case_name(text: str) -> str:
    """A URL-safe test case name: runs of other characters become '-'."""
    return _NAME.sub("-", str(text)).strip("-") or "case"


def open_bundle_spec(spec: str, flag: str = "BUNDLE") -> Bundle:
    """A bundle directory, or ``toy`` / ``toy:NXxNY`` (the analytic toy room), as the
    command line names one (``simulate --bundle`` takes the same)."""
    return open_override(str(spec), flag)


@dataclass(frozen=True)
class Day:
    """The daylight steps a test run follows: ISO times (may be empty), their start
    seconds and durations, the weights per step and the tick grid."""

    times: list[str]
    t_seconds: np.ndarray
    durations: np.ndarray
    weights: np.ndarray        # (T, 3) aUc, aUb, aE per step
    grid: TickGrid

    @property
    def date(self) -> str | None:
        return self.times[0][:10] if self.times else None

    def clock_seconds(self, hhmm: str) -> float:
        """Seconds from the day's first time to local clock time ``hhmm`` that day."""
        t0 = _dt.datetime.fromisoformat(self.times[0])
        c = parse_clock(hhmm)
        at = t0.replace(hour=c.hour, minute=c.minute, second=c.second, microsecond=0)
        return (at - t0).total_seconds()

    def iso(self, seconds: float) -> str | None:
        """The ISO-8601 time ``seconds`` after the first (None without clock times)."""
        if not self.times:
            return None
        t0 = _dt.datetime.fromisoformat(self.times[0])
        return (t0 + _dt.timedelta(seconds=float(seconds))).isoformat(timespec="seconds")


class TestCase:
    """One selectable test case (see module docstring). Build with :meth:`from_scenario`
    or :meth:`from_bundle`."""

    __test__ = False  # not a pytest class

    def __init__(self, *, name: str, description: str, bundle: Bundle, bundle_spec: str,
                 scenario: Scenario, plant_bundle: Bundle | None, model: Bundle | None):
        self.name = name
        self.description = description
        self.bundle = bundle
        self.bundle_spec = bundle_spec
        self.scenario = scenario
        self.plant_bundle = plant_bundle if plant_bundle is not None else bundle
        self.C_hat = (model.C if model is not None else bundle.C).astype(float)
        self.N, self.M = bundle.n_fixtures, bundle.n_sensors
        self.K = int(scenario.iterations)
        self.daylight = bool(scenario.daylight)
        self.noise_std = float(scenario.noise_std)
        self.seed = scenario.seed
        self.window = scenario.window
        self.has_effects = bool(self.plant_bundle.extra.get("fixture_effects")
                                or self.plant_bundle.extra.get("sensor_effects"))
        self.base_day = self._day(scenario)
        self.usp = setpoint_of(scenario, bundle)                       # (N, 3)
        y = y_des_of(scenario, bundle)
        self.y_des = (self.C_hat @ self.usp.reshape(-1)) if y is None else np.asarray(y, float)
        self.e = energy_weights(bundle.power_w, self.N)
        self.initial_u = self._initial(scenario.initial_u)
        self.law = SteppedLaw(self.C_hat, self.y_des, bundle.adjacency_index, self.e,
                              self.base_day.weights,
                              None if scenario.eta is None else
                              np.full(self.base_day.grid.T, float(scenario.eta)))
        self.points = Points(bundle, self.y_des)
        pb = self.plant_bundle
        if self.daylight and pb.n_times and pb.n_times < self.base_day.grid.T:
            raise ScenarioError(f"{scenario.path}: key 'plant': the plant bundle has daylight "
                                f"for {pb.n_times} times, the run needs {self.base_day.grid.T}")

    # ---- construction ----------------------------------------------------------------
    @classmethod
    def from_scenario(cls, path, *, bundle: str | None = None) -> "TestCase":
        """The test case of a scenario file; ``bundle`` (a directory or ``toy:NXxNY``)
        replaces the scenario's room bundle, as ``simulate --bundle`` does."""
        scn = load_scenario(path)
        if bundle:
            b, spec = open_bundle_spec(bundle), _spec_of(bundle)
        else:
            b = open_bundle(scn, "bundle", scn.bundle)
            spec = scn.bundle if scn.bundle.startswith("toy") else str(scn.resolve(scn.bundle).resolve())
        plant = open_bundle(scn, "plant", scn.plant) if scn.plant else None
        model = open_bundle(scn, "model", scn.model) if scn.model else None
        for what, other in (("plant", plant), ("model", model)):
            if other is not None and (other.fixture_ids != b.fixture_ids
                                      or other.sensor_ids != b.sensor_ids):
                raise ScenarioError(f"{scn.path}: key '{what}': that bundle has other fixture or "
                                    "sensor ids than the room bundle; give a bundle of the same room")
        return cls(name=case_name(Path(path).stem), description=scn.description or scn.name,
                   bundle=b, bundle_spec=spec, scenario=scn, plant_bundle=plant, model=model)

    @classmethod
    def from_bundle(cls, bundle: str) -> "TestCase":
        """The default test case of a bundle: ``simulate``'s defaults (setpoint (0.48, 0.50,
        0.52), no weights, 30 iterations, daylight on, no noise)."""
        b = open_bundle_spec(bundle)
        spec = _spec_of(bundle)
        scn = Scenario(path=Path(spec if spec.startswith("toy") else Path(spec) / "bundle"),
                       name=b.room, bundle=spec)
        return cls(name=case_name(b.room), description=f"{b.room} with the default settings",
                   bundle=b, bundle_spec=spec, scenario=scn, plant_bundle=None, model=None)

    def _day(self, scn: Scenario) -> Day:
        n, times, dt, t_sec = time_grid(scn, self.bundle)
        W = weights_of(scn, scn.weights, scn.schedule, times, t_sec)
        durations = TickGrid.durations(t_sec, dt)
        return Day(times=list(times), t_seconds=t_sec, durations=durations, weights=W,
                   grid=TickGrid(t_sec, durations, scn.iterations))

    def _initial(self, initial_u) -> np.ndarray:
        a = np.asarray(initial_u, dtype=float)
        return np.tile(a, self.N) if a.shape == (3,) else a.reshape(-1).copy()

    # ---- what a test run asks for --------------------------------------------------------
    def day(self, date: str | None = None, weather: str | None = None) -> Day:
        """The day a run follows (the weather hook: see module docstring)."""
        if weather is not None:
            raise RequestError(
                f"scenario key 'weather' = {weather!r}: this bench has no weather source yet "
                "(annual runs are not built); leave 'weather' out (or null) to use the bundle's "
                "baked daylight (docs/serve.md, 'Weather')")
        d = self.base_day
        if date is not None and date != d.date:
            have = f"for {d.date} only" if d.date else "without dates (no clock times)"
            raise RequestError(
                f"scenario key 'date' = {date!r}: test case {self.name!r} has daylight {have}; "
                "other dates need annual weather, which this bench does not have yet (leave "
                "'date' out, or give the bundle's date)")
        return d

    def make_plant(self, *, sensor_effects: bool, daylight: bool):
        """A fresh plant for one test run (see module docstring)."""
        pb = self.plant_bundle
        T = self.base_day.grid.T
        if sensor_effects and self.has_effects:
            try:
                plant = plant_from_bundle(pb, daylight=daylight and pb.n_times > 0)
            except BundleError as e:
                raise RequestError(f"the plant bundle's effects cannot be replayed: {e}",
                                   status=500) from None
            plant.record = False  # a run may take many readings: keep no history in the plant
            return plant
        return LinearPlant(pb.C, pb.D[:T] if daylight and pb.n_times else None)

    def daylight_term(self, plant) -> np.ndarray:
        """(T, 3M) daylight term ``d_t`` the plant adds (zeros without daylight)."""
        D = getattr(plant, "D", None)
        T = self.base_day.grid.T
        if D is None or len(D) == 0:
            return np.zeros((T, 3 * self.M))
        D = np.asarray(D, dtype=float)
        if len(D) < T:  # a SensorPlant holds the last step beyond its daylight
            D = np.vstack([D, np.repeat(D[-1:], T - len(D), axis=0)])
        return D[:T]


def _spec_of(bundle: str) -> str:
    s = str(bundle)
    return s if s.startswith("toy") else str(Path(s).expanduser().resolve())
