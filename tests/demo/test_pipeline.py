"""The demo pipeline end to end on toy bundles: files, numbers recomputed from traces, rebuild."""

from __future__ import annotations

import datetime as dt
import json
import re
from pathlib import Path

import numpy as np
import pytest

from lightloop.bundle import load_bundle


def _hours(times) -> np.ndarray:
    out = []
    for t in times:
        d = dt.datetime.fromisoformat(str(t))
        out.append(d.hour + d.minute / 60)
    return np.array(out)


def _mean_power_window(run_dir: Path, bundle_times) -> float:
    """Independent: mean of trace.npz power_w over 08:00 <= local time < 20:00."""
    with np.load(run_dir / "trace.npz", allow_pickle=False) as z:
        p = np.array(z["power_w"], float)
    h = _hours(bundle_times[: len(p)])
    m = (h >= 8) & (h < 20)
    return float(p[m].mean())


def test_report_exists_from_the_start_and_at_the_end(demo_out):
    out, res, lines, early = demo_out
    assert early, "the report page must exist before the first experiment runs"
    idx = out / "report" / "index.html"
    assert idx.exists() and res.report == idx
    text = idx.read_text()
    for sec in ("exp1", "exp2", "exp3", "exp4", "video", "sweep", "shade"):
        assert f"id='{sec}'" in text
    assert any("report" in s and "index.html" in s for s in lines)


def test_every_linked_file_exists(demo_out):
    out, *_ = demo_out
    rep = out / "report"
    text = (rep / "index.html").read_text()
    links = re.findall(r"(?:src|href)='([^'#]+)'", text)
    assert len(links) > 20
    for ln in links:
        assert (rep / ln).exists(), ln


def test_runs_saved_with_traces(demo_out):
    out, res, *_ = demo_out
    for key in ("exp1a", "exp1b", "exp1c", "exp1d", "exp1e-0.001", "exp1e-1", "exp1f",
                "exp2-base", "exp2a", "exp2b", "exp3-base", "exp3"):
        d = out / "runs" / key
        for f in ("trace.npz", "summary.json", "demo.npz", "meta.json"):
            assert (d / f).exists(), f"{key}/{f}"
    assert (out / "runs" / "sweep" / "sweep.npz").exists()
    assert (out / "runs" / "shade" / "shade.npz").exists()
    assert (out / "runs" / "video" / "day.gif").exists()
    frames = sorted((out / "runs" / "video" / "frames").glob("frame_*.png"))
    assert len(frames) == 10
    for s in ("exp1", "exp2", "exp3", "exp4", "video", "sweep", "shade"):
        assert res.sections[s]["status"] == "done", (s, res.sections[s])


def test_energy_numbers_in_report_come_from_the_traces(demo_out, toy_bundles):
    """Recompute % of Exp-1a with numpy from trace.npz; the report's table shows the same."""
    out, *_ = demo_out
    times = load_bundle(toy_bundles["conference-60"]).times
    base = _mean_power_window(out / "runs" / "exp1a", times)
    text = (out / "report" / "index.html").read_text()
    checked = 0
    for key in ("exp1b", "exp1c", "exp1d", "exp1e-0.001", "exp1e-0.01", "exp1e-0.1", "exp1e-1",
                "exp1f"):
        pct = 100 * _mean_power_window(out / "runs" / key, times) / base
        row = re.search(rf"<tr><td class='l'>{re.escape(key)}</td>(.*?)</tr>", text)
        assert row, key
        cells = re.findall(r"<td>([^<]*)</td>", row.group(1))
        # cells: daylight, % of Exp-1a, paper, % fully on, paper, mean W, ...
        assert cells[1] == f"{pct:.1f}", (key, cells, pct)
        checked += 1
    # % of fully on: sum of every fixture's power_w at full command
    b = load_bundle(toy_bundles["conference-60"])
    full = b.power_w.sum()
    pf = 100 * _mean_power_window(out / "runs" / "exp1f", times) / full
    row = re.search(r"<tr><td class='l'>exp1f</td>(.*?)</tr>", text).group(1)
    assert re.findall(r"<td>([^<]*)</td>", row)[3] == f"{pf:.1f}"
    assert checked == 8


