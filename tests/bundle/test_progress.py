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
