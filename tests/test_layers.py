"""The layers of README's Layout section hold: every import of every module of ``readers/``
and ``bgrerun/`` (parsed with ``ast``: top-level, inside functions, under ``TYPE_CHECKING``)
goes to its own layer or a lower one, and no modules import each other in a circle."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: Lowest first. A module may import its own layer and the layers below it.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("readers",),
    ("bgrerun.errors",),
    ("bgrerun.core",),
    ("bgrerun", "bgrerun.options", "bgrerun.api", "bgrerun.outputs", "bgrerun.messages",
     "bgrerun.fdguard"),
    ("bgrerun.report", "bgrerun.annotate", "bgrerun.synth"),
    ("bgrerun.batch",),
    ("bgrerun.cli",),
)

#: Packages of one layer that must not import each other.
INDEPENDENT = frozenset({"bgrerun.report", "bgrerun.annotate", "bgrerun.synth"})


def _modules() -> dict[str, Path]:
    mods: dict[str, Path] = {}
    for pkg in ("bgrerun", "readers"):
        for p in (ROOT / pkg).rglob("*.py"):
            parts = list(p.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join(parts)] = p
    return mods


MODULES = _modules()


def _unit(module: str) -> str:
    """The layer unit a module belongs to: ``readers``, ``bgrerun`` (the package itself) or
    ``bgrerun.<name>``."""
    parts = module.split(".")
    if parts[0] == "readers" or len(parts) == 1:
        return parts[0]
    return ".".join(parts[:2])


LEVEL = {unit: i for i, units in enumerate(LAYERS) for unit in units}


def _resolve(name: str) -> str | None:
    """The project module ``name`` (a module, or a name inside one) is, else ``None``."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def imports_of(module: str) -> list[tuple[int, str]]:
    """``(line, imported module)`` for every project module ``module`` imports."""
    tree = ast.parse(MODULES[module].read_text(), filename=str(MODULES[module]))
    package = module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]
    out: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*up, base] if base else up)
            names = [f"{base}.{a.name}" for a in node.names]
        for name in names:
            if name.split(".")[0] not in ("bgrerun", "readers"):
                continue
            target = _resolve(name)
            if target is not None and target != module:
                out.append((node.lineno, target))
    return out


GRAPH = {m: imports_of(m) for m in MODULES}


def test_every_unit_has_a_layer() -> None:
    assert sorted({_unit(m) for m in MODULES} - set(LEVEL)) == []


def upward_imports(graph: dict[str, list[tuple[int, str]]]) -> list[str]:
    """``module:line: imports target`` for each import of a higher layer or of an
    independent sibling."""
    upward = []
    for module, imported in graph.items():
        mine = _unit(module)
        for line, target in imported:
            theirs = _unit(target)
            if LEVEL[theirs] > LEVEL[mine] or (
                    theirs != mine and {mine, theirs} <= INDEPENDENT):
                upward.append(f"{module}:{line}: imports {target}")
    return upward


def test_no_module_imports_a_higher_layer() -> None:
    assert upward_imports(GRAPH) == []


def test_the_layer_check_finds_upward_imports() -> None:
    graph = {"readers.records": [(3, "bgrerun.core.scorer")],
             "bgrerun.core.scorer": [(5, "bgrerun.messages"), (6, "readers.records")],
             "bgrerun.report.log": [(7, "bgrerun.synth.scene")],
             "bgrerun.cli.main": [(9, "bgrerun.batch.run")]}
    assert upward_imports(graph) == [
        "readers.records:3: imports bgrerun.core.scorer",
        "bgrerun.core.scorer:5: imports bgrerun.messages",
        "bgrerun.report.log:7: imports bgrerun.synth.scene",
    ]


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_no_import_circle() -> None:
    graph = {m: {t for _, t in imported} for m, imported in GRAPH.items()}
    assert _cycles(graph) == []


@pytest.mark.parametrize(("graph", "circle"), [
    ({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}, [["a", "b", "c"]]),
    ({"a": {"b"}, "b": set()}, []),
])
def test_the_circle_finder_finds_circles(graph: dict[str, set[str]],
                                         circle: list[list[str]]) -> None:
    assert _cycles(graph) == circle


def test_lazy_and_type_checking_imports_are_seen() -> None:
    """Imports inside functions (the batch's worker plumbing imports the worker on use) and
    under ``TYPE_CHECKING`` (the package's lazy re-exports) are in the graph."""
    assert "bgrerun.batch.worker" in {t for _, t in GRAPH["bgrerun.batch.pool"]}
    assert "bgrerun.core.analysis" in {t for _, t in GRAPH["bgrerun"]}
