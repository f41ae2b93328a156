"""The house as a new reader measures it: structure, not speed.

    .venv/bin/python benchmarks/house_metrics.py [--room acquisition]

Prints, read from the source alone (nothing is imported or run):
- the import graph inside a room (every import, also those inside functions): its edges,
  how many are inside functions, its circles (strongly connected sets of modules);
- branches on the design kind or scan mode: comparisons with a design-kind or scan-mode
  string, ``.design`` / ``.scan`` compared with None, ``isinstance`` on a design class;
- functions with every parameter and the return annotated, per room;
- source lines over 120 characters;
- source modules no test file names (``tests/**/test_<module>.py``).
"""

from __future__ import annotations

import argparse
import ast
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ROOMS = ("processing", "drivers", "simulator", "calibration", "acquisition")
#: strings that name a design kind or a scan mode
KIND_STRINGS = {"uniform", "half-diff", "adaptive", "fly", "stop-and-go", "random"}
DESIGN_CLASSES = {"Design", "AdaptiveDesign", "HalfDiffDesign", "UniformDesign", "Scan", "FlyScan"}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def sources(room: str) -> list[Path]:
    return sorted(p for p in (ROOT / room).rglob("*.py"))


def imports(path: Path) -> list[tuple[str, bool]]:
    """(module imported, inside a function) for every import of ``path``, relative ones
    resolved; ``from pkg import name`` counts ``pkg.name`` when that is a module."""
    tree = ast.parse(path.read_text(), str(path))
    me = module_name(path)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    out: list[tuple[str, bool]] = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef))
            if isinstance(child, ast.Import):
                out.extend((a.name, in_function) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = package.split(".")
                    base = base[: len(base) - (child.level - 1)]
                    target = ".".join(base + ([child.module] if child.module else []))
                else:
                    target = child.module or ""
                out.append((target, in_function))
                out.extend((f"{target}.{a.name}", in_function) for a in child.names)
            visit(child, inner)

    visit(tree, False)
    return out


def import_graph(room: str) -> tuple[dict[str, set[str]], int]:
    """Module -> the room's modules it imports; and how many of those edges are inside functions."""
    modules = {module_name(p): p for p in sources(room)}
    graph: dict[str, set[str]] = defaultdict(set)
    inside: set[tuple[str, str]] = set()
    for name, path in modules.items():
        for target, in_function in imports(path):
            if target in modules and target != name and not name.startswith(target + "."):
                graph[name].add(target)
                if in_function:
                    inside.add((name, target))
        graph.setdefault(name, set())
    return graph, len(inside)


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected sets of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def strong(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                out.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            strong(v)
    return out


def _about_kinds(node: ast.AST) -> bool:
    """Whether an expression names a design or a scan (``campaign.design.kind``, ``scan``,
    ``row.design``, ``cfg.get("kind")``...): a kind string compared with it decides by kind;
    the same string beside a parametrization or a grid spacing does not."""
    text = ast.unparse(node).lower()
    return any(w in text for w in ("design", "kind", "scan", "mode"))


def kind_branches(path: Path) -> int:
    """Comparisons and isinstance tests that decide by design kind or scan mode."""
    n = 0
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Compare):
            sides = [node.left, *node.comparators]
            if not any(_about_kinds(s) for s in sides if not isinstance(s, ast.Constant)):
                continue
            strings = [s for s in sides if isinstance(s, ast.Constant) and s.value in KIND_STRINGS]
            tuples = [s for s in sides if isinstance(s, (ast.Tuple, ast.Set, ast.List))
                      and any(isinstance(e, ast.Constant) and e.value in KIND_STRINGS for e in s.elts)]
            none_test = (any(isinstance(s, ast.Attribute) and s.attr in ("design", "scan") for s in sides)
                         and any(isinstance(s, ast.Constant) and s.value is None for s in sides))
            n += bool(strings or tuples or none_test)
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "isinstance":
            names = {e.id for e in ast.walk(node.args[1]) if isinstance(e, ast.Name)} if len(node.args) > 1 else set()
            n += bool(names & DESIGN_CLASSES)
    return n


def annotated(path: Path) -> tuple[int, int]:
    """(fully annotated functions, functions) of a module (self/cls need none)."""
    full = total = 0
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            total += 1
            a = node.args
            params = [p for p in a.posonlyargs + a.args + a.kwonlyargs if p.arg not in ("self", "cls")]
            params += [p for p in (a.vararg, a.kwarg) if p is not None]
            full += all(p.annotation is not None for p in params) and node.returns is not None
    return full, total


def untested(room: str) -> list[str]:
    """The modules of ``room`` no test file names: tests/test_layout.py's rule, which the suite holds."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("test_layout", ROOT / "tests" / "test_layout.py")
    assert spec is not None and spec.loader is not None
    layout = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(layout)
    found: list[str] = layout.untested(room)
    return found


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--room", default="acquisition", help="the room whose import graph is drawn (default acquisition)")
    args = ap.parse_args()
    graph, inside = import_graph(args.room)
    edges = sum(len(v) for v in graph.values())
    found = circles(graph)
    print(f"import graph inside {args.room}/: {len(graph)} modules, {edges} edges, {inside} of them inside functions")
    print(f"circles: {len(found)}" + "".join(f"\n  {len(c)} modules: {', '.join(c)}" for c in found))
    in_circles = sum(1 for v, ws in graph.items() for w in ws if any(v in c and w in c for c in found))
    print(f"edges inside circles: {in_circles}")
    per_module: dict[str, int] = {}
    for room in ROOMS:
        for p in sources(room):
            k = kind_branches(p)
            if k:
                per_module[str(p.relative_to(ROOT))] = k
    print(f"branches on design kind / scan mode: {sum(per_module.values())} in {len(per_module)} modules")
    for name, k in sorted(per_module.items(), key=lambda kv: -kv[1]):
        print(f"  {k:3d}  {name}")
    for room in ROOMS:
        full = total = 0
        for p in sources(room):
            f, t = annotated(p)
            full, total = full + f, total + t
        print(f"fully annotated functions in {room}/: {full}/{total} ({100 * full / max(total, 1):.0f} %)")
    long_lines = sum(1 for room in ROOMS for p in sources(room) for line in p.read_text().splitlines()
                     if len(line) > 120)
    print(f"source lines over 120 characters: {long_lines}")
    missing = [m for room in ROOMS for m in untested(room)]
    print(f"source modules no test file names: {len(missing)}" + "".join(f"\n  {m}" for m in missing))


if __name__ == "__main__":
    main()
