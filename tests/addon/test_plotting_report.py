"""Plot data, plot images and the exported report (no bpy)."""

import json
import struct
import subprocess
import sys
import zlib

import numpy as np
import pytest

from lightloop.addon import logic, plotting, report
from lightloop.controller.toyroom import make_toy_bundle


@pytest.fixture(scope="module")
def run():
    b = make_toy_bundle(3, 2, n_times=24, floor_res=20)
    s = logic.settings_from_preset("exp1e-0.001")
    return b, s, logic.run(b, s)


def test_plot_data_is_the_fixtures_sensor_and_inputs(run):
    b, _, res = run
    d = plotting.fixture_plot_data(b, res, "F05")
    n = b.fixture_index("F05")
    m = [i for i, s in enumerate(b.sensors) if s.extra["fixture"] == "F05"][0]
    assert d.sensor_id == b.sensors[m].id
    assert np.array_equal(d.inputs, res.trace.u[:, 3 * n:3 * n + 3])
    assert np.array_equal(d.readings, res.trace.y[:, 3 * m:3 * m + 3])
    # the dashed setpoint is that sensor's y_des = C u_sp
    y_des = b.C @ np.tile([0.48, 0.5, 0.52], b.n_fixtures)
    assert np.allclose(d.setpoint, y_des[3 * m:3 * m + 3])
    assert d.x[0] == 0.0 and d.x[-1] == 23.0


def test_numpy_rasteriser_draws_lines_where_the_values_are():
    x = np.arange(10.0)
    d = plotting.PlotData(x=x, x_label="t", readings=np.zeros((10, 3)), setpoint=None,
                          inputs=np.tile([0.0, 0.5, 1.0], (10, 1)), fixture_id="F", sensor_id="S")
    img = plotting.render_rgba(d, 200, 160, use_matplotlib=False)
    assert img.shape == (160, 200, 4)
    pad = 200 // 16
    y0, y1 = pad, 160 // 2 - pad // 2     # the lower (inputs) box, rows counted from the bottom
    mid = 100
    for k, frac in enumerate((0.0, 0.5, 1.0)):
        row = int(round(y0 + frac * (y1 - y0)))
        colour = np.array(plotting.CHANNEL_COLOURS[k])
        assert np.allclose(img[row, mid, :3], colour, atol=1e-6), k


def test_matplotlib_image_and_png_round_trip(run, tmp_path):
    pytest.importorskip("matplotlib")
    b, _, res = run
    d = plotting.fixture_plot_data(b, res, "F01", title="t")
    img = plotting.render_rgba(d, 320, 240, use_matplotlib=True)
    assert img.shape == (240, 320, 4) and 0.0 <= img.min() and img.max() <= 1.0
    assert img[..., :3].std() > 0.05          # something is drawn
    p = tmp_path / "plot.png"
    plotting.write_png(img, p)
    import matplotlib.image as mpimg

    back = mpimg.imread(str(p))               # top row first
    assert back.shape == (240, 320, 4)
    assert np.allclose(back, img[::-1], atol=1 / 255 + 1e-6)


def test_png_encoder_is_standard():
    img = np.zeros((2, 3, 4), dtype=np.float32)
    img[0, 0] = (1, 0, 0, 1)                  # bottom-left red
    import pathlib
    import tempfile

    with tempfile.TemporaryDirectory() as t:
        p = pathlib.Path(t) / "a.png"
        plotting.write_png(img, p)
        data = p.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    w, h = struct.unpack(">II", data[16:24])
    assert (w, h) == (3, 2)
    idat = data[data.index(b"IDAT") + 4:data.index(b"IEND") - 8]
    raw = zlib.decompress(idat)
    rows = [raw[i * (1 + 12) + 1:(i + 1) * (1 + 12)] for i in range(2)]
    assert rows[1][:4] == bytes([255, 0, 0, 255])   # bottom row is the last PNG row


def test_report_files_and_numbers(run, tmp_path):
    b, s, res = run
    files = report.write_report(tmp_path / "rep", b, res, s, preset_key="exp1e-0.001",
                                plot_fixtures=["F01", "F02"])
    names = sorted(f.name for f in files)
    for n in ("trace.npz", "summary.json", "trace.csv", "settings.json", "report.md",
              "plot_F01.png", "plot_F02.png"):
        assert n in names
        assert (tmp_path / "rep" / n).stat().st_size > 0
    with np.load(tmp_path / "rep" / "trace.npz", allow_pickle=False) as z:
        assert np.allclose(z["u"], res.trace.u)
    summ = json.loads((tmp_path / "rep" / "summary.json").read_text())
    # the percentage in the report is the summary's, and it is mean power / baseline mean power
    pct = summ["energy"]["pct_of_baseline"]
    md = (tmp_path / "rep" / "report.md").read_text()
    assert f"{pct:.1f} % of baseline" in md
    assert "Exp-1e" in md and "79 % of Exp-1a" in md
    sett = json.loads((tmp_path / "rep" / "settings.json").read_text())
    assert sett["settings"]["alpha_Ub"] == 0.001 and sett["preset"] == "exp1e-0.001"
    assert not list((tmp_path / "rep").glob("*.tmp"))   # atomic writes leave no temp files


def test_addon_logic_needs_only_numpy(tmp_path):
    """Inside Blender only NumPy is guaranteed: run the add-on's controller path with
    scipy, matplotlib, colour-science, pvlib and OpenImageIO made unimportable (so a
    module-level import of any of them on that path fails here)."""
    code = """
import sys
for name in ("scipy", "matplotlib", "colour", "pvlib", "pandas", "OpenImageIO"):
    sys.modules[name] = None          # import of these now raises ImportError
from lightloop.addon import logic, plotting, sun, node_plans, presets, bakejob, report
from lightloop.controller.toyroom import make_toy_bundle
b = make_toy_bundle(2, 2, n_times=6, floor_res=10)
res = logic.run(b, logic.settings_from_preset("exp1e-0.001"))
img = plotting.render_rgba(plotting.fixture_plot_data(b, res, "F01"), 64, 48)
assert img.shape == (48, 64, 4)
assert len(sun.track(b)) == 6
print("ok", res.summary["energy"]["pct_of_baseline"])
"""
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and "ok" in p.stdout, p.stderr[-2000:]


def test_the_report_prints_the_setpoint_as_entered_not_its_single_precision_value(run, tmp_path):
    """Blender stores the panel's 0.48 as the float32 0.47999998927116394; the report shows
    what the user typed."""
    import dataclasses

    b, s, res = run
    f32 = float(np.float32(0.48))
    assert repr(f32) == "0.47999998927116394"
    s32 = dataclasses.replace(s, setpoint_u=(f32, f32, f32))
    report.write_report(tmp_path / "rep", b, res, s32, preset_key="exp1e-0.001", plot_fixtures=["F01"])
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "u_sp = [0.48, 0.48, 0.48]" in md and "0.4799999" not in md
