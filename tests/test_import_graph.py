"""The import graph of orca_ctrl, drivers and sim_plant is acyclic, between and inside the
packages, counting every import statement (also those inside functions: a cycle broken only
by importing late is still a cycle of responsibilities)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("orca_ctrl", "drivers", "sim_plant")


def modules(root: Path = ROOT) -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for f in (root / pkg).rglob("*.py"):
            rel = f.relative_to(root).with_suffix("")
            out[".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)] = f
    return out


def import_graph(mods: dict[str, Path]) -> dict[str, set[str]]:
    """module -> the modules of the three packages it imports (anywhere in its source)."""

    def resolve(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    edges: dict[str, set[str]] = {m: set() for m in mods}
    for m, f in mods.items():
        pkg = m if f.name == "__init__.py" else m.rpartition(".")[0]
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                    base = ".".join(parts + ([base] if base else []))
                targets = [base] + [f"{base}.{a.name}" for a in node.names]
            else:
                continue
            for t in targets:
                r = resolve(t)
                if r is not None and r != m:
                    edges[m].add(r)
    return edges


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on, stack, out = set(), [], []
    counter = 0
    for root in edges:
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(edges.get(w, ())))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    x = stack.pop()
                    on.discard(x)
                    comp.append(x)
                    if x == v:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


def test_the_three_packages_import_without_a_cycle():
    mods = modules()
    assert {"orca_ctrl.runtime.loop", "orca_ctrl.runtime.service", "drivers.interface", "sim_plant.rig"} <= set(mods)
    edges = import_graph(mods)
    # the graph is the real one: the edges the layout rests on are seen
    assert "orca_ctrl.runtime.records" in edges["orca_ctrl.runtime.telemetry"]
    assert "orca_ctrl.runtime.service" in edges["orca_ctrl.scenes.wire_track"]
    assert "orca_ctrl.scenes.wire_track" in edges["orca_ctrl.protocols"]
    assert cycles(edges) == []
    # drivers and sim_plant never import the service (layering)
    for m, targets in edges.items():
        if not m.startswith("orca_ctrl"):
            assert not any(t.startswith("orca_ctrl") for t in targets), (m, targets)


def test_the_cycle_finder_finds_cycles(tmp_path):
    """The checker on a tree with a late (function-level) import closing a cycle."""
    for pkg in PACKAGES:
        (tmp_path / pkg).mkdir()
        (tmp_path / pkg / "__init__.py").write_text("")
    (tmp_path / "orca_ctrl" / "a.py").write_text("from orca_ctrl import b\n")
    (tmp_path / "orca_ctrl" / "b.py").write_text("def f():\n    from .a import x\n")
    (tmp_path / "orca_ctrl" / "c.py").write_text("import orca_ctrl.a\n")
    edges = import_graph(modules(tmp_path))
    assert cycles(edges) == [["orca_ctrl.a", "orca_ctrl.b"]]
