"""The layers stay as designed: dependencies point one way, no import cycles, no node
imports the command line.

Imports are read from the source (``ast``), every import statement counted, also those
inside functions, so a cycle hidden behind a lazy import is found too.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: Packages in dependency order: each may import only those before it.
PACKAGES = ('modular_vtol_model', 'modular_vtol_allocator', 'modular_vtol_sim')
#: The command line, which nothing below it may import.
CLI = 'modular_vtol_sim.cli'


def module_files() -> dict[str, Path]:
    """Dotted module name -> source file, for the three packages."""
    modules = {}
    for package in PACKAGES:
        root = REPO / 'src' / package
        for path in sorted((root / package).rglob('*.py')):
            parts = list(path.relative_to(root).with_suffix('').parts)
            if parts[-1] == '__init__':
                parts.pop()
            modules['.'.join(parts)] = path
    return modules


MODULES = module_files()


def imported_modules(name: str, path: Path) -> Iterator[str]:
    """The project modules ``name`` imports (the module itself, or the module a name
    is imported from when that name is no submodule)."""
    package = name if path.name == '__init__.py' else name.rpartition('.')[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                anchor = package.split('.')
                anchor = anchor[: len(anchor) - node.level + 1]
                base = '.'.join([*anchor, base] if base else anchor)
            targets = [f'{base}.{alias.name}' if f'{base}.{alias.name}' in MODULES else base for alias in node.names]
        else:
            continue
        for target in targets:
            while target and target not in MODULES:
                target = target.rpartition('.')[0]
            if target and target != name:
                yield target


GRAPH = {name: set(imported_modules(name, path)) for name, path in MODULES.items()}


def strongly_connected_components(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's algorithm, iterative: the components of more than one module are cycles."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    components = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            for child in children:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                    break
                if child in on_stack:
                    low[node] = min(low[node], index[child])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.append(member)
                        if member == node:
                            break
                    components.append(component)
    return components


def test_the_graph_reader_sees_real_imports():
    assert 'modular_vtol_model.model.config' in GRAPH['modular_vtol_model']
    assert 'modular_vtol_allocator.allocation.allocator' in GRAPH['modular_vtol_allocator.ros.allocator_node']


def test_cycle_finder_finds_a_cycle():
    graph = {'a': {'b'}, 'b': {'c'}, 'c': {'a'}, 'd': {'a'}}
    assert sorted(map(sorted, (c for c in strongly_connected_components(graph) if len(c) > 1))) == [['a', 'b', 'c']]


def test_no_import_cycles():
    cycles = [sorted(c) for c in strongly_connected_components(GRAPH) if len(c) > 1]
    assert cycles == []


@pytest.mark.parametrize('position', range(len(PACKAGES)))
def test_dependencies_point_one_way(position):
    package = PACKAGES[position]
    later = PACKAGES[position + 1 :]
    wrong = sorted(
        f'{name} -> {target}'
        for name, targets in GRAPH.items()
        if name.split('.')[0] == package
        for target in targets
        if target.split('.')[0] in later
    )
    assert wrong == []


def test_nothing_below_the_command_line_imports_it():
    wrong = sorted(
        f'{name} -> {target}'
        for name, targets in GRAPH.items()
        if not (name == CLI or name.startswith(CLI + '.'))
        for target in targets
        if target == CLI or target.startswith(CLI + '.')
    )
    assert wrong == []
