"""The package's structure, read from its source: no import cycles (between modules, nor between
subpackages), no ``_private`` name imported from another module, every subpackage with a stated
public API, and no command function longer than a screen."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "crowd_pinn"
COMMANDS = ("train", "diagnose", "simulate", "convert", "report", "forecast")
MAX_COMMAND_FUNCTION_LINES = 60


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def package_modules() -> dict[str, Path]:
    return {module_name(p): p for p in PACKAGE.rglob("*.py") if "conf" not in p.relative_to(PACKAGE).parts}


def imports(path: Path):
    """(module imported, names imported from it, line) for every import in the file, at any depth
    (an import inside a function is still a dependency)."""
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, [], node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module_name(path).split(".")
                base = base[: len(base) - node.level + (1 if path.name == "__init__.py" else 0)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            yield module, [a.name for a in node.names], node.lineno


def dependency_graph() -> dict[str, set[str]]:
    """Module -> the package modules it imports. ``from a.b import c`` depends on a.b.c when that
    is a module, else on a.b (the name is defined there or re-exported by its __init__)."""
    modules = package_modules()
    graph = {m: set() for m in modules}
    for m, path in modules.items():
        for target, names, _ in imports(path):
            if not target.startswith("crowd_pinn"):
                continue
            subs = [f"{target}.{n}" for n in names if f"{target}.{n}" in modules]
            deps = subs if subs and len(subs) == len(names) else subs + [target]
            graph[m] |= {d for d in deps if d in modules and d != m}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state, stack = {}, []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = "done"
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def subpackage(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "crowd_pinn"


def test_cycle_finder_finds_a_planted_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_no_import_cycle_between_modules():
    assert find_cycle(dependency_graph()) is None


def test_no_import_cycle_between_subpackages():
    graph = {}
    for m, deps in dependency_graph().items():
        graph.setdefault(subpackage(m), set()).update(subpackage(d) for d in deps if subpackage(d) != subpackage(m))
    assert find_cycle(graph) is None, graph


@pytest.mark.parametrize("folder", ["crowd_pinn", "tests", "benchmarks"])
def test_no_private_name_imported_from_another_module(folder):
    found = []
    for path in sorted((ROOT / folder).rglob("*.py")):
        if "conf" in path.relative_to(ROOT).parts:
            continue
        for target, names, line in imports(path):
            if target.startswith("crowd_pinn"):
                found += [f"{path.relative_to(ROOT)}:{line} {target}.{n}" for n in names
                          if n.startswith("_") and n != "__version__"]
    assert found == []


def test_every_subpackage_states_its_public_api():
    for init in sorted(PACKAGE.glob("*/__init__.py")):
        if init.parent.name == "conf":
            continue
        tree = ast.parse(init.read_text())
        declared = [n for n in tree.body if isinstance(n, ast.Assign) and any(getattr(t, "id", None) == "__all__"
                                                                               for t in n.targets)]
        assert declared, f"{init.relative_to(ROOT)} has no __all__"
        assert ast.get_docstring(tree), f"{init.relative_to(ROOT)} says nothing of its room"


def test_every_name_in_a_public_api_exists():
    import importlib

    for name in sorted(package_modules()):
        module = importlib.import_module(name)
        missing = [n for n in getattr(module, "__all__", []) if not hasattr(module, n)]
        assert missing == [], name


def test_command_functions_are_short():
    long = []
    for name in COMMANDS:
        path = PACKAGE / "cli" / f"{name}.py"
        if not path.exists():
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                if length > MAX_COMMAND_FUNCTION_LINES:
                    long.append(f"cli/{name}.py:{node.lineno} {node.name} ({length} lines)")
    assert long == []
