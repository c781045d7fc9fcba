"""A bench's server dies with the process that started it, even when that one is killed
outright (kill -9): no orphaned ``lightloop serve`` keeps its port and memory."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux process checks")


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split()[2] != "Z"
    except OSError:
        return False


def test_the_server_exits_when_its_parent_is_killed(tmp_path):
    code = textwrap.dedent("""
        import sys, time
        from lightloop.bench.server import ServerProcess
        s = ServerProcess(["toy:3x2"]).start()
        print(s.proc.pid, s.url, flush=True)
        time.sleep(600)
    """)
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        line = parent.stdout.readline().split()
        assert line, "the parent did not start a server"
        server = int(line[0])
        assert _alive(server)
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(10)
        deadline = time.monotonic() + 10
        while _alive(server) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _alive(server), "the server outlived its parent"
    finally:
        if parent.poll() is None:
            parent.kill()
