"""The house rules of ``src/dynhair``: which package may import which, and no import loops.

Every ``import`` / ``from ... import`` in every module is parsed with :mod:`ast` — at module
level *and* inside functions (a function-level import hides a loop from Python, not from
this test) — and checked against the floors below (bottom up; nothing imports upward):

0. ``capture``, ``strands``: the input contract and the strand containers;
1. ``geometry``: projection with the one camera model, rasterising, visibility;
2. the algorithms: ``orient``, ``preprocess``, ``motion`` (§4.1), ``predict`` (§4.2),
   ``static`` (§3), ``spacetime`` (§5), ``export``, ``calibrate`` (the rig, from a board);
3. ``synth`` (synthetic captures), ``newcapture`` (a capture folder from a real rig's videos,
   calibration and the template head, which is synth's mannequin), then ``evaluate``
   (metrics; may use synth's stand-ins), ``figures`` (pictures);
   ``pipeline`` (the framework: it knows the capture, nothing else);
4. ``stages``: the stage adapters, the only place besides ``cli`` that imports ``pipeline``;
5. ``bench`` (and its §3 and §5 sections, ``bench_static`` and ``bench_strands``), ``report``,
   ``cli``.

``report`` only reads what stages and evaluations wrote: it imports no algorithm.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import dynhair

ROOT = Path(dynhair.__file__).resolve().parent

_BASE = {"capture", "strands", "geometry"}
_ALGORITHMS = {"orient", "preprocess", "motion", "predict", "static", "spacetime", "export",
               "calibrate"}

# package (or top-level module) of dynhair → the packages it may import
ALLOWED: dict[str, set[str]] = {
    "__init__": set(),
    "capture": set(),
    "strands": set(),
    "geometry": {"capture", "strands"},
    "orient": _BASE,
    "export": _BASE,
    "calibrate": {"capture"},
    "preprocess": _BASE | {"orient"},
    "motion": _BASE | {"orient"},
    "predict": _BASE | {"orient", "motion"},
    "static": _BASE | {"orient", "preprocess", "motion"},
    # §5 writes its output through the strand store
    "spacetime": _BASE | {"orient", "preprocess", "motion", "predict", "static", "export"},
    "synth": _BASE | _ALGORITHMS,
    "newcapture": _BASE | _ALGORITHMS | {"synth"},
    # evaluate sits just above synth: ceilings are scored on synthetic stand-ins
    # (e.g. §5 grown from GT ribbons); synth never imports evaluate
    "evaluate": _BASE | _ALGORITHMS | {"synth"},
    "figures": _BASE | _ALGORITHMS,
    "pipeline": {"capture"},
    "stages": _BASE | _ALGORITHMS | {"synth", "evaluate", "figures", "pipeline"},
    "bench": _BASE | _ALGORITHMS | {"synth", "evaluate", "figures", "stages", "bench_strands",
                                    "bench_static", "bench_calibration"},
    "bench_calibration": _BASE | _ALGORITHMS | {"synth"},
    "bench_static": _BASE | _ALGORITHMS | {"synth", "evaluate", "figures", "stages"},
    "bench_strands": _BASE | _ALGORITHMS | {"synth", "evaluate", "figures", "stages"},
    "report": {"capture", "strands", "stages"},
    "cli": _BASE | _ALGORITHMS | {"synth", "newcapture", "evaluate", "figures", "pipeline", "stages",
                                   "bench", "report"},
}


def _module_name(path: Path) -> str:
    parts = ("dynhair", *path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def _imports(name: str, path: Path, modules) -> list[tuple[str, int, bool]]:
    """``(imported dynhair module, line, at module level)`` for every import in the file.

    ``from pkg import name`` counts as an import of ``pkg.name`` when that is a module, else
    of ``pkg``; relative imports are resolved against the file's package."""
    tree = ast.parse(path.read_text(), str(path))
    top = {id(n) for n in tree.body}
    # imports in the module body, including under if/try at module level
    for node in tree.body:
        if isinstance(node, (ast.If, ast.Try)):
            top |= {id(n) for n in ast.walk(node)}
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in modules else mod
                       for a in node.names]
        else:
            continue
        for t in targets:
            if t == "dynhair" or t.startswith("dynhair."):
                while t not in modules and "." in t:   # dynhair.a.b.attr → dynhair.a.b
                    t = t.rpartition(".")[0]
                out.append((t, node.lineno, id(node) in top))
    return out


def _package(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _graph():
    modules = _modules()
    edges = {m: _imports(m, p, modules) for m, p in modules.items()}
    return modules, edges


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan, iterative)."""
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter[0]
        counter[0] += 1
        stack.append(start)
        on.add(start)
        while work:
            node, it = work[-1]
            nxt = next(it, None)
            if nxt is not None:
                if nxt not in index:
                    index[nxt] = low[nxt] = counter[0]
                    counter[0] += 1
                    stack.append(nxt)
                    on.add(nxt)
                    work.append((nxt, iter(sorted(graph.get(nxt, ())))))
                elif nxt in on:
                    low[node] = min(low[node], index[nxt])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    n = stack.pop()
                    on.discard(n)
                    comp.append(n)
                    if n == node:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


def test_every_package_has_a_floor():
    modules, _ = _graph()
    unknown = sorted({_package(m) for m in modules} - set(ALLOWED))
    assert not unknown, (f"dynhair packages/modules without a floor in tests/test_layering.py: "
                         f"{unknown}; put them in a package of the layout (docs/DESIGN.md) or "
                         "add them to ALLOWED")


def test_imports_follow_the_floors():
    modules, edges = _graph()
    bad = []
    for m, imps in edges.items():
        src = _package(m)
        for target, line, _ in imps:
            dst = _package(target)
            if dst != src and dst not in ALLOWED.get(src, set()):
                bad.append(f"{modules[m].relative_to(ROOT.parent)}:{line}: {src} imports {target}")
    assert not bad, "imports against the floors:\n" + "\n".join(sorted(set(bad)))


def test_no_module_import_loops():
    """No loop among modules, counting imports inside functions too (an import of a
    package's ``__init__`` from inside that package is not counted: ``__init__`` re-exports
    its submodules)."""
    _, edges = _graph()
    graph = defaultdict(set)
    for m, imps in edges.items():
        graph[m]
        for target, _, _ in imps:
            if target != m and not (m.startswith(target + ".")):
                graph[m].add(target)
    cycles = _cycles(graph)
    assert not cycles, "module import loops:\n" + "\n".join(" ↔ ".join(c) for c in cycles)


def test_no_package_import_loops():
    _, edges = _graph()
    graph = defaultdict(set)
    for m, imps in edges.items():
        graph[_package(m)]
        for target, _, _ in imps:
            if _package(target) != _package(m):
                graph[_package(m)].add(_package(target))
    cycles = _cycles(graph)
    assert not cycles, "package import loops:\n" + "\n".join(" ↔ ".join(c) for c in cycles)


def test_the_checker_sees_function_level_imports(tmp_path):
    """The parser must count an import inside a function (where loops hide)."""
    f = tmp_path / "mod.py"
    f.write_text("import os\n\ndef f():\n    from dynhair.capture import camera\n")
    found = _imports("dynhair.capture.x", f, {"dynhair.capture", "dynhair.capture.camera"})
    assert found == [("dynhair.capture.camera", 4, False)]
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
