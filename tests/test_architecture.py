"""The house rules of the code, checked over its source (ast, deferred imports included):
which package may import which, no import circle, and modules and functions of a readable size."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("twin", "server", "web")
MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 80
LONG_ALLOWED = {
    # module or "module:function" -> why it may exceed the limit (keep this list short)
    "server.live.runtime": "the live twin's commands and frames share one lock and its state; pacing, publishing, "
                           "the failure latch, mode external's port and the lock itself are their own modules",
    "twin.rigs.balls.kernel:_advance": "the numba tick loop: split into njit helpers it ran 25-35 % slower (inline='always' too)",
    "twin.rigs.lamstf.kernel:_advance": "the numba tick loop: split into njit helpers it ran 40-50 % slower",
    "twin.rigs.angstrom.kernel:_advance": "the numba tick loop: split into njit helpers it ran 5-8 % slower (inlined too)",
}


def _modules() -> dict[str, Path]:
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            found[name.removesuffix(".__init__")] = path
    return found


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """Every project module ``name`` imports, anywhere in it (``from a import b``: ``a.b`` when
    that is a module, else ``a``)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[:len(parts) - node.level + 1] + ([base] if base else []))
            for alias in node.names:
                found.add(f"{base}.{alias.name}" if f"{base}.{alias.name}" in MODULES else base)
    return {module for module in found if module.split(".")[0] in PACKAGES and module in MODULES}


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _within(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def test_no_module_imports_itself_back_through_others():
    """No cycle: a module never waits, directly or through others, for its own import."""
    state: dict[str, int] = {}
    cycles = []

    def visit(module: str, trail: list[str]) -> None:
        state[module] = 1
        for other in sorted(GRAPH[module]):
            if state.get(other) == 1:
                cycles.append(trail[trail.index(other):] + [other] if other in trail else [module, other])
            elif other not in state:
                visit(other, trail + [other])
        state[module] = 2

    for module in sorted(GRAPH):
        if module not in state:
            visit(module, [module])
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


@pytest.mark.parametrize(("package", "allowed", "why"), [
    ("twin", ("twin",), "the physics is pure: no service, no browser"),
    ("web", ("web", "twin", "server.wire"), "the dashboard speaks the wire format only; the composition root hands it its link"),
    ("server.wire", ("server.wire", "twin"), "what two processes agree on depends on no live twin and no tool"),
])
def test_each_room_imports_only_what_it_may(package, allowed, why):
    wrong = sorted(f"{module} -> {other}" for module, others in GRAPH.items() if _within(module, package)
                   for other in others if not any(_within(other, ok) for ok in allowed))
    assert not wrong, f"{package} may import only {', '.join(allowed)} ({why}): " + ", ".join(wrong)


def test_the_graph_sees_the_deferred_imports_too():
    """A function-level import counts: the composition root reaches the dashboard that way."""
    assert "web.dashboard" in GRAPH["server.service"]


def test_modules_and_functions_stay_readable():
    too_long = []
    for name, path in MODULES.items():
        source = path.read_text()
        lines = len(source.splitlines())
        if lines > MAX_MODULE_LINES and name not in LONG_ALLOWED:
            too_long.append(f"{name}: {lines} lines")
        for node in ast.walk(ast.parse(source)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                length = node.end_lineno - node.lineno + 1
                if length > MAX_FUNCTION_LINES and f"{name}:{node.name}" not in LONG_ALLOWED:
                    too_long.append(f"{name}:{node.name}: {length} lines")
    assert not too_long, f"over {MAX_MODULE_LINES} lines a module or {MAX_FUNCTION_LINES} a function: " + ", ".join(too_long)


def test_every_exception_to_the_size_rule_is_still_needed():
    for entry in LONG_ALLOWED:
        module, _, function = entry.partition(":")
        source = MODULES[module].read_text()
        if not function:
            assert len(source.splitlines()) > MAX_MODULE_LINES, f"{entry} is short now: drop it from LONG_ALLOWED"
            continue
        lengths = [n.end_lineno - n.lineno + 1 for n in ast.walk(ast.parse(source))
                   if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef) and n.name == function]
        assert lengths and max(lengths) > MAX_FUNCTION_LINES, f"{entry} is short now: drop it from LONG_ALLOWED"
