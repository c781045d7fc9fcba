"""Every command, fed bad input, fails cleanly: exit 2, one line naming the file or field,
no traceback, and nothing the user had changed.

The table drives ``bake``, ``farm doctor``, ``simulate``, ``twin``, ``calibrate``,
``validate``, ``demo``, ``report``, ``annual``, ``serve`` and ``bench`` with malformed, wrong-type, out-of-range, non-finite,
huge, empty and binary inputs, unwritable outputs and outputs that already exist (a user's
file, a bundle). Each case runs ``lightloop`` in-process (``cli.main``) and asserts

* the exit status is 2;
* stderr is exactly one line, ``lightloop <command>: error: ...``, that names the file or the
  field (``expect``), and holds no traceback; stdout is empty;
* every file and folder of the workspace is byte-identical afterwards (no file written,
  replaced or removed, no folder made).

Bad input must be refused before any work starts, which is what keeps this file fast (no
bake, no controller run, no calibration fit is ever started). After the table: the named
checks of issue 17 (the millimetre room refused in under a second, a killed farm leaving no
live worker, a read-only output through the real console script, twin and the manifest).
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from lightloop.bundle import save_bundle
from lightloop.cli import main
from lightloop.controller.toyroom import make_toy_bundle

OFFICE = """
name = "office"
units = "m"
[room]
size = [6.0, 4.0, 2.8]
[[fixtures]]
kind = "panel"
position = [3.0, 2.0, 2.79]
size = [0.6, 0.6]
lumens = 3000
power_w = [10, 10, 10]
[[sensors]]
position = [3.0, 2.0, 0.75]
direction = [0, 0, 1]
"""


def _room(**repl: str) -> str:
    text = OFFICE
    for a, b in repl.items():
        text = text.replace(a.replace("__", " = "), b)
    return text


# ---------------------------------------------------------------------------------------
# the workspace: good inputs, bad inputs, a user's own files
# ---------------------------------------------------------------------------------------
def _unwritable_dir(tmp: Path) -> Path:
    """An existing folder in which nothing can be created, even by root: a chmod'ed folder
    for an ordinary user; for root (whom permissions do not stop) a kernel folder of /sys."""
    if os.geteuid() != 0:
        d = tmp / "readonly"
        d.mkdir()
        (d / "keep.txt").write_text("mine\n")
        d.chmod(0o555)
        return d
    d = Path("/sys/kernel")
    try:
        (d / ".lightloop-probe").write_text("x")
    except OSError:
        return d
    pytest.skip("no folder here refuses writes to root")


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    w = tmp_path_factory.mktemp("reliability")
    toy = make_toy_bundle(2, 2, n_times=4)
    save_bundle(toy, w / "bundle")
    big = save_bundle(make_toy_bundle(2, 2, n_times=4), w / "big_bundle")
    with np.load(big / "transport.npz") as z:
        arr = {k: np.array(z[k]) for k in z.files}
    arr["C"] = arr["C"] * 1e307
    np.savez(big / "transport.npz", **arr)
    binb = save_bundle(make_toy_bundle(2, 2, n_times=4), w / "bin_bundle")
    (binb / "manifest.json").write_bytes(b"\xff\xfe\x00binary")

    (w / "bad.toml").write_text("name = \n[room\n")
    (w / "binary.toml").write_bytes(b"\xff\xfe\x00\x01 name")
    (w / "empty.toml").write_text("")
    rooms = {
        "office": OFFICE,
        "r_type": _room(**{"size__[6.0, 4.0, 2.8]": 'size = "big"'}),
        "r_range": _room(**{"lumens__3000": "lumens = -3"}),
        "r_nan": _room(**{"lumens__3000": "lumens = nan"}),
        "r_overflow": _room(**{"lumens__3000": "lumens = 1e300"}),
        "r_mm": _room(**{"size__[6.0, 4.0, 2.8]": "size = [6000, 4000, 2800]",
                         "position__[3.0, 2.0, 2.79]": "position = [3000, 2000, 2790]",
                         "position__[3.0, 2.0, 0.75]": "position = [3000, 2000, 750]"}),
    }
    rooms["r_mm_limit"] = rooms["r_mm"] + "[limits]\nroom_side_m = 1e5\n"
    for name, text in rooms.items():
        (w / f"{name}.toml").write_text(text)
    scn = '[run]\ndaylight = false\nsteps = 2\niterations = 2\n'
    (w / "scenario.toml").write_text('bundle = "bundle"\n' + scn)
    (w / "s_type.toml").write_text('bundle = "bundle"\n' + scn.replace("iterations = 2", 'iterations = "x"'))
    (w / "s_huge.toml").write_text('bundle = "toy:200x200"\n' + scn)
    (w / "s_nan.toml").write_text('bundle = "bundle"\n' + scn + "[noise]\nstd = nan\n")
    year = '[annual]\ndays = ["mon"]\nhours = ["09:00", "10:00"]\nsweep = false\n'
    (w / "a_scn.toml").write_text('bundle = "window-toy:2x2"\n' + year)
    (w / "a_bad.toml").write_text('bundle = "window-toy:2x2"\n' + year + "dayz = 1\n")

    # a measurement log lightloop wrote, and a user's own files lightloop must never replace
    assert main(["twin", str(w / "bundle"), "--out", str(w / "log.csv"), "--no-controller",
                 "--random-steps", "4", "--seed", "1"]) == 0
    (w / "binary.csv").write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00")
    (w / "empty.csv").write_text("")
    (w / "bad.csv").write_text("this is not, a log\n1,2\n")
    user = w / "user"
    user.mkdir()
    for name in ("measured.csv", "summary.json", "report.json", "notes.txt"):
        (user / name).write_text(f"the user's own {name}\n")
    (w / "cal_users" / "bundle").mkdir(parents=True)
    (w / "cal_users" / "bundle" / "thesis.tex").write_text("the user's\n")
    fake = w / "fake_demo"
    (fake / "runs").mkdir(parents=True)
    (fake / "report").mkdir()
    (fake / "report" / "notes.txt").write_text("the user's\n")
    return w


@pytest.fixture(scope="module")
def ro(tmp_path_factory):
    return _unwritable_dir(tmp_path_factory.mktemp("ro"))


def snapshot(root: Path) -> dict[str, str]:
    """Every path under ``root`` -> the SHA-256 of its bytes (``dir`` for a folder)."""
    out = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        out[rel] = "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
    return out


# ---------------------------------------------------------------------------------------
# the table: (command words..., expected text in the message)
# ---------------------------------------------------------------------------------------
W, RO = "{ws}", "{ro}"
CASES = [
    # bake: the room file
    ("bake-malformed", ["bake", f"{W}/bad.toml", "--out", f"{W}/o"], "bad.toml: not valid TOML"),
    ("bake-binary", ["bake", f"{W}/binary.toml", "--out", f"{W}/o"], "binary.toml: not UTF-8"),
    ("bake-empty", ["bake", f"{W}/empty.toml", "--out", f"{W}/o"], "field 'name': missing"),
    ("bake-wrong-type", ["bake", f"{W}/r_type.toml", "--out", f"{W}/o"], "field 'room.size'"),
    ("bake-out-of-range", ["bake", f"{W}/r_range.toml", "--out", f"{W}/o"], "field 'fixtures[0].lumens'"),
    ("bake-non-finite", ["bake", f"{W}/r_nan.toml", "--out", f"{W}/o"], "field 'fixtures[0].lumens'"),
    ("bake-overflow", ["bake", f"{W}/r_overflow.toml", "--out", f"{W}/o"], "field 'fixtures[0].lumens'"),
    ("bake-huge-room", ["bake", f"{W}/r_mm.toml", "--out", f"{W}/o"], "field 'room.size'"),
    ("bake-huge-memory", ["bake", f"{W}/r_mm_limit.toml", "--out", f"{W}/o"], "of memory"),
    ("bake-missing-room", ["bake", f"{W}/nope.toml", "--out", f"{W}/o"], "nope.toml"),
    # bake: options and outputs
    ("bake-workers-type", ["bake", f"{W}/office.toml", "--out", f"{W}/o", "--workers", "x"], "--workers"),
    ("bake-workers-range", ["bake", f"{W}/office.toml", "--out", f"{W}/o", "--workers", "0"], "--workers"),
    ("bake-memory-nan", ["bake", f"{W}/office.toml", "--out", f"{W}/o", "--max-memory", "nan"], "--max-memory"),
    ("bake-unwritable-out", ["bake", f"{W}/office.toml", "--out", f"{RO}/b"], "--out"),
    ("bake-unwritable-cache", ["bake", f"{W}/office.toml", "--out", f"{W}/o", "--cache", f"{RO}/c"], "--cache"),
    ("bake-out-is-users", ["bake", f"{W}/office.toml", "--out", f"{W}/user"], "not a lightloop bundle"),
    ("bake-out-in-bundle", ["bake", f"{W}/office.toml", "--out", f"{W}/bundle/inner"], "inside the bundle"),
    ("bake-cache-in-bundle", ["bake", f"{W}/office.toml", "--out", f"{W}/o", "--cache", f"{W}/bundle/c"], "--cache"),
    ("bake-cache-is-users", ["bake", f"{W}/office.toml", "--out", f"{W}/o", "--cache", f"{W}/user"], "--cache"),
    # farm doctor
    ("doctor-address", ["farm", "doctor", "--scheduler", "nonsense"], "--scheduler"),
    ("doctor-missing-file", ["farm", "doctor", "--scheduler-file", f"{W}/nope.json"], "--scheduler-file"),
    ("doctor-binary-file", ["farm", "doctor", "--scheduler-file", f"{W}/binary.toml"], "--scheduler-file"),
    ("doctor-empty-file", ["farm", "doctor", "--scheduler-file", f"{W}/empty.toml"], "--scheduler-file"),
    # simulate
    ("simulate-malformed", ["simulate", f"{W}/bad.toml", "--out", f"{W}/o"], "bad.toml"),
    ("simulate-binary", ["simulate", f"{W}/binary.toml", "--out", f"{W}/o"], "binary.toml"),
    ("simulate-empty", ["simulate", f"{W}/empty.toml", "--out", f"{W}/o"], "empty.toml"),
    ("simulate-wrong-type", ["simulate", f"{W}/s_type.toml", "--out", f"{W}/o"], "iterations"),
    ("simulate-non-finite", ["simulate", f"{W}/s_nan.toml", "--out", f"{W}/o"], "noise"),
    ("simulate-huge", ["simulate", f"{W}/s_huge.toml", "--out", f"{W}/o"], "bundle"),
    ("simulate-iterations", ["simulate", f"{W}/scenario.toml", "--out", f"{W}/o", "--iterations", "0"], "--iterations"),
    ("simulate-weight-nan", ["simulate", f"{W}/scenario.toml", "--out", f"{W}/o", "--alpha-E", "nan"], "--alpha-E"),
    ("simulate-damaged-bundle", ["simulate", f"{W}/scenario.toml", "--out", f"{W}/o", "--bundle", f"{W}/bin_bundle"], "manifest.json"),
    ("simulate-overflow-bundle", ["simulate", f"{W}/scenario.toml", "--out", f"{W}/o", "--bundle", f"{W}/big_bundle"], "transport.npz: field 'C'"),
    ("simulate-unwritable", ["simulate", f"{W}/scenario.toml", "--out", f"{RO}/s"], "--out"),
    ("simulate-existing", ["simulate", f"{W}/scenario.toml", "--out", f"{W}/user"], "summary.json"),
    ("simulate-into-bundle", ["simulate", f"{W}/scenario.toml", "--out", f"{W}/bundle"], "bundle"),
    # twin
    ("twin-missing-bundle", ["twin", f"{W}/nope", "--out", f"{W}/m.csv"], "nope"),
    ("twin-damaged-bundle", ["twin", f"{W}/bin_bundle", "--out", f"{W}/m.csv"], "manifest.json"),
    ("twin-noise-nan", ["twin", f"{W}/bundle", "--out", f"{W}/m.csv", "--noise", "nan"], "--noise"),
    ("twin-dt-range", ["twin", f"{W}/bundle", "--out", f"{W}/m.csv", "--dt", "-1"], "--dt"),
    ("twin-seed-type", ["twin", f"{W}/bundle", "--out", f"{W}/m.csv", "--seed", "x"], "--seed"),
    ("twin-params-malformed", ["twin", f"{W}/bundle", "--out", f"{W}/m.csv", "--params", "{oops"], "JSON"),
    ("twin-params-binary", ["twin", f"{W}/bundle", "--out", f"{W}/m.csv", "--params", f"@{W}/binary.csv"], "binary.csv"),
    ("twin-unknown-effect", ["twin", f"{W}/bundle", "--out", f"{W}/m.csv", "--effects", "crosstalkk"], "crosstalk"),
    ("twin-huge", ["twin", f"{W}/bundle", "--out", f"{W}/m.csv", "--random-steps", "1000000000"], "--random-steps"),
    ("twin-existing-log", ["twin", f"{W}/bundle", "--out", f"{W}/user/measured.csv"], "measured.csv"),
    ("twin-into-manifest", ["twin", f"{W}/bundle", "--out", f"{W}/bundle/manifest.json"], "inside the bundle"),
    ("twin-unwritable", ["twin", f"{W}/bundle", "--out", f"{RO}/m.csv"], "--out"),
    # calibrate
    ("calibrate-binary-log", ["calibrate", "--bundle", f"{W}/bundle", "--log", f"{W}/binary.csv", "--out", f"{W}/c"], "binary.csv"),
    ("calibrate-empty-log", ["calibrate", "--bundle", f"{W}/bundle", "--log", f"{W}/empty.csv", "--out", f"{W}/c"], "empty.csv"),
    ("calibrate-malformed-log", ["calibrate", "--bundle", f"{W}/bundle", "--log", f"{W}/bad.csv", "--out", f"{W}/c"], "bad.csv"),
    ("calibrate-missing-log", ["calibrate", "--bundle", f"{W}/bundle", "--log", f"{W}/nope.csv", "--out", f"{W}/c"], "nope.csv"),
    ("calibrate-blocks", ["calibrate", "--bundle", f"{W}/bundle", "--log", f"{W}/log.csv", "--out", f"{W}/c", "--blocks", "1"], "--blocks"),
    ("calibrate-blocks-type", ["calibrate", "--bundle", f"{W}/bundle", "--log", f"{W}/log.csv", "--out", f"{W}/c", "--blocks", "2.5"], "--blocks"),
    ("calibrate-unknown-effect", ["calibrate", "--bundle", f"{W}/bundle", "--log", f"{W}/log.csv", "--out", f"{W}/c", "--effects", "gian"], "gain"),
    ("calibrate-damaged-bundle", ["calibrate", "--bundle", f"{W}/bin_bundle", "--log", f"{W}/log.csv", "--out", f"{W}/c"], "manifest.json"),
    ("calibrate-overflow-bundle", ["calibrate", "--bundle", f"{W}/big_bundle", "--log", f"{W}/log.csv", "--out", f"{W}/c"], "transport.npz"),
    ("calibrate-into-bundle", ["calibrate", "--bundle", f"{W}/bundle", "--log", f"{W}/log.csv", "--out", f"{W}/bundle/cal"], "bundle"),
    ("calibrate-unwritable", ["calibrate", "--bundle", f"{W}/bundle", "--log", f"{W}/log.csv", "--out", f"{RO}/c"], "--out"),
    ("calibrate-existing", ["calibrate", "--bundle", f"{W}/bundle", "--log", f"{W}/log.csv", "--out", f"{W}/user"], "report.json"),
    ("calibrate-users-bundle-folder", ["calibrate", "--bundle", f"{W}/bundle", "--log", f"{W}/log.csv", "--out", f"{W}/cal_users"], "not a lightloop bundle"),
    # validate
    ("validate-only", ["validate", "--out", f"{W}/v", "--only", "nosuch"], "nosuch"),
    ("validate-quality", ["validate", "--out", f"{W}/v", "--quality", "ultra"], "--quality"),
    ("validate-seed-type", ["validate", "--out", f"{W}/v", "--seed", "x"], "--seed"),
    ("validate-unwritable", ["validate", "--out", f"{RO}/v"], "--out"),
    ("validate-existing", ["validate", "--out", f"{W}/user"], "--out"),
    ("validate-into-bundle", ["validate", "--out", f"{W}/bundle/v"], "inside the bundle"),
    # demo
    ("demo-quality", ["demo", "--out", f"{W}/d", "--quality", "ultra"], "--quality"),
    ("demo-only", ["demo", "--out", f"{W}/d", "--only", "exp9"], "exp9"),
    ("demo-workers", ["demo", "--out", f"{W}/d", "--workers", "0"], "--workers"),
    ("demo-unwritable", ["demo", "--out", f"{RO}/d"], "--out"),
    ("demo-existing", ["demo", "--out", f"{W}/user"], "--out"),
    ("demo-into-bundle", ["demo", "--out", f"{W}/bundle"], "is the bundle"),
    # report
    ("report-no-runs", ["report", "--out", f"{W}/user"], "runs"),
    ("report-bundle", ["report", "--out", f"{W}/bundle"], "runs"),
    ("report-existing", ["report", "--out", f"{W}/fake_demo"], "report"),
    # annual: the scenario's [annual] table and the output folder, before the year runs
    ("annual-missing-scenario", ["annual", f"{W}/nope.toml", "--out", f"{W}/a"], "nope.toml"),
    ("annual-bad-key", ["annual", f"{W}/a_bad.toml", "--out", f"{W}/a"], "annual.dayz"),
    ("annual-bad-weather", ["annual", f"{W}/a_scn.toml", "--out", f"{W}/a", "--weather", f"{W}/binary.csv"], "binary.csv"),
    ("annual-existing", ["annual", f"{W}/a_scn.toml", "--out", f"{W}/user"], "did not write"),
    ("annual-into-bundle", ["annual", f"{W}/a_scn.toml", "--out", f"{W}/bundle/a"], "bundle"),
    ("annual-unwritable", ["annual", f"{W}/a_scn.toml", "--out", f"{RO}/a"], "--out"),
    # serve and bench: refused before a server starts
    ("serve-missing-bundle", ["serve", f"{W}/nope"], "nope"),
    ("serve-damaged-bundle", ["serve", f"{W}/bin_bundle"], "manifest.json"),
    ("serve-open-host-no-token", ["serve", f"{W}/bundle", "--host", "0.0.0.0"], "--token-file"),
    ("bench-no-controller", ["bench", "--controllers", ",", "--bundle", f"{W}/bundle"], "--controllers"),
    ("bench-unknown-controller", ["bench", "--controllers", "magic", "--bundle", f"{W}/bundle"], "magic"),
    ("bench-existing", ["bench", "--bundle", f"{W}/bundle", "--out", f"{W}/user"], "did not write"),
]
#: every command the issue names is driven by the table (and the later annual, serve, bench)
COMMANDS = {"bake", "farm", "simulate", "twin", "calibrate", "validate", "demo", "report",
            "annual", "serve", "bench"}


def test_the_table_drives_every_command():
    assert {c[1][0] for c in CASES} == COMMANDS
    assert len({c[0] for c in CASES}) == len(CASES)


def _run(argv: list[str], capsys) -> tuple[int, str, str]:
    try:
        rc = main(argv)
    except SystemExit as e:  # argparse's own errors exit through SystemExit
        rc = e.code
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.mark.parametrize("name, argv, expect", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_exit_2_and_changes_nothing(name, argv, expect, ws, ro, capsys):
    argv = [a.replace(W, str(ws)).replace(RO, str(ro)) for a in argv]
    before = snapshot(ws)
    rc, out, err = _run(argv, capsys)
    command = " ".join(argv[:2]) if argv[0] == "farm" else argv[0]
    assert rc == 2, (rc, out, err)
    assert "Traceback" not in err and out == "", (out, err)
    lines = err.rstrip("\n").split("\n")
    assert len(lines) == 1, err
    assert lines[0].startswith(f"lightloop {command}: error: "), err
    assert expect in lines[0], err
    assert snapshot(ws) == before, "a refused command changed the workspace"


# ---------------------------------------------------------------------------------------
# the named checks of issue 17
# ---------------------------------------------------------------------------------------
def test_twin_refuses_to_overwrite_a_log_or_a_bundle_manifest(ws, capsys):
    """A real measurement log and a bundle's manifest survive ``twin --out`` (the bundle even
    with --force); a log twin wrote itself may be regenerated, a changed one only with --force."""
    user_log = ws / "user" / "measured.csv"
    before = user_log.read_bytes(), (ws / "bundle" / "manifest.json").read_bytes()
    for out, extra in ((user_log, []), (ws / "bundle" / "manifest.json", []),
                       (ws / "bundle" / "manifest.json", ["--force"])):
        rc, _, err = _run(["twin", str(ws / "bundle"), "--out", str(out), "--no-controller", *extra], capsys)
        assert rc == 2 and ("was not written by lightloop" in err or "inside the bundle" in err), err
    assert (user_log.read_bytes(), (ws / "bundle" / "manifest.json").read_bytes()) == before
    mine = ws / "twin_own.csv"
    args = ["twin", str(ws / "bundle"), "--out", str(mine), "--no-controller", "--random-steps", "2"]
    assert _run(args, capsys)[0] == 0
    assert _run(args + ["--seed", "5"], capsys)[0] == 0          # its own output: replaced
    mine.write_text(mine.read_text() + "# a note the user added\n")
    rc, _, err = _run(args, capsys)
    assert rc == 2 and "changed since lightloop wrote it" in err and "--force" in err
    assert _run(args + ["--force"], capsys)[0] == 0
    assert "a note the user added" not in mine.read_text()


def test_a_millimetre_room_is_refused_in_under_a_second_before_any_worker(ws, monkeypatch):
    """``size = [6000, 4000, 2800]`` with ``units = "m"``: refused by the room's plausibility
    limit, and with that limit raised, by the memory estimate; no worker is ever started and
    no cache folder is made."""
    from lightloop.farm import executors, runner
    from lightloop.farm.roomspec import RoomSpecError

    def no_workers(*a, **k):
        raise AssertionError("a worker was started for a room that cannot be baked")

    monkeypatch.setattr(runner, "default_executor", no_workers)
    monkeypatch.setattr(executors, "default_executor", no_workers)
    for room, err in (("r_mm.toml", RoomSpecError), ("r_mm_limit.toml", runner.FarmError)):
        t0 = time.perf_counter()
        with pytest.raises(err) as ei:
            runner.bake(ws / room, ws / "mm_bundle", progress=False)
        assert time.perf_counter() - t0 < 1.0
        assert ("room.size" in str(ei.value) and "millimetres" in str(ei.value)) or \
            ("TB of memory" in str(ei.value) and "120000 x 80000 px" in str(ei.value)), ei.value
    assert not (ws / "mm_bundle").exists() and not (ws / "mm_bundle.farm").exists()


_PARENT = textwrap.dedent("""
    import json, sys, threading, time
    from pathlib import Path
    from lightloop.farm.executors import TASK_FN, default_executor
    d = Path(sys.argv[1])
    ex = default_executor(2)
    tasks = [{"id": f"t{i}", "kind": "selftest", "hash": "h", "outputs": [str(d / f"o{i}.json")],
              "params": {"sleep": 300}, "log": str(d / f"t{i}.log")} for i in range(2)]
    def tell():
        while len([w for w in ex._workers if w.ready]) < 2:
            time.sleep(0.05)
        (d / "pids.json").write_text(json.dumps([w.proc.pid for w in ex._workers]))
    threading.Thread(target=tell, daemon=True).start()
    ex.map(TASK_FN, tasks, lambda t, o: None)
