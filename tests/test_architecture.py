"""The layers of ``host_tools`` and ``firmware_sim`` as the import graph shows them.

Every import of the two packages, module level or inside a function, is read from the
source with ``ast``; each module belongs to a layer (its folder, or a named base module),
and a layer may import only the layers listed for it in ``ALLOWED``. The graph of
module imports must have no cycle (a function-level import counts: it is a cycle all
the same, only deferred). ``firmware_sim`` never imports ``host_tools``, and only
``host_tools.emulation`` imports ``firmware_sim``.
"""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("host_tools", "firmware_sim")

# layer -> the layers it may import (besides itself); base modules are their own layer
BASE = {"host_tools.exceptions", "host_tools.earth", "host_tools.durations", "host_tools.error_config",
        "host_tools.outputs", "host_tools.arguments", "host_tools.stop_signals", "host_tools.memory"}
ALLOWED = {
    "base": set(),
    "contract": {"base"},
    "canbus": {"contract", "base"},
    "device": {"canbus", "contract", "base"},
    "traffic": {"device", "canbus", "contract", "base"},
    "nav": {"base"},
    "sequences": {"nav", "contract", "base"},
    "emulation": {"sequences", "nav", "traffic", "device", "canbus", "contract", "base", "firmware_sim"},
    "plots": {"nav", "base"},
    "commands": {"emulation", "plots", "sequences", "nav", "traffic", "device", "canbus", "contract", "base"},
    "cli": {"commands", "base"},
    "root": set(),
    "firmware_sim": set(),
}



def module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def all_modules() -> dict[str, Path]:
    return {module_name(p): p for pkg in PACKAGES for p in (REPO / pkg).rglob("*.py")}


def layer(module: str) -> str:
    if module.startswith("firmware_sim"):
        return "firmware_sim"
    if module in BASE:
        return "base"
    parts = module.split(".")
    if len(parts) == 1:
        return "root"
    return {"plots": "plots", "cli": "cli"}.get(parts[1], parts[1])


def imports_of(module: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The project modules ``module`` imports (a package import counts as its ``__init__``)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            names = [f"{base}.{alias.name}" for alias in node.names] + [base]
        else:
            continue
        for name in names:
            while name and name not in modules:
                name = name.rpartition(".")[0]
            if name and name != module and name not in PACKAGES:
                found.add(name)
    return found


def import_graph() -> dict[str, set[str]]:
    modules = all_modules()
    return {m: imports_of(m, p, modules) for m, p in modules.items()}


def test_every_module_is_in_a_known_layer():
    unknown = sorted(m for m in all_modules() if layer(m) not in ALLOWED)
    assert not unknown, f"modules outside the layers: {unknown}"


def test_imports_point_down_the_layers():
    violations = set()
    for module, targets in import_graph().items():
        for target in targets:
            src, dst = layer(module), layer(target)
            if src == dst or dst in ALLOWED[src]:
                continue
            violations.add((module, target))
    assert violations == set(), "upward or sideways imports"


def test_firmware_never_imports_the_host():
    graph = import_graph()
    assert not {(m, t) for m, ts in graph.items() if m.startswith("firmware_sim")
                for t in ts if t.startswith("host_tools")}
    assert {m for m, ts in graph.items() if any(t.startswith("firmware_sim") for t in ts)
            and m.startswith("host_tools")} <= {m for m in graph if m.startswith("host_tools.emulation")}


def strongly_connected(graph: dict[str, set[str]]) -> list[set[str]]:
    """Tarjan's algorithm: the components of more than one module (the cycles)."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(component)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles():
    cycles = strongly_connected(import_graph())
    assert cycles == [], f"import cycles: {cycles}"


def test_the_checker_sees_a_violation_and_a_cycle():
    """The rules are not vacuous: a made-up upward import and a made-up cycle are found."""
    assert "host_tools.contract.dbc" in all_modules()
    assert layer("host_tools.contract.dbc") == "contract"
    assert "commands" not in ALLOWED[layer("host_tools.contract.e2e")]
    assert strongly_connected({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [{"a", "b", "c"}]
