"""``run_demo``: the end-to-end pipeline behind ``lightloop demo``.

Order (chosen so that something real is on the page within minutes, see docs/demo.md):

1. write ``out/report/index.html`` at once, every section "pending";
2. smart-space (12 fixtures, no windows: the quickest bake) -> Experiment 4;
3. conference-60 (the big bake) -> Experiment 1, Experiment 3, the video, the weight sweep,
   the daylight what-if (screen shades);
4. conference-16 -> Experiment 2;
5. conference-60 again -> the test bench: the example controllers through a real
   ``lightloop serve`` (about a minute; last, so the page has every experiment first).

Bundles live in ``out/bundles/<room>`` and are reused by the farm's content-hash cache on the
next run. After every experiment the run is saved under ``out/runs/<key>`` and the report
is rebuilt (atomically) from the saved runs. A section that fails (or does not apply to
its room) is marked so on the page and the demo goes on to the end.
"""

from __future__ import annotations

import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from ..bundle import Bundle
from . import experiments as X
from . import annual, bench, laws, metrics, pipeline, report, runs, shade, sweep, video
from .state import State

QUALITIES = ("draft", "preview", "final")


@dataclass
class DemoResult:
    out: Path
    report: Path
    sections: dict[str, dict[str, Any]] = field(default_factory=dict)
    seconds: float = 0.0


class Demo:
    def __init__(self, out: Path, quality: str, sections: tuple[str, ...], workers: int | None,
                 bundles: dict[str, Any] | None, progress: Callable[[str], None],
                 video_frames: int | None):
        self.out = Path(out)
        self.quality = quality
        self.sections = sections
        self.workers = workers
        self.injected = dict(bundles or {})
        self.say = progress
        self.video_frames = video_frames
        self.bundles: dict[str, tuple[Bundle, str, str]] = {}
        self.state = State(self.out, sections, X.SECTIONS, quality)
        self.runs_dir = self.out / "runs"

    # ---- helpers ------------------------------------------------------------------------
    def rebuild(self) -> None:
        try:
            report.build_report(self.out)
        except Exception as e:  # the report must never kill the demo; say why
            self.say(f"  (report rebuild failed: {type(e).__name__}: {e})")
            traceback.print_exc()

    def bundle(self, room: str) -> tuple[Bundle, str, str]:
        if room not in self.bundles:
            t0 = time.perf_counter()
            self.state.room(room, status="baking" if room not in self.injected else "loading")
            self.say(f"[{room}] preparing bundle ({self.quality})")
            b, src, note = pipeline.obtain_bundle(room, self.out, self.quality, self.workers,
                                                  self.say, self.injected.get(room))
            dt = time.perf_counter() - t0
            self.state.room(room, status="ready", source=src, note=note, seconds=round(dt, 1),
                            fixtures=b.n_fixtures, sensors=b.n_sensors, times=b.n_times)
            self.say(f"[{room}] {b.n_fixtures} fixtures, {b.n_sensors} sensors, {b.n_times} daylight "
                     f"steps ({src}, {dt:.1f} s)")
            self.bundles[room] = (b, src, note)
        return self.bundles[room]

    # ---- sections -----------------------------------------------------------------------
    def run_section(self, name: str) -> None:
        t0 = time.perf_counter()
        self.state.section(name, "running", "")
        self.rebuild()
        try:
            msg = getattr(self, f"sec_{name}")()
        except pipeline.Skipped as e:
            self.state.section(name, "skipped", str(e))
            self.say(f"[{name}] skipped: {e}")
        except Exception as e:
            self.state.section(name, "failed", f"{type(e).__name__}: {e}")
            self.say(f"[{name}] FAILED: {type(e).__name__}: {e}")
            traceback.print_exc()
        else:
            dt = time.perf_counter() - t0
            self.state.section(name, "done", msg or "", seconds=round(dt, 2))
            self.say(f"[{name}] done in {dt:.1f} s")
        self.rebuild()

    def _experiments(self, name: str) -> str:
        exps = X.experiments_in(name)
        room = exps[-1].room
        b, src, note = self.bundle(room)
        done = 0
        for i, e in enumerate(exps):
            if e.key == "exp1a" and name == "exp3" and metrics.load_run(self.runs_dir / "exp1a") \
                    and "exp1" in self.sections:
                continue  # already run by Experiment 1 in this demo
            self.state.section(name, "running", f"{e.key} ({i + 1}/{len(exps)})")
            t0 = time.perf_counter()
            runs.run_experiment(b, e, self.runs_dir, source=src, note=note, progress=self.say)
            done += 1
            self.say(f"  {e.key:<12s} {e.weights_label}  ({time.perf_counter() - t0:.1f} s)")
            self.rebuild()
        return f"{done} runs on {b.room}"

    def sec_exp1(self) -> str:
        msg = self._experiments("exp1")
        # the recommended design's run, both feedback laws on its own problem (demo/laws.py)
        r = metrics.load_run(self.runs_dir / X.VIDEO_EXPERIMENT)
        if r is not None:
            b, _, _ = self.bundle(X.BY_KEY[X.VIDEO_EXPERIMENT].room)
            t0 = time.perf_counter()
            d = laws.compare_run_laws(b, r.summary, r.trace, run_dir=r.dir)
            self.say(f"  laws on {X.VIDEO_EXPERIMENT}: day's cost / optimum paper "
                     f"{d['laws']['paper']['day_ratio']:.4f}, apg {d['laws']['apg']['day_ratio']:.4f} "
                     f"({time.perf_counter() - t0:.1f} s)")
        return msg

    def sec_exp2(self) -> str:
        return self._experiments("exp2")

    def sec_exp3(self) -> str:
        return self._experiments("exp3")

    def sec_exp4(self) -> str:
        from . import exp4

        b, src, note = self.bundle(X.EXP4.room)
        res = exp4.run_exp4(b, self.runs_dir / "exp4", source=src, note=note, progress=self.say)
        return res

    def saved_run(self, key: str) -> tuple[metrics.Run, Bundle, str, str]:
        """Experiment ``key``'s saved run on this demo's bundle (run now if absent or made
        from another bundle), and the bundle with its source and note."""
        e = X.BY_KEY[key]
        b, src, note = self.bundle(e.room)
        r = metrics.load_run(self.runs_dir / key)
        if r is None or r.meta.get("bundle_path") != (str(b.path) if b.path else None):
            r = runs.run_experiment(b, e, self.runs_dir, source=src, note=note, progress=self.say)
        return r, b, src, note

    def sec_video(self) -> str:
        r, b, _, _ = self.saved_run(X.VIDEO_EXPERIMENT)
        m = video.make_video(r, b, self.runs_dir / "video", progress=self.say,
                             max_frames=self.video_frames)
        return f"{m['frames']} frames ({m['source']})"

    def sec_sweep(self) -> str:
        b, src, note = self.bundle("conference-60")
        sweep.run_sweep(b, self.runs_dir / "sweep", self.quality, source=src, note=note,
                        progress=self.say)
        return f"{len(sweep.sweep_grid(self.quality))} settings"

    def sec_shade(self) -> str:
        b, src, note = self.bundle("conference-60")
        shade.run_shade(b, self.runs_dir / "shade", source=src, note=note, progress=self.say)
        return f"{len(shade.SHADE_TAUS)} screens x {len(shade.shade_weights())} settings"

    def sec_annual(self) -> str:
        b, _, _ = self.bundle(annual.ROOM_NAME)
        return annual.run_annual_demo(self.runs_dir / "annual", bundle=b, progress=self.say)

    def sec_bench(self) -> str:
        # the in-process run that the paper's law through the server is compared with
        r, b, src, note = self.saved_run(bench.EXPERIMENT)
        msg = bench.run_bench_demo(b, self.runs_dir / "bench", source=src, note=note,
                                   progress=self.say)
        got = bench.load_bench(self.runs_dir / "bench")
        cmp = bench.law_vs_simulate(got[2], r) if got else None
        if cmp and cmp.get("steps"):
            msg += f"; paper's law vs simulate: max |du| {cmp['du']:.1e}"
        return msg


