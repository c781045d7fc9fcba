"""Start-up: building the ``lightloop`` parser imports no heavy library (scipy, matplotlib,
pandas, pvlib, OpenImageIO, dask, bpy, colour...): each command imports what it needs when it
runs, so ``lightloop simulate`` starts in a fraction of a second (benchmarks/controller.py
prints the time). Checked in a fresh interpreter, by the modules it has loaded."""

from __future__ import annotations

import json
import subprocess
import sys

HEAVY = ("scipy", "matplotlib", "pandas", "pvlib", "OpenImageIO", "dask", "distributed", "bpy",
         "colour", "imageio", "PIL", "bokeh", "threadpoolctl")


def _loaded_after(code: str) -> set[str]:
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys, json\n"
                          "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))"],
                         capture_output=True, text=True, check=True, timeout=120)
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


def test_building_the_parser_imports_no_heavy_library():
    loaded = _loaded_after("import lightloop.cli\nlightloop.cli.build_parser()")
    assert "numpy" in loaded and "lightloop" in loaded  # the check itself sees imports
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))


def test_a_toy_simulate_run_imports_no_plotting_or_solar_library(tmp_path):
    """The whole `lightloop simulate` of a toy-room day: numpy only, plus threadpoolctl."""
    scn = tmp_path / "s.toml"
    scn.write_text('bundle = "toy"\n[weights]\nalpha_Uc = 1.0\n')
    loaded = _loaded_after(f"from lightloop.cli import main\n"
                           f"assert main(['simulate', {str(scn)!r}, '--out', "
                           f"{str(tmp_path / 'out')!r}, '-q']) == 0")
    assert not loaded & (set(HEAVY) - {"threadpoolctl"}), sorted(loaded & set(HEAVY))
