"""Build and validate the Lightloop extension zip with Blender's own extension CLI (no bpy import).

    python -m lightloop.addon.build_extension [--out DIR] [--validate-only]   # DIR: ./dist
    python -m lightloop.addon.build_extension --wheels [--platform linux-x64 ...] [--wheel-dir DIR]

The CLI is ``blender_ext.py``, shipped inside the PyPI bpy wheel at
``<site-packages>/bpy/<ver>/scripts/addons_core/bl_pkg/cli/blender_ext.py``; it runs in any
Python without a Blender binary (``--blender-ext PATH`` or ``$BLENDER_EXT_CLI`` to point
elsewhere). With a full Blender the same is ``blender --command extension build``.

The default build bundles no wheels: inside Blender the add-on needs only NumPy (bundled
by Blender); see docs/addon.md, "Wheels". ``--wheels`` makes per-platform builds that also
carry scipy and colour-science (and matplotlib for nicer plots): the source tree is staged
in a temporary folder, the wheels are fetched with ``pip download`` (or taken from
``--wheel-dir``) into its ``wheels/``, and the staged manifest lists them in
``wheels = [...]`` with ``platforms = [...]``.
"""

from __future__ import annotations

import argparse
import glob
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MANIFEST = "blender_manifest.toml"

#: Blender platform -> pip ``--platform`` tag
PLATFORMS = {
    "linux-x64": "manylinux_2_28_x86_64",
    "windows-x64": "win_amd64",
    "macos-arm64": "macosx_11_0_arm64",
    "macos-x64": "macosx_10_15_x86_64",
}
#: Wheels of an optional full build (never numpy: Blender bundles it; never OpenImageIO:
#: a full Blender has its own module, and a second copy would shadow it).
WHEEL_PACKAGES = ("scipy", "colour-science", "matplotlib")
#: Python deps of those that Blender does not have either.
WHEEL_EXCLUDE_PREFIXES = ("numpy-",)

STAGE_IGNORE = shutil.ignore_patterns(".git", "__pycache__", "*.pyc", "*.egg-info", "out", "build",
                                      "dist", "wheels", "tests", "benchmarks", "docs", ".pytest_cache",
                                      ".lightloop-cache", "*.zip", "*.blend1")


class BuildError(RuntimeError):
    pass


