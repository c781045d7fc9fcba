"""Shared fixtures for the bench tests: toy rooms saved as bundles, scenarios, real servers.

The servers are real ``lightloop serve`` processes on free loopback ports
(:class:`lightloop.bench.server.ServerProcess`), driven with a real HTTP client (httpx).
CI has no baked bundle, so the 60-fixture room is the analytic toy (``controller.toyroom``)
with conference-60's shape: 60 fixtures in a 6 x 10 grid, one sensor under each, 144
daylight steps of 10 minutes.
"""

from __future__ import annotations

from pathlib import Path

import httpx
import numpy as np
import pytest

from lightloop.bench.server import ServerProcess
from lightloop.bundle import save_bundle
from lightloop.controller.toyroom import make_toy_bundle

#: iterations per daylight step in the small test scenarios, and in the 60-fixture day
#: (the paper's 30 makes a day 10x longer without testing anything more)
K = 5
K_DAY = 2


@pytest.fixture(scope="session")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("serve")


@pytest.fixture(scope="session")
def toy60(work) -> Path:
    """A 60-fixture, 144-step toy room saved as a bundle directory."""
    b = make_toy_bundle(6, 10, n_times=144, width=8.0, depth=12.0, daylight_scale=1.5,
                        floor_res=48, room="toy60")
    return save_bundle(b, work / "toy60")


@pytest.fixture(scope="session")
def calibrated(work) -> Path:
    """A small toy room whose manifest carries fitted effects (as ``lightloop calibrate``
    writes): a one-sample command latency and per-channel sensor gains."""
    b = make_toy_bundle(3, 2, n_times=24, room="toycal")
    rng = np.random.default_rng(5)
    b.extra["fixture_effects"] = [{"name": "latency", "params": {"samples": 1}}]
    b.extra["sensor_effects"] = [{"name": "gain", "params": {
        "gain": rng.uniform(0.8, 1.2, (b.n_sensors, 3)).tolist()}}]
    return save_bundle(b, work / "toycal")


def write_scenario(path: Path, bundle: str, *, iterations: int = K, weights=(1.0, 0.001, 0.1),
                   extra: str = "") -> Path:
    path.write_text(f"""name = "{path.stem}"
bundle = "{bundle}"
[setpoint]
u = [0.48, 0.50, 0.52]
[weights]
alpha_Uc = {weights[0]}
alpha_Ub = {weights[1]}
alpha_E = {weights[2]}
[run]
iterations = {iterations}
initial_u = [0.1, 0.1, 0.1]
{extra}
""", encoding="utf-8")
    return path


@pytest.fixture(scope="session")
def scenarios(work, toy60, calibrated) -> dict[str, Path]:
    """``day`` (the 60-fixture day), ``small`` (a 6-fixture toy, 24 steps), ``noisy`` (the
    small toy with seeded sensor noise), ``cal`` (the calibrated toy)."""
    d = work / "scenarios"
    d.mkdir(exist_ok=True)
    return {
        "day": write_scenario(d / "day.toml", str(toy60), iterations=K_DAY),
        "small": write_scenario(d / "small.toml", "toy:3x2"),
        "noisy": write_scenario(d / "noisy.toml", "toy:3x2", extra="[noise]\nstd = 0.01\nseed = 11"),
        "cal": write_scenario(d / "cal.toml", str(calibrated)),
    }


@pytest.fixture(scope="session")
def server(scenarios):
    """One server with every test scenario (stopped at the end of the session)."""
    args = [a for s in scenarios.values() for a in ("--scenario", str(s))]
    with ServerProcess(args) as srv:
        yield srv


@pytest.fixture()
def http(server):
    with httpx.Client(base_url=server.url, timeout=60.0) as c:
        yield c
