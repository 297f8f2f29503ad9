"""The import graph of ``puppet/`` and ``devices/``: no cycles, and imports point one way along the data path.

Every ``.py`` file is read with :mod:`ast` (nothing is imported), so the test sees every import, at module level
and inside functions, and fails with the offending edges rather than with an import error.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OURS = ("puppet", "devices")

RANKS: dict[str, int] = {
    # rank 0: leaf helpers; they import nothing of ours except each other
    "puppet": 0,  # the root package's __init__ (empty); it must not pull the rest in
    "puppet.errors": 0,
    "puppet.resources": 0,
    "puppet.progress": 0,
    "puppet.diskcache": 0,
    "puppet.shipped": 0,
    "devices.events": 1,  # the event contract
    "devices": 2,  # every other module in devices/
    "puppet.capture": 3,
    "puppet.face": 4,
    "puppet.live": 5,
    "puppet.takes": 6,
    "puppet.render": 6,  # same rank as puppet.takes: neither may import the other
    "puppet.export": 7,
    "puppet.studio": 8,
    "puppet.cli": 9,
}
"""Rank of each package: a module may import only its own package or a package of a lower rank."""

LEAF_RANK = 0
"""The one rank whose packages may import each other (the leaf helpers)."""

ENGINE = "puppet.live.engine"
ENGINE_FORBIDDEN = ("moderngl", "glcontext", "OpenGL", "pygame", "mido", "rtmidi", "serial", "hid", "pythonosc")
"""Top-level names the engine must not import: GL, windowing and device libraries."""


def _module_name(path: Path) -> str:
    """The dotted module name of a source file under ROOT (a package's ``__init__`` is the package)."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_ours(name: str) -> bool:
    """Whether a dotted module name belongs to this repository."""
    return name.split(".")[0] in OURS


def import_graph() -> dict[str, set[str]]:
    """Every module of ours and the modules it imports (third-party and stdlib included; filter with _is_ours).

    Relative imports are resolved, and ``from pkg import name`` counts as importing ``pkg.name`` when that is one
    of our modules (else ``pkg``).
    """
    paths = {_module_name(p): p for top in OURS for p in sorted((ROOT / top).rglob("*.py"))}
    graph: dict[str, set[str]] = {}
    for module, path in paths.items():
        package = module if path.name == "__init__.py" else module.rpartition(".")[0]
        imported: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
            if isinstance(node, ast.Import):
                imported.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1])
                    base = ".".join(filter(None, (base, node.module)))
                else:
                    base = node.module or ""
                for alias in node.names:
                    sub = f"{base}.{alias.name}"
                    imported.add(sub if sub in paths else base)
        imported.discard(module)
        imported.discard("__future__")
        graph[module] = imported
    return graph


GRAPH = import_graph()
OUR_GRAPH = {module: {i for i in imported if _is_ours(i)} for module, imported in GRAPH.items()}


def package_of(module: str) -> str:
    """The package a module ranks by: ``devices.events``, ``devices``, ``puppet.<x>`` or ``puppet``."""
    parts = module.split(".")
    if parts[0] == "devices":
        return "devices.events" if parts[:2] == ["devices", "events"] else "devices"
    return ".".join(parts[:2])


def _edges(edges: list[tuple[str, str]]) -> str:
    """One ``a -> b`` per line, for failure messages."""
    return "\n".join(f"  {a} -> {b}" for a, b in sorted(edges))


