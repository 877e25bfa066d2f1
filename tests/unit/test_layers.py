"""The layout's imports run one way: every module imports only its own layer or layers below,
and no files import each other round a circle.

Bottom to top: the pure core (agent/core), the shared base (deploy/base), the simulator
(world/sim) and the radio, the process shells (agent, cloud, world), the launcher
(deploy/launch), the benches (deploy/bench), the fault suite (deploy/faults), the command
(deploy/cli.py).  An upward or sideways import between two layers fails here, naming the file.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LEVEL = {
    "core": 0, "base": 1, "sim": 2, "radio": 2, "agent": 3, "cloud": 3, "world": 3,
    "launch": 4, "bench": 5, "faults": 6, "cli": 7,
}  # fmt: skip


def layer(module: str) -> str | None:
    """The layer of a dotted module name of this project (None: not ours)."""
    parts = module.split(".")
    head, sub = parts[0], parts[1] if len(parts) > 1 else ""
    if head == "agent":
        return "core" if sub == "core" else "agent"
    if head == "world":
        return "sim" if sub == "sim" else "world"
    if head == "deploy":
        return sub if sub in ("base", "launch", "bench", "faults", "cli") else "base"
    return head if head in ("cloud", "radio") else None


def imports(path: Path) -> list[str]:
    out: list[str] = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append(node.module)
        elif isinstance(node, ast.Import):
            out += [a.name for a in node.names]
    return out


FILES = sorted(
    p for top in ("agent", "cloud", "world", "radio", "deploy") for p in (ROOT / top).rglob("*.py")
)


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_a_module_imports_only_its_layer_and_those_below(path: Path) -> None:
    mine = layer(".".join(path.relative_to(ROOT).with_suffix("").parts))
    assert mine is not None
    for name in imports(path):
        theirs = layer(name)
        if theirs is None or theirs == mine:
            continue
        assert LEVEL[theirs] < LEVEL[mine], (
            f"{path.relative_to(ROOT)} ({mine}) imports {name} ({theirs})"
        )


def test_the_rule_sees_an_upward_import() -> None:
    assert LEVEL[layer("deploy.launch.up")] > LEVEL[layer("deploy.base.wire")]
    assert layer("agent.core.rules") == "core" and layer("world.sim.fast") == "sim"


def module_of(path: Path) -> str:
    return ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import circles of ``graph`` (Tarjan's strongly connected components of > 1 file)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while (w := stack.pop()) != v:
                component.append(w)
            if component:
                found.append(sorted([v, *component]))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def imported_modules(path: Path, ours: set[str]) -> set[str]:
    """The project's modules ``path`` imports: ``from a import b`` is ``a.b`` if that is a
    module, else ``a``; a name that is not a module stands for the nearest package above."""
    names: list[str] = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names += [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names += [a.name for a in node.names]
    found = set()
    for name in names:
        while name and name not in ours:
            name = name.rpartition(".")[0]
        if name:
            found.add(name)
    return found - {module_of(path)}


def test_no_two_files_import_each_other_round_a_circle() -> None:
    ours = {module_of(p) for p in FILES}
    assert circles({module_of(p): imported_modules(p, ours) for p in FILES}) == []


def test_the_circle_finder_finds_a_circle() -> None:
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
