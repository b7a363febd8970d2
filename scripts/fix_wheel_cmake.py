"""Repair the CMake exports of the ROS 2 PyPI wheels inside the repo's venv.

The ``ros-*`` wheels were built in a manylinux image whose Python lived in
``/opt/python/cp3XX-cp3XX``.  Their ``*__rosidl_generator_pyExport.cmake`` files
name that image's Python include dir and numpy include dir in
``INTERFACE_INCLUDE_DIRECTORIES``; CMake refuses to generate a project that links
an imported target with a non-existent include dir, so building any message
package that depends on e.g. ``std_msgs`` fails.

Chosen workaround (least invasive that is robust): rewrite, *only inside this
venv* (which scripts/setup.sh created and owns), each such non-existent path to
the venv interpreter's real include dir / numpy include dir.  Nothing outside
the repo is touched (no symlink under /opt, no root needed), the edit is
idempotent, re-applied after every (re)install, and on a full ROS 2 install
this script is never run.  Paths that exist are left alone.

Usage: python scripts/fix_wheel_cmake.py PREFIX   (prints how many files it fixed)
"""
from __future__ import annotations

import re
import sys
import sysconfig
from pathlib import Path

PY_INC = re.compile(r"/[^\";]*?/include/python3\.\d+")
NP_INC = re.compile(r"/[^\";]*?/site-packages/numpy/(?:_core|core)/include")


def main(prefix: str) -> int:
    import numpy  # the venv's numpy: its headers are what the build must use

    real_py = sysconfig.get_config_var("INCLUDEPY") or sysconfig.get_paths()["include"]
    real_np = numpy.get_include()
    for d in (real_py, real_np):
        if not Path(d, "Python.h" if d == real_py else "numpy").exists():
            print(f"fix_wheel_cmake: expected headers missing in {d}", file=sys.stderr)
            return 1

    def swap(pattern: re.Pattern[str], real: str, text: str) -> str:
        return pattern.sub(lambda m: m.group(0) if Path(m.group(0)).exists() else real, text)

    fixed = 0
    for f in sorted(Path(prefix, "share").glob("*/cmake/*Export*.cmake")):
        text = f.read_text()
        if "INTERFACE_INCLUDE_DIRECTORIES" not in text:
            continue
        new = swap(NP_INC, real_np, swap(PY_INC, real_py, text))
        if new != text:
            f.write_text(new)
            fixed += 1
    print(f"fix_wheel_cmake: rewrote missing Python/numpy include dirs in {fixed} file(s)")
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    sys.exit(main(sys.argv[1]))