def find_cli(explicit: str | None = None) -> list[str]:
    """The command that runs Blender's extension CLI."""
    explicit = explicit or os.environ.get("BLENDER_EXT_CLI")
    if explicit:
        return [sys.executable, explicit]
    spec = importlib.util.find_spec("bpy")
    if spec is not None and spec.submodule_search_locations:
        for loc in spec.submodule_search_locations:
            hits = sorted(glob.glob(os.path.join(loc, "*", "scripts", "addons_core", "bl_pkg", "cli",
                                                 "blender_ext.py")))
            if hits:
                return [sys.executable, hits[-1]]
    if spec is not None and spec.origin:
        base = Path(spec.origin).parent
        hits = sorted(base.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
        if hits:
            return [sys.executable, str(hits[-1])]
    blender = shutil.which("blender")
    if blender:
        return [blender, "--factory-startup", "--command", "extension"]
    raise BuildError("Blender's extension CLI was not found: install the bpy module "
                     "(pip install 'bpy==4.5.*'), put 'blender' on PATH, or pass --blender-ext PATH")


def _run(cmd: list[str]) -> str:
    p = subprocess.run(cmd, capture_output=True, text=True)
    out = (p.stdout or "") + (p.stderr or "")
    if p.returncode != 0:
        raise BuildError(f"{' '.join(cmd)} failed (exit {p.returncode}):\n{out}")
    return out


def validate(path: str | Path, cli: list[str] | None = None) -> str:
    """Validate a source folder or a built zip; returns the CLI's output."""
    return _run((cli or find_cli()) + ["validate", str(path)])


def default_out() -> Path:
    """``./dist`` in the current folder: never inside the installed package (``ROOT``), where a
    build would land in site-packages or be picked up by the next build's source tree."""
    return Path.cwd() / "dist"


def build(source: str | Path = ROOT, out_dir: str | Path | None = None, cli: list[str] | None = None,
          split_platforms: bool = False) -> list[Path]:
    """Build the zip(s) from ``source`` into ``out_dir`` (default :func:`default_out`);
    returns the zip paths."""
    out_dir = default_out() if out_dir is None else out_dir
    cli = cli or find_cli()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    before = set(out_dir.glob("*.zip"))
    cmd = cli + ["build", "--source-dir", str(source), "--output-dir", str(out_dir)]
    if split_platforms:
        cmd.append("--split-platforms")
    _run(cmd)
    made = sorted(set(out_dir.glob("*.zip")) - before) or sorted(out_dir.glob("*.zip"))
    if not made:
        raise BuildError(f"the extension CLI wrote no zip into {out_dir}")
    for z in made:
        validate(z, cli)
    return made


def manifest_with_wheels(text: str, wheels: list[str], platforms: list[str]) -> str:
    """The manifest text with ``wheels`` and ``platforms`` set (top-level keys, before any table)."""
    lines = text.splitlines()
    keep = [ln for ln in lines if not ln.strip().startswith(("wheels =", "wheels=", "platforms =",
                                                            "platforms="))]
    first_table = next((i for i, ln in enumerate(keep) if ln.strip().startswith("[")), len(keep))
    extra = [f"platforms = {json.dumps(platforms)}", "wheels = ["]
    extra += [f"  {json.dumps(w)}," for w in wheels] + ["]", ""]
    return "\n".join(keep[:first_table] + extra + keep[first_table:]) + "\n"


def download_wheels(dest: Path, platform: str, packages=WHEEL_PACKAGES, python_version: str = "3.11") -> list[Path]:
    """``pip download`` binary wheels for one Blender platform into ``dest``."""
    tag = PLATFORMS[platform]
    dest.mkdir(parents=True, exist_ok=True)
    _run([sys.executable, "-m", "pip", "download", *packages, "--dest", str(dest), "--only-binary=:all:",
          f"--python-version={python_version}", f"--platform={tag}"])
    return sorted(dest.glob("*.whl"))


def build_with_wheels(out_dir: Path, platforms: list[str], wheel_dir: Path | None = None,
                      cli: list[str] | None = None) -> list[Path]:
    """Stage the tree, add wheels, build one zip per platform."""
    cli = cli or find_cli()
    made: list[Path] = []
    with tempfile.TemporaryDirectory(prefix="lightloop-ext-") as tmp:
        stage = Path(tmp) / "lightloop"
        shutil.copytree(ROOT, stage, ignore=STAGE_IGNORE)
        wdir = stage / "wheels"
        wdir.mkdir()
        for plat in platforms:
            src = wheel_dir if wheel_dir is not None else Path(tmp) / f"dl-{plat}"
            if wheel_dir is None:
                download_wheels(src, plat)
            for old in wdir.glob("*.whl"):
                old.unlink()
            wheels = []
            for w in sorted(Path(src).glob("*.whl")):
                if w.name.startswith(WHEEL_EXCLUDE_PREFIXES):
                    continue
                shutil.copy2(w, wdir / w.name)
                wheels.append(f"./wheels/{w.name}")
            if not wheels:
                raise BuildError(f"no wheels found in {src}")
            text = (ROOT / MANIFEST).read_text(encoding="utf-8")
            (stage / MANIFEST).write_text(manifest_with_wheels(text, wheels, [plat]), encoding="utf-8")
            # the staged manifest must not exclude its own wheels folder
            t = (stage / MANIFEST).read_text(encoding="utf-8").replace('  "/wheels/",\n', "")
            (stage / MANIFEST).write_text(t, encoding="utf-8")
            validate(stage, cli)
            made += build(stage, out_dir, cli)
    return made


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lightloop.addon.build_extension",
                                 description="Build and validate the Lightloop Blender extension zip.")
    ap.add_argument("--out", default=None, metavar="DIR",
                    help="folder for the zip(s) (default: dist/ in the current folder, never inside "
                         "the package)")
    ap.add_argument("--validate-only", action="store_true", help="only validate the source manifest")
    ap.add_argument("--wheels", action="store_true",
                    help="also bundle scipy, colour-science, matplotlib wheels (one zip per platform)")
    ap.add_argument("--platform", nargs="+", default=["linux-x64"], choices=sorted(PLATFORMS))
    ap.add_argument("--wheel-dir", default=None, help="use the wheels in this folder instead of pip download")
    ap.add_argument("--blender-ext", default=None, help="path to blender_ext.py")
    a = ap.parse_args(argv)
    out = Path(a.out) if a.out else default_out()
    try:
        cli = find_cli(a.blender_ext)
        print(validate(ROOT, cli).strip())
        if a.validate_only:
            return 0
        if a.wheels:
            zips = build_with_wheels(out, a.platform,
                                     Path(a.wheel_dir) if a.wheel_dir else None, cli)
        else:
            zips = build(ROOT, out, cli)
    except BuildError as e:
        print(f"build_extension: error: {e}", file=sys.stderr)
        return 2
    for z in zips:
        print(f"built and validated: {z}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