def run_demo(out: str | Path = "out", quality: str = "draft", only: Any = None,
             workers: int | None = None, bundles: dict[str, Any] | None = None,
             progress: Callable[[str], None] | None = None,
             video_frames: int | None = None) -> DemoResult:
    """Run the demo; ``bundles`` maps room name -> Bundle or bundle dir to skip baking it.

    ``only`` is a comma list or sequence of ``exp1,exp2,exp3,exp4,annual,sweep,shade,video,bench``;
    ``video_frames`` caps the number of video frames (tests).
    """
    if quality not in QUALITIES:
        raise ValueError(f"--quality: expected one of {', '.join(QUALITIES)}, got {quality!r}")
    t0 = time.perf_counter()
    say = progress or (lambda s: print(s, flush=True))
    sections = X.parse_only(only)
    demo = Demo(Path(out), quality, sections, workers, bundles, say, video_frames)
    demo.rebuild()  # the page exists before anything else happens
    say(f"report (fills in as experiments finish): {demo.out / 'report' / 'index.html'}")
    for name in X.SECTIONS:
        if name in sections:
            demo.run_section(name)
    demo.state.finish()
    demo.rebuild()
    res = DemoResult(out=demo.out, report=demo.out / "report" / "index.html",
                     sections=demo.state.data["sections"], seconds=time.perf_counter() - t0)
    return res


def summary_table(res: DemoResult) -> str:
    """The short table the terminal ends with."""
    import json

    rows = {}
    sp = res.out / "report" / "summary.json"
    if sp.exists():
        rows = {r["section"]: r["figure"] for r in json.loads(sp.read_text())["sections"]}
    lines = [f"{'part':<7s} {'status':<14s} {'time':>7s}  key figures (energy % of baseline)"]
    for name in X.SECTIONS:
        s = res.sections.get(name, {})
        t = s.get("seconds")
        lines.append(f"{name:<7s} {s.get('status', ''):<14s} "
                     f"{(f'{t:.1f}s' if isinstance(t, (int, float)) else ''):>7s}  {rows.get(name, '')}")
    lines.append(f"total {res.seconds:.0f} s; report: {res.report}")
    return "\n".join(lines)
