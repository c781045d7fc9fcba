"""Start ``lightloop serve`` as a real server process on a free loopback port, and stop it.

Used by ``lightloop bench``, the load benchmark and the tests: the server binds port 0
itself and prints the port it got on its first stdout line, so there is no race for a
port. The process is ended (SIGTERM, then SIGKILL after a grace period) on exit, always.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from ..bundle.lifetime import child_env

_LISTEN = re.compile(r"listening on (http://\S+?) ")


class ServerError(RuntimeError):
    """The server process did not start; the message carries its output."""


class ServerProcess:
    """``with ServerProcess(["toy:6x10"]) as srv: srv.url``: a running ``lightloop serve``."""

    def __init__(self, args: list[str], *, start_timeout: float = 120.0, env: dict | None = None,
                 cwd: str | os.PathLike | None = None):
        self.args = [str(a) for a in args]
        self.start_timeout = float(start_timeout)
        self.env = env
        self.cwd = cwd
        self.proc: subprocess.Popen | None = None
        self.url: str | None = None
        self.stderr_lines: list[str] = []

    def start(self) -> "ServerProcess":
        cmd = [sys.executable, "-m", "lightloop.cli", "serve", *self.args]
        if "--port" not in self.args:
            cmd += ["--port", "0"]
        # the server exits when this process dies, even by kill -9 (bundle/lifetime.py)
        env = child_env(os.environ if self.env is None else self.env)
        env.setdefault("PYTHONUNBUFFERED", "1")
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, env=env, cwd=self.cwd)
        drain = threading.Thread(target=self._drain_stderr, daemon=True)
        drain.start()
        line = self._first_line()
        m = _LISTEN.search(line or "")
        if not m:
            self.stop()
            drain.join(5.0)
            said = " | ".join(x for x in [(line or "").strip()] + self.stderr_lines[-3:] if x)
            raise ServerError(f"lightloop serve did not start ({said or 'no output'})")
        self.url = m.group(1)
        threading.Thread(target=self._drain_stdout, daemon=True).start()
        return self

    def _first_line(self) -> str | None:
        out: list[str] = []
        t = threading.Thread(target=lambda: out.append(self.proc.stdout.readline()), daemon=True)
        t.start()
        t.join(self.start_timeout)
        return out[0] if out else None

    def _drain_stderr(self) -> None:
        for line in self.proc.stderr:
            self.stderr_lines.append(line.rstrip())
            del self.stderr_lines[:-200]

    def _drain_stdout(self) -> None:
        for _ in self.proc.stdout:
            pass

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc else None

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self, grace: float = 10.0) -> int | None:
        p = self.proc
        if p is None:
            return None
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(grace)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(grace)
        return p.returncode

    def __enter__(self) -> "ServerProcess":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def rss_bytes(pid: int) -> int:
    """Resident memory of process ``pid`` (Linux /proc; 0 where unavailable)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def wait_until(pred, timeout: float, every: float = 0.05) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(every)
    return pred()
