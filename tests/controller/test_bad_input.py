"""Bad input gets a message naming the file, the field and the fix, never a traceback."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from lightloop.bundle import BundleError, load_bundle, save_bundle
from lightloop.scenario.spec import ScenarioError, load_scenario, run_scenario, write_outputs
from lightloop.controller.toyroom import make_toy_bundle


@pytest.fixture()
def toy_dir(tmp_path):
    return save_bundle(make_toy_bundle(2, 2, n_times=6), tmp_path / "toy")


def test_damaged_transport_files_are_named_with_the_fix(toy_dir):
    tp = toy_dir / "transport.npz"
    good = tp.read_bytes()
    for damaged in (good[:200], b""):
        tp.write_bytes(damaged)
        with pytest.raises(BundleError, match=r"transport\.npz.*damaged or truncated: re-bake"):
            load_bundle(toy_dir)
    tp.write_bytes(good)
    (toy_dir / "manifest.json").write_bytes(b"\xff\xfe{}")
    with pytest.raises(BundleError, match=r"manifest\.json: not UTF-8"):
        load_bundle(toy_dir)


def _edit_manifest(d, fn):
    mp = d / "manifest.json"
    m = json.loads(mp.read_text())
    fn(m)
    mp.write_text(json.dumps(m))


def test_daylight_times_must_strictly_increase(toy_dir):
    _edit_manifest(toy_dir, lambda m: m["times"].__setitem__(3, m["times"][2]))
    with pytest.raises(BundleError, match=r"times\[3\].*strictly increase"):
        load_bundle(toy_dir)


def test_an_all_zero_transport_is_refused(tmp_path):
    b = make_toy_bundle(2, 2, n_times=3)
    d = save_bundle(b, tmp_path / "z")
    with np.load(d / "transport.npz") as z:
        arr = {k: np.array(z[k]) for k in z.files}
    arr["C"][:] = 0.0
    np.savez(d / "transport.npz", **arr)
    with pytest.raises(BundleError, match=r"field 'C': all zero.*re-bake"):
        load_bundle(d)


def test_scenario_file_problems(tmp_path, toy_dir):
    bad = tmp_path / "bin.toml"
    bad.write_bytes(b"\xff\xfe name = 1")
    with pytest.raises(ScenarioError, match="not UTF-8"):
        load_scenario(bad)
    (tmp_path / "dir.toml").mkdir()
    with pytest.raises(ScenarioError, match="is a directory"):
        load_scenario(tmp_path / "dir.toml")
    neg = tmp_path / "neg.toml"
    neg.write_text(f'bundle = "{toy_dir}"\n[noise]\nstd = 0.01\nseed = -5\n')
    with pytest.raises(ScenarioError, match=r"seed.*\[0, 2\*\*63\)"):
        load_scenario(neg)
    for toy in ("toy:0x3", "toy:200x200"):
        big = tmp_path / "big.toml"
        big.write_text(f'bundle = "{toy}"\n')
        with pytest.raises(ScenarioError, match=r"key 'bundle'.*1\.\.40"):
            run_scenario(load_scenario(big))


def test_out_that_is_a_file_is_refused_before_writing(tmp_path, toy_dir):
    scn = tmp_path / "ok.toml"
    scn.write_text(f'bundle = "{toy_dir}"\n[run]\ndaylight = false\nsteps = 2\niterations = 2\n')
    trace, summary = run_scenario(load_scenario(scn))
    f = tmp_path / "afile"
    f.write_text("mine")
    for out in (f, f / "sub"):
        with pytest.raises(ScenarioError, match="--out"):
            write_outputs(trace, summary, out)
    assert f.read_text() == "mine"
    # a rerun whose last file cannot be written keeps the whole previous set
    out = tmp_path / "run"
    write_outputs(trace, summary, out)
    old = {n: (out / n).read_bytes() for n in ("trace.npz", "summary.json", "trace.csv")}
    (out / "trace.csv").unlink()
    (out / "trace.csv").mkdir()
    summary2 = dict(summary, note="second run")
    with pytest.raises(ScenarioError, match=r"--out .*trace\.csv: is a directory"):
        write_outputs(trace, summary2, out)
    assert (out / "trace.npz").read_bytes() == old["trace.npz"]
    assert (out / "summary.json").read_bytes() == old["summary.json"]
    shutil.rmtree(toy_dir)


@pytest.mark.parametrize("edit, field", [
    (lambda m: m["units"].__setitem__("lux_per_unit", True), "units.lux_per_unit"),
    (lambda m: m.__setitem__("site", {"latitude": True, "longitude": 0.0}), "site.latitude"),
    (lambda m: m.__setitem__("site", {"latitude": 40.0, "longitude": 1000.0}), "site.longitude"),
    (lambda m: m["fixtures"][0].__setitem__("id", 1), r"fixtures\[0\]\.id"),
    (lambda m: m["fixtures"][0].__setitem__("id", None), r"fixtures\[0\]\.id"),
])
def test_manifest_values_of_the_wrong_kind_are_named(toy_dir, edit, field):
    _edit_manifest(toy_dir, edit)
    with pytest.raises(BundleError, match=rf"field '{field}'"):
        load_bundle(toy_dir)


def test_a_diverging_step_size_is_named_with_the_stable_bound(tmp_path, toy_dir):
    s = tmp_path / "eta.toml"
    s.write_text(f'bundle = "{toy_dir}"\n[run]\ndaylight = false\nsteps = 3\niterations = 5\neta = 1e308\n')
    with pytest.raises(ScenarioError, match=r"key 'run\.eta'.*diverged.*eta < 2/L"):
        run_scenario(load_scenario(s))


def test_complex_or_text_transport_and_mistyped_image_entries_are_named(toy_dir):
    tp = toy_dir / "transport.npz"
    with np.load(tp) as z:
        arr = {k: np.array(z[k]) for k in z.files}
    good = dict(arr)
    arr["C"] = arr["C"].astype(complex)
    np.savez(tp, **arr)
    with pytest.raises(BundleError, match=r"field 'C': complex128 values.*real numbers"):
        load_bundle(toy_dir)
    np.savez(tp, **good)
    for key, bad in (("lightmaps", [1, 2]), ("views", {"cam": 3})):
        _edit_manifest(toy_dir, lambda m, key=key, bad=bad: m.__setitem__(key, bad))
        with pytest.raises(BundleError, match=rf"field '{key}': expected an object"):
            load_bundle(toy_dir)
        _edit_manifest(toy_dir, lambda m, key=key: m.pop(key))
    load_bundle(toy_dir)


@pytest.mark.parametrize("scale, lux_per_unit", [(1e307, None), (1e307, 1e-300), (1e12, None)])
def test_overflowing_transport_is_refused_on_load_naming_the_array(toy_dir, scale, lux_per_unit):
    tp = toy_dir / "transport.npz"
    with np.load(tp) as z:
        arr = {k: np.array(z[k]) for k in z.files}
    arr["C"] = arr["C"] * scale
    np.savez(tp, **arr)
    if lux_per_unit is not None:
        _edit_manifest(toy_dir, lambda m: m["units"].__setitem__("lux_per_unit", lux_per_unit))
    with pytest.raises(BundleError, match=r"transport\.npz: field 'C': .* more than the plausible "
                                          r".*re-bake the bundle"):
        load_bundle(toy_dir)


def test_saving_a_bundle_never_replaces_a_folder_of_other_files(tmp_path):
    """``save_bundle`` swaps its new folder in and deletes the old one: a folder that is not
    a bundle (calibrate --out X where X/bundle is the user's) must be refused, not deleted."""
    dest = tmp_path / "bundle"
    dest.mkdir()
    (dest / "thesis.tex").write_text("years of work")
    with pytest.raises(BundleError, match="exists and is not a lightloop bundle"):
        save_bundle(make_toy_bundle(2, 2, n_times=2), dest)
    assert (dest / "thesis.tex").read_text() == "years of work"
    (tmp_path / "afile").write_text("x")
    with pytest.raises(BundleError, match="not a lightloop bundle"):
        save_bundle(make_toy_bundle(2, 2, n_times=2), tmp_path / "afile")
    ok = save_bundle(make_toy_bundle(2, 2, n_times=2), tmp_path / "empty_then_bundle")
    save_bundle(make_toy_bundle(2, 2, n_times=2), ok)  # a bundle is replaced by a bundle
