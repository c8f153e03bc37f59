"""The layout docs/development.md, "Architecture", describes, checked on the imports.

Data flows one way; a module may import only from its own layer or the layers below
(docs/development.md, Architecture)::

    base (errors, config, cycle, fileio, batching, parallel, distributed)
      < signals (the record type, the ISO band)
      < model, measurement (make signals: simulated, read from files)
      < inference (judge signals)
      < reports (lay judgements out, write files)
      < jobs (compose the above: the Python API)
      < cli

(the package's ``__init__`` is the exception: a facade that serves the jobs lazily),
and no module keeps mutable state at module level (caches, registries), so what a
worker computes depends only on its arguments.
"""

from __future__ import annotations

import ast
from pathlib import Path

import enginehealth

PACKAGE = Path(enginehealth.__file__).resolve().parent

LAYERS: dict[str, int] = {
    "__init__": 0, "errors": 0, "config": 0, "cycle": 0, "fileio": 0, "parallel": 0,
    "distributed": 0, "batching": 0,
    "signals": 1, "model": 2, "measurement": 2, "inference": 3, "calibration": 3, "reports": 4,
    "jobs": 5,
    "cli": 6, "__main__": 7,
}


def _part(module: str) -> str:
    """``enginehealth.model.simulate`` -> ``model``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
            if node.module == "enginehealth":  # from enginehealth import cycle, COMPONENTS
                names = [f"enginehealth.{a.name}" for a in node.names
                         if f"enginehealth.{a.name}".split(".")[1] in LAYERS]
            out += [(node.lineno, n) for n in names if n.startswith("enginehealth")]
        elif isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names
                    if a.name.startswith("enginehealth")]
    return out


def upward_imports(root: Path = PACKAGE) -> list[str]:
    """``path:line: layer -> layer`` for every import of a higher layer."""
    found = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root.parent).with_suffix("")
        here = _part(".".join(rel.parts))
        if rel.parts == (root.name, "__init__"):
            continue  # the facade: serves the jobs lazily (from enginehealth import report)
        for line, module in _imports(path):
            there = _part(module)
            if there not in LAYERS:
                found.append(f"{rel}:{line}: unknown part {there!r} (add it to LAYERS)")
            elif LAYERS[there] > LAYERS[here]:
                found.append(f"{rel}:{line}: {here} imports {module} ({there})")
    return found


def test_every_part_of_the_package_has_a_layer():
    parts = {p.stem if p.is_file() else p.name for p in PACKAGE.iterdir()
             if (p.suffix == ".py" or (p.is_dir() and (p / "__init__.py").exists()))}
    assert parts == set(LAYERS)


def test_data_flows_one_way():
    offenders = upward_imports()
    assert not offenders, "imports against the data flow:\n" + "\n".join(offenders)


def test_the_scan_sees_an_upward_import(tmp_path):
    pkg = tmp_path / "enginehealth"
    (pkg / "model").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "model" / "__init__.py").write_text("")
    (pkg / "model" / "x.py").write_text("from enginehealth.reports.tables import fmt\n"
                                        "from enginehealth.errors import InputError\n")
    assert upward_imports(pkg) == [
        "enginehealth/model/x:1: model imports enginehealth.reports.tables (reports)"]


_MUTATORS = {"append", "extend", "update", "add", "clear", "pop", "popitem", "setdefault",
             "insert", "remove", "discard"}


def module_state(root: Path = PACKAGE) -> list[str]:
    """Module-level names that are mutated from inside a function (caches, registries),
    and every ``global`` statement."""
    found = []
    for path in sorted(root.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        top = {t.id for node in tree.body if isinstance(node, ast.Assign | ast.AnnAssign)
               for t in (node.targets if isinstance(node, ast.Assign) else [node.target])
               if isinstance(t, ast.Name)}
        rel = path.relative_to(root.parent)
        for fn in [n for n in ast.walk(tree)
                   if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)]:
            for node in ast.walk(fn):
                if isinstance(node, ast.Global):
                    found.append(f"{rel}:{node.lineno}: global {', '.join(node.names)}")
                elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                      and node.func.attr in _MUTATORS and isinstance(node.func.value, ast.Name)
                      and node.func.value.id in top):
                    found.append(f"{rel}:{node.lineno}: {node.func.value.id}.{node.func.attr}()")
                elif isinstance(node, ast.Assign | ast.AugAssign):
                    targets = node.targets if isinstance(node, ast.Assign) else [node.target]
                    for t in targets:
                        if (isinstance(t, ast.Subscript) and isinstance(t.value, ast.Name)
                                and t.value.id in top):
                            found.append(f"{rel}:{node.lineno}: {t.value.id}[...] =")
    return found


def test_no_module_keeps_mutable_state():
    offenders = module_state()
    assert not offenders, "module-level state mutated at run time:\n" + "\n".join(offenders)


def test_the_state_scan_sees_a_cache(tmp_path):
    pkg = tmp_path / "enginehealth"
    pkg.mkdir()
    (pkg / "m.py").write_text("_CACHE = {}\n_SEEN = set()\nN = None\n"
                              "def get(k):\n    _CACHE[k] = 1\n    _SEEN.add(k)\n"
                              "def set_n():\n    global N\n    N = 2\n")
    assert module_state(pkg) == ["enginehealth/m.py:5: _CACHE[...] =",
                                 "enginehealth/m.py:6: _SEEN.add()",
                                 "enginehealth/m.py:8: global N"]
