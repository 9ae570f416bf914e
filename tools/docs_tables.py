"""Rewrite the docs' generated tables from the files they come from: `python -m tools.docs_tables`.

A table in a docs page that a tool renders from a committed JSON file sits under a marker line
`<!-- KIND: FILE -->`, a blank line, then the table. This command re-renders every such table of the pages
below in place; tests/test_docs.py checks that each is what its file renders.

KINDS: `noise` (mmd_noise's summary of results/mmd_noise/noise.json), `shares` and `choices` (urlb_mmd's
pilot runs and the lambda rule's choices of results/urlb_pilot/mmd_share.json).
"""

from __future__ import annotations

import json
import re
import sys
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent  # the repository root (this file is in tools/)
PAGES = ("docs/urlb.md",)
MARKER = re.compile(r"^<!-- (noise|shares|choices): (\S+) -->$")


def renderers() -> dict[str, Callable[[dict], list[str]]]:
    from tools import mmd_noise, urlb_mmd

    return {"noise": lambda d: mmd_noise.summary_table(d["summary"]), "shares": urlb_mmd.share_table,
            "choices": urlb_mmd.choice_table}


def tables(text: str) -> list[tuple[str, str, int, int]]:
    """(kind, file, first line, end line) of each generated table of a page: the table's lines after its marker
    and a blank line, up to the first line that is not a table row."""
    lines = text.splitlines()
    out = []
    for i, line in enumerate(lines):
        m = MARKER.match(line)
        if m:
            start = i + 2
            end = start
            while end < len(lines) and lines[end].startswith("|"):
                end += 1
            out.append((m.group(1), m.group(2), start, end))
    return out


def refresh(text: str) -> str:
    """The page with every generated table rendered anew from its file."""
    lines = text.splitlines()
    render = renderers()
    for kind, target, start, end in reversed(tables(text)):
        lines[start:end] = render[kind](json.loads((ROOT / target).read_text()))
    return "\n".join(lines) + ("\n" if text.endswith("\n") else "")


def main() -> None:
    for page in PAGES:
        path = ROOT / page
        text = path.read_text()
        new = refresh(text)
        if new != text:
            path.write_text(new)
            print(f"{page}: tables rewritten")


if __name__ == "__main__":
    try:
        main()
    except (FileNotFoundError, KeyError, json.JSONDecodeError) as e:
        sys.exit(f"error: {e}")
