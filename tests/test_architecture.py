"""The package's import graph against docs/architecture.md: no loop, and no import that runs up its layers.

Every ``import`` and ``from ... import`` of an ``irlx`` module counts, at the top of a file
or inside a function (a lazy import still ties the two modules together).
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "irlx"
LAYERS_DOC = ROOT / "docs" / "architecture.md"


def modules() -> dict[str, Path]:
    """Every module of the package by dotted name (a package by its ``__init__``)."""
    found = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        found[".".join(parts)] = path
    return found


def _owner(name: str, known: dict[str, Path]) -> str | None:
    """The module that ``name`` (a module, or a name inside one) resolves to."""
    while name and name not in known:
        name = name.rpartition(".")[0]
    return name or None


def imports(source: str, known: dict[str, Path]) -> set[str]:
    """The irlx modules a file's code imports, wherever in the file the import stands."""
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            # ``from irlx.a import b`` imports module irlx.a.b when there is one, else irlx.a
            names = [f"{node.module}.{alias.name}" if f"{node.module}.{alias.name}" in known else node.module
                     for alias in node.names]
        else:
            continue
        found |= {owner for name in names if name == "irlx" or name.startswith("irlx.")
                  if (owner := _owner(name, known)) is not None}
    return found


def graph() -> dict[str, set[str]]:
    known = modules()
    return {name: imports(path.read_text(encoding="utf-8"), known) - {name} for name, path in known.items()}


def layers() -> dict[str, int]:
    """The layer of each module or package docs/architecture.md's table names."""
    table = {}
    for line in LAYERS_DOC.read_text(encoding="utf-8").splitlines():
        row = re.match(r"\| (\d+) \| (.+?) \|", line)
        if row:
            for name in re.findall(r"`(irlx[\w.]*)`", row.group(2)):
                assert name not in table, f"{name} stands in two layers of {LAYERS_DOC.name}"
                table[name] = int(row.group(1))
    return table


def layer_of(module: str, table: dict[str, int]) -> int | None:
    """The row that names the module or its nearest package (the root ``irlx`` only by its own name)."""
    name = module
    while name:
        if name in table and (name != "irlx" or module == "irlx"):
            return table[name]
        name = name.rpartition(".")[0]
    return None


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected set of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for other in sorted(edges.get(node, ())):
            if other not in index:
                visit(other)
                low[node] = min(low[node], low[other])
            elif other in on_stack:
                low[node] = min(low[node], index[other])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(edges):
        if node not in index:
            visit(node)
    return found


def test_the_package_has_no_import_loop() -> None:
    assert cycles(graph()) == []


def test_every_module_has_a_layer() -> None:
    table = layers()
    assert [m for m in modules() if layer_of(m, table) is None] == []


def test_no_import_runs_up_the_layers() -> None:
    table = layers()
    upward = [f"{module} (layer {layer_of(module, table)}) imports {other} (layer {layer_of(other, table)})"
              for module, targets in sorted(graph().items()) for other in sorted(targets)
              if (layer_of(other, table) or 0) > (layer_of(module, table) or 0)]
    assert upward == []


def test_the_table_names_only_modules_that_exist() -> None:
    assert sorted(set(layers()) - set(modules())) == []


# ---- the checks themselves, on graphs made by hand --------------------------------------------------
def test_a_loop_of_three_is_found_and_a_chain_is_not() -> None:
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


@pytest.mark.parametrize(("source", "expected"), [
    ("import irlx.model", {"irlx.model"}),
    ("from irlx.planning import optimal_policy", {"irlx.planning"}),
    ("from irlx.planning import certified", {"irlx.planning.certified"}),
    ("def f():\n    from irlx.store.files import make_folder\n", {"irlx.store.files"}),
    ("import numpy\nfrom irlx_other import x", set()),
])
def test_imports_are_read_wherever_they_stand(source: str, expected: set[str]) -> None:
    assert imports(source, modules()) == expected


def test_a_row_covers_its_package_but_the_root_only_itself() -> None:
    table = {"irlx": 1, "irlx.planning": 2}
    assert layer_of("irlx.planning.certified", table) == 2
    assert layer_of("irlx", table) == 1
    assert layer_of("irlx.cli", table) is None
