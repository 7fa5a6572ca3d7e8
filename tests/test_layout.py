"""The package layout stays honest: no import cycles, and each room imports only what its docstring allows."""

from __future__ import annotations

import ast
import pkgutil
from pathlib import Path

import cbf_gym

PKG = Path(cbf_gym.__file__).parent
ROOMS = {"core", "solvers", "control", "world", "envs", "wrappers", "viz"}

# what each room may import from cbf_gym (besides itself); the ground floor (params) is open to all
ALLOWED: dict[str, set[str]] = {
    "core": {"params"},
    "solvers": {"params", "core"},
    "control": {"params", "core", "solvers", "world"},
    "world": {"params", "core"},
    "envs": {"params", "core", "control", "world", "safety_state", "viz"},  # viz: lazily, for render()
    "wrappers": {"params", "core", "solvers", "control", "safety_state"},
    "viz": {"params", "core", "control", "safety_state", "wrappers", "world"},
}
GYM_ROOMS = {"envs", "wrappers", "viz"}


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {_module_name(p): p for p in PKG.rglob("*.py")}
AGENTS = PKG.parent / "agents"
if AGENTS.is_dir():  # the agents (not installed with every layout): part of the no-cycle rule too
    MODULES.update({_module_name(p): p for p in AGENTS.rglob("*.py")})


def _imports(name: str) -> set[str]:
    """Every cbf_gym module ``name`` imports, at any level (TYPE_CHECKING and lazy imports included)."""
    tree = ast.parse(MODULES[name].read_text())
    is_pkg = MODULES[name].name == "__init__.py"
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".")
                base = base[: len(base) - node.level + (1 if is_pkg else 0)]
                mod = ".".join([*base, node.module] if node.module else base)
            else:
                mod = node.module or ""
            targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in MODULES else mod for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in MODULES:
                t = t.rpartition(".")[0]
            if t and t != name:
                out.add(t)
    return out


GRAPH = {name: _imports(name) for name in MODULES}


def _room(name: str) -> str:
    parts = name.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_no_import_cycles() -> None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(GRAPH[node]):
            if state.get(nxt) == 1:
                cycle = [*stack[stack.index(nxt):], nxt]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = 2

    for name in sorted(GRAPH):
        if name not in state:
            visit(name)


def test_top_level_is_rooms_plus_ground_floor() -> None:
    names = {m.name for m in pkgutil.iter_modules(cbf_gym.__path__)}
    assert names == ROOMS | {"params", "safety_state", "demo", "sb3"}  # sb3: the SB3 extra, named by issue 11


def test_rooms_import_only_downward() -> None:
    bad = []
    for name, deps in GRAPH.items():
        if not name.startswith("cbf_gym"):
            continue
        room = _room(name)
        if room not in ALLOWED:
            continue
        for dep in deps:
            dep_room = _room(dep)
            if dep_room and dep_room != room and dep_room not in ALLOWED[room]:
                bad.append(f"{name} -> {dep}")
    assert not bad, bad


def test_gym_only_where_allowed_and_nothing_imports_agents() -> None:
    bad = []
    for name, path in MODULES.items():
        if not name.startswith("cbf_gym"):
            continue
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            mods = ([a.name for a in node.names] if isinstance(node, ast.Import)
                    else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            for mod in mods:
                top = mod.split(".")[0]
                if top in {"agents", "benchmarks"}:
                    bad.append(f"{name} imports {mod}")
                if top == "gymnasium" and _room(name) not in GYM_ROOMS and name not in ("cbf_gym", "cbf_gym.demo"):
                    bad.append(f"{name} imports {mod}")
    assert not bad, bad


def test_the_graph_sees_known_edges() -> None:
    # guards the walker itself: a test that finds no edges would pass vacuously
    assert "cbf_gym.control.rows" in GRAPH["cbf_gym.control.controllers"]
    assert "cbf_gym.viz.rendering" in GRAPH["cbf_gym.envs.render_host"]  # a lazy import
    assert "cbf_gym.wrappers" in GRAPH["cbf_gym"]
    assert "agents.trials" in GRAPH["agents.sweep"]
