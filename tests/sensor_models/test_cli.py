"""`lightloop twin` and `lightloop calibrate` through the real console entry point."""

from __future__ import annotations

import json

import pytest

from lightloop.cli import main
from lightloop.bundle import load_bundle, save_bundle
from lightloop.controller.toyroom import make_toy_bundle


def test_twin_then_calibrate(tmp_path, toy32_dir, hash_tree, capsys):
    log = tmp_path / "measured.csv"
    h_bundle = hash_tree(toy32_dir)
    rc = main(["twin", str(toy32_dir), "--effects", "crosstalk,angular_response", "--seed", "3",
               "--out", str(log), "--units", "lux"])
    assert rc == 0 and log.exists() and (tmp_path / "measured.truth.json").exists()
    assert "hidden effects: crosstalk, angular_response" in capsys.readouterr().out
    truth = json.loads((tmp_path / "measured.truth.json").read_text())
    assert truth["units"] == "lux" and [e["name"] for e in truth["effects"]] == ["crosstalk", "angular_response"]
    h_log = hash_tree(log)
    out = tmp_path / "cal"
    rc = main(["calibrate", "--bundle", str(toy32_dir), "--log", str(log), "--out", str(out),
               "--units", "lux"])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "effects: crosstalk, angular_response" in text and "unexplained: false" in text
    assert hash_tree(toy32_dir) == h_bundle and hash_tree(log) == h_log  # inputs untouched
    rep = json.loads((out / "report.json").read_text())
    assert list(rep)[:9] == ["effects", "rmse_before", "rmse_after", "cv_rmse_before",
                         "cv_rmse_after", "nmbe_before", "nmbe_after", "unexplained",
                         "unexplained_detail"]
    assert {e["name"] for e in rep["effects"]} == {"crosstalk", "angular_response"}
    assert rep["rmse_after"] < rep["rmse_before"] / 10
    md = (out / "report.md").read_text()
    assert "residuals_before.png" in md and "residuals_after.png" in md and "`phase`" in md
    for png in ("residuals_before.png", "residuals_after.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG"
    cal = load_bundle(out / "bundle")
    assert [e["name"] for e in cal.extra["sensor_effects"]] == [e["name"] for e in rep["effects"]]
    assert json.loads((out / "diagnostics.json").read_text())["units"] == "lux"
    # a rerun that cannot write one of its files keeps the whole previous set, bundle included
    h_out = hash_tree(out)
    (out / "diagnostics.json").unlink()
    (out / "diagnostics.json").mkdir()
    h_out_dir = hash_tree(out)
    assert main(["calibrate", "--bundle", str(toy32_dir), "--log", str(log), "--out", str(out),
                 "--units", "lux", "--effects", "gain", "--no-plots"]) == 2
    assert "diagnostics.json is a directory" in capsys.readouterr().err
    assert hash_tree(out) == h_out_dir and h_out != h_out_dir
    # twin: an --out that is a directory, or below a file, gets a message, not a traceback
    assert main(["twin", str(toy32_dir), "--out", str(tmp_path)]) == 2
    assert "is a directory; give the log's file name" in capsys.readouterr().err
    assert main(["twin", str(toy32_dir), "--out", str(log / "x.csv")]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err


def test_twin_params_and_noise_options(tmp_path, toy32_dir, capsys):
    pfile = tmp_path / "p.json"
    pfile.write_text(json.dumps({"latency": {"samples": 2}}))
    log = tmp_path / "m.csv"
    assert main(["twin", str(toy32_dir), "--effects", "latency", "--params", f"@{pfile}",
                 "--noise", "0", "--no-controller", "--random-steps", "5", "--out", str(log)]) == 0
    truth = json.loads((tmp_path / "m.truth.json").read_text())
    assert truth["effects"] == [{"name": "latency", "params": {"samples": 2}}] and truth["noise_std"] == 0


def _err(capsys):
    return capsys.readouterr().err


def test_bad_inputs_give_clear_errors(tmp_path, toy32_dir, capsys, hash_tree):
    log = tmp_path / "m.csv"
    assert main(["twin", str(toy32_dir), "--effects", "gain", "--no-controller",
                 "--random-steps", "10", "--out", str(log)]) == 0
    capsys.readouterr()
    # unknown effect
    assert main(["twin", str(toy32_dir), "--effects", "glare", "--out", str(tmp_path / "x.csv")]) == 2
    assert "unknown effect 'glare'" in _err(capsys)
    # bad --params JSON
    assert main(["twin", str(toy32_dir), "--effects", "gain", "--params", "{oops",
                 "--out", str(tmp_path / "x.csv")]) == 2
    assert "--params: invalid JSON" in _err(capsys)
    # malformed CSV: a ragged row
    bad = tmp_path / "ragged.csv"
    lines = log.read_text().splitlines()
    lines[5] += ",9"
    bad.write_text("\n".join(lines) + "\n")
    h = hash_tree(bad)
    assert main(["calibrate", "--bundle", str(toy32_dir), "--log", str(bad), "--out",
                 str(tmp_path / "o1")]) == 2
    assert "line 6" in _err(capsys) and hash_tree(bad) == h
    assert not (tmp_path / "o1" / "report.json").exists()
    # NaN reading
    nan = tmp_path / "nan.csv"
    lines = log.read_text().splitlines()
    cells = lines[9].split(",")
    cells[20] = "nan"
    lines[9] = ",".join(cells)
    nan.write_text("\n".join(lines) + "\n")
    assert main(["calibrate", "--bundle", str(toy32_dir), "--log", str(nan), "--out",
                 str(tmp_path / "o2")]) == 2
    assert "line 10" in (e := _err(capsys)) and "non-finite" in e and "--drop-incomplete" in e
    # mismatched ids: a log of another room
    other = tmp_path / "other"
    save_bundle(make_toy_bundle(2, 2, n_times=0), other)
    assert main(["calibrate", "--bundle", str(other), "--log", str(log), "--out", str(tmp_path / "o3")]) == 2
    assert "fixture id 'F05' is not in the bundle" in _err(capsys)
    # output onto the input bundle is refused
    assert main(["calibrate", "--bundle", str(toy32_dir), "--log", str(log), "--out", str(toy32_dir)]) == 2
    assert "would write into the input bundle" in _err(capsys)
    # ... and so are a folder inside it and the folder whose bundle/ the input is
    assert main(["calibrate", "--bundle", str(toy32_dir), "--log", str(log), "--out",
                 str(toy32_dir / "cal")]) == 2
    assert "would write into the input bundle" in _err(capsys)
    import shutil
    prev = tmp_path / "prev"
    shutil.copytree(toy32_dir, prev / "bundle")
    before = (prev / "bundle" / "manifest.json").read_bytes()
    assert main(["calibrate", "--bundle", str(prev / "bundle"), "--log", str(log), "--out",
                 str(prev)]) == 2
    assert "would write into the input bundle" in _err(capsys)
    assert (prev / "bundle" / "manifest.json").read_bytes() == before
    # missing files
    assert main(["calibrate", "--bundle", str(toy32_dir), "--log", str(tmp_path / "none.csv"),
                 "--out", str(tmp_path / "o4")]) == 2
    assert "no such measurement log" in _err(capsys)


@pytest.mark.parametrize("flag", ["--dt", "--noise"])
def test_twin_refuses_nan_options(tmp_path, toy32_dir, capsys, flag):
    assert main(["twin", str(toy32_dir), flag, "nan", "--out", str(tmp_path / "m.csv")]) == 2
    assert flag in capsys.readouterr().err
    assert not (tmp_path / "m.csv").exists()


def test_calibrate_option_errors_name_the_option(tmp_path, toy32_dir, capsys):
    log = tmp_path / "m.csv"
    assert main(["twin", str(toy32_dir), "--effects", "gain", "--noise", "0.001", "--random-steps", "8",
                 "--no-controller", "--out", str(log)]) == 0
    capsys.readouterr()
    base = ["calibrate", "--bundle", str(toy32_dir), "--log", str(log), "--no-plots"]
    assert main(base + ["--out", str(tmp_path / "a"), "--blocks", "0"]) == 2
    assert "--blocks 0" in capsys.readouterr().err
    assert main(base + ["--out", str(tmp_path / "b"), "--effects", ","]) == 2
    assert "names no effect" in capsys.readouterr().err
    assert main(base + ["--out", str(tmp_path / "c"), "--effects", "gian"]) == 2
    err = capsys.readouterr().err
    assert "--effects 'gian'" in err and "did you mean 'gain'" in err
    # more blocks than the log can fill: used fewer, and the report says so
    assert main(base + ["--out", str(tmp_path / "d"), "--effects", "gain", "--blocks", "5000"]) == 0
    diag = json.loads((tmp_path / "d" / "diagnostics.json").read_text())
    assert diag["split"]["n_blocks"] < 5000
    assert any("5000 time blocks asked for" in n for n in diag["notes"])


def test_calibrate_progress_on_a_terminal_and_silence_with_quiet(tmp_path, toy32_dir, capsys, monkeypatch):
    import sys

    log = tmp_path / "m.csv"
    assert main(["twin", str(toy32_dir), "--effects", "gain", "--no-controller",
                 "--random-steps", "20", "--out", str(log)]) == 0
    capsys.readouterr()
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    assert main(["calibrate", "--bundle", str(toy32_dir), "--log", str(log), "--out",
                 str(tmp_path / "a"), "--no-plots"]) == 0
    cap = capsys.readouterr()
    assert "calibrate [" in cap.err and "screening: " in cap.err and " s] " in cap.err
    # the success lines read cleanly: no "false: None:"
    assert "unexplained: false -- the residual is at the sensor noise floor" in cap.out
    assert "None:" not in cap.out
    assert main(["calibrate", "--bundle", str(toy32_dir), "--log", str(log), "--out",
                 str(tmp_path / "b"), "--no-plots", "--quiet"]) == 0
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err == ""
    assert (tmp_path / "b" / "report.json").exists()


def test_calibrate_progress_callback_in_python(toy32, twin_log):
    from lightloop.sensor_models import Calibrator

    _, lg = twin_log(toy32, ["gain"], 5)
    seen = []
    Calibrator(progress=lambda stage, effect, elapsed: seen.append((stage, effect, elapsed))).fit(toy32, lg)
    stages = [s for s, _, _ in seen]
    assert {"reading log", "screening", "fitting", "refitting", "diagnosing"} <= set(stages)
    assert ("screening", "gain") in {(s, e) for s, e, _ in seen}
    el = [e for _, _, e in seen]
    assert el == sorted(el) and el[0] >= 0


@pytest.mark.parametrize("cell,unit", [("1e300", "normalized"), ("-1e300", "lux"), ("1e12", "normalized")])
def test_huge_readings_are_refused_up_front_naming_the_field(cell, unit, tmp_path, toy32_dir, capsys):
    log = tmp_path / "m.csv"
    assert main(["twin", str(toy32_dir), "--effects", "gain", "--no-controller",
                 "--random-steps", "10", "--out", str(log)]) == 0
    lines = log.read_text().splitlines()
    header = lines[0].split(",")
    col = header.index("y.S03.g")
    cells = lines[7].split(",")
    cells[col] = cell
    lines[7] = ",".join(cells)
    log.write_text("\n".join(lines) + "\n")
    capsys.readouterr()
    out = tmp_path / "o"
    assert main(["calibrate", "--bundle", str(toy32_dir), "--log", str(log), "--out", str(out),
                 "--units", unit]) == 2
    err = capsys.readouterr().err
    assert "line 8" in err and "'y.S03.g'" in err and "not a plausible reading" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out.exists() or not (out / "report.json").exists()


def test_calibrator_parameters_are_checked(toy32, twin_log):
    from lightloop.sensor_models import CalibrationError, Calibrator

    _, lg = twin_log(toy32, [], 1)
    for bad in ({"blocks": 1}, {"blocks": 2.5}, {"z_threshold": -1.0}, {"units": "lumens"},
                {"effects": 3}, {"progress": "yes"}, {"structure_threshold": 1.0}, {"plots": 1}):
        with pytest.raises(CalibrationError, match=f"parameter '{next(iter(bad))}'"):
            Calibrator(**bad).fit(toy32, lg)
    c = Calibrator(blocks=5)
    assert c.get_params()["blocks"] == 5 and c.set_params(blocks=7).blocks == 7
    assert repr(c) == "Calibrator(blocks=7)"
    with pytest.raises(CalibrationError, match="no parameter 'block'"):
        c.set_params(block=3)
    with pytest.raises(CalibrationError, match="not fitted"):
        Calibrator().predict(lg.U)


def test_twin_noise_rel_option(tmp_path, toy32_dir, capsys):
    log = tmp_path / "m.csv"
    assert main(["twin", str(toy32_dir), "--noise", "0.001", "--noise-rel", "0.02",
                 "--no-controller", "--random-steps", "10", "--out", str(log)]) == 0
    assert "+ 0.02 x reading" in capsys.readouterr().out
    truth = json.loads((tmp_path / "m.truth.json").read_text())
    assert truth["noise_rel"] == 0.02 and truth["noise_std"] == 0.001
    assert main(["twin", str(toy32_dir), "--noise-rel", "-1", "--out", str(tmp_path / "x.csv")]) == 2
    assert "--noise-rel" in capsys.readouterr().err
