"""No module of the package imports another module's private (``_name``) names: what a
module shares is public and documented (project rules)."""

from __future__ import annotations

import ast
from pathlib import Path

import enginehealth

PACKAGE = Path(enginehealth.__file__).resolve().parent


def _private(name: str) -> bool:
    """``_x`` is private; dunders (``__version__``, ``__future__``) are not."""
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_imports(root: Path) -> list[str]:
    """``path:line: statement`` for every import of a private name or module under
    ``root``: ``from X import _y``, ``from X._m import y``, ``import X._m``."""
    found = []
    for path in sorted(root.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                parts = (node.module or "").split(".")
                names = [a.name for a in node.names]
                if any(_private(p) for p in parts) or any(_private(n) for n in names):
                    found.append(f"{path.relative_to(root.parent)}:{node.lineno}: from "
                                 f"{'.' * node.level}{node.module or ''} import "
                                 f"{', '.join(names)}")
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    if any(_private(p) for p in alias.name.split(".")):
                        found.append(f"{path.relative_to(root.parent)}:{node.lineno}: "
                                     f"import {alias.name}")
    return found


def test_the_scan_finds_what_it_should(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "a.py").write_text("from __future__ import annotations\n"
                              "from pkg.b import public, _hidden\n"
                              "from ._impl import thing\n"
                              "import pkg._impl\n"
                              "from pkg import __version__\n")
    found = private_imports(pkg)
    assert [f.split(": ", 1)[1] for f in found] == [
        "from pkg.b import public, _hidden", "from ._impl import thing", "import pkg._impl"]
    assert found[0].startswith("pkg/a.py:2")


def test_no_module_imports_a_private_name():
    offenders = private_imports(PACKAGE)
    assert not offenders, "imports of private names:\n" + "\n".join(offenders)


def test_benchmarks_import_no_private_name():
    offenders = private_imports(PACKAGE.parent / "benchmarks")
    assert not offenders, "imports of private names:\n" + "\n".join(offenders)
