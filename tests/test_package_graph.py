"""Package boundaries (docs/design.md, Module boundaries), read from the source with ``ast``.

Nothing is imported: every ``import`` statement of every module of the five packages counts,
at module level or deferred inside a function, so a boundary cannot be crossed at run time
through an import the module-level graph does not show.
"""

from __future__ import annotations

import ast
import graphlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("plant", "flight_controller", "link", "telemetry", "drogue_hil")

#: the other packages each package may import (third-party and standard-library imports are free)
ALLOWED = {
    "plant": set(),
    "flight_controller": {"link"},  # it talks MAVLink: sample types and the wire
    "link": set(),
    "telemetry": {"link"},  # a sink: it decodes the link's frames and records them
    "drogue_hil": set(PACKAGES),  # the orchestration wires everything
}

#: the leaf modules every package may import: the one parameter mechanism (declaration, checking,
#: listing) and the compiled-kernel entry point, which import nothing of the project's (test below)
LEAVES = {"drogue_hil.schema", "drogue_hil.compiled"}

#: edges that break ALLOWED on purpose: (importing module, imported module or package) -> why
EXCEPTIONS = {
    # the plant process speaks the wire itself (drogue_hil hands it the plant side, which it does
    # not import); moving it out of plant would split the process from its loop
    ("plant.process", "link"): "the plant process's MAVLink/Zenoh I/O",
    # the sensor suite emits the link's sample types rather than a copy of them
    ("plant.sensors.channels", "link.samples"): "sensor samples are link.samples types",
    ("plant.sensors.suite", "link.samples"): "sensor samples are link.samples types",
    # the table generator's command line reads a profile (--profile) through the config loader,
    # deferred inside its main()
    ("plant.fins.generate_table", "drogue_hil.config"): "generate_table --profile",
    ("plant.fins.generate_table", "drogue_hil.fins_config"): "generate_table --profile",
}


def _module_files() -> dict[str, Path]:
    """Dotted module name -> source file, for every module of PACKAGES."""
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


MODULES = _module_files()


def imports_of(name: str, path: Path, modules=MODULES) -> list[tuple[str, int]]:
    """(imported module, line) of every import statement in the file, relative ones resolved.

    ``from X import y`` counts as an import of ``X.y`` when that is a module of ours, else of ``X``.
    """
    is_package = path.name == "__init__.py"
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_package else name.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            subs = [f"{target}.{a.name}" for a in node.names if f"{target}.{a.name}" in modules]
            out += [(sub, node.lineno) for sub in subs]
            if len(subs) < len(node.names):
                out.append((target, node.lineno))
    return out


def _within(target: str, prefix: str) -> bool:
    return target == prefix or target.startswith(prefix + ".")


@pytest.fixture(scope="module")
def edges() -> list[tuple[str, str, int]]:
    """(importing module, imported module, line) for every import of every module of PACKAGES."""
    return [(name, target, line) for name, path in MODULES.items() for target, line in imports_of(name, path)]


def test_the_scan_sees_the_known_imports(edges):
    """A scan that found nothing would pass every rule below: check it sees a module-level, a
    deferred (inside a function) and a relative import that are known to be there."""
    found = {(a, b) for a, b, _ in edges}
    assert ("flight_controller.process", "link.transport") in found          # module level
    assert ("drogue_hil.simulation", "flight_controller.runner") in found    # inside simulate()
    assert ("drogue_hil.simulation", "drogue_hil.assembly") in found         # relative
    assert ("drogue_hil.campaign.engine", "drogue_hil.campaign.stats") in found  # from . import stats
    assert all(sum(m.split(".")[0] == p for m in MODULES) >= 5 for p in PACKAGES)


def test_packages_import_only_what_they_may(edges):
    bad, used = [], set()
    for source, target, line in edges:
        src, dst = source.split(".")[0], target.split(".")[0]
        if dst not in PACKAGES or dst == src or dst in ALLOWED[src] or target in LEAVES:
            continue
        why = [key for key in EXCEPTIONS if key[0] == source and _within(target, key[1])]
        if why:
            used.update(why)
        else:
            bad.append(f"{MODULES[source].relative_to(ROOT)}:{line}: {source} imports {target}")
    assert not bad, "imports across a package boundary (docs/design.md, Module boundaries):\n" + "\n".join(bad)
    assert used == set(EXCEPTIONS), f"exceptions no longer needed, remove them: {sorted(set(EXCEPTIONS) - used)}"


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """A cycle of ``graph`` (node -> the nodes it imports) as [a, b, ..., a], a importing b; or None."""
    try:
        tuple(graphlib.TopologicalSorter(graph).static_order())
    except graphlib.CycleError as exc:
        # graphlib lists each node before the one that depends on it (its importer)
        return exc.args[1][::-1]
    return None


def test_the_cycle_check_finds_a_cycle():
    cycle = _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}})
    assert cycle[0] == cycle[-1] and {(x, y) for x, y in zip(cycle, cycle[1:])} <= {("a", "b"), ("b", "c"), ("c", "a")}
    assert _cycle({"a": {"b"}, "b": {"c"}, "d": {"a", "c"}}) is None


def test_drogue_hil_module_graph_has_no_cycle(edges):
    """Deferred imports count: a cycle dodged by an import inside a function is still a cycle.

    An import of a submodule runs its parent package's ``__init__`` first; that implicit edge is
    Python's, not the code's, and is left out.
    """
    graph = {name: set() for name in MODULES if name.split(".")[0] == "drogue_hil"}
    lines = {}
    for source, target, line in edges:
        if source in graph:
            while target and target not in MODULES:
                target = target.rpartition(".")[0]  # `from drogue_hil.x import name`: module drogue_hil.x
            if target in graph and target != source:
                graph[source].add(target)
                lines.setdefault((source, target), line)
    cycle = _cycle(graph)
    assert cycle is None, "import cycle in drogue_hil: " + " -> ".join(cycle) + "\n" + "\n".join(
        f"  {MODULES[a].relative_to(ROOT)}:{lines[(a, b)]}: imports {b}" for a, b in zip(cycle[:-1], cycle[1:]))


def test_the_leaf_modules_import_nothing_of_the_project(edges):
    """``drogue_hil.schema`` is imported by the plant and the flight controller: it must stay a leaf
    (its package's ``__init__`` included), or the boundaries above would hold only on paper."""
    for leaf in LEAVES | {"drogue_hil"}:
        ours = [(t, line) for s, t, line in edges if s == leaf and t.split(".")[0] in PACKAGES]
        assert not ours, f"{leaf} imports {ours}"
    users = {s.split(".")[0] for s, t, _ in edges if t in LEAVES}
    assert {"plant", "flight_controller"} <= users  # the scan sees the leaf being used
