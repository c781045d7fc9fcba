"""The effect plug-in point (issue 15): ``register_effect`` and the ``lightloop.effects``
entry points. docs/sensor_models.md's worked example ("Writing an effect") is run here as
written, from outside the package: registered at run time, the Python Calibrator finds
it; installed as an entry point of a throw-away distribution, the CLI finds it in a fresh
process."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lightloop.sensor_models import (Calibrator, Effect, EffectError, library, make_twin,
                                     register_effect, unregister_effect)
from lightloop.sensor_models.logs import MeasurementLog

ROOT = Path(__file__).resolve().parents[2]
SIGMA = 0.003


def example_code() -> str:
    """The first python block after docs/sensor_models.md's 'Worked example' heading."""
    text = (ROOT / "docs" / "sensor_models.md").read_text(encoding="utf-8")
    part = text[text.index("### Worked example"):]
    return re.search(r"```python\n(.*?)```", part, re.S).group(1)


@pytest.fixture
def warmup():
    ns: dict = {}
    exec(compile(example_code(), "docs/sensor_models.md", "exec"), ns)   # registers it
    yield ns["Warmup"]
    unregister_effect("warmup")


def test_registered_effect_is_found_by_the_python_calibrator(warmup, toy32):
    assert "warmup" in library()
    tw = make_twin(toy32, ["warmup"], 2, params={"warmup": {"depth": 0.25, "tau_s": 25.0, "t_start": 0.0}})
    t, U, Y, _ = tw.generate_log()
    cal = Calibrator().fit(toy32, MeasurementLog(t=t, U=U, Y=Y, observed=np.ones(Y.shape[1], bool)))
    r = cal.report_
    assert [e["name"] for e in r["effects"]] == ["warmup"], (r["effects_not_written"], cal.diagnostics_["selection"])
    p = r["effects"][0]["params"]
    assert p["depth"] == pytest.approx(0.25, abs=0.01) and p["tau_s"] == pytest.approx(25.0, rel=0.1)
    assert r["effects"][0]["verdict"] == "confirmed" and r["unexplained"] is False
    assert "settling with tau" in r["effects"][0]["describe"]
    assert r["rmse_after"] < 1.1 * SIGMA


def test_entry_point_plugin_is_found_by_the_cli(tmp_path, toy32_dir):
    """A distribution ``warmup-fx`` with an entry point in ``lightloop.effects``, on
    PYTHONPATH only (nothing of ours is edited): ``lightloop twin`` hides the effect and
    ``lightloop calibrate`` names it."""
    site = tmp_path / "site"
    (site / "warmup_fx-0.1.dist-info").mkdir(parents=True)
    (site / "warmup_fx.py").write_text(example_code().replace("register_effect(Warmup)\n", ""))
    (site / "warmup_fx-0.1.dist-info" / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: warmup-fx\nVersion: 0.1\n")
    (site / "warmup_fx-0.1.dist-info" / "entry_points.txt").write_text(
        "[lightloop.effects]\nwarmup = warmup_fx:Warmup\n")
    env = {**__import__("os").environ, "PYTHONPATH": str(site)}
    log = tmp_path / "m.csv"

    def cli(*args):
        return subprocess.run([sys.executable, "-m", "lightloop.cli", *args], capture_output=True,
                              text=True, env=env, cwd=tmp_path)

    p = cli("twin", str(toy32_dir), "--effects", "warmup", "--params",
            json.dumps({"warmup": {"depth": 0.2, "tau_s": 30.0, "t_start": 0.0}}), "--seed", "4",
            "--no-controller", "--out", str(log))
    assert p.returncode == 0, p.stderr
    assert "hidden effects: warmup" in p.stdout
    p = cli("calibrate", "--bundle", str(toy32_dir), "--log", str(log), "--out", str(tmp_path / "cal"),
            "--no-plots")
    assert p.returncode == 0, p.stderr
    assert "effects: warmup" in p.stdout and "unexplained: false" in p.stdout
    rep = json.loads((tmp_path / "cal" / "report.json").read_text())
    assert [e["name"] for e in rep["effects"]] == ["warmup"]
    # and without the plug-in on the path, the name is unknown (nothing leaked into the package)
    p = subprocess.run([sys.executable, "-m", "lightloop.cli", "calibrate", "--bundle", str(toy32_dir),
                        "--log", str(log), "--out", str(tmp_path / "cal2"), "--effects", "warmup"],
                       capture_output=True, text=True, cwd=tmp_path)
    assert p.returncode == 2 and "unknown effect 'warmup'" in p.stderr


def test_registration_is_checked():
    class NoStage(Effect):
        name = "nostage"
        stage = "somewhere"

    with pytest.raises(EffectError, match="stage 'somewhere'; use one of command, transport"):
        register_effect(NoStage)

    class NoHook(Effect):
        name = "nohook"
        stage = "additive"

        def identity(self, ctx):
            return {}

    with pytest.raises(EffectError, match="does not implement .*additive"):
        register_effect(NoHook)

    class Taken(Effect):
        name = "gain"
        stage = "reading"

        def identity(self, ctx): return {}
        def check(self, p, ctx): return {}
        def to_vector(self, p, ctx): return np.zeros(0)
        def from_vector(self, v, p, ctx): return {}
        def bounds(self, p, ctx): return np.zeros(0), np.zeros(0)
        def forward(self, Z, p, t, ctx): return Z

    with pytest.raises(EffectError, match="already registered"):
        register_effect(Taken)
    with pytest.raises(EffectError, match="not an Effect"):
        register_effect(dict)
    Taken.name = "bad name"
    with pytest.raises(EffectError, match="plain identifier"):
        register_effect(Taken)


def test_a_broken_plugin_names_itself(monkeypatch):
    from importlib import metadata

    from lightloop.sensor_models import registry

    class EP:
        name, value = "oops", "nowhere:Thing"

        def load(self):
            raise ImportError("No module named 'nowhere'")

    monkeypatch.setattr(metadata, "entry_points", lambda group: [EP()] if group == registry.ENTRY_POINT_GROUP else [])
    with pytest.raises(EffectError, match="plug-in 'oops' .*nowhere:Thing.* failed to load"):
        registry.load_entry_points(force=True)
