"""Output paths: refuse, before any work is done, a file or folder that cannot be written.

`uavjam plan --out FILE` and `uavjam sweep --out DIR` check their output here first (so a
bad path costs no solve), and write inside `writing(...)`, which turns any OSError left (a
disk that fills, a folder removed meanwhile) into the same one-line UsageError, exit 2.
"""
from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Iterator

from .errors import UsageError


def _os_reason(e: OSError) -> str:
    return e.strerror or type(e).__name__


def _writable_dir(d: Path, what: str) -> None:
    """Create `d` (and its parents) if needed and prove a file can be created in it."""
    for anc in (d, *d.parents):
        if anc.exists():
            if not anc.is_dir():
                raise UsageError(f"{what}: {anc} is a file, not a folder")
            break
    try:
        d.mkdir(parents=True, exist_ok=True)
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
