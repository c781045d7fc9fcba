"""Which paths a command may write (bundle/outputs.py): never a user's file, never inside a
bundle, and a rerun may replace exactly what lightloop wrote."""

from __future__ import annotations

import pytest

from lightloop.bundle import OutputError, atomic_write_files, save_bundle
from lightloop.bundle.outputs import LEDGER, claim_file, claim_files, claim_folder
from lightloop.controller.toyroom import make_toy_bundle


def _write(folder, names, text, **kw):
    with claim_files(folder, names, command="test", **kw):
        atomic_write_files(folder, {n: text for n in names})


def test_a_rerun_replaces_its_own_outputs_but_not_a_changed_or_foreign_file(tmp_path):
    out = tmp_path / "run"
    _write(out, ["a.json", "b.csv"], "one")
    _write(out, ["a.json", "b.csv"], "two")  # its own outputs: replaced
    assert (out / "a.json").read_text() == "two" and (out / LEDGER).exists()
    (out / "b.csv").write_text("edited by the user")
    with pytest.raises(OutputError, match=r"b\.csv exists and changed since lightloop wrote it.*--force"):
        _write(out, ["a.json", "b.csv"], "three")
    assert (out / "a.json").read_text() == "two"  # the whole set was refused
    (out / "c.txt").write_text("the user's")
    with pytest.raises(OutputError, match=r"c\.txt exists and was not written by lightloop"):
        _write(out, ["c.txt"], "x")
    _write(out, ["b.csv", "c.txt"], "forced", force=True)
    assert (out / "c.txt").read_text() == "forced"


def test_nothing_is_written_inside_a_bundle(tmp_path):
    b = save_bundle(make_toy_bundle(2, 2, n_times=2), tmp_path / "b")
    for target in (b / "manifest.json", b / "lightmaps" / "x.csv"):
        with pytest.raises(OutputError, match="inside the bundle"):
            claim_file(target, command="test", force=True)
    with pytest.raises(OutputError, match="is the bundle"):
        claim_folder(b, command="test", force=True)


def test_folder_claims_take_empty_new_or_own_folders_only(tmp_path):
    claim_folder(tmp_path / "new", command="demo")
    (tmp_path / "mine").mkdir()
    with claim_folder(tmp_path / "mine", command="demo"):
        (tmp_path / "mine" / "x").write_text("made by the demo")
    claim_folder(tmp_path / "mine", command="demo")  # its ledger says it is lightloop's
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "demo_state.json").write_text("{}")
    claim_folder(tmp_path / "old", command="demo", marker="demo_state.json")
    (tmp_path / "users").mkdir()
    (tmp_path / "users" / "thesis.tex").write_text("")
    with pytest.raises(OutputError, match="holds files lightloop did not write"):
        claim_folder(tmp_path / "users", command="demo")
    claim_folder(tmp_path / "users", command="demo", force=True)


def test_paths_under_a_file_are_named_before_anything_is_made(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(OutputError, match=r"--out .*f/sub/x\.csv: .*f is a file, not a folder"):
        claim_file(tmp_path / "f" / "sub" / "x.csv", command="test")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"]
    claim_file(tmp_path / "a" / "b" / "x.csv", command="test")  # creatable: nothing made yet
    assert not (tmp_path / "a").exists()


def test_an_unchanged_rerun_leaves_the_record_untouched(tmp_path):
    out = tmp_path / "run"
    _write(out, ["a.json"], "same")
    before = (out / LEDGER).stat().st_mtime_ns, (out / LEDGER).read_bytes()
    _write(out, ["a.json"], "same")
    with claim_folder(out, command="test"):
        pass
    with claim_folder(out, command="test"):  # the folder record is written once
        pass
    assert (out / LEDGER).read_bytes() != before[1]
    after = (out / LEDGER).stat().st_mtime_ns, (out / LEDGER).read_bytes()
    _write(out, ["a.json"], "same")
    with claim_folder(out, command="test"):
        pass
    assert ((out / LEDGER).stat().st_mtime_ns, (out / LEDGER).read_bytes()) == after
