"""package.xml declares every module the package imports (rosdep keys), so that
`rosdep install --from-paths src` on a ROS machine brings everything the code needs."""

from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET

from conftest import ROOT

# import name -> rosdep key (None: no rosdep key resolves to a system package; README says
# how to install it)
KEYS = {
    "numpy": "python3-numpy", "scipy": "python3-scipy", "sklearn": "python3-sklearn",
    "joblib": "python3-joblib", "yaml": "python3-yaml", "matplotlib": "python3-matplotlib",
    "tqdm": "python3-tqdm", "rclpy": "rclpy", "std_msgs": "std_msgs",
    "geometry_msgs": "geometry_msgs", "diagnostic_msgs": "diagnostic_msgs",
    "rosgraph_msgs": "rosgraph_msgs", "rcl_interfaces": "rcl_interfaces",
    "ament_index_python": "ament_index_python",
    "launch": "launch", "launch_ros": "launch_ros", "rosbags": None,
}


# imported submodules whose own run-time dependencies need rosdep keys of their own
SUBMODULE_KEYS = {"rclpy.lifecycle": ("rcl_lifecycle", "lifecycle_msgs")}


def imported_modules(full: bool = False) -> set[str]:
    """Top-level names (``full``: dotted names) imported anywhere in the package and its
    launch files."""
    names = set()
    for path in [*(ROOT / "rcbht_monitor").rglob("*.py"), *(ROOT / "launch").glob("*.py")]:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module)
    if full:
        return names
    return {n.split(".")[0] for n in names} - set(sys.stdlib_module_names) - {"rcbht_monitor"}


def test_every_import_is_an_exec_depend():
    root = ET.parse(ROOT / "package.xml").getroot()
    declared = {e.text.strip() for tag in ("exec_depend", "depend") for e in root.iter(tag)}
    modules = imported_modules()
    unknown = modules - set(KEYS)
    assert not unknown, f"imported but not mapped to a rosdep key here: {sorted(unknown)}"
    missing = {m: KEYS[m] for m in modules if KEYS[m] and KEYS[m] not in declared}
    assert not missing, f"package.xml lacks <exec_depend> for {missing}"


def test_submodules_bring_their_depends():
    root = ET.parse(ROOT / "package.xml").getroot()
    declared = {e.text.strip() for tag in ("exec_depend", "depend") for e in root.iter(tag)}
    used = imported_modules(full=True)
    missing = {m: keys for m, keys in SUBMODULE_KEYS.items()
               if m in used and not set(keys) <= declared}
    assert "rclpy.lifecycle" in used  # (nodes/lifecycle.py: the check checks something)
    assert not missing, f"package.xml lacks <exec_depend> for {missing}"
