"""Rewrite every report-tied table of README.md and docs/*.md from the files it comes from, and the ledger:
`python -m tools.docs_tables` (`--check`: write nothing, exit 1 when something is stale).

A table that a report ties to a committed JSON file sits under a marker line `<!-- KIND: FILE -->`, a blank
line, then the table. This command re-renders every such table of every page in place, then writes the ledger
(`tools/ledger.py`: docs/ledger.md and README.md's block); tests/test_docs.py runs it on the committed state and
asks that nothing changes.

KINDS:
- `verdicts` (a comparisons.json of tools/urlb_report.py or a summary.json of tools/maze_report.py): the page
  chooses the rows (by their `comparison` cell) and the columns (by their headers); every other cell is rewritten
  as the report's own table formats it;
- `maze_means` (a summary.json of tools/maze_report.py): a table of methods (rows, by name: HUSD, CIC, MOSS, BeCL,
  APT..., uniform random actions) and, per maze of the study in turn, its headline metrics (coverage, final-state
  accuracy, I(final; z)); every cell is the report's mean ± standard error over seeds;
- `maze_cells` (a summary.json of tools/maze_report.py): a table whose rows name a run set by their `method`
  (as the report names it; HUSD where the table has no method column), `maze`, `lambda` and `batch` cells and by
  the marker's options (`maze=NAME` where the table has no maze column, `skills=30`), and whose other columns
  name metrics (MAZE_METRICS, `final modes (of K)`, `seeds`, `minutes`); every metric cell is rewritten;
- `mmd_vs_mi` (tools/maze_mmd.py's mmd_vs_mi.json): the correlation table's rows chosen by their `runs` cell (a
  group's name, or the name followed by a parenthesis), every other cell the report's;
- `scores` (a comparisons.json of tools/urlb_report.py, with the aggregates.json beside it; `paper=EXP,EXP`: the
  paper's rows of those methods): the whole table of final scores (urlb_report.score_table);
- `order` and `order_focus` (a comparisons.json of tools/urlb_report.py): the report's tables beside the paper's
  Table 4, the methods' order per task (urlb_report.paper_order_table) and every HUSD setting against each of the
  paper's methods per task (urlb_report.paper_focus_table);
- `noise` (tools/mmd_noise.py's summary of a noise.json), `shares` and `choices` (tools/urlb_mmd.py's pilot runs
  and the lambda rule's choices of an mmd_share.json), `sweep` and `sweep_repeat` (tools/skill_sweep.py's
  per-method tables of a skill_sweep.json): the whole table.

The sentences that state what committed files hold sit between `<!-- text: KIND FILE OPTIONS -->` and
`<!-- /text -->` inside a paragraph; tools/docs_text.py renders them.
"""

from __future__ import annotations

import json
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import tyro

from tools import docs_text

ROOT = Path(__file__).resolve().parent.parent  # the repository root (this file is in tools/)
KINDS = ("verdicts", "maze_means", "maze_cells", "mmd_vs_mi", "scores", "order", "order_focus", "noise", "shares",
         "choices", "sweep", "sweep_repeat")
MARKER = re.compile(rf"^<!-- ({'|'.join(KINDS)}): (\S+)((?: \w+=\S+)*) -->$")
MAZE_METRICS = {"coverage": "coverage_all_0.5", "final-state acc.": "final_state_accuracy",
                "trajectory acc.": "trajectory_accuracy", "I(final; z), nats": "mi_final_nats",
                "mode purity": "mode_purity", "final spread": "final_spread"}
"""a maze_cells table's metric columns: header -> summary.json's metric (also `final modes (of K)`, `seeds`,
`minutes`)"""
MAZE_KEYS = ("method", "maze", "lambda", "batch")
"""a maze_cells table's columns that name the run set of a row (kept as written)"""


@dataclass
class Args:
    check: bool = False
    """write nothing; exit 1 when a table or the ledger is not what its files give"""


def pages(root: Path = ROOT) -> list[Path]:
    return [root / "README.md", *sorted((root / "docs").glob("*.md"))]


# ---------------------------------------------------------------------------------------------
# Tables
# ---------------------------------------------------------------------------------------------
def cells(row: str) -> list[str]:
    return [c.strip() for c in row.strip().strip("|").split("|")]


def row_line(values: list[str]) -> str:
    return "| " + " | ".join(values) + " |"


def report_cells(path: Path) -> dict[str, dict[str, str]]:
    """{comparison name: its cells} of a report's JSON: comparisons.json (tools/urlb_report.py) or summary.json
    (tools/maze_report.py), formatted as the report's own table formats them; comparisons.json's per-task verdicts
    too, as "A vs B on TASK"."""
    from tools import maze_report, urlb_report

    comps = json.loads(path.read_text())["comparisons"]
    if path.name != "comparisons.json":
        return {c["name"]: maze_report.comparison_cells(c) for c in comps}
    out = {c["name"]: urlb_report.comparison_cells(c) for c in comps}
    for c in comps:
        out.update(urlb_report.per_task_cells(c))
    return out


