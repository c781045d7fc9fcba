"""Atomic file output: nothing the user made is ever half-written.

* :func:`atomic_write_files` writes several files as one set: every target is checked,
  every file is staged as a temporary sibling, and only when all are on disk are they
  renamed in (a failure leaves the previous set whole);
* :func:`atomic_write_bytes` / :func:`atomic_write_text` are the one-file case;
* :func:`swap_in_dir` puts a complete staged directory in place by renames.

Staged files get the mode an ordinary ``open(path, "w")`` would give (the existing file's,
or 0666 less the umask), not ``mkstemp``'s 0600. Pure standard library.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from .errors import UserError


def _umask() -> int:
    """The process's umask, read without changing it (``/proc``; 022 where unreadable)."""
    try:
        with open("/proc/self/status") as fh:
            return next(int(ln.split()[1], 8) for ln in fh if ln.startswith("Umask:"))
    except (OSError, StopIteration, ValueError, IndexError):
        return 0o022


def _new_file_mode(path: Path) -> int:
    """The mode an ordinary ``open(path, "w")`` would give: the existing file's, or
    ``0o666`` less the umask (``mkstemp`` makes 0600 files, which a web server or a
    colleague could not read)."""
    try:
        return path.stat().st_mode & 0o7777
    except OSError:
        pass
    return 0o666 & ~_umask()


def make_staging_dir(parent: str | os.PathLike, name: str, suffix: str = ".tmp") -> Path:
    """A new temporary folder beside ``parent/name`` with the mode ``mkdir`` would give
    (0777 less the umask), not ``mkdtemp``'s 0700: a staged folder renamed into place (a
    bundle) must be as readable as its files for the other accounts of a shared farm."""
    d = Path(tempfile.mkdtemp(prefix=f".{name}.", suffix=suffix, dir=parent))
    os.chmod(d, 0o777 & ~_umask())
    return d


class OutputError(UserError, ValueError):
    """An output path that cannot take the file (a directory in its place, ...): nothing of
    the set being written was changed."""


def _stage(path: Path, data: bytes) -> str:
    """Write ``data`` to a temporary sibling of ``path`` (flushed to disk); return its name."""
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = _new_file_mode(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, mode)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return tmp


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary sibling and rename (never half-written)."""
    atomic_write_files(Path(path).parent, {Path(path).name: data})


def atomic_write_files(dest_dir: str | os.PathLike, files: dict[str, bytes | str]) -> None:
    """Write several files (``{relative name: bytes or text}``) under ``dest_dir`` as one set.

    Every target is checked first (a directory where a file should go is an
    :class:`OutputError`), every file is staged as a temporary sibling, and only when all are
    on disk are they renamed in; a failure before that leaves the previous set whole, so a
    rerun never leaves new and old outputs side by side.
    """
    d = Path(dest_dir)
    targets = {d / name: (data.encode("utf-8") if isinstance(data, str) else data)
               for name, data in files.items()}
    for p in targets:
        if p.is_dir():
            raise OutputError(f"{p}: is a directory where the output file goes; move or remove "
                              "it (nothing was written)")
    staged: list[tuple[str, Path]] = []
    try:
        for p, data in targets.items():
            staged.append((_stage(p, data), p))
        for tmp, p in staged:
            os.replace(tmp, p)
    except BaseException:
        for tmp, _ in staged:
            if os.path.exists(tmp):
                os.unlink(tmp)
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def swap_in_dir(staged: str | os.PathLike, dest: str | os.PathLike) -> None:
    """Put the complete directory ``staged`` at ``dest`` by renames; an existing ``dest`` is
    moved aside first and removed only once the new one is in place, so a crash never leaves
    a half-written directory where a good one was."""
    staged, dest = Path(staged), Path(dest)
    if dest.exists():
        old = dest.with_name(f".{dest.name}.old-{os.getpid()}")
        os.replace(dest, old)
        os.replace(staged, dest)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(staged, dest)


