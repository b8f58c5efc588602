"""Print the requirements of some of setup.py's extras, one per line, for a venv that must not
install the package itself (colcon builds it) or that swaps some pins (the old stack).

    python3 .ci/requirements.py core ros test [--override FILE]...

The extras are read from setup.py's source (``extras_require={...}``, a literal dict), so
setup.py stays the one place their pins live. ``--override FILE``: each requirement in FILE
replaces the extras' requirement of the same project (or is added); ``#`` starts a comment.
"""

from __future__ import annotations

import argparse
import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def extras(setup_py: Path) -> dict[str, list[str]]:
    for node in ast.walk(ast.parse(setup_py.read_text())):
        if isinstance(node, ast.keyword) and node.arg == "extras_require":
            return ast.literal_eval(node.value)
    raise SystemExit(f"{setup_py}: no literal extras_require")


def project(req: str) -> str:
    """The normalised project name of a requirement (PEP 503)."""
    name = re.match(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)", req)
    if not name:
        raise SystemExit(f"not a requirement: {req!r}")
    return re.sub(r"[-_.]+", "-", name.group(1)).lower()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("extras", nargs="+")
    ap.add_argument("--override", action="append", default=[], type=Path)
    args = ap.parse_args()
    known = extras(ROOT / "setup.py")
    reqs: dict[str, str] = {}
    for name in args.extras:
        if name not in known:
            raise SystemExit(f"setup.py has no extra {name!r} (has {sorted(known)})")
        for r in known[name]:
            reqs.setdefault(project(r), r)
    for path in args.override:
        for line in path.read_text().splitlines():
            line = line.split("#", 1)[0].strip()
            if line:
                reqs[project(line)] = line
    print("\n".join(reqs.values()))


if __name__ == "__main__":
    main()
