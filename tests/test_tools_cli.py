"""Every tool's command line: `python -m tools.<name> --help` works, names the command as a user types it, and
shows no path of the machine it runs on; bench's one-line error for an unknown section."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
COMMANDS = ("bench", "docs_tables", "ledger", "maze_mmd", "maze_report", "mmd_noise", "skill_sweep", "sweep",
            "urlb_mmd", "urlb_report", "urlb_skills")


def tool(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *argv], capture_output=True, text=True, cwd=ROOT)


def test_every_tool_with_a_main_is_listed():
    mains = {p.stem for p in (ROOT / "tools").glob("*.py") if 'if __name__ == "__main__":' in p.read_text()}
    assert mains == set(COMMANDS)


@pytest.mark.slow
@pytest.mark.parametrize("name", COMMANDS)
def test_help_names_the_command_and_no_machine_path(name):
    out = tool(f"tools.{name}", "--help")
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith(f"usage: python -m tools.{name} "), out.stdout.splitlines()[0]
    assert str(ROOT) not in out.stdout


@pytest.mark.slow
def test_bench_refuses_an_unknown_section_in_one_line():
    out = tool("tools.bench", "mmd", "nosuch")
    assert out.returncode != 0 and out.stdout == ""
    assert out.stderr.strip() == ("error: unknown bench section(s) ['nosuch']; allowed: mmd, maze, urlb, agents, "
                                  "stages, batch")