""")


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")  # a zombie has exited; only its entry is left


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_killed_farm_leaves_no_live_worker(tmp_path):
    """The farm's worker pool (the one ``bake`` uses) busy with two long tasks; its process
    is killed with SIGKILL (no cleanup can run); both workers are gone within seconds."""
    parent = subprocess.Popen([sys.executable, "-c", _PARENT, str(tmp_path)])
    try:
        deadline = time.monotonic() + 60
        while not (tmp_path / "pids.json").exists():
            assert parent.poll() is None and time.monotonic() < deadline, "workers did not start"
            time.sleep(0.05)
        pids = json.loads((tmp_path / "pids.json").read_text())
        assert all(_alive(p) for p in pids)
        parent.send_signal(signal.SIGKILL)
        parent.wait()
        deadline = time.monotonic() + 10
        while any(_alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.05)
        left = [p for p in pids if _alive(p)]
    finally:
        if parent.poll() is None:
            parent.kill()
    for p in left:  # do not leave them running if the test fails
        os.kill(p, signal.SIGKILL)
    assert not left, f"workers {left} outlived their killed parent"


def test_a_read_only_output_is_one_line_and_exit_2_from_the_console_script(ws, ro):
    """The installed ``lightloop`` (a fresh process, no test harness in between)."""
    exe = Path(sys.executable).with_name("lightloop")
    cmds = [["simulate", str(ws / "scenario.toml"), "--out", str(ro / "sim")],
            ["twin", str(ws / "bundle"), "--out", str(ro / "m.csv")],
            ["bake", str(ws / "office.toml"), "--out", str(ws / "ro_bundle"), "--cache", str(ro / "c")]]
    for argv in cmds:
        p = subprocess.run([str(exe), *argv], capture_output=True, text=True, timeout=120)
        assert p.returncode == 2 and p.stdout == "", (argv, p.stdout, p.stderr)
        assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr, p.stderr
        assert ("cannot write in" in p.stderr or "cannot create" in p.stderr) and str(ro) in p.stderr, p.stderr
    assert not (ws / "ro_bundle").exists()