def test_exp2_and_exp3_energy_from_traces(demo_out, toy_bundles):
    out, *_ = demo_out
    text = (out / "report" / "index.html").read_text()
    t16 = load_bundle(toy_bundles["conference-16"]).times
    t60 = load_bundle(toy_bundles["conference-60"]).times
    base2 = _mean_power_window(out / "runs" / "exp2-base", t16)
    for key in ("exp2a", "exp2b"):
        pct = 100 * _mean_power_window(out / "runs" / key, t16) / base2
        row = re.search(rf"<tr><td class='l'>{key}</td>(.*?)</tr>", text).group(1)
        assert re.findall(r"<td>([^<]*)</td>", row)[1] == f"{pct:.1f}"
    p3 = _mean_power_window(out / "runs" / "exp3", t60)
    row = re.search(r"<tr><td class='l'>exp3</td>(.*?)</tr>", text).group(1)
    cells = re.findall(r"<td>([^<]*)</td>", row)
    assert cells[1] == f"{100 * p3 / _mean_power_window(out / 'runs' / 'exp3-base', t60):.1f}"
    assert cells[3] == f"{100 * p3 / _mean_power_window(out / 'runs' / 'exp1a', t60):.1f}"


def test_sweep_objectives_from_saved_arrays(demo_out, toy_bundles):
    """Energy of each sweep setting recomputed from sweep.npz u and the bundle's power_w."""
    out, *_ = demo_out
    b = load_bundle(toy_bundles["conference-60"])
    with np.load(out / "runs" / "sweep" / "sweep.npz", allow_pickle=False) as z:
        u, W = np.array(z["u"], float), np.array(z["weights"])
    h = _hours(b.times)
    m = (h >= 8) & (h < 20)
    P = u @ b.power_w.ravel()
    P_sp = np.tile([0.48, 0.5, 0.52], b.n_fixtures) @ b.power_w.ravel()
    energy = 100 * P[:, m].mean(axis=1) / P_sp
    text = (out / "report" / "index.html").read_text()
    sweep_html = text[text.index("id='sweep'"):]
    sweep_html = sweep_html[:sweep_html.index("<h2")] if "<h2" in sweep_html else sweep_html
    rows = re.findall(r"<tr><td>([^<]*)</td><td>([^<]*)</td><td>([^<]*)</td>", sweep_html)
    assert rows, "the Pareto table lists at least one setting"
    for aub, ae, e in rows:
        i = np.flatnonzero((np.isclose(W[:, 1], float(aub))) & np.isclose(W[:, 2], float(ae)))[0]
        assert e == f"{energy[i]:.1f}"
    # energy falls along aE at fixed aUb (a setting with more energy weight never costs more)
    for aub in np.unique(W[:, 1]):
        sel = np.flatnonzero(W[:, 1] == aub)
        order = sel[np.argsort(W[sel, 2])]
        assert np.all(np.diff(energy[order]) <= 1e-6)


def _cli(argv):
    """Parse with the demo's own subcommands and run (as the root dispatcher does)."""
    import argparse

    from lightloop.demo import cli

    p = argparse.ArgumentParser(prog="lightloop")
    cli.add_commands(p.add_subparsers(dest="command"))
    args = p.parse_args(argv)
    return args.func(args)


def test_report_command_rebuilds_the_same_page(demo_out):
    out, *_ = demo_out
    idx = out / "report" / "index.html"
    before = idx.read_text()
    idx.unlink()
    for p in (out / "report" / "plots").glob("*_focus.png"):
        p.unlink()
    assert _cli(["report", "--out", str(out)]) == 0
    after = idx.read_text()
    assert after == before
    assert any((out / "report" / "plots").glob("exp1a_focus.png"))


def test_report_without_state_file_marks_saved_sections_done(demo_out, tmp_path):
    import shutil

    from lightloop.demo.report import build_report

    out, *_ = demo_out
    copy = tmp_path / "out"
    shutil.copytree(out / "runs", copy / "runs")
    text = build_report(copy).read_text()
    assert text.count("rebuilt from saved runs") >= 5


def test_room_images_by_superposition(demo_out):
    out, *_ = demo_out
    meta = json.loads((out / "runs" / "exp1c" / "meta.json").read_text())
    assert set(meta["images"]) >= {"07:00", "14:00"}
    for name in (meta["images"]["07:00"], meta["images"]["14:00"]):
        assert (out / "runs" / "exp1c" / name).stat().st_size > 100
    vmeta = json.loads((out / "runs" / "video" / "meta.json").read_text())
    assert vmeta["source"].startswith("camera view")


def test_cli_rejects_bad_options():
    from lightloop.demo.cli import DemoError

    with pytest.raises(DemoError, match="exp9"):
        _cli(["demo", "--only", "exp9"])
    with pytest.raises(DemoError, match="ultra"):
        _cli(["demo", "--quality", "ultra"])


def test_report_command_without_runs(tmp_path):
    from lightloop.demo.cli import DemoError

    with pytest.raises(DemoError, match="no saved runs"):
        _cli(["report", "--out", str(tmp_path / "nothing")])


