"""The progress callback shape and its terminal display (bundle/progress.py)."""

from __future__ import annotations

import io

from lightloop.bundle.progress import TerminalProgress, clock, terminal


class Tty(io.StringIO):
    def isatty(self):
        return True


def test_silent_unless_a_terminal_and_not_quiet():
    assert not isinstance(terminal(io.StringIO()), TerminalProgress)   # a pipe or a log
    assert not isinstance(terminal(Tty(), quiet=True), TerminalProgress)
    assert isinstance(terminal(Tty()), TerminalProgress)


def test_one_line_rewritten_in_place_with_count_elapsed_and_eta_from_the_pace():
    now = [0.0]
    s = Tty()
    p = TerminalProgress(s, delay=2.0, interval=0.1, width=80, now=lambda: now[0])
    p("simulate", 0, 100)
    now[0] = 1.0
    p("simulate", 10, 100)
    assert s.getvalue() == ""  # a run shorter than the delay shows nothing
    now[0] = 5.0
    p("simulate", 25, 100)  # 25 steps in 5 s since the stage began: 75 more take 15 s
    assert s.getvalue() == "\r" + "simulate  25/100 ( 25%)  elapsed 0:05  ETA 0:15".ljust(80)
    now[0] = 5.05
    p("simulate", 26, 100)  # within the interval: not redrawn
    assert s.getvalue().count("\r") == 1
    p.close()
    assert s.getvalue().endswith("\r" + " " * 80 + "\r")


def test_clock():
    assert clock(5) == "0:05" and clock(3725) == "1:02:05"


def test_the_control_law_and_the_twin_report_their_steps():
    """``progress`` reaches the long loops: one call per controller step, ending at n/n, on
    the fast linear path and on a general plant; the twin counts seconds of log."""
    import numpy as np

    from lightloop.controller.loop import LinearPlant, run
    from lightloop.controller.toyroom import make_toy_bundle
    from lightloop.sensor_models.twin import LogPlan, make_twin

    b = make_toy_bundle(2, 2, n_times=3)
    for noise, general in ((0.0, False), (0.01, False), (0.0, True)):
        calls = []
        run(b.C, b.C @ np.full(b.C.shape[1], 0.5), LinearPlant(b.C), 5, adjacency=b.adjacency_index,
            e=np.ones(b.C.shape[1]), weights=(0.0, 0.0, 0.0), iterations=3, noise_std=noise, seed=1,
            record_iterations=general, progress=lambda s, d, n: calls.append((s, d, n)))
        assert calls[-1] == ("steps", 5, 5) and {c[2] for c in calls} == {5}
        assert [c[1] for c in calls] == sorted(c[1] for c in calls)
    calls = []
    tw = make_twin(b, "gain", 0, plan=LogPlan(n_random=3))
    t, *_ = tw.generate_log(progress=lambda s, d, n: calls.append((s, d, n)))
    total = int(LogPlan(n_random=3).duration(b.n_fixtures))
    assert calls and calls[-1][0] == "seconds of log" and calls[-1][2] == total
    assert calls[-1][1] == min(int(t[-1]), total)
