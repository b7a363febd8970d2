"""package.xml of both packages: valid format 3, and every import of the code is declared.

The import scan reads the source (ast), so a new third-party import without its rosdep key
in package.xml fails here, and so does a declared key that nothing imports any more.
"""
from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGES = {"uavjam_ros": REPO / "package.xml",
            "uavjam_msgs": REPO / "msg_defs" / "uavjam_msgs" / "package.xml"}

#: top-level import name -> rosdep key (None: there is none; the README says how to install it)
ROSDEP_KEY = {
    "rclpy": "rclpy", "rcl_interfaces": "rcl_interfaces", "std_msgs": "std_msgs",
    "std_srvs": "std_srvs", "geometry_msgs": "geometry_msgs", "nav_msgs": "nav_msgs",
    "diagnostic_msgs": "diagnostic_msgs", "visualization_msgs": "visualization_msgs",
    "uavjam_msgs": "uavjam_msgs", "ament_index_python": "ament_index_python",
    "launch": "launch", "launch_ros": "launch_ros",
    "numpy": "python3-numpy", "scipy": "python3-scipy", "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib", "tqdm": "python3-tqdm", "pymap3d": "python3-pymap3d",
    "pymavlink": "python3-pymavlink-pip", "rosbags": "python3-rosbags-pip",
    "clarabel": None,      # pip only (README: full ROS 2 install)
    "distributed": None,   # pip only, and only for `uavjam sweep --scheduler`
}


def _imports(paths: list[Path], base: Path = REPO) -> dict[str, str]:
    """Top-level names of every absolute import -> the first file that has it."""
    found: dict[str, str] = {}
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for n in names:
                found.setdefault(n.split(".")[0], str(path.relative_to(base)))
    return found


def _third_party_imports() -> dict[str, str]:
    files = sorted((REPO / "uavjam_ros").rglob("*.py")) + sorted((REPO / "launch").glob("*.py"))
    assert len(files) > 20
    return {k: v for k, v in _imports(files).items()
            if k not in sys.stdlib_module_names and k != "uavjam_ros"}


def _run_deps(xml: Path) -> set[str]:
    root = ET.parse(xml).getroot()
    return {e.text.strip() for tag in ("depend", "exec_depend") for e in root.iter(tag)}


def test_every_import_has_a_declared_rosdep_key():
    deps = _run_deps(PACKAGES["uavjam_ros"])
    imports = _third_party_imports()
    unknown = sorted(set(imports) - set(ROSDEP_KEY))
    assert not unknown, f"imports without a known rosdep key: {[(u, imports[u]) for u in unknown]}"
    missing = sorted((n, ROSDEP_KEY[n]) for n in imports
                     if ROSDEP_KEY[n] and ROSDEP_KEY[n] not in deps)
    assert not missing, f"package.xml lacks exec_depend for {missing}"
    unused = deps - {ROSDEP_KEY[n] for n in imports}
    assert not unused, f"package.xml declares keys nothing imports: {sorted(unused)}"


def test_readme_full_install_runs_rosdep_and_names_the_pip_only_packages():
    readme = (REPO / "README.md").read_text()
    section = readme.split("## Full ROS 2 install", 1)[1].split("\n## ", 1)[0]
    assert ("rosdep install --from-paths src/uavjam_ros/msg_defs src/uavjam_ros --ignore-src"
            in section)
    pip_only = [n for n, key in ROSDEP_KEY.items() if key is None]
    pip_line = next(line for line in section.splitlines() if "pip install clarabel" in line)
    for name in pip_only:
        assert name in pip_line, f"README full install: say how to install {name} (no rosdep key)"


def test_the_import_scan_sees_absolute_imports_only(tmp_path):
    # the checks above rest on this scan: it must see `import a.b` and `from c import d`
    # (top-level names), and skip relative imports
    f = tmp_path / "x.py"
    f.write_text("import numpy.linalg\nfrom cv2 import imread\nfrom . import sibling\n"
                 "def f():\n    import yaml\n")
    assert set(_imports([f], base=tmp_path)) == {"numpy", "cv2", "yaml"}


@pytest.mark.parametrize("name", sorted(PACKAGES))
def test_package_xml_is_valid_format_3(name):
    from catkin_pkg.package import parse_package

    pkg = parse_package(str(PACKAGES[name]))  # raises InvalidPackage on a schema error
    pkg.validate()
    assert pkg.name == name and pkg.package_format == 3
    assert pkg.get_build_type() == ("ament_python" if name == "uavjam_ros" else "ament_cmake")
