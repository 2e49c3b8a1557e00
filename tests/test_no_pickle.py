"""Run folders hold no pickles: no module of ``src/dynhair`` imports ``pickle`` or
``joblib`` (or ``cloudpickle`` / ``dill``), so reading a run folder from a shared disk runs no
code it holds; every ``np.load`` passes ``allow_pickle=False``."""

import ast
from pathlib import Path

import dynhair

ROOT = Path(dynhair.__file__).resolve().parent
_UNSAFE = {"pickle", "cPickle", "_pickle", "joblib", "cloudpickle", "dill", "shelve"}


def _imported(tree) -> list[tuple[str, int]]:
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name.split(".")[0], node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.module.split(".")[0], node.lineno))
    return out


def test_no_module_imports_pickle_or_joblib():
    bad = [f"{p.relative_to(ROOT)}:{line} imports {name}"
           for p in sorted(ROOT.rglob("*.py"))
           for name, line in _imported(ast.parse(p.read_text(), str(p))) if name in _UNSAFE]
    assert not bad, bad


def test_every_np_load_refuses_pickles():
    bad = []
    for p in sorted(ROOT.rglob("*.py")):
        for node in ast.walk(ast.parse(p.read_text(), str(p))):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr == "load" and isinstance(node.func.value, ast.Name)
                    and node.func.value.id == "np"):
                kw = {k.arg: k.value for k in node.keywords}
                if "allow_pickle" in kw and not (isinstance(kw["allow_pickle"], ast.Constant)
                                                 and kw["allow_pickle"].value is False):
                    bad.append(f"{p.relative_to(ROOT)}:{node.lineno} allow_pickle not False")
    assert not bad, bad
