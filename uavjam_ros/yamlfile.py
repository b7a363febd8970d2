"""Reading a YAML input file with one-line errors (scenarios, sweeps)."""
from __future__ import annotations

from pathlib import Path
from typing import Any


def read_yaml(path: str | Path, error: type[Exception], what: str) -> Any:
    """The decoded YAML of `path`; a missing, unreadable or malformed file raises `error`
    with a one-line message that starts with `what`."""
    import yaml

    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise error(f"{what}: file not found: {p}") from None
    except OSError as e:
        raise error(f"{what}: cannot read {p}: {e.strerror}") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise error(f"{what}: malformed YAML in {p}{where}: {problem}") from None