def verdict_rows(table: list[str], data: dict[str, dict[str, str]], where: str) -> list[str]:
    """A verdict table with its rows and columns kept and its cells the report's."""
    head = cells(table[0])
    if "comparison" not in head:
        raise ValueError(f"{where}: a verdict table needs a 'comparison' column; it has {head}")
    out = table[:2]
    for line in table[2:]:
        name = dict(zip(head, cells(line), strict=True))["comparison"]
        if name not in data:
            raise KeyError(f"{where}: {name!r} is no comparison of the report")
        missing = [h for h in head if h not in data[name]]
        if missing:
            raise KeyError(f"{where}: the report has no column {missing} for {name!r}")
        out.append(row_line([data[name][h] for h in head]))
    return out


def maze_means_rows(table: list[str], agg: dict, where: str) -> list[str]:
    """A maze headline table with its rows and headers kept and its cells the report's means ± standard errors."""
    from tools import maze_report

    keys = [(maze, key) for maze in maze_report.MAZES for key, _ in maze_report.HEADLINE]
    head = cells(table[0])
    if len(head) != 1 + len(keys):
        raise ValueError(f"{where}: a maze_means table has a method column and {len(keys)} metric columns "
                         f"({', '.join(f'{m} {k}' for m, k in keys)}); it has {len(head)} columns")
    out = table[:2]
    for line in table[2:]:
        name = cells(line)[0]
        try:
            method = maze_method(name)
        except KeyError as e:
            raise KeyError(f"{where}: {e.args[0]}") from None
        if any(f"{maze}/{method}" not in agg for maze in maze_report.MAZES):
            raise KeyError(f"{where}: {name!r} is no method of the report")
        out.append(row_line([name, *(maze_report.fmt(agg[f"{maze}/{method}"][key]) for maze, key in keys)]))
    return out


def maze_method(name: str) -> str:
    """The report's method of a row's name: HUSD, CIC, ..., 'uniform random actions', each maybe followed by a
    parenthesis ('APT (one policy, 10 groups)')."""
    from tools import maze_report

    by_name = {"uniform random actions": "random", **{n: m for m, n in maze_report.NAMES.items()}}
    method = next((m for n, m in by_name.items() if name == n or name.startswith(n + " (")), None)
    if method is None:
        raise KeyError(f"{name!r} is no method of the report")
    return method


def leading_number(cell: str) -> float:
    """The number a key cell starts with ('15 (default)' -> 15, '1e2' -> 100)."""
    m = re.match(r"[-+\d.e]+", cell)
    if not m:
        raise ValueError(f"{cell!r} does not start with a number")
    return float(m.group())


def maze_run_set(row: dict[str, str], options: dict[str, str]) -> str:
    """summary.json's aggregate key of a maze_cells row: MAZE/METHOD[_lambdaL|_batchB|_30skills]."""
    from tools import maze_report

    method = maze_method(row["method"]) if "method" in row else "husd"
    suffix = ""
    if "lambda" in row and leading_number(row["lambda"]) != maze_report.DEFAULT_LAMBDA:
        suffix = f"_lambda{leading_number(row['lambda']):.0f}"
    if "batch" in row and leading_number(row["batch"]) != maze_report.STUDY_BATCH:
        suffix = f"_batch{leading_number(row['batch']):.0f}"
    if options.get("skills", "10") != "10":
        suffix = f"_{options['skills']}skills"
    maze = row.get("maze", options.get("maze"))
    if maze is None:
        raise KeyError("a maze_cells table needs a maze column or the marker's maze=NAME")
    return f"{maze}/{method}{suffix}"


def maze_cell(agg: dict, header: str) -> str:
    from tools import maze_report

    if header == "seeds":
        return str(agg["n"])
    if header.startswith("minutes"):
        return f"{agg['minutes'][0]:.0f}"
    if re.fullmatch(r"final modes \(of \d+\)", header):
        return maze_report.fmt(agg["final_modes"])
    if header not in MAZE_METRICS:
        raise KeyError(f"no metric for the column {header!r} (known: {', '.join(MAZE_METRICS)}, final modes "
                       "(of K), seeds, minutes)")
    return maze_report.fmt(agg[MAZE_METRICS[header]])


