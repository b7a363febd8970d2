"""Output paths: refuse, before any work is done, a file or folder that cannot be written.

`uavjam plan --out FILE` and `uavjam sweep --out DIR` check their output here first (so a
bad path costs no solve), and write inside `writing(...)`, which turns any OSError left (a
disk that fills, a folder removed meanwhile) into the same one-line UsageError, exit 2.
Only the last folder level of an output path is created: `--out /nonexistent/dir/x.json`
is refused, it does not create /nonexistent/dir.

A command that writes an output folder (demo, fly, export, sweep) holds it with
`claimed(...)` while it runs: a lock file LOCK_NAME in the folder, locked with flock and
holding the owner's pid. A second run on the same folder is refused in one line naming
that pid; the lock goes when its run ends (the kernel drops it even on SIGKILL, so the file
of a dead run is simply taken over).
"""
from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
from pathlib import Path
from typing import Iterator

from .errors import UsageError


def _os_reason(e: OSError) -> str:
    return e.strerror or type(e).__name__


#: The lock file of an output folder in use (`claimed`).
LOCK_NAME = ".uavjam.lock"


def _writable_dir(d: Path, what: str) -> None:
    """Create `d` (its last level only) if needed and prove a file can be created in it."""
    for anc in (d, *d.parents):
        if anc.exists():
            if not anc.is_dir():
                raise UsageError(f"{what}: {anc} is a file, not a folder")
            break
    parent = d.parent if str(d.parent) else Path(".")
    if not d.exists() and not parent.is_dir():
        raise UsageError(f"{what}: folder {parent} does not exist (only the last level of an "
                         "output path is created)")
    try:
        d.mkdir(exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".uavjam-probe.", dir=d)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise UsageError(f"{what}: cannot write to {d}: {_os_reason(e)}") from None


def check_output_file(path: str | os.PathLike, what: str = "--out") -> Path:
    """A file path the command may write; one-line UsageError otherwise."""
    text = os.fspath(path)
    if not text.strip():
        raise UsageError(f"{what}: empty path; give a file name")
    p = Path(text)
    if text.endswith(("/", os.sep)) or p.is_dir():
        raise UsageError(f"{what}: {p} is a folder; give a file name")
    _writable_dir(p.parent if str(p.parent) else Path("."), what)
    return p


def check_output_dir(path: str | os.PathLike, what: str = "--out") -> Path:
    """A folder the command may create and write into; one-line UsageError otherwise."""
    text = os.fspath(path)
    if not text.strip():
        raise UsageError(f"{what}: empty path; give a folder")
    p = Path(text)
    if p.exists() and not p.is_dir():
        raise UsageError(f"{what}: {p} exists and is not a folder")
    _writable_dir(p, what)
    return p


@contextlib.contextmanager
def writing(path: str | os.PathLike, what: str = "--out") -> Iterator[None]:
    """Report an OSError while writing `path` as one line (exit 2), not a traceback."""
    try:
        yield
    except OSError as e:
        raise UsageError(f"{what}: cannot write {os.fspath(path)}: {_os_reason(e)}") from None


def _lock_owner(path: Path) -> str:
    try:
        text = path.read_text()[:32].strip()
    except OSError:
        return "?"
    return text if text.isdigit() else "?"


def _lock(d: Path, what: str) -> int:
    """An fd holding the flock of d/LOCK_NAME, the file holding our pid (retried when the
    file was replaced between open and lock, so two runs never hold two inodes)."""
    path = d / LOCK_NAME
    for _ in range(100):
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as e:
            raise UsageError(f"{what}: cannot write to {d}: {_os_reason(e)}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise UsageError(f"{what}: {d} is in use by another run (pid {_lock_owner(path)}); "
                             "wait for it or give another folder") from None
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            return fd
        os.close(fd)  # the previous owner removed it meanwhile: lock the new one
    raise UsageError(f"{what}: cannot lock {path}")


def _unlock(d: Path, fd: int) -> None:
    with contextlib.suppress(OSError):
        os.unlink(d / LOCK_NAME)  # while still locked: nobody can hold the file we remove
    os.close(fd)


@contextlib.contextmanager
def claimed(path: str | os.PathLike, what: str = "--out") -> Iterator[Path]:
    """The output folder `path`, checked (check_output_dir) and held by this run until the
    block ends; a one-line UsageError when another run holds it."""
    d = check_output_dir(path, what)
    fd = _lock(d, what)
    try:
        yield d
    finally:
        _unlock(d, fd)
