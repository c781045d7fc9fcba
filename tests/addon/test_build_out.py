"""The extension builder writes where it is told, and never into the package by default."""

from __future__ import annotations

from pathlib import Path

from lightloop.addon import build_extension as B


def _fake(monkeypatch, got):
    monkeypatch.setattr(B, "find_cli", lambda explicit=None: ["cli"])
    monkeypatch.setattr(B, "validate", lambda path, cli=None: "ok")
    monkeypatch.setattr(B, "build", lambda src, out, cli: got.append(Path(out)) or [Path(out) / "x.zip"])


def test_out_is_where_the_zip_goes_and_the_default_is_dist_in_the_current_folder(tmp_path, monkeypatch, capsys):
    got: list[Path] = []
    _fake(monkeypatch, got)
    assert B.main(["--out", str(tmp_path / "zips")]) == 0
    monkeypatch.chdir(tmp_path)
    assert B.main([]) == 0
    assert got == [tmp_path / "zips", tmp_path / "dist"]
    assert B.ROOT not in got[1].parents  # not inside the package