def maze_cells_rows(table: list[str], agg: dict, options: dict[str, str], where: str) -> list[str]:
    """A maze table with its rows and key columns kept and every metric cell the report's."""
    head = cells(table[0])
    out = table[:2]
    for line in table[2:]:
        row = dict(zip(head, cells(line), strict=True))
        try:
            key = maze_run_set(row, options)
            if key not in agg:
                raise KeyError(f"{key} is no run set of the report")
            out.append(row_line([v if h in MAZE_KEYS else maze_cell(agg[key], h) for h, v in row.items()]))
        except (KeyError, ValueError) as e:
            raise type(e)(f"{where}: {e.args[0]}") from None
    return out


def mmd_vs_mi_rows(table: list[str], result: dict, where: str) -> list[str]:
    """The MMD-against-I correlation table with its rows (by their `runs` cell) and headers kept."""
    from tools import maze_mmd

    groups = result["spearman"]["final"]
    out = table[:2]
    for line in table[2:]:
        name = cells(line)[0]
        group = next((g for g in groups if name == g or name.startswith(g + " (")), None)
        if group is None:
            raise KeyError(f"{where}: {name!r} is no group of the correlations ({', '.join(groups)})")
        out.append(row_line([name, *maze_mmd.correlation_cells(result["spearman"], group)]))
    return out


def renderers() -> dict[str, Callable[[Path, list[str], str, dict[str, str]], list[str]]]:
    from tools import mmd_noise, skill_sweep, urlb_mmd, urlb_report

    def read(path):
        return json.loads(path.read_text())

    def whole(render):
        return lambda path, table, where, options: render(read(path))

    return {"verdicts": lambda path, table, where, options: verdict_rows(table, report_cells(path), where),
            "maze_means": lambda path, table, where, options: maze_means_rows(table, read(path)["aggregate"], where),
            "maze_cells": lambda path, table, where, options: maze_cells_rows(
                table, read(path)["aggregate"], options, where),
            "mmd_vs_mi": lambda path, table, where, options: mmd_vs_mi_rows(table, read(path), where),
            "scores": lambda path, table, where, options: urlb_report.score_table(
                read(path), read(path.with_name("aggregates.json")),
                tuple(filter(None, options.get("paper", "").split(",")))),
            "order": whole(lambda d: urlb_report.paper_order_table(d["paper"], d["display_names"].get)),
            "order_focus": whole(lambda d: urlb_report.paper_focus_table(d["paper"], d["display_names"].get)),
            "noise": whole(lambda d: mmd_noise.summary_table(d["summary"])), "shares": whole(urlb_mmd.share_table),
            "choices": whole(urlb_mmd.choice_table), "sweep": whole(lambda d: skill_sweep.summary_table(d["summary"])),
            "sweep_repeat": whole(lambda d: skill_sweep.repeat_table(d["summary"]))}


def tables(text: str) -> list[tuple[str, str, int, int, dict[str, str]]]:
    """(kind, file, first line, end line, the marker's options) of each generated table of a page: the table's
    lines after its marker and a blank line, up to the first line that is not a table row."""
    lines = text.splitlines()
    out = []
    for i, line in enumerate(lines):
        m = MARKER.match(line)
        if m:
            start = i + 2
            end = start
            while end < len(lines) and lines[end].startswith("|"):
                end += 1
            options = dict(o.split("=", 1) for o in m.group(3).split())
            out.append((m.group(1), m.group(2), start, end, options))
    return out


def refresh(text: str, page: str = "page", root: Path = ROOT) -> str:
    """The page with every generated table and sentence (tools/docs_text.py) rendered anew from its file."""
    lines = text.splitlines()
    render = renderers()
    for kind, target, start, end, options in reversed(tables(text)):
        lines[start:end] = render[kind](root / target, lines[start:end], f"{page}, {target}", options)
    return docs_text.refresh("\n".join(lines) + ("\n" if text.endswith("\n") else ""), page, root)


# ---------------------------------------------------------------------------------------------
# The command
# ---------------------------------------------------------------------------------------------
def main(a: Args, root: Path = ROOT) -> int:
    from tools import ledger

    stale = []
    for path in pages(root):
        text = path.read_text()
        new = refresh(text, path.name, root)
        if new != text:
            stale.append(path.relative_to(root))
            if not a.check:
                path.write_text(new)
    for path, text in ledger.outputs(root).items():  # after the tables: the README's block is the ledger's
        if not path.exists() or path.read_text() != text:
            stale.append(path.relative_to(root))
            if not a.check:
                path.write_text(text)
    verb = "stale" if a.check else "rewritten"
    print("; ".join(f"{p}: {verb}" for p in dict.fromkeys(stale)) or "every generated table and the ledger: current")
    return 1 if a.check and stale else 0


if __name__ == "__main__":
    try:
        sys.exit(main(tyro.cli(Args, prog="python -m tools.docs_tables")))
    except (FileNotFoundError, KeyError, ValueError, json.JSONDecodeError) as e:
        sys.exit(f"error: {e}")
