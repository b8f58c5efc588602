"""Where the installed pieces are, for a pip install (a venv) and a colcon install space alike.

pip puts the console scripts beside the interpreter (``.venv/bin``); colcon puts them in
``<prefix>/lib/rcbht_monitor`` (setup.cfg's ``install_scripts``), a folder that is on no
``PATH`` (``ros2 run`` finds them through the ament index).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

PACKAGE = "rcbht_monitor"
_PROBE = "failure_monitor"  # one of the console scripts (setup.py)


def bindir() -> Path:
    """The folder holding the node executables (``failure_monitor``, ``rcbht_container``, ...).

    In order: the install space this package was imported from
    (``<prefix>/lib/pythonX.Y/site-packages/rcbht_monitor`` -> ``<prefix>/lib/rcbht_monitor``),
    the interpreter's folder (pip), each prefix on ``AMENT_PREFIX_PATH`` (``colcon test`` imports
    the sources but sources the install space), else the interpreter's folder.
    """
    here = Path(sys.executable).parent
    pkg = Path(__file__).resolve().parents[1]  # rcbht_monitor/
    candidates = [pkg.parents[2] / PACKAGE] if len(pkg.parents) > 2 else []
    candidates.append(here)
    candidates += [Path(p) / "lib" / PACKAGE
                   for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for folder in candidates:
        if (folder / _PROBE).is_file():
            return folder
    return here


def monitor_params() -> Path:
    """``config/monitor.yaml``: the source tree's, else the copy installed with the package."""
    pkg = Path(__file__).resolve().parents[1]  # rcbht_monitor/
    source = pkg.parent / "config" / "monitor.yaml"
    if source.is_file():
        return source
    return pkg / "_config" / "monitor.yaml"
