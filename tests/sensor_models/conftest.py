"""Shared fixtures for the sensor_models tests (small analytic rooms, twin logs)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from lightloop.bundle import save_bundle
from lightloop.controller.toyroom import make_toy_bundle


@pytest.fixture(scope="session")
def toy32():
    """3 x 2 fixtures with one downward sensor each; no daylight."""
    return make_toy_bundle(3, 2, n_times=0)


@pytest.fixture(scope="session")
def toy43():
    """The smart-space-like layout: 4 x 3 LED/sensor pairs, no daylight."""
    return make_toy_bundle(4, 3, n_times=0)


@pytest.fixture(scope="session")
def office():
    """The documented example's room: a 6 x 4 x 2.8 m office (office.py)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("office_room", Path(__file__).with_name("office.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.office_bundle()


@pytest.fixture(scope="session")
def toy32_dir(tmp_path_factory, toy32):
    d = tmp_path_factory.mktemp("bundles") / "toy32"
    save_bundle(toy32, d)
    return d


@pytest.fixture
def twin_log():
    """twin_log(bundle, effects, seed, controller=False, noise=0.003) -> (twin, MeasurementLog)."""
    from lightloop.scenario.testbed import Exp4
    from lightloop.sensor_models import LogPlan, make_twin
    from lightloop.sensor_models.logs import MeasurementLog

    def make(bundle, effects, seed, *, controller=False, noise=0.003, params=None):
        tw = make_twin(bundle, effects, seed, noise_std=noise, params=params,
                       plan=LogPlan(closed_loop=Exp4() if controller else None))
        t, U, Y, _ = tw.generate_log()
        return tw, MeasurementLog(t=t, U=U, Y=Y, observed=np.ones(Y.shape[1], bool))

    return make


def tree_hash(path: Path) -> str:
    """Hash of every file under ``path`` (names and bytes)."""
    h = hashlib.sha256()
    p = Path(path)
    files = [p] if p.is_file() else sorted(x for x in p.rglob("*") if x.is_file())
    for f in files:
        h.update(str(f.relative_to(p.parent)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


@pytest.fixture
def hash_tree():
    return tree_hash
