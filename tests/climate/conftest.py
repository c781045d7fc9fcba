"""Shared helpers for the climate tests: Radiance (pyradiance ships the binaries)."""

import os
import subprocess

import pytest


@pytest.fixture(scope="session")
def radiance():
    """``run(args, input=None, binary=False) -> stdout`` for a Radiance program by name."""
    pr = pytest.importorskip("pyradiance")
    env = dict(os.environ, RAYPATH=str(pr.BINPATH.parent / "lib"),
               PATH=str(pr.BINPATH) + os.pathsep + os.environ.get("PATH", ""))

    def run(args, input=None, binary=False, cwd=None):
        p = subprocess.run([str(pr.BINPATH / args[0]), *map(str, args[1:])], input=input,
                           capture_output=True, text=not binary, env=env, cwd=cwd, check=False)
        if p.returncode != 0:
            raise RuntimeError(f"{args[0]} failed: {p.stderr!s:.500}")
        return p.stdout

    return run
