"""The docs' sentences that state what committed files hold (runs so far, their cost, a HUSD row's seeds and MMD
shares, the finetuning sweep's counts), rendered from those files: `python -m tools.docs_tables` rewrites each.

In a page, such a span sits between `<!-- text: KIND FILE OPTIONS -->` and `<!-- /text -->` (inside a sentence;
GitHub shows neither marker). KINDS, each a function of FILE (relative to the repository root) and the marker's
`key=value` options:
- `runs_list` (a report's runs.json, `domain=`): per method (in report order) its finished finetuning seeds on the
  domain's tasks, "CIC: seeds 0, 1, 2 on the four quadruped tasks. ...";
- `runs_cost` (runs.json, `domain=`): what the domain's runs so far took and what the domain's full grid (the
  control's finetunes and five methods' 3 pretrainings and finetunes per task) takes at their median minutes;
- `husd_row` (a domain report's comparisons.json, `exp=`, `show=seeds|shares|scores|count`): a HUSD row's
  pretraining seeds with a finetuning score, their end-of-training MMD shares or mean finetuning scores
  ("0, 1 and 2"; `count`: "one seed", "three seeds");
- `seeds` (a report's comparisons.json, `exp=`, `show=list|count`): the seeds the report keeps of a method ("0, 1
  and 2"; `count`: "three seeds");
- `sweep` (tools/skill_sweep.py's skill_sweep.json, `show=runs|same|repeat_same`, or `domain=` and `method=` with
  `show=step|spread|seeds`): the number of scored runs, of those whose reset choice is the back-to-back choice, of
  those that choose alike from two resets; or a method's mean step and spread, or its seeds in words.
"""

from __future__ import annotations

import json
import re
import statistics
from collections.abc import Callable
from pathlib import Path

import urlb_env
from tools import urlb_names

SPAN = re.compile(r"<!-- text: ([a-z_]+) (\S+)((?: \w+=\S+)*) -->(.*?)<!-- /text -->", re.DOTALL)
COUNT_WORDS = {1: "one", 2: "two", 3: "three", 4: "four", 5: "five", 6: "six", 7: "seven", 8: "eight", 9: "nine",
               10: "ten", 11: "eleven", 12: "twelve"}


def and_list(items) -> str:
    """"0", "0 and 1", "0, 1 and 2"."""
    items = list(items)
    return " and ".join([", ".join(items[:-1]), items[-1]] if len(items) > 1 else items)


def counted(n: int, noun: str) -> str:
    """"one seed", "three seeds"."""
    return f"{COUNT_WORDS.get(n, str(n))} {noun}{'s' if n != 1 else ''}"


def domain_tasks(domain: str) -> list[str]:
    tasks = [t for t in urlb_env.TASKS if urlb_env.domain_of(t) == domain]
    if not tasks:
        raise KeyError(f"no URLB domain {domain!r}; allowed: {', '.join(urlb_env.DOMAINS)}")
    return tasks


def runs_list(runs: dict, domain: str) -> str:
    """Per method of the domain's finished finetuning runs (report order): its seeds and the tasks that have them
    ("CIC: seeds 0, 1 on quadruped_stand, quadruped_walk; seed 0 on quadruped_run, quadruped_jump")."""
    tasks = domain_tasks(domain)
    mine = [r for r in runs["runs"] if r["stage"] == "finetune" and r["domain"] == domain]
    parts = []
    for m in urlb_names.by_name({r["exp_name"] for r in mine}):
        seeds = {t: tuple(sorted(r["seed"] for r in mine if r["exp_name"] == m and r["env_id"] == t)) for t in tasks}
        text = []
        for group in sorted({s for s in seeds.values() if s}, key=lambda s: (-len(s), s)):
            on = [t for t in tasks if seeds[t] == group]
            where = f"the {COUNT_WORDS[len(tasks)]} {domain} tasks" if len(on) == len(tasks) else ", ".join(on)
            text.append(f"seed{'s' if len(group) > 1 else ''} {', '.join(map(str, group))} on {where}")
        parts.append(f"{next(r['method'] for r in mine if r['exp_name'] == m)}: {'; '.join(text)}")
    return ". ".join(parts)


def runs_cost(runs: dict, domain: str) -> str:
    """The domain's runs so far in hours of one core, and its full grid (the control's finetuning run on each task,
    each of five methods' 3 pretrainings and 3 finetuning runs per task) at the median minutes of those runs."""
    n_tasks = len(domain_tasks(domain))
    mine = [r for r in runs["runs"] if r["domain"] == domain]
    pre = [r["minutes"] for r in mine if r["stage"] == "pretrain"]
    fine = [r["minutes"] for r in mine if r["stage"] == "finetune" and r["exp_name"] != "ddpg"]
    ctrl = [r["minutes"] for r in mine if r["exp_name"] == "ddpg"]
    if not (pre and fine and ctrl):
        raise ValueError(f"runs_cost needs {domain} pretraining, pretrained finetuning and control runs")
    pre, fine, ctrl = (statistics.median(v) for v in (pre, fine, ctrl))
    per = 3 * n_tasks
    full = per * ctrl + 5 * (3 * pre + per * fine)
    return (f"The {len(mine)} {domain} runs so far took {sum(r['minutes'] for r in mine) / 60:.1f} hours of one core; "
            f"at their median minutes (pretraining {pre:.0f}, finetuning {fine:.0f} for a pretrained method and "
            f"{ctrl:.0f} for the control) the full {domain} grid, the control's {per} finetuning runs and each of the "
            f"five methods' 3 pretrainings and {per} finetunings, takes about {full / 60:.0f} hours of one core")