def _strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of ``graph`` (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            components.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return components


def _cycle_through(start: str, members: set[str], graph: dict[str, set[str]]) -> list[str]:
    """A shortest import cycle from ``start`` back to itself inside one strongly connected component."""
    paths = {w: [start, w] for w in sorted(graph[start] & members)}
    queue = list(paths)
    while start not in paths:
        v = queue.pop(0)
        for w in sorted(graph[v] & members):
            if w not in paths:
                paths[w] = [*paths[v], w]
                queue.append(w)
    return paths[start]


def test_graph_is_read():
    """The walk finds the packages it is meant to check (guards against a silently empty graph)."""
    assert {"puppet.cli.main", ENGINE, "devices.sim"} <= set(GRAPH)


def test_no_import_cycles():
    """No group of our modules imports each other round in a circle."""
    graph = {m: {i for i in imported if i in OUR_GRAPH} for m, imported in OUR_GRAPH.items()}
    cycles = [c for c in _strongly_connected(graph) if len(c) > 1]
    report = []
    for members in cycles:
        edges = [(a, b) for a in members for b in graph[a] if b in members]
        example = " -> ".join(_cycle_through(members[0], set(members), graph))
        report.append(f"cycle among {', '.join(members)}:\n  e.g. {example}\n{_edges(edges)}")
    assert not cycles, "import cycles:\n" + "\n".join(report)


def test_every_module_has_a_rank():
    """Every module of ours, and every module of ours that is imported, belongs to a package in RANKS."""
    missing = sorted({m for m in OUR_GRAPH if package_of(m) not in RANKS})
    missing_targets = sorted(
        (a, b) for a, imported in OUR_GRAPH.items() for b in imported if package_of(b) not in RANKS
    )
    assert not missing and not missing_targets, (
        "modules whose package has no rank (add it to the table RANKS):\n"
        + "\n".join(f"  {m} (package {package_of(m)})" for m in missing)
        + ("\nimported by:\n" + _edges(missing_targets) if missing_targets else "")
    )


def test_imports_point_down_the_data_path():
    """A module imports only its own package or a package of lower rank (the leaf helpers may share rank 0)."""
    wrong = []
    for a, imported in OUR_GRAPH.items():
        for b in imported:
            pa, pb = package_of(a), package_of(b)
            if pa == pb or pa not in RANKS or pb not in RANKS:
                continue  # own package; an unranked package is test_every_module_has_a_rank's failure
            if RANKS[pb] < RANKS[pa] or RANKS[pa] == RANKS[pb] == LEAF_RANK:
                continue
            wrong.append((f"{a} [{pa}, rank {RANKS[pa]}]", f"{b} [{pb}, rank {RANKS[pb]}]"))
    assert not wrong, "imports up the data path (or sideways, between packages of equal rank):\n" + _edges(wrong)


def test_only_cli_imports_cli():
    """Nothing outside ``puppet.cli`` imports ``puppet.cli``: the command line is the top of the tree."""
    wrong = [
        (a, b)
        for a, imported in OUR_GRAPH.items()
        for b in imported
        if package_of(b) == "puppet.cli" and package_of(a) != "puppet.cli"
    ]
    assert not wrong, "imports of puppet.cli from outside it:\n" + _edges(wrong)


def test_nothing_below_the_studio_imports_it():
    """Only ``puppet.studio`` itself and the packages above it (the CLI) import ``puppet.studio``."""
    studio = RANKS["puppet.studio"]
    wrong = [
        (a, b)
        for a, imported in OUR_GRAPH.items()
        for b in imported
        if package_of(b) == "puppet.studio" and RANKS.get(package_of(a), 0) < studio
    ]
    assert not wrong, "imports of puppet.studio from below it:\n" + _edges(wrong)


def test_engine_imports_no_gl_or_device_module():
    """The engine stays headless and deterministic: no GL, pygame or device library, and of ``devices`` only the
    event contract ``devices.events``."""
    assert ENGINE in GRAPH, f"{ENGINE} not found under {ROOT / 'puppet'}"
    wrong = sorted(
        name
        for name in GRAPH[ENGINE]
        if name.split(".")[0] in ENGINE_FORBIDDEN
        or (name.split(".")[0] == "devices" and package_of(name) != "devices.events")
    )
    assert not wrong, f"{ENGINE} imports:\n" + "\n".join(f"  {ENGINE} -> {name}" for name in wrong)
