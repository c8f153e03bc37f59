"""Smoke test of the benchmarks: every section imports and runs in its --quick configuration.

Benchmarks are not tests: nothing here asserts a speed or a target verdict. A section
may skip (with a message) while a part of the project it measures has not landed; it
must not fail.
"""

from __future__ import annotations

import importlib
import os
from pathlib import Path

import pytest

from benchmarks import SECTIONS
from benchmarks.__main__ import main
from benchmarks.machine import Section, Table, alternate, machine_info, machine_markdown


def test_machine_states_cpu_cores_and_versions():
    info = machine_info()
    for key in ("CPU", "cores", "Python", "casadi", "numpy", "scipy", "scikit-fuzzy", "pandas"):
        assert info[key]
    assert machine_markdown(info).startswith("### Machine")


def test_alternate_rotates_and_repeats():
    order: list[str] = []
    times, last = alternate({"a": lambda: order.append("a") or 1,
                             "b": lambda: order.append("b") or 2}, reps=3)
    assert order == ["a", "b", "b", "a", "a", "b"]
    assert {k: len(v) for k, v in times.items()} == {"a": 3, "b": 3}
    assert last == {"a": 1, "b": 2}


def test_table_markdown_is_aligned():
    text = Table("T", ["x", "long name"], [[1, 2], ["three", 4]]).to_markdown()
    lines = text.splitlines()
    assert lines[0] == "### T"
    assert len({len(line) for line in lines[2:]}) == 1


#: sections that compile functions of their own, in a private cache only
PRIVATE_CACHE = ("integrators", "steps", "end_to_end")


@pytest.mark.parametrize("name", SECTIONS)
def test_section_runs_quick(name, tmp_path, monkeypatch):
    users = tmp_path / "users-cache"
    if name in PRIVATE_CACHE:
        monkeypatch.setenv("ENGINEHEALTH_CACHE_DIR", str(users))
    module = importlib.import_module(f"benchmarks.{name}")
    section = module.run(quick=True)
    if name in PRIVATE_CACHE:
        assert not users.exists(), "the section wrote to the user's compile cache"
    assert isinstance(section, Section)
    assert not section.skipped.startswith("failed"), section.skipped
    text = section.to_markdown()
    assert text.startswith(f"## {module.TITLE}")
    if section.skipped:
        assert "SKIPPED" in text
    else:
        assert section.tables and section.targets
        for _target, _measured, verdict in section.targets:
            assert verdict in ("met", "MISSED", "skipped")


def test_main_writes_markdown(tmp_path, capsys):
    out = tmp_path / "bench.md"
    assert main(["--quick", "--only", "fuzzy", "--out", str(out)]) == 0
    text = out.read_text(encoding="utf-8")
    assert text.startswith("# enginehealth benchmarks (quick run")
    assert "### Machine" in text and "## 2. Fuzzy scoring" in text
    assert "## 2. Fuzzy scoring" in capsys.readouterr().out


def test_private_compile_cache_leaves_the_users_cache_alone(tmp_path, monkeypatch):
    from benchmarks.machine import private_compile_cache
    from enginehealth.model.compiled import ENV_CACHE_DIR

    users = tmp_path / "users-cache"
    monkeypatch.setenv(ENV_CACHE_DIR, str(users))
    cwd = os.getcwd()
    with private_compile_cache() as path:
        assert os.environ[ENV_CACHE_DIR] == path != str(users)
        assert os.getcwd() != cwd
        (Path(path) / "entry").mkdir()
    assert os.environ[ENV_CACHE_DIR] == str(users)
    assert os.getcwd() == cwd
    assert not os.path.exists(path)
    assert not users.exists()
