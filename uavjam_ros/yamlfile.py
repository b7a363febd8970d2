"""Reading a YAML input file with one-line errors (scenarios, sweeps)."""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Any


class _DuplicateKey(ValueError):
    pass


@lru_cache(maxsize=1)
def _strict_loader():  # built on first use: yaml is imported lazily
    import yaml

    class Loader(yaml.SafeLoader):
        """safe_load, but a key given twice in one mapping is an error (YAML 1.2 says so)."""

        def construct_mapping(self, node, deep=False):
            seen: dict = {}
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=True)
                try:
                    dup = key in seen
                except TypeError:  # an unhashable key: the base class reports it
                    break
                if dup:
                    raise _DuplicateKey(f"key {key!r} given twice (lines {seen[key] + 1} and "
                                        f"{key_node.start_mark.line + 1})")
                seen[key] = key_node.start_mark.line
            return super().construct_mapping(node, deep=deep)

    return Loader


def read_yaml(path: str | Path, error: type[Exception], what: str) -> Any:
    """The decoded YAML of `path`; a missing, unreadable or malformed file raises `error`
    with a one-line message that starts with `what`."""
    import yaml

    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise error(f"{what}: file not found: {p}") from None
    except IsADirectoryError:
        raise error(f"{what}: {p} is a directory, not a YAML file") from None
    except OSError as e:
        raise error(f"{what}: cannot read {p}: {e.strerror}") from None
    except UnicodeDecodeError as e:
        raise error(f"{what}: {p} is not a text file (byte {e.start} is not UTF-8)") from None
    try:
        return yaml.load(text, Loader=_strict_loader())
    except _DuplicateKey as e:
        raise error(f"{what}: {p}: {e}") from None
    except RecursionError:
        raise error(f"{what}: {p} is nested too deeply") from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise error(f"{what}: malformed YAML in {p}{where}: {problem}") from None