def test_a_failing_section_is_marked_failed_and_the_demo_goes_on(tmp_path, monkeypatch, toy_bundles):
    """A section that raises is reported as failed (with the error) on the page and in the
    terminal; the sections after it still run."""
    from lightloop.demo import runs
    from lightloop.demo.run import run_demo

    def broken(*a, **k):
        raise RuntimeError("the law diverged (injected)")

    monkeypatch.setattr(runs, "simulate", broken)
    lines: list[str] = []
    res = run_demo(tmp_path / "out", "draft", "exp1,sweep", bundles=dict(toy_bundles),
                   progress=lines.append)
    assert res.sections["exp1"]["status"] == "failed"
    assert "injected" in res.sections["exp1"]["message"]
    assert res.sections["sweep"]["status"] == "done"       # runs on after the failure
    assert res.sections["exp2"]["status"] == "not run"
    text = res.report.read_text()
    assert "failed" in text and "injected" in text
    assert any("FAILED" in s and "injected" in s for s in lines)


def test_shade_table_recomputed_and_optimum_checked(demo_out, toy_bundles):
    """The screen what-if: every table cell from shade.npz; u_opt is the optimum (L-BFGS-B)."""
    from scipy.optimize import minimize

    out, *_ = demo_out
    b = load_bundle(toy_bundles["conference-60"])
    with np.load(out / "runs" / "shade" / "shade.npz", allow_pickle=False) as z:
        z = {k: np.array(z[k]) for k in z.files}
    taus, W, u, u_opt, steps = z["taus"], z["weights"], z["u"].astype(float), z["u_opt"], z["opt_steps"]
    labels = [str(x) for x in z["labels"]]
    assert 1.0 in taus and np.all(np.diff(taus) < 0)
    h = _hours(b.times)
    m = (h >= 8) & (h < 20)
    assert np.all(m[steps])
    pw = b.power_w.ravel()
    P_sp = np.tile([0.48, 0.5, 0.52], b.n_fixtures) @ pw
    energy = 100 * (u @ pw)[..., m].mean(axis=-1) / P_sp
    energy_opt = 100 * (u_opt @ pw).mean(axis=-1) / P_sp
    text = (out / "report" / "index.html").read_text()
    html = text[text.index("id='shade'"):]
    html = html[:html.index("<h2")] if "<h2" in html else html
    rows = re.findall(r"<tr><td>([^<]+)</td><td>([0-9]+)</td>((?:<td>[^<]*</td>)+)</tr>", html)
    assert len(rows) == len(taus)
    y_des = b.C @ np.tile([0.48, 0.5, 0.52], b.n_fixtures)
    for k, (tau, share, cells) in enumerate(rows):
        assert tau == labels[k]
        d_share = 100 * (taus[k] * b.D[m]).sum(axis=1).mean() / y_des.sum()
        assert share == f"{d_share:.0f}"
        vals = re.findall(r"<td>([0-9.]+) \(([0-9.]+)\)</td>", cells)
        assert len(vals) == len(W)
        for s, (e, eo) in enumerate(vals):
            assert e == f"{energy[k, s]:.1f}" and eo == f"{energy_opt[k, s]:.1f}"
    # the stored optimum is the minimiser of J (checked with an independent solver)
    from lightloop.controller.core import Weights, cost_terms, energy_weights
    e_w = energy_weights(b.power_w, b.n_fixtures)
    k, s, p = len(taus) - 1, len(W) - 1, len(steps) // 2
    d = taus[k] * b.D[steps[p]]
    w = Weights(*W[s])

    def J(x):
        t = cost_terms(x, b.C @ x + d, y_des, b.adjacency_index, e_w)
        return t["muQ"] + w.alpha_Uc * t["muUc"] + w.alpha_Ub * t["muUb"] + w.alpha_E * t["muE"]

    ref = minimize(J, np.full(3 * b.n_fixtures, 0.5), method="L-BFGS-B",
                   bounds=[(0, 1)] * (3 * b.n_fixtures), options={"ftol": 1e-15, "gtol": 1e-12,
                                                                  "maxiter": 20000})
    assert J(u_opt[k, s, p]) <= ref.fun + 1e-7 * max(1.0, abs(ref.fun))
    assert np.max(np.abs(u_opt[k, s, p] - ref.x)) < 1e-3


