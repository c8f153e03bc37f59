"""The README and the documentation site (docs/, mkdocs.yml): the README stays short, every
relative link points at a file that exists, CI's test command is still in the README, and
the monitor's JSON Schema printed in docs/outputs.md is the one the code checks lines
against. (``mkdocs build --strict`` in .ci/run checks the site's own links and anchors.)"""

from __future__ import annotations

import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
PAGES = sorted((ROOT / "docs").glob("*.md"))

#: [text](target) and [text](target "title"); images too
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")


def _without_code(text: str) -> str:
    """The markdown outside fenced blocks and inline code spans."""
    text = re.sub(r"^(```|~~~).*?^\1", "", text, flags=re.M | re.S)
    return re.sub(r"`[^`\n]*`", "", text)


def relative_links(path: Path) -> list[str]:
    links = LINK.findall(_without_code(path.read_text(encoding="utf-8")))
    return [t for t in links if not re.match(r"^[a-z][a-z0-9+.-]*:", t) and not t.startswith("#")]


def test_the_readme_is_under_25_kb():
    assert README.stat().st_size < 25 * 1024, README.stat().st_size


def test_the_docs_site_has_its_pages():
    names = {p.name for p in PAGES}
    assert {"index.md", "getting-started.md", "records.md", "diagnosis.md", "outputs.md",
            "severity-trend.md", "risk.md", "model.md", "integration.md", "contacts.md",
            "calibration.md", "parameters.md", "fleet.md", "guarantees.md", "performance.md",
            "development.md", "cli.md", "api.md", "domain-notes.md"} <= names
    nav = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    for name in names:  # every page is in the navigation (mkdocs only warns otherwise)
        assert f" {name}" in nav, name


def test_every_relative_link_points_at_a_file_that_exists():
    missing = []
    for path in [README, *PAGES]:
        for target in relative_links(path):
            file = target.split("#", 1)[0]
            if file and not (path.parent / file).exists():
                missing.append(f"{path.relative_to(ROOT)}: {target}")
    assert not missing, missing
    assert relative_links(README)  # the check reads links at all


def test_the_link_check_sees_a_broken_link(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("[a](there.md) [b](https://example.org/x.md) [c](#here) `[d](code.md)`\n"
                    "```\n[e](fenced.md)\n```\n")
    assert relative_links(page) == ["there.md"]


def test_the_readme_keeps_ci_s_test_command():
    """.ci/run runs "README's test command"; the quick start keeps both commands."""
    quick = README.read_text(encoding="utf-8").split("## Quick start", 1)[1].split("\n## ", 1)[0]
    block = quick.split("```bash", 1)[1].split("```", 1)[0]
    assert "pip install . && enginehealth report" in block
    assert "pip install -e '.[test]' && python -m pytest" in block


def test_the_monitor_schema_in_the_docs_is_the_code_s():
    from enginehealth.jobs.monitor import line_schema

    text = (ROOT / "docs" / "outputs.md").read_text(encoding="utf-8")
    section = text.split("## Monitor lines", 1)[1]
    printed = json.loads(section.split("```json", 1)[1].split("```", 1)[0])
    assert printed == line_schema()