def husd_row(comparisons: dict, exp: str, show: str) -> str:
    """A HUSD row's pretraining runs with a finetuning score in a domain report (comparisons.json's mmd_share): their
    seeds, end-of-training MMD shares or mean normalised finetuning scores, or the number of seeds in words."""
    rows = sorted((r for r in comparisons.get("mmd_share", {}).get("runs", [])
                   if r["exp_name"] == exp and r.get("finetune_score") is not None), key=lambda r: r["seed"])
    if not rows:
        raise KeyError(f"no {exp} pretraining run with a finetuning score in the report")
    cells = {"seeds": lambda r: str(r["seed"]), "shares": lambda r: f"{r['ratio']:.2f}",
             "scores": lambda r: f"{r['finetune_score']:.3f}"}
    if show == "count":
        return counted(len(rows), "seed")
    if show not in cells:
        raise KeyError(f"husd_row show={show!r}; allowed: {', '.join([*cells, 'count'])}")
    return and_list(map(cells[show], rows))


def seeds(comparisons: dict, exp: str, show: str = "list") -> str:
    """The seeds a report keeps of a method (comparisons.json's `seeds`), listed or counted in words."""
    kept = comparisons.get("seeds", {}).get(exp)
    if not kept:
        raise KeyError(f"the report keeps no seed of {exp}; it has {', '.join(comparisons.get('seeds', {})) or 'none'}")
    if show not in ("list", "count"):
        raise KeyError(f"seeds show={show!r}; allowed: list, count")
    return and_list(map(str, kept)) if show == "list" else counted(len(kept), "seed")


def sweep(result: dict, show: str, domain: str = "", method: str = "") -> str:
    """skill_sweep.json's run counts, or one method's mean step, spread or seeds ("one seed")."""
    runs = result["runs"]
    counts = {"runs": lambda: len(runs), "same": lambda: sum(r["same"] for r in runs),
              "repeat_same": lambda: sum(r["repeat_same"] for r in runs)}
    if not method:
        if show not in counts:
            raise KeyError(f"sweep show={show!r} without method=; allowed: {', '.join(counts)}")
        return str(counts[show]())
    row = next((r for r in result["summary"] if r["domain"] == domain and r["method"] == method), None)
    if row is None:
        raise KeyError(f"no {domain} {method} in the sweep's summary")
    if show == "seeds":
        return counted(len({r["seed"] for r in runs if r["domain"] == domain and r["method"] == method}), "seed")
    key = {"step": "mean_step_back_to_back", "spread": "mean_spread_reset"}.get(show)
    if key is None:
        raise KeyError(f"sweep show={show!r} with method=; allowed: step, spread, seeds")
    return f"{row[key]:.4f}"


RENDER: dict[str, Callable[..., str]] = {"runs_list": runs_list, "runs_cost": runs_cost, "husd_row": husd_row,
                                          "seeds": seeds, "sweep": sweep}


def plain(text: str) -> str:
    """A page's text without the spans' markers, its whitespace runs one space: what a reader sees."""
    return " ".join(re.sub(r"<!-- (?:text: [^>]*|/text) -->", "", text).split())


def spans(text: str) -> list[tuple[str, str, dict[str, str]]]:
    """(kind, file, options) of each generated span of a page, in order."""
    return [(m.group(1), m.group(2), dict(o.split("=", 1) for o in m.group(3).split())) for m in SPAN.finditer(text)]


def refresh(text: str, page: str, root: Path) -> str:
    """The page with every span rendered anew from its file; an unknown kind, file or option is an error naming the
    page."""
    def render(m: re.Match) -> str:
        kind, target, options = m.group(1), m.group(2), dict(o.split("=", 1) for o in m.group(3).split())
        if kind not in RENDER:
            raise KeyError(f"{page}: no text kind {kind!r}; allowed: {', '.join(RENDER)}")
        try:
            body = RENDER[kind](json.loads((root / target).read_text()), **options)
        except TypeError as e:
            raise KeyError(f"{page}, {target}: bad options for {kind}: {e}") from e
        except KeyError as e:
            raise KeyError(f"{page}, {target}: {e.args[0]}") from e
        return m.group(0)[:m.start(4) - m.start(0)] + body + "<!-- /text -->"
    return SPAN.sub(render, text)
