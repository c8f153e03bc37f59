"""The layout docs/development.md, "Architecture", describes, checked on the imports.

Data flows one way; a module may import only from its own layer or the layers below
(docs/development.md, Architecture)::

    base (errors, config, cycle, fileio, batching, parallel, distributed)
      < signals (the record type, the ISO band, signal metrics)
      < model, measurement (make signals: simulated, read from files)
      < inference (judge signals)
      < reports (lay judgements out, write files)
      < jobs (compose the above: the Python API)
      < cli

(the package's ``__init__`` is the exception: a facade that serves the jobs lazily);
within a layer no modules import each other round a circle (function-local imports
count); and no module keeps mutable state at module level (caches, registries), so what
a worker computes depends only on its arguments.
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


def _module_name(path: Path, root: Path) -> str:
    """``<root>/model/simulate.py`` -> ``enginehealth.model.simulate`` (a package: its
    ``__init__`` is the package's own name)."""
    parts = path.relative_to(root.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph(root: Path = PACKAGE) -> dict[str, dict[str, int]]:
    """Module -> {imported module: first line}, from the AST, so function-local (lazy)
    imports count too. ``from enginehealth.x import y`` imports the submodule
    ``enginehealth.x.y`` when there is one, else the package ``enginehealth.x``."""
    files = {_module_name(p, root): p for p in sorted(root.rglob("*.py"))}
    packages = {_module_name(p, root) for p in files.values() if p.name == "__init__.py"}
    graph: dict[str, dict[str, int]] = {}
    for here, path in files.items():
        edges = graph.setdefault(here, {})
        if here == root.name:
            continue  # the facade: serves the jobs lazily, on first attribute access
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in ast.walk(tree):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:  # relative: from the package this module is in
                    anchor = here if here in packages else here.rpartition(".")[0]
                    for _ in range(node.level - 1):
                        anchor = anchor.rpartition(".")[0]
                    base = f"{anchor}.{base}" if base else anchor
                subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in files]
                targets = subs if len(subs) == len(node.names) else [base, *subs]
            for target in targets:
                if target in files and target != here:
                    edges.setdefault(target, node.lineno)
    return graph


def import_circles(root: Path = PACKAGE) -> list[str]:
    """One line per group of modules that import each other round in a circle (a strongly
    connected component of the import graph): the circle's files with the import lines."""
    import networkx as nx  # a test dependency (skfuzzy.control's reference evaluation)

    graph = import_graph(root)
    groups = [sorted(c) for c in nx.strongly_connected_components(nx.DiGraph(
        [(a, b) for a, edges in graph.items() for b in edges])) if len(c) > 1]

    def file_of(module: str) -> str:
        rel = module.replace(".", "/")
        return f"{rel}/__init__.py" if (root.parent / rel).is_dir() else f"{rel}.py"

    return [" <-> ".join(file_of(m) for m in group) + ": "
            + ", ".join(f"{file_of(a)}:{line} -> {file_of(b)}"
                        for a in group for b, line in graph[a].items() if b in group)
            for group in sorted(groups)]


def test_no_circles_among_modules():
    circles = import_circles()
    assert not circles, "modules that import each other in a circle:\n" + "\n".join(circles)


def test_the_circle_scan_sees_a_lazy_circle(tmp_path):
    pkg = tmp_path / "enginehealth"
    (pkg / "model").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "model" / "__init__.py").write_text("")
    (pkg / "model" / "a.py").write_text("from enginehealth.model import b\n")
    (pkg / "model" / "b.py").write_text("def f():\n    from enginehealth.model.a import g\n")
    (pkg / "model" / "c.py").write_text("from enginehealth.model.a import g\n")
    assert import_circles(pkg) == [
        "enginehealth/model/a.py <-> enginehealth/model/b.py: "
        "enginehealth/model/a.py:1 -> enginehealth/model/b.py, "
        "enginehealth/model/b.py:2 -> enginehealth/model/a.py"]


def package_imports(inner: str, outer: str, root: Path = PACKAGE) -> list[str]:
    """``file:line -> module`` for every import (lazy and type-checking ones included) of
    the package ``outer`` by a module of the package ``inner`` (dotted names below
    ``enginehealth``)."""
    graph = import_graph(root)
    inner, outer = f"{root.name}.{inner}", f"{root.name}.{outer}"
    return [f"{a.replace('.', '/')}.py:{line} -> {b}"
            for a, edges in sorted(graph.items())
            if a == inner or a.startswith(inner + ".")
            for b, line in sorted(edges.items(), key=lambda e: e[1])
            if b == outer or b.startswith(outer + ".")]


def test_risk_never_imports_the_diagnosis():
    """inference/risk/ (zones, fuzzy engine, impact, risk, likelihood, reliability, FMEA)
    sits below inference/diagnosis/: the diagnosis uses it, and what the likelihood reads
    of a diagnosis is a protocol (likelihood.DiagnosisLike), not the diagnosis module."""
    offenders = package_imports("inference.risk", "inference.diagnosis")
    assert not offenders, "inference/risk imports inference/diagnosis:\n" + "\n".join(offenders)


def test_the_package_scan_sees_a_type_checking_import(tmp_path):
    pkg = tmp_path / "enginehealth"
    for sub in ("inference", "inference/risk", "inference/diagnosis"):
        (pkg / sub).mkdir(parents=True)
        (pkg / sub / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "inference" / "diagnosis" / "j.py").write_text("X = 1\n")
    (pkg / "inference" / "risk" / "r.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
        "    from enginehealth.inference.diagnosis.j import X\n")
    assert package_imports("inference.risk", "inference.diagnosis", pkg) == [
        "enginehealth/inference/risk/r.py:3 -> enginehealth.inference.diagnosis.j"]
