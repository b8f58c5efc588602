"""Which build of the taxonomy layers runs: compiled by mypyc, or their Python sources.

``setup.py`` compiles the modules of :data:`COMPILED` with mypyc where it is installed (the
default ``pip install``; ``RCBHT_COMPILE=0`` or no mypyc: nothing is compiled). The compiled
modules are the same code run as C: the same results (the golden tests run on whichever build
is installed; ``test_compiled.py`` compares the two), in less time (``rcbht bench --composer``
with and without ``RCBHT_PURE=1``).

A compiled module is used only while its source is the one it was built from (``setup.py``
records their sha256 in :data:`BUILT_FROM`): after an edit without a rebuild, or with
``RCBHT_PURE=1``, every one of them runs from its source instead.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import sys
import warnings
from importlib.machinery import EXTENSION_SUFFIXES
from pathlib import Path

# in import order
COMPILED = ("ieee", "primitives", "composites", "behaviors", "hlb", "settled", "windows")
BUILT_FROM = "_built_from.json"


def source_digests(folder: Path) -> dict[str, str]:
    """sha256 of each compiled module's source in ``folder``."""
    return {m: hashlib.sha256((folder / f"{m}.py").read_bytes()).hexdigest() for m in COMPILED}


def _has_extension(folder: Path, module: str) -> bool:
    return any((folder / f"{module}{suffix}").exists() for suffix in EXTENSION_SUFFIXES)


def why_sources(folder: Path) -> str | None:
    """Why the sources must run although compiled modules are there (None: use them, or
    there are none)."""
    if not any(_has_extension(folder, m) for m in COMPILED):
        return None
    if os.environ.get("RCBHT_PURE", "") not in ("", "0"):
        return "RCBHT_PURE is set"
    try:
        built = json.loads((folder / BUILT_FROM).read_text())
    except (OSError, ValueError):
        return f"{BUILT_FROM} is missing"
    changed = [m for m, h in source_digests(folder).items() if built.get(m) != h]
    if changed or not all(_has_extension(folder, m) for m in COMPILED):
        return f"compiled from other sources than {changed or 'these'}: rebuild (make setup)"
    return None


def select(package: str, folder: Path) -> bool:
    """Before the package imports its modules: load them from their sources if the compiled
    ones must not run. True when the compiled ones run."""
    why = why_sources(folder)
    if why is None:
        return _has_extension(folder, COMPILED[0])
    if not why.startswith("RCBHT_PURE"):
        warnings.warn(f"rcbht_monitor.taxonomy: running the Python sources ({why})",
                      stacklevel=3)
    for m in COMPILED:
        name = f"{package}.{m}"
        spec = importlib.util.spec_from_file_location(name, folder / f"{m}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return False
