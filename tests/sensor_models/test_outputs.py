"""Calibrate's outputs are one set (issue 17): a kill right after the ``bundle/`` swap never
leaves the new bundle beside the old reports; the next run finishes or undoes what an
interrupted one left, and stale staging folders are cleaned."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from lightloop.bundle import load_bundle
from lightloop.sensor_models import Calibrator, make_twin
from lightloop.sensor_models.logs import write_log
from lightloop.bundle.outputs import LEDGER
from lightloop.sensor_models.outputs import OUTPUT_NAMES


@pytest.fixture
def log_path(tmp_path, toy32_dir):
    b = load_bundle(toy32_dir)
    tw = make_twin(b, ["gain"], 3)
    t, U, Y, _ = tw.generate_log()
    p = tmp_path / "measured.csv"
    write_log(p, t, U, Y, b)
    return p


def _run_id_of_set(out):
    rep = out / "report.json"
    man = out / "bundle" / "manifest.json"
    r = json.loads(rep.read_text())["run_id"] if rep.exists() else None
    m = json.loads(man.read_text())["calibration"]["run_id"] if man.exists() else None
    return r, m


def _kill_after(out, log_path, toy32_dir, moved: str, effects: str):
    """Run calibrate in a child that SIGKILLs itself right after moving ``moved`` into
    place during the commit (no except or finally runs: a real kill)."""
    code = textwrap.dedent(f"""
        import os, signal
        from lightloop.sensor_models import outputs
        real = outputs._move
        def move(src, dst):
            real(src, dst)
            if dst.name == {moved!r} and dst.parent == outputs.Path({str(out)!r}):
                os.kill(os.getpid(), signal.SIGKILL)
        outputs._move = move
        from lightloop.sensor_models import Calibrator
        Calibrator(effects={effects!r}, plots=False).fit({str(toy32_dir)!r}, {str(log_path)!r}).write({str(out)!r})
    """)
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.returncode == -signal.SIGKILL, p.stderr


@pytest.mark.parametrize("moved", ["bundle", "diagnostics.json", "report.md"])
def test_kill_during_the_commit_never_mixes_sets_and_the_next_run_completes(moved, tmp_path, toy32_dir, log_path):
    out = tmp_path / "cal"
    Calibrator(effects="gain", plots=False).fit(toy32_dir, log_path).write(out)
    old_id = _run_id_of_set(out)
    assert old_id[0] == old_id[1] is not None
    _kill_after(out, log_path, toy32_dir, moved, "gain,offset")
    # the live folder: the old set is gone before any of the new comes in
    r, m = _run_id_of_set(out)
    assert r is None                                  # report.json comes in last
    assert m is None or m != old_id[1]                # no old bundle left beside new files
    if (out / "diagnostics.json").exists():
        assert json.loads((out / "diagnostics.json").read_text())["run_id"] != old_id[0]
    staged = [p.name for p in out.iterdir() if p.name.startswith(".calibrate-")]
    assert staged                                     # the interrupted commit is on disk
    # the next run finishes the interrupted commit, then writes its own set: one set, no leftovers
    Calibrator(effects="gain", plots=False).fit(toy32_dir, log_path).write(out)
    r, m = _run_id_of_set(out)
    assert r == m is not None and r != old_id[0]
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == [LEDGER]
    notes = json.loads((out / "diagnostics.json").read_text())["notes"]
    assert any("interrupted commit" in n for n in notes)


def test_stale_staging_folders_of_dead_runs_are_cleaned(tmp_path, toy32_dir, log_path):
    out = tmp_path / "cal"
    Calibrator(effects="gain", plots=False).fit(toy32_dir, log_path).write(out)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    (out / f".bundle.old-{dead}").mkdir()                     # left by an earlier version
    (out / f".bundle.old-{dead}" / "manifest.json").write_text("{}")
    (out / f".calibrate-new-{dead}-00ff").mkdir()             # a staging without its journal
    (out / f".calibrate-old-{dead}-00aa").mkdir()
    alive = out / f".calibrate-new-{os.getppid()}-abcd"       # a live process's run: left alone
    alive.mkdir()
    Calibrator(effects="gain", plots=False).fit(toy32_dir, log_path).write(out)
    left = sorted(p.name for p in out.iterdir() if p.name.startswith(".") and p.name != LEDGER)
    assert left == [alive.name], left
    r, m = _run_id_of_set(out)
    assert r == m is not None


def test_a_set_replaces_the_whole_previous_set(tmp_path, toy32_dir, log_path, monkeypatch):
    """A rerun without plots leaves no old plots beside the new reports; a run that writes
    no bundle leaves no old bundle."""
    out = tmp_path / "cal"
    Calibrator(effects="gain").fit(toy32_dir, log_path).write(out)
    assert (out / "residuals_before.png").exists() and (out / "bundle").is_dir()
    Calibrator(effects="gain", plots=False).fit(toy32_dir, log_path).write(out)
    assert not (out / "residuals_before.png").exists() and not (out / "residuals_after.png").exists()
    cal = Calibrator(effects="gain", plots=False).fit(toy32_dir, log_path)
    cal.bundle_ = None                       # as when the fitted model is worse than the input
    cal.write(out)
    assert not (out / "bundle").exists() and (out / "report.json").exists()
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [LEDGER, *(n for n in OUTPUT_NAMES if n in ("report.json", "report.md", "diagnostics.json"))])
    # other files the user keeps there are never touched
    (out / "notes.txt").write_text("mine")
    Calibrator(effects="gain", plots=False).fit(toy32_dir, log_path).write(out)
    assert (out / "notes.txt").read_text() == "mine"


def test_report_json_is_strict_json(tmp_path, toy32_dir, log_path):
    out = tmp_path / "cal"
    Calibrator(effects="gain", plots=False).fit(toy32_dir, log_path).write(out)
    text = (out / "report.json").read_text()
    json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in report.json"))
    assert np.isfinite(json.loads(text)["rmse_after"])


def test_an_unwritable_out_is_one_line(tmp_path, toy32_dir, log_path, capsys, monkeypatch):
    """An --out the process cannot create (PermissionError, as for a read-only folder; the
    tests may run as root, who can write anywhere, so the refusal is simulated)."""
    from pathlib import Path

    from lightloop.cli import main

    target = tmp_path / "ro" / "cal"
    real = Path.mkdir

    def mkdir(self, *a, **k):
        if self == target:
            raise PermissionError(13, "Permission denied", str(self))
        return real(self, *a, **k)

    monkeypatch.setattr(Path, "mkdir", mkdir)
    assert main(["calibrate", "--bundle", str(toy32_dir), "--log", str(log_path), "--out",
                 str(target), "--effects", "gain", "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert "cannot write there (Permission denied" in err and str(target) in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_a_users_file_is_refused_then_replaced_with_force(tmp_path, toy32_dir, log_path):
    """A report.md the user wrote is never replaced silently: refused (naming --force), and
    replaced only with force; the user's other files stay as they were."""
    from lightloop.bundle import OutputError

    out = tmp_path / "cal"
    out.mkdir()
    (out / "report.md").write_text("my own notes\n")
    (out / "keep.txt").write_text("mine")
    cal = Calibrator(effects="gain", plots=False).fit(toy32_dir, log_path)
    with pytest.raises(OutputError, match="--force"):
        cal.write(out)
    assert (out / "report.md").read_text() == "my own notes\n" and not (out / "report.json").exists()
    cal.write(out, force=True)
    assert (out / "report.md").read_text() != "my own notes\n"
    assert json.loads((out / "report.json").read_text())["run_id"]
    assert (out / "keep.txt").read_text() == "mine"
