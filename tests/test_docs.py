"""The documentation against the repository: links resolve, generated pages are current, the README stays short."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import bench

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"\]\(([^)\s]+)\)")


def slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def anchors(page: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)  # a '#' in a code block is no heading
    return {slug(m) for m in re.findall(r"^#+ (.+)$", text, flags=re.M)}


def test_slug_matches_github():
    assert slug("Implementation details") == "implementation-details"
    assert slug("GPU runbook: the full protocol") == "gpu-runbook-the-full-protocol"
    assert slug("The maze (the paper's Sec. 4.1)") == "the-maze-the-papers-sec-41"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_relative_link_resolves(page):
    broken = []
    for target in LINK.findall(page.read_text()):
        if target.startswith(("http://", "https://")):
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            broken.append(target)
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            broken.append(target)
    assert not broken, f"{page.name}: links to nothing: {broken}"


def test_pages_name_no_history_and_no_placeholders():
    history = re.compile(r"\bsessions?\b|\(#\d+\)|\bissue #?\d+|open question|planner|_RESULTS\b", re.I)
    found = {p.name: history.findall(p.read_text()) for p in PAGES}
    assert not {k: v for k, v in found.items() if v}


def test_readme_is_short_and_starts_with_the_commands():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 200
    first_block = "\n".join(lines[: next(i for i, line in enumerate(lines) if line.startswith("## Algorithms"))])
    for command in ("pip install -r requirements.txt", "python husd_ddpg.py", "pytest"):
        assert command in first_block


def test_benchmarks_page_is_generated_from_the_committed_tables():
    assert (ROOT / "docs" / "benchmarks.md").read_text() == bench.benchmarks_page()
    for section in bench.SECTIONS:  # every section has a place on the page
        assert section in bench.PAGE_SECTIONS


@pytest.mark.parametrize("script", ["husd", "cic", "apt", "becl", "moss"])
def test_each_script_points_to_its_page(script):
    first = (ROOT / f"{script}_ddpg.py").read_text().splitlines()[0]
    assert first == f"# docs and implementation details: docs/{script}.md"
    page = (ROOT / "docs" / f"{script}.md").read_text()
    sections = re.findall(r"^## (.+)$", page, flags=re.M)
    assert sections == ["Overview", "Usage", "Logged metrics", "Implementation details", "Experiment results"]
