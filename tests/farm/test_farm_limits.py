"""The farm before and under a bake: refused writes are not retried and read as one line,
the bake's memory is estimated before it starts, outputs are checked before any work."""

from __future__ import annotations

import io
import os
from pathlib import Path

import pytest

from lightloop.farm import plan
from lightloop.farm.executors import LocalPoolExecutor
from lightloop.farm.memory import estimate, peak
from lightloop.farm.quality import get_quality
from lightloop.farm.runner import FarmError, check_outputs, failure_report, run_tasks


def _unwritable(tmp_path: Path) -> Path:
    if os.geteuid() != 0:
        d = tmp_path / "ro"
        d.mkdir()
        d.chmod(0o555)
        return d
    return Path("/sys/kernel")  # root is not stopped by permissions; sysfs refuses new files


def test_a_refused_write_is_not_retried_and_reads_as_one_line(tmp_path):
    ro = _unwritable(tmp_path)
    t = {"id": "t00", "kind": "selftest", "hash": plan.content_hash({"x": 1}),
         "outputs": [str(ro / "lightloop-t00.json")], "params": {"value": 1}, "quality": {},
         "log": str(tmp_path / "logs" / "t00.log"), "blend": ""}
    s = io.StringIO()
    ex = LocalPoolExecutor(1, log_dir=tmp_path / "logs")
    try:
        ran, fails = run_tasks([t], ex, retries=3, stream=s)
    finally:
        ex.close()
    assert ran == [] and [x["id"] for x, _ in fails] == ["t00"]
    assert "PermissionError" in fails[0][1]["error"]
    assert "retrying" not in s.getvalue()
    assert Path(t["log"]).read_text().count("--- lightloop task t00") == 1  # ran once
    rep = failure_report(fails)
    assert "\n" not in rep and "not retried" in rep and "--cache" in rep


def test_the_memory_estimate_scales_with_the_floor_area_and_the_passes():
    q = get_quality("draft")
    kw = dict(n_fixtures=4, n_sensors=4, n_times=0, views=[])
    small = estimate(width_m=6, length_m=4, q=q, **kw)[0]
    big = estimate(width_m=60, length_m=40, q=q, **kw)[0]
    assert small.kind == big.kind == "sensor_c"
    # 0.05 m pixels: 120 x 80 px, then 1200 x 800 px, 3 copies of 16-byte passes for 5
    # passes plus 17 bytes per sensor disc and 32 of coordinates, per pixel
    per_px = 3 * 16 * 5 + 17 * 4 + 32
    assert small.bytes == 120 * 80 * per_px and big.bytes == 100 * small.bytes
    mm = estimate(width_m=6000, length_m=4000, q=q, **kw)
    assert peak(mm, 1) > 1e12  # a terabyte: no machine here bakes a millimetre room


def test_bake_outputs_are_checked_before_anything(tmp_path):
    from lightloop.bundle import save_bundle
    from lightloop.controller.toyroom import make_toy_bundle

    b = make_toy_bundle(2, 2, n_times=2)
    b.extra["calibration"] = {"effects": []}
    cal = save_bundle(b, tmp_path / "calibrated")
    with pytest.raises(FarmError, match="made by lightloop calibrate.*--force"):
        check_outputs(cal, tmp_path / "c.farm")
    check_outputs(cal, tmp_path / "c.farm", force=True)
    with pytest.raises(FarmError, match="--cache .* is inside --out"):
        check_outputs(tmp_path / "new", tmp_path / "new" / "cache")
    farm_b = make_toy_bundle(2, 2, n_times=2)
    farm_b.extra["farm"] = {"bundle_key": "k"}
    fb = save_bundle(farm_b, tmp_path / "baked")
    check_outputs(fb, tmp_path / "baked.farm")  # the farm's own bundle: replaced on a rebake
    assert not (tmp_path / "baked.farm").exists()  # checking makes nothing


def test_on_dask_a_refused_write_is_returned_not_raised_so_dask_does_not_retry_it(tmp_path):
    """Dask retries any task that raises (``--dask-retries``); a refused write comes back as
    a failed result instead, which the executor reports as failed without a retry."""
    pytest.importorskip("distributed")
    from lightloop.farm.dask_executor import LASTING_FAILURE, run_task_in_worker

    ro = _unwritable(tmp_path)
    t = {"id": "t00", "kind": "selftest", "hash": plan.content_hash({"x": 2}),
         "outputs": [str(ro / "lightloop-t00.json")], "params": {"value": 1}, "quality": {},
         "log": str(tmp_path / "t00.log"), "blend": ""}
    res = run_task_in_worker(t, isolation="thread", render_threads=None)
    assert "PermissionError" in res[LASTING_FAILURE]
