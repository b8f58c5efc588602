"""The package's folders are layers: a module imports only its own folder and the layers below
it (each folder's ``__init__`` says which), nothing imports ``nodes`` but the CLI, and the
monitor's path loads no scikit-learn."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT

PACKAGE = ROOT / "rcbht_monitor"
# what each layer may import of the package (besides itself); ``cli`` may import everything
ALLOWED = {
    "taxonomy": set(),
    "io": {"taxonomy"},
    "features": {"taxonomy", "io"},
    "learn": {"taxonomy", "io", "features"},
    "viz": {"taxonomy", "io", "features", "learn"},
    "evaluation": {"taxonomy", "io", "features", "learn", "viz"},
    "online": {"taxonomy", "io", "features", "learn"},
    "nodes": {"taxonomy", "io", "features", "learn", "online"},
    "cli": {"taxonomy", "io", "features", "learn", "viz", "evaluation", "online", "nodes",
            "<package root>"},
}
ONLINE_MAY_USE_LEARN = {"monitor"}  # only the monitor core scores with the bundle


def _layer(path: Path) -> tuple[str, str]:
    rel = path.relative_to(PACKAGE)
    return (rel.parts[0] if len(rel.parts) > 1 else rel.stem), rel.stem


def _imports(source: str, layer: str) -> set[str]:
    """The package's layers a module of ``layer`` imports (absolute or relative imports)."""
    out = set()
    tree = ast.parse(source)
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.module == "rcbht_monitor" and {a.name for a in node.names} == {"__version__"}:
                continue  # the package's version, from anywhere
            if node.level:  # relative: only ever inside its own folder
                if node.level > 1 or (node.module or "").startswith(".."):
                    out.add("<relative above>")
                continue
            names = [node.module or ""]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        for name in names:
            parts = name.split(".")
            if parts[0] == "rcbht_monitor" and len(parts) > 1:
                out.add(parts[1])
            elif parts[0] == "rcbht_monitor":
                out.add("<package root>")
    out.discard(layer)
    return out


def _modules() -> list[Path]:
    return sorted(p for p in PACKAGE.rglob("*.py") if p.name not in ("__init__.py", "__main__.py"))


def test_every_module_belongs_to_a_layer():
    stray = [str(p.relative_to(PACKAGE)) for p in _modules()
             if _layer(p)[0] not in ALLOWED]
    assert not stray, f"modules outside every layer folder: {stray}"


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_stay_below(path):
    layer, module = _layer(path)
    allowed = set(ALLOWED[layer])
    if layer == "online" and module not in ONLINE_MAY_USE_LEARN:
        allowed.discard("learn")
    crossed = _imports(path.read_text(), layer) - allowed
    assert not crossed, f"{path.relative_to(ROOT)} ({layer}) imports {sorted(crossed)}"


def test_the_rule_catches_a_crossing():
    """The check itself: upward, root and relative-above imports are reported."""
    assert _imports("from rcbht_monitor.features.counts import summarise\n",
                    "taxonomy") == {"features"}
    assert _imports("import rcbht_monitor.nodes.demo\n", "online") == {"nodes"}
    assert _imports("from ..learn import bundle\n", "online") == {"<relative above>"}
    assert _imports("from rcbht_monitor import cli\n", "io") == {"<package root>"}
    assert _imports("from rcbht_monitor.io.trials import Trial\n", "io") == set()


def test_monitor_path_loads_no_scikit_learn():
    """The segmenter, composer and monitor cores and their nodes' modules import neither
    scikit-learn nor scipy (the monitor scores the bundle with numpy)."""
    code = ("import sys; import rcbht_monitor.online.segmenter, rcbht_monitor.online.composer, "
            "rcbht_monitor.online.monitor, rcbht_monitor.learn.bundle; "
            "bad = sorted({m.split('.')[0] for m in sys.modules} & {'sklearn', 'scipy'}); "
            "print(bad); sys.exit(1 if bad else 0)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr


def test_no_import_cycle():
    """Importing each module first, alone, works (a cycle would fail on some order)."""
    mods = [".".join(p.relative_to(ROOT).with_suffix("").parts) for p in _modules()
            if _layer(p)[0] != "nodes"]
    code = ("import importlib, sys\n"
            f"for m in {mods!r}:\n"
            "    for k in [k for k in sys.modules if k.startswith('rcbht_monitor')]:\n"
            "        del sys.modules[k]\n"
            "    importlib.import_module(m)\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr[-3000:]


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _type_checking(node: ast.If) -> bool:
    test = node.test
    return getattr(test, "id", getattr(test, "attr", None)) == "TYPE_CHECKING"


def _module_imports(source: str, modules: set[str]) -> set[str]:
    """The package's modules a source imports anywhere -- at the top or nested in a function
    or class body (an ast walk of every body), but not under ``if TYPE_CHECKING``; ``from
    package import name`` counts as the submodule ``name`` when there is one."""
    out: set[str] = set()

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _type_checking(node):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.ImportFrom) and not node.level and node.module:
            for alias in node.names:
                sub = f"{node.module}.{alias.name}"
                out.add(sub if sub in modules else node.module)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(ast.parse(source))
    return out & modules


def _cycle(graph: dict[str, set[str]]) -> list[str]:
    """One import cycle of ``graph`` (module -> the modules it imports), or []."""
    state: dict[str, int] = {}  # 1: on the path, 2: done
    path: list[str] = []

    def dfs(m: str) -> list[str]:
        state[m] = 1
        path.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                return path[path.index(n):] + [n]
            if n not in state and (found := dfs(n)):
                return found
        state[m] = 2
        path.pop()
        return []

    for m in sorted(graph):
        if m not in state and (found := dfs(m)):
            return found
    return []


def _import_graph() -> dict[str, set[str]]:
    files = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    return {m: _module_imports(p.read_text(), set(files)) - {m} for m, p in files.items()}


def test_no_import_cycle_even_in_function_bodies():
    """No cycle among the package's modules counting every import, also those nested in
    function bodies (which the import test above cannot see: they run late)."""
    cycle = _cycle(_import_graph())
    assert not cycle, "import cycle: " + " -> ".join(cycle)


def test_the_cycle_check_sees_nested_imports():
    mods = {"p.a", "p.b", "p.c"}
    nested = "def f():\n    from p.b import x\n"
    assert _module_imports(nested, mods) == {"p.b"}
    assert _module_imports("if TYPE_CHECKING:\n    import p.c\n", mods) == set()
    assert _module_imports("from p import c\n", mods) == {"p.c"}
    assert _cycle({"p.a": {"p.b"}, "p.b": {"p.c"}, "p.c": {"p.a"}}) == ["p.a", "p.b", "p.c",
                                                                         "p.a"]
    assert _cycle({"p.a": {"p.b"}, "p.b": set(), "p.c": {"p.a"}}) == []
