"""Print which subpackages of handteach import which, and any cycles among them.

    uv run python docs/import_graph.py

Edges count module-level and function-level imports alike (import-linter's view, via grimp).
"""

from __future__ import annotations

import itertools

import grimp


def subpackage(module: str) -> str:
    parts = module.split(".")
    return ".".join(parts[:2]) if len(parts) > 1 else module


def main() -> None:
    graph = grimp.build_graph("handteach")
    edges: dict[tuple[str, str], int] = {}
    for importer in graph.modules:
        for imported in graph.find_modules_directly_imported_by(importer):
            a, b = subpackage(importer), subpackage(imported)
            if a != b and b.startswith("handteach.") and a.startswith("handteach."):
                edges[(a, b)] = edges.get((a, b), 0) + 1
    packages = sorted({p for edge in edges for p in edge})
    for a in packages:
        targets = sorted(b for (x, b) in edges if x == a)
        print(f"{a.removeprefix('handteach.'):14s} -> {', '.join(t.removeprefix('handteach.') for t in targets) or '-'}")
    cycles = [(a, b) for a, b in itertools.combinations(packages, 2) if (a, b) in edges and (b, a) in edges]
    reach = {p: {b for (x, b) in edges if x == p} for p in packages}
    changed = True
    while changed:   # transitive closure: a cycle may run through several packages
        changed = False
        for p in packages:
            extra = set().union(*(reach[q] for q in reach[p])) - reach[p]
            if extra:
                reach[p] |= extra
                changed = True
    in_cycle = sorted(p.removeprefix("handteach.") for p in packages if p in reach[p])
    print("cycles:", ", ".join(f"{a.removeprefix('handteach.')} <-> {b.removeprefix('handteach.')}" for a, b in cycles)
          or "none", "| packages on a cycle:", ", ".join(in_cycle) or "none")


if __name__ == "__main__":
    main()