def test_shade_factors_raise_a_recorded_screen():
    """A bundle baked with one interior screen on every window gets a 'screens raised' row."""
    from lightloop.controller.toyroom import make_toy_bundle
    from lightloop.demo.shade import SHADE_TAUS, shade_factors

    b = make_toy_bundle(2, 1, n_times=4, floor_res=10)
    assert [f for f, _ in shade_factors(b)] == list(SHADE_TAUS)
    b.extra["farm"] = {"daylight": {"windows": [{"screen_transmittance": 0.05}] * 2}}
    rows = shade_factors(b)
    assert rows[0][0] == pytest.approx(20.0) and "screens raised" in rows[0][1]
    assert [f for f, _ in rows[1:]] == list(SHADE_TAUS[:-1])
    b.extra["farm"]["daylight"]["windows"] = [{"screen_transmittance": 0.05}, {"screen_transmittance": 1.0}]
    assert [f for f, _ in shade_factors(b)] == list(SHADE_TAUS)   # mixed screens: no single row
    # a screen that scatters or reflects reshapes the daylight: raising it is not a scale of D
    for w in ({"screen_transmittance": 0.05, "screen_openness": 0.02, "screen_reflectance": 0.0},
              {"screen_transmittance": 0.05, "screen_openness": 0.05, "screen_reflectance": 0.3}):
        b.extra["farm"]["daylight"]["windows"] = [w] * 2
        assert [f for f, _ in shade_factors(b)] == list(SHADE_TAUS)
    b.extra["farm"]["daylight"]["windows"] = [{"screen_transmittance": 0.05, "screen_openness": 0.05,
                                               "screen_reflectance": 0.0}] * 2
    assert "screens raised" in shade_factors(b)[0][1]


def test_darkest_sensor_column_recomputed_from_the_traces(demo_out):
    """Independent: luminance (Rec.709 weights) of trace y against y_des, minimum over the
    working hours; and without daylight the converged law tracks, so Exp-1a's darkest
    sensor gets its setpoint (a square, invertible toy C)."""
    out, *_ = demo_out
    text = (out / "report" / "index.html").read_text()
    w = np.array([0.2126, 0.7152, 0.0722])
    for key in ("exp1a", "exp1c", "exp1e-0.001", "exp1f", "exp3"):
        d = out / "runs" / key
        with np.load(d / "trace.npz") as z:
            y = np.array(z["y"], float)
        with np.load(d / "demo.npz") as z:
            y_des = np.array(z["y_des"], float)
        meta = json.loads((d / "meta.json").read_text())
        h = _hours(meta["times"][: len(y)])
        m = (h >= 8) & (h < 20)
        q = (y.reshape(len(y), -1, 3) @ w) / (y_des.reshape(-1, 3) @ w)
        q[~m] = np.inf
        t, s = np.unravel_index(np.argmin(q), q.shape)
        want = (f"{100 * q[t, s]:.0f} % ({meta['sensor_ids'][s]}, "
                f"{int(h[t]):02d}:{int(round(60 * (h[t] - int(h[t])))):02d})")
        row = re.search(rf"<tr><td class='l'>{re.escape(key)}</td>(.*?)</tr>", text).group(1)
        assert re.findall(r"<td>([^<]*)</td>", row)[-1] == want, key
        if key == "exp1a":
            assert abs(q[t, s] - 1.0) < 0.02


@pytest.mark.parametrize("damage", ["meta.json", "trace.npz", "exp4-meta"])
def test_report_on_a_damaged_saved_run_names_the_file(demo_out, tmp_path, capsys, damage):
    import shutil

    from lightloop import cli

    out, *_ = demo_out
    copy = tmp_path / "out"
    shutil.copytree(out / "runs", copy / "runs")
    target = {"meta.json": copy / "runs" / "exp1a" / "meta.json",
              "trace.npz": copy / "runs" / "exp1a" / "trace.npz",
              "exp4-meta": copy / "runs" / "exp4" / "meta.json"}[damage]
    target.write_bytes(target.read_bytes()[:40])
    assert cli.main(["report", "--out", str(copy)]) == 2
    err = capsys.readouterr().err
    assert str(target) in err and "rerun it" in err


def test_exp1_compares_both_laws_on_the_recommended_run(demo_out):
    """The demo's recommended run (exp1e-0.001) carries laws.json: its own law recomputed
    reproduces the trace, no law beats each step's optimum, and the exp1 section prints the
    comparison's numbers."""
    out = demo_out[0]
    d = json.loads((out / "runs" / "exp1e-0.001" / "laws.json").read_text())
    assert d["run_law"] == "paper" and d["self_check"] < 1e-9
    J_opt = np.asarray(d["per_step"]["J_opt"])
    for law in ("paper", "apg"):
        assert np.all(np.asarray(d["per_step"][law]) >= J_opt - 1e-9 * (1 + J_opt))
    tr = np.load(out / "runs" / "exp1e-0.001" / "trace.npz")
    np.testing.assert_allclose(d["per_step"]["paper"], tr["J"], rtol=1e-9)
    html = (out / "report" / "index.html").read_text()
    start = html.index("<h2 id='exp1'>")
    nxt = html.find("<h2 id=", start + 1)
    sec = html[start:nxt if nxt > 0 else len(html)]
    assert f"{d['laws']['paper']['day_ratio']:.4f}" in sec and f"{d['laws']['apg']['day_ratio']:.4f}" in sec
