"""Atomic writes: whole files or nothing, readable like any file the user's tools write."""

from __future__ import annotations

import os
import stat

import pytest

from lightloop.bundle import atomic_write_bytes, atomic_write_text


def test_new_file_gets_the_umask_mode_not_mkstemps_0600(tmp_path):
    old = os.umask(0o022)
    try:
        p = tmp_path / "report" / "index.html"
        atomic_write_text(p, "<html></html>")
    finally:
        os.umask(old)
    assert p.read_text() == "<html></html>"
    assert stat.S_IMODE(p.stat().st_mode) == 0o644


def test_rewrite_keeps_the_existing_files_mode(tmp_path):
    p = tmp_path / "summary.json"
    p.write_text("{}")
    p.chmod(0o640)
    atomic_write_bytes(p, b'{"a": 1}')
    assert p.read_bytes() == b'{"a": 1}'
    assert stat.S_IMODE(p.stat().st_mode) == 0o640


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    p = tmp_path / "keep.txt"
    p.write_text("old")

    def boom(fd):
        raise OSError("disk full")

    monkeypatch.setattr(os, "fsync", boom)
    with pytest.raises(OSError, match="disk full"):
        atomic_write_bytes(p, b"new")
    assert p.read_text() == "old"
    assert [q.name for q in tmp_path.iterdir()] == ["keep.txt"]


def test_a_set_is_written_whole_or_not_at_all(tmp_path, monkeypatch):
    from lightloop.bundle import OutputError, atomic_write_files

    atomic_write_files(tmp_path, {"a.npz": b"old a", "b.json": "old b"})
    calls = []
    real = os.fsync

    def fail_second(fd):
        calls.append(fd)
        if len(calls) == 2:
            raise OSError("disk full")
        real(fd)

    monkeypatch.setattr(os, "fsync", fail_second)
    with pytest.raises(OSError, match="disk full"):
        atomic_write_files(tmp_path, {"a.npz": b"new a", "b.json": "new b"})
    monkeypatch.undo()
    assert (tmp_path / "a.npz").read_bytes() == b"old a"  # the first was staged, never renamed in
    assert (tmp_path / "b.json").read_text() == "old b"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz", "b.json"]
    # a directory where a file goes: refused before anything is written
    (tmp_path / "c.csv").mkdir()
    with pytest.raises(OutputError, match=r"c\.csv: is a directory"):
        atomic_write_files(tmp_path, {"a.npz": b"newer", "c.csv": "x"})
    assert (tmp_path / "a.npz").read_bytes() == b"old a"


@pytest.mark.parametrize("umask", [0o022, 0o002, 0o077])
def test_bundle_folders_follow_the_umask_like_their_files(tmp_path, umask):
    """A bundle is staged in a temporary folder and renamed into place: the folder must get
    the mode ``mkdir`` gives (0777 less the umask), as its files get ``open``'s, not
    ``mkdtemp``'s 0700 (on a shared farm other accounts could not read the bundle)."""
    from lightloop.bundle import save_bundle
    from lightloop.controller.toyroom import make_toy_bundle

    old = os.umask(umask)
    try:
        d = save_bundle(make_toy_bundle(2, 2, n_times=2), tmp_path / "b")
        save_bundle(make_toy_bundle(2, 2, n_times=2), d)  # a rebuild swaps in a new folder
        (tmp_path / "plain").mkdir()
    finally:
        os.umask(old)
    assert stat.S_IMODE(d.stat().st_mode) == 0o777 & ~umask
    assert stat.S_IMODE(d.stat().st_mode) == stat.S_IMODE((tmp_path / "plain").stat().st_mode)
    assert stat.S_IMODE((d / "manifest.json").stat().st_mode) == 0o666 & ~umask
