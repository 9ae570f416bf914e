"""The documentation against the repository: links resolve, generated pages are current, the README stays short,
every verdict the docs state is the one its report computed."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

import urlb_env
from tools import bench, docs_text, maze_report, urlb_names, urlb_report, verdicts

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
    placeholder = re.compile(r"@[A-Za-z][\w-]*@")  # @WORD@: a number or name still to be filled in
    found = {p.name: placeholder.findall(p.read_text()) for p in PAGES}
    assert not {k: v for k, v in found.items() if v}, "placeholders left in the docs"


def test_readme_is_short_and_starts_with_the_commands():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 140  # the set-up, the commands, the ledger, the algorithms, a headline table per study
    first_block = "\n".join(lines[: next(i for i, line in enumerate(lines) if line.startswith("## Algorithms"))])
    for command in ("pip install -r requirements.txt", "python husd_ddpg.py", "pytest"):
        assert command in first_block


def test_benchmarks_page_is_generated_from_the_committed_tables():
    assert (ROOT / "docs" / "benchmarks.md").read_text() == bench.benchmarks_page()
    for section in bench.SECTIONS:  # every section has a place on the page
        assert section in bench.PAGE_SECTIONS


def test_bench_records_the_cpu_and_the_page_names_it():
    """A bench section's `.json` holds the CPU as a run's config.json does (`cpu_info`); the page says which CPU
    each table ran on, or that its `.json` records none."""
    import husd_ddpg

    info = bench.machine_info()
    assert info["cpu"] and info["cpu_info"] == husd_ddpg.cpu_info() and info["threads"] >= 1
    line = bench.machine_line(info)
    assert line.startswith("CPU: ") and str(info["cpu_info"].get("torch_cpu_capability")) in line
    if "vendor" in info["cpu_info"]:
        assert f"family {info['cpu_info']['family']}, model {info['cpu_info']['model']}" in line
    old = {"cpu": "x86_64", "threads": 2, "torch": "2.13.0+cpu"}
    assert bench.machine_line(old) == "CPU: not recorded (this section's `.json` gives only `x86_64`, 2 threads; " \
                                      "torch 2.13.0+cpu)."


@pytest.mark.parametrize("script", ["husd", "cic", "apt", "becl", "moss"])
def test_each_script_points_to_its_page(script):
    first = (ROOT / f"{script}_ddpg.py").read_text().splitlines()[0]
    assert first == f"# docs and implementation details: docs/{script}.md"
    page = (ROOT / "docs" / f"{script}.md").read_text()
    sections = re.findall(r"^## (.+)$", page, flags=re.M)
    assert sections == ["Overview", "Usage", "Logged metrics", "Implementation details", "Experiment results"]


VERDICT_MARK = re.compile(r"^<!-- verdicts: (\S+) -->$")
VERDICT_WORDS = re.compile(r"\b(ahead|behind|cannot tell)\b", re.I)
COMPARATIVE_WORDS = re.compile(
    r"\b(outperform(s|ed|ing)?|surpass(es|ed|ing)?|beat(s|en|ing)?|better than|worse than|superior|inferior"
    r"|exceed(s|ed|ing)?|trail(s|ed|ing)?|lead(s|ing)?\b(?! to\b)|wins?|won(?!['’])|winners?|lose|loses|losing|losers?"
    r"|dominat(e|es|ed|ing)|outscor(e|es|ed|ing)|outdo(es|ne)?|f[ae]lls? short)\b", re.I)
"""words a reader takes as a verdict between methods ("leads to" is no verdict); in a claim section only inside a
quotation, the paper's words"""
QUOTED = re.compile(r'"[^"]*"|“[^”]*”')
# the sections whose comparative claims must come from a report: (page, heading)
CLAIM_SECTIONS = [("README.md", "### The maze (the paper's Sec. 4.1)"), ("README.md", "### URLB"),
                  ("docs/urlb.md", "## The from-scratch control"), ("docs/urlb.md", "## URLB at reduced scale"),
                  ("docs/maze_study.md", "## Results and the paper's claims"),
                  ("README.md", "# HUSD: Hilbert Unsupervised Skill Discovery")]  # all of it, its ledger blanked


def cells(row: str) -> list[str]:
    return [c.strip() for c in row.strip().strip("|").split("|")]


def verdict_tables(text: str) -> list[tuple[str, list[dict[str, str]], tuple[int, int]]]:
    """Each table right after a `<!-- verdicts: FILE -->` line: FILE, its rows as {header: cell}, and the span
    of lines (marker to last row)."""
    lines, found = text.splitlines(), []
    for i, line in enumerate(lines):
        m = VERDICT_MARK.match(line)
        if not m:
            continue
        j = i + 1
        while j < len(lines) and not lines[j].strip():
            j += 1
        table = []
        while j < len(lines) and lines[j].startswith("|"):
            table.append(lines[j])
            j += 1
        head = cells(table[0]) if table else []
        found.append((m.group(1), [dict(zip(head, cells(r), strict=True)) for r in table[2:]], (i, j)))
    return found


def report_cells(path: Path) -> dict[str, dict[str, str]]:
    """{comparison name: its cells} of a report's JSON: comparisons.json (tools/urlb_report.py) or summary.json
    (tools/maze_report.py), formatted as the report's own table formats them; comparisons.json's per-task verdicts too,
    as "A vs B on TASK"."""
    comps = json.loads(path.read_text())["comparisons"]
    if path.name != "comparisons.json":
        return {c["name"]: maze_report.comparison_cells(c) for c in comps}
    out = {c["name"]: urlb_report.comparison_cells(c) for c in comps}
    for c in comps:
        out.update(urlb_report.per_task_cells(c))
    return out


def test_verdict_tables_parse():
    text = "x\n<!-- verdicts: a.json -->\n\n| comparison | verdict |\n|---|---|\n| A vs B | ahead |\n\nafter"
    assert verdict_tables(text) == [("a.json", [{"comparison": "A vs B", "verdict": "ahead"}], (1, 6))]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_verdict_in_the_docs_is_the_reports(page):
    """Each table under a `<!-- verdicts: FILE -->` marker holds rows of FILE's comparisons: every cell is the
    report's own, the verdict among them."""
    for target, rows, _ in verdict_tables(page.read_text()):
        want = report_cells(ROOT / target)
        assert rows, f"{page.name}: the verdict table of {target} is empty"
        for row in rows:
            name = row["comparison"]
            assert name in want, f"{page.name}: {name!r} is no comparison of {target}"
            assert "verdict" in row and set(row) <= set(want[name]), f"{page.name}: {set(row) - set(want[name])}"
            assert {k: want[name][k] for k in row} == row, f"{page.name}: {name} differs from {target}"


def unquoted(text: str) -> str:
    """`text` with each quotation ("...", or curly “...”) blanked; an unpaired mark fails, so that it cannot make
    the rest of a section a quotation."""
    assert text.count('"') % 2 == 0 and text.count("“") == text.count("”"), f"an unpaired quotation mark: {text[:80]}"
    return QUOTED.sub(" ", text)


def comparative_words(text: str) -> list[str]:
    """The comparative verdict words of `text` outside its quotations."""
    return [m.group(0) for m in COMPARATIVE_WORDS.finditer(unquoted(text))]


def test_comparative_words_outside_quotations_only():
    assert comparative_words('The paper: "HUSD consistently surpasses CIC" and “BeCL trails”.') == []
    assert comparative_words('HUSD outperforms CIC, "as the paper says".') == ["outperforms"]
    assert comparative_words('"the MMD reward dominate" and the noise Dominates it') == ["Dominates"]
    assert comparative_words("a larger lambda leads to clusters; HUSD leads; it beat CIC") == ["leads", "beat"]
    assert comparative_words("it is better than CIC and won't lose") == ["better than", "lose"]
    with pytest.raises(AssertionError, match="unpaired"):
        comparative_words('HUSD wins, "as CIC does')


MIN_RUNS_RULE = (f'the rule gives a side with fewer than {["no", "one", "two", "three"][verdicts.MIN_RUNS]} runs '
                 'per task "cannot tell" whatever its intervals')
"""docs/urlb.md's statement of verdicts.MIN_RUNS, which names the verdict as the rule does"""


def claim_section(name: str, heading: str) -> str:
    """The section of page `name` under `heading`, up to the next heading of its level or above (a `#` line in a
    code block is no heading), on one line, with its generated tables (the verdict tables among them) and README's
    ledger blanked."""
    from tools import docs_tables, ledger

    text = (ROOT / name).read_text()
    lines = text.splitlines()
    for _, _, (a, b) in verdict_tables(text):
        lines[a:b] = [""] * (b - a)
    for _, _, a, b, _ in docs_tables.tables(text):
        lines[a:b] = [""] * (b - a)
    if ledger.LEDGER_START in lines:
        a, b = lines.index(ledger.LEDGER_START), lines.index(ledger.LEDGER_END)
        lines[a:b + 1] = [""] * (b + 1 - a)
    start = lines.index(heading)
    level = heading.split()[0]
    fenced, end = False, len(lines)
    for i in range(start + 1, len(lines)):
        fenced ^= lines[i].startswith("```")
        if not fenced and re.match(rf"#{{1,{len(level)}}} ", lines[i]):
            end = i
            break
    return " ".join(" ".join(lines[start:end]).split())


def test_claim_section_reaches_past_code_blocks():
    section = claim_section("docs/urlb.md", "## URLB at reduced scale")
    assert section.startswith("## URLB at reduced scale") and "# results/urlb_reduced/ keeps" in section
    assert "## Finetuning's skill sweep" not in section and "The control's final quadruped_stand returns" in section


def test_claim_sections_state_verdicts_only_in_verdict_tables():
    """In the results sections, 'ahead', 'behind' and 'cannot tell' appear only in verdict tables and in the
    rule, which docs/urlb.md states word for word as verdicts.RULE (and its MIN_RUNS as MIN_RUNS_RULE); comparative
    verdict words (COMPARATIVE_WORDS: outperforms, beats, leads, ...) appear only inside quotations."""
    urlb = " ".join((ROOT / "docs" / "urlb.md").read_text().split())
    assert verdicts.RULE in urlb and MIN_RUNS_RULE in urlb
    for name, heading in CLAIM_SECTIONS:
        section = claim_section(name, heading)
        assert not comparative_words(section), f"{name}, {heading}: {comparative_words(section)}"
        section = section.replace(verdicts.RULE, "").replace(MIN_RUNS_RULE, "")
        assert not VERDICT_WORDS.findall(section), f"{name}, {heading}: {VERDICT_WORDS.findall(section)}"


def test_committed_results_hold_no_machine_paths():
    """No committed run's config.json or adopted_from.json names a folder of the machine that made it."""
    found = []
    for path in sorted((ROOT / "results").rglob("*.json")):
        if path.name in ("config.json", "adopted_from.json"):
            found += [f"{path.relative_to(ROOT)}: {k}" for k, v in json.loads(path.read_text()).items()
                      if isinstance(v, str) and v.startswith("/")]
    assert not found


def test_committed_snapshots_hold_no_machine_paths():
    """No committed snapshot's stored arguments name a folder of the machine that made it (tools/urlb_mmd.py's
    collect rewrites them as it copies)."""
    import torch

    found = []
    for path in sorted((ROOT / "results").rglob("snapshot_*.pt")):
        args = torch.load(path, map_location="cpu", weights_only=False, mmap=True).get("args", {})
        found += [f"{path.relative_to(ROOT)}: {k}" for k, v in args.items() if isinstance(v, str) and v.startswith("/")]
    assert not found


def test_committed_runs_record_the_device_they_used():
    """`cuda` in a committed config.json is the device the run used: false for every run made with a CPU build of
    torch (which cannot use CUDA)."""
    wrong = [str(p.relative_to(ROOT)) for p in sorted((ROOT / "results").rglob("config.json"))
             if (c := json.loads(p.read_text())).get("versions", {}).get("torch", "").endswith("+cpu")
             and c.get("cuda") is not False]
    assert not wrong, f"{len(wrong)} config.json say cuda where torch had no CUDA: {wrong[:5]}"


def and_list(items) -> str:
    """"0", "0 and 1", "0, 1 and 2"."""
    items = list(items)
    return " and ".join([", ".join(items[:-1]), items[-1]] if len(items) > 1 else items)


@pytest.mark.parametrize("domain", ["walker", "quadruped"])
def test_husd_lambda_1000_seeds_and_shares_are_the_reports(domain):
    """README and docs/urlb.md give HUSD (λ=1000)'s seeds on a domain as the committed report has them (its seeds
    with a run on each of the domain's tasks, report.md's count), its pretraining runs' end-of-training MMD shares
    and finetuning scores as comparisons.json's mmd_share."""
    folder = ROOT / "results" / "urlb_reduced"
    saved = json.loads((folder / domain / "comparisons.json").read_text())
    report = (folder / domain / "report.md").read_text()
    runs = json.loads((folder / "runs.json").read_text())["runs"]
    page = " ".join((ROOT / "docs" / "urlb.md").read_text().split())
    readme = " ".join((ROOT / "README.md").read_text().split())
    seeds = sorted(set.intersection(*({r["seed"] for r in runs if r["exp_name"] == "husd_ddpg_lam1000"
                                       and r["env_id"] == t and r["stage"] == "finetune"} for t in saved["tasks"])))
    assert f"| HUSD (λ=1000) | {len(seeds)} |" in report
    listed = and_list(map(str, seeds))
    s = "s" if len(seeds) > 1 else ""
    count = {1: "one seed", 2: "two seeds", 3: "three seeds"}[len(seeds)]
    tasks = {3: "three", 4: "four"}[len(saved["tasks"])]
    lead = "HUSD at lambda 1000" if domain == "walker" else f"On {domain}, HUSD at lambda 1000"
    assert f"{lead} has {count} on the {tasks} tasks (seed{s} {listed}" in page
    if domain == "walker":
        assert f"(HUSD (λ=1000): seed{s} {listed})" in page
        assert f"HUSD (λ=1000), with seed{s} {listed}." in readme
        lam15 = [r["ratio"] for r in saved["mmd_share"]["runs"] if r["exp_name"] == "husd_ddpg"]
        assert f"pilot and {min(lam15):.3f} to {max(lam15):.3f} in the lambda-15 second pretrainings" in page
    else:
        assert f"(HUSD (λ=1000): seed{s} {listed}" in readme
        walker = [r["ratio"] for r in json.loads((folder / "walker" / "comparisons.json").read_text())["mmd_share"]
                  ["runs"] if r["exp_name"] == "husd_ddpg_lam1000"]
        assert f"against {min(walker):.2f} to {max(walker):.2f} on walker at the same lambda" in page
    rows = sorted((r for r in saved["mmd_share"]["runs"] if r["exp_name"] == "husd_ddpg_lam1000"),
                  key=lambda r: r["seed"])
    rows = [r for r in rows if r["seed"] in seeds]  # a seed still finetuning has a share and no score yet
    assert [r["seed"] for r in rows] == seeds and {r["domain"] for r in rows} == {domain}
    shares = and_list(f"{r['ratio']:.2f}" for r in rows)
    scores = and_list(f"{r['finetune_score']:.3f}" for r in rows)
    verb = "MMD shares at the end of training are" if s else "MMD share at the end of training is"
    where = "`mmd_share.md`" if domain == "walker" else f"`{domain}/report.md`"
    assert f"{verb} {shares} (seed{s} {listed}, {where})" in page
    assert f"finetuning runs ({scores})" in page
    assert f"from {saved['mmd_share']['min_runs']} such runs on" in page


def curves_final_cells(path: Path) -> dict[str, dict[str, str]]:
    """{task: {method display name: cell}} of the last row of each task's table in a report's curves.md."""
    out, task, head = {}, None, []
    for line in path.read_text().splitlines():
        if line.startswith("### "):
            task = line[4:].strip()
        elif line.startswith("| frame |"):
            head = cells(line)
        elif task and line.startswith("| ") and "---" not in line:
            out[task] = dict(zip(head[1:], cells(line)[1:], strict=True))  # the last row wins
    return out


def table_rows(lines: list[str], head: str) -> list[list[str]]:
    """The cells of the first table whose header line starts with `head`: the header, then each row below the rule."""
    start = next(i for i, line in enumerate(lines) if line.startswith(head))
    end = next(i for i in range(start, len(lines)) if not lines[i].startswith("|"))
    return [cells(lines[start]), *(cells(r) for r in lines[start + 2:end])]


@pytest.mark.parametrize("domain", ["walker", "quadruped", "jaco"])
def test_urlb_reduced_score_table_is_the_reports(domain):
    """docs/urlb.md's table of final normalised returns on a domain: one row per method of the committed report of
    that domain, each cell the report's (curves.md's last row, aggregates.json's IQM and OG), and the seed count
    report.md gives; the table is the `scores` kind of tools/docs_tables.py (rendered anew by its command)."""
    folder = ROOT / "results" / "urlb_reduced" / domain
    first = next(t for t in urlb_env.TASKS if t.startswith(f"{domain}_"))
    lines = (ROOT / "docs" / "urlb.md").read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"| method | seeds | {first} |"))
    assert lines[start - 2].startswith(f"<!-- scores: results/urlb_reduced/{domain}/comparisons.json"), lines[start - 2]
    head, *body = table_rows(lines, f"| method | seeds | {first} |")
    rows = [dict(zip(head, r, strict=True)) for r in body]
    paper = [r for r in rows if " in the paper" in r["method"]]
    rows = [r for r in rows if r not in paper]
    tasks = head[2:-2]
    for r in paper:  # "HUSD in the paper (Table 4 / expert score, ...)": the paper's means / the same expert scores
        m = next(k for k, v in urlb_names.DISPLAY_NAMES.items() if r["method"].startswith(f"{v} in the paper"))
        table4 = urlb_report.PAPER_TABLE4[m]
        assert {t: r[t] for t in tasks} == {t: f"{table4[t][0] / urlb_env.expert_score(t, 'husd'):.3f}"
                                            for t in tasks}, r["method"]
    names = json.loads((folder / "comparisons.json").read_text())["display_names"]
    aggs = json.loads((folder / "aggregates.json").read_text())
    finals = curves_final_cells(folder / "curves.md")
    report = (folder / "report.md").read_text()
    assert [r["method"] for r in rows] == [names[m] for m in sorted(aggs, key=lambda m: -aggs[m]["IQM"][0])]
    for r in rows:
        m = next(k for k, v in names.items() if v == r["method"])
        assert f"| {r['method']} | {len(r['seeds'].split(', '))} |" in report, r["method"]
        assert {t: r[t] for t in tasks} == {t: finals[t][r["method"]] for t in tasks}, r["method"]
        for col, metric in ((head[-2], "IQM"), (head[-1], "OG")):
            p, lo, hi = aggs[m][metric]
            assert r[col] == f"{p:.3f} [{lo:.3f}, {hi:.3f}]", (r["method"], metric)


def test_urlb_extension_costs_are_the_runs_files():
    """The minutes docs/urlb.md quotes for the grid's extension (quadruped, HUSD (λ=1000), walker_walk) are the
    ranges of the committed runs.json."""
    runs = json.loads((ROOT / "results" / "urlb_reduced" / "runs.json").read_text())["runs"]
    ext = [r for r in runs if not r["run"].startswith("urlb_reduced_walk/")  # the second pretrainings: below
           and (r["domain"] == "quadruped" or r["exp_name"].endswith("_lam1000") or r["env_id"] == "walker_walk")]

    def span(keep) -> str:
        m = [r["minutes"] for r in ext if keep(r)]
        return f"{round(min(m))}-{round(max(m))}"
    want = (f"pretraining {span(lambda r: r['stage'] == 'pretrain')} minutes, a finetuning run "
            f"{span(lambda r: r['stage'] == 'finetune' and r['exp_name'] != 'ddpg')} minutes for the pretrained "
            f"methods, {span(lambda r: r['exp_name'] == 'ddpg' and r['domain'] == 'quadruped')} for the control on "
            f"quadruped and {span(lambda r: r['exp_name'] == 'ddpg' and r['env_id'] == 'walker_walk')} for the "
            "control on walker_walk")
    assert want in " ".join((ROOT / "docs" / "urlb.md").read_text().split())


WALK = ROOT / "results" / "urlb_reduced_walk"
WALK_METHODS = ("cic_ddpg", "husd_ddpg", "apt_ddpg", "becl_ddpg", "moss_ddpg")
"""the methods whose walker_walk runs finetune from a second pretraining, in `results/urlb_reduced_walk/`"""


def walker_walk_text() -> str:
    """docs/urlb.md's account of walker_walk's second pretrainings, from the committed files: the seeds of each
    method's walker_walk finetuning runs in `results/urlb_reduced_walk/` and the minutes of those runs and of
    the second pretrainings they start from (each run's done.json)."""
    done = sorted(WALK.rglob("done.json"))
    parts = []
    for m in urlb_names.by_name(WALK_METHODS):
        seeds = sorted(int(d.parent.name.removeprefix("seed")) for d in done
                       if d.parts[-4:-2] == ("walker_walk", m))
        name = "HUSD (λ=15)" if m == "husd_ddpg" else urlb_names.DISPLAY_NAMES[m]  # the test below checks 15
        parts.append(f"{name}: seed{'s' if len(seeds) != 1 else ''} "
                     + (", ".join(map(str, seeds)) or "none"))
    minutes = {stage: [json.loads(d.read_text())["time_s"] / 60 for d in done if d.parts[-5] == stage]
               for stage in ("pretrain", "finetune")}
    span = {s: f"{round(min(v))}-{round(max(v))}" for s, v in minutes.items()}
    return (f"walker_walk's finetuning runs from second pretrainings (`results/urlb_reduced/runs.md`): "
            f"{'; '.join(parts)}. A second pretraining took {span['pretrain']} minutes and a "
            f"walker_walk finetuning from it {span['finetune']} (each run's `done.json` in "
            f"`results/urlb_reduced_walk/`)")


def walk_relation_text() -> str:
    """docs/urlb.md's relation between the MMD share and the walker_walk score: the walker_walk report's
    Spearman's rho and its exact permutation p-value (comparisons.json's mmd_share)."""
    rel = json.loads((WALK / "comparisons.json").read_text())["mmd_share"]["domains"]["walker"]
    return (f"over its {rel['n']} runs, Spearman's rho between the share and the score is "
            f"{rel['spearman_rho']:+.2f} (exact permutation p = {rel['p_value']:.3f})")


def test_walker_walk_share_relation_is_the_reports():
    assert walk_relation_text() in " ".join((ROOT / "docs" / "urlb.md").read_text().split())


def test_walker_walk_second_pretrainings_are_the_committed_runs():
    want = walker_walk_text()
    assert want in " ".join((ROOT / "docs" / "urlb.md").read_text().split()), want
    done = {str(d.parent.relative_to(WALK)) for d in WALK.rglob("done.json")}
    assert done, "results/urlb_reduced_walk/ holds no finished run"
    for run in done:  # only the second pretrainings and their finetuning runs, each with its files
        stage, where, name, seed = run.split("/")
        assert (stage, where) in (("pretrain", "walker"), ("finetune", "walker_walk")) and name in WALK_METHODS, run
        assert {"config.json", "eval.csv", "done.json", "scalars.csv"} <= {f.name for f in (WALK / run).iterdir()}
        cfg = json.loads((WALK / run / "config.json").read_text())
        assert cfg["run_dir"] == f"runs/urlb_reduced_walk/{run}" and cfg["hidden_dim"] == cfg["batch_size"] == 256
        if name == "husd_ddpg":
            assert cfg["mmd_lambda"] == 15.0, run
        if stage == "finetune":
            want = f"runs/urlb_reduced_walk/pretrain/walker/{name}/{seed}/snapshot_250000.pt"
            assert cfg["snapshot_path"] == want, run


# every generated table of the pages: (kind, file) in page order; deleting a marker, or its table, fails here
MARKERS = {
    "README.md": [("maze_means", "results/maze/summary.json"),
                  ("verdicts", "results/urlb_reduced/quadruped/comparisons.json")],
    "maze_study.md": [("maze_cells", "results/maze/summary.json"), ("verdicts", "results/maze/summary.json"),
                      ("maze_cells", "results/maze/summary.json"), ("verdicts", "results/maze/summary.json"),
                      ("verdicts", "results/maze/summary.json"), ("maze_cells", "results/maze/summary.json"),
                      ("verdicts", "results/maze/summary.json"), ("maze_cells", "results/maze/summary.json"),
                      ("verdicts", "results/maze/summary.json"), ("mmd_vs_mi", "results/maze/mmd_vs_mi.json")],
    "urlb.md": [("verdicts", "results/urlb_scratch/clamp/comparisons.json"),
                ("verdicts", "results/urlb_scratch/walk_sets/comparisons.json"),
                *[(k, f"results/urlb_reduced/{d}comparisons.json")
                  for k, d in (("scores", "walker/"), ("verdicts", "walker/"), ("verdicts", "quadruped/"),
                               ("verdicts", ""), ("verdicts", "jaco/"), ("verdicts", "all_tasks/"),
                               ("verdicts", "walker/"), ("verdicts", "walker/"),
                               ("verdicts", "quadruped/"), ("verdicts", "quadruped/"), ("verdicts", ""),
                               ("verdicts", "walker/"), ("verdicts", "walker/"), ("order", "walker/"),
                               ("scores", "quadruped/"), ("verdicts", "quadruped/"), ("verdicts", "quadruped/"),
                               ("verdicts", ""), ("order", "quadruped/"), ("order_focus", "quadruped/"),
                               ("order", "jaco/"), ("order_focus", "jaco/"),
                               ("scores", "jaco/"), ("verdicts", "jaco/"), ("scores", "all_tasks/"),
                               ("verdicts", "all_tasks/"))],
                ("sweep", "results/skill_sweep/skill_sweep.json"),
                ("sweep_repeat", "results/skill_sweep/repeat/skill_sweep.json"),
                ("noise", "results/mmd_noise/noise.json"), ("noise", "results/mmd_noise/maze/noise.json"),
                ("noise", "results/mmd_noise/rows/noise.json"), ("shares", "results/urlb_pilot/mmd_share.json"),
                ("choices", "results/urlb_pilot/mmd_share.json")],
}


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_generated_tables_in_the_docs_are_their_files_rendered(page):
    """Every table under a `<!-- KIND: FILE -->` marker is, line for line, what tools/docs_tables.py renders from
    FILE, none is empty, and each page has the markers it must have."""
    from tools import docs_tables

    text = page.read_text()
    found = docs_tables.tables(text)
    assert [(k, f) for k, f, *_ in found] == MARKERS.get(page.name, []), page.name
    assert all(end > start + 2 for _, _, start, end, _ in found), f"{page.name}: an empty generated table"
    assert docs_tables.refresh(text) == text, f"{page.name}: a generated table differs; run python -m tools.docs_tables"


RUNS, QUAD = "results/urlb_reduced/runs.json", "results/urlb_reduced/quadruped/comparisons.json"
JACO = "results/urlb_reduced/jaco/comparisons.json"
SWEEP, SWEEP_REPEAT = "results/skill_sweep/skill_sweep.json", "results/skill_sweep/repeat/skill_sweep.json"
SPANS = {
    "README.md": [("husd_row", QUAD)],
    "urlb.md": [("seeds", JACO), *[("husd_row", QUAD)] * 4, ("runs_list", RUNS), ("runs_cost", RUNS),
                ("runs_cost", RUNS), *[("seeds", JACO)] * 3, *[("husd_row", JACO)] * 3, *[("sweep", SWEEP)] * 2,
                *[("sweep", SWEEP)] * 3, *[("sweep", SWEEP_REPEAT)] * 3],
}
"""the sentences of each page that tools/docs_text.py renders (kind, file), in order: none may be dropped"""


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_generated_sentences_are_their_files_rendered(page):
    text = page.read_text()
    assert [(k, f) for k, f, _ in docs_text.spans(text)] == SPANS.get(page.name, []), page.name
    assert docs_text.refresh(text, page.name, ROOT) == text, f"{page.name}: stale; run python -m tools.docs_tables"


def test_skill_sweep_repeat_runs_have_both_choices():
    """The second reset's file, whose counts docs/urlb.md states (docs_text's `sweep` spans), has both choices of
    every run."""
    again = json.loads((ROOT / "results" / "skill_sweep" / "repeat" / "skill_sweep.json").read_text())["runs"]
    assert again and all("repeat_same" in r for r in again)


def test_the_quadruped_candidates_spread_is_the_files():
    """docs/urlb.md's sentence on how far apart quadruped's candidates score: each number the summary's, the
    ordering it states true of them."""
    rows = {r["method"]: r for r in json.loads((ROOT / "results" / "skill_sweep" / "skill_sweep.json").read_text())
            ["summary"] if r["domain"] == "quadruped"}
    step, spread = "mean_step_back_to_back", "mean_spread_reset"
    low, cic, own = rows["husd_ddpg_lam1000"], rows["cic_ddpg"], rows["husd_ddpg_lam100"]
    want = (f"On quadruped the candidates of HUSD (λ=1000) score closest together (mean step {low[step]:.4f}, spread "
            f"{low[spread]:.4f}; CIC {cic[step]:.4f} and {cic[spread]:.4f}; HUSD (λ=100) {own[step]:.4f} and "
            f"{own[spread]:.4f})")
    page = docs_text.plain((ROOT / "docs" / "urlb.md").read_text())
    assert want in page
    assert all(low[k] == min(r[k] for r in rows.values()) for k in (step, spread))
    assert own[step] >= cic[step] and own[spread] >= cic[spread]  # "at least as far apart as CIC's on both"
    hsic = rows["husd_ddpg_lam1000_hsic"]  # its numbers: docs_text's `sweep` spans
    assert "score closer together back to back than CIC's and farther apart than CIC's from a reset" in page
    assert hsic[step] < cic[step] and hsic[spread] > cic[spread]


def test_the_docs_command_rewrites_a_stale_cell(tmp_path, capsys):
    """`python -m tools.docs_tables --check` finds a hand-edited verdict, maze mean, noise number, lambda-ablation
    mean and correlation verdict; without --check it writes the report's cells back, and then --check is clean."""
    from tools import docs_tables

    shutil.copytree(ROOT / "docs", tmp_path / "docs")
    shutil.copy(ROOT / "README.md", tmp_path / "README.md")
    (tmp_path / "results").symlink_to(ROOT / "results")
    readme, urlb, maze = tmp_path / "README.md", tmp_path / "docs" / "urlb.md", tmp_path / "docs" / "maze_study.md"
    good = {p: p.read_text() for p in (readme, urlb, maze)}
    row = next(line for line in good[readme].splitlines() if line.startswith("| HUSD (λ=1000) vs CIC |"))
    mean = next(line for line in good[readme].splitlines() if line.startswith("| HUSD | "))
    readme.write_text(good[readme].replace(row, row.rsplit("|", 2)[0] + "| ahead |")
                      .replace(mean, mean.replace(" ± ", "1 ± ", 1)))  # a maze mean edited by hand
    start, end = docs_tables.tables(good[urlb])[-5][2:4]  # the first noise table
    lines = good[urlb].splitlines()
    lines[start + 2] = lines[start + 2].replace("0.", "9.", 1)
    urlb.write_text("\n".join(lines) + "\n")
    lam = next(line for line in good[maze].splitlines() if line.startswith("| 1e3 | 3 |"))
    rho = next(line for line in good[maze].splitlines() if line.startswith("| all runs | 70 |"))
    maze.write_text(good[maze].replace(lam, lam.replace(" ± ", "1 ± ", 1)).replace(rho, rho.replace("agree", "x", 1)))
    assert docs_tables.main(docs_tables.Args(check=True), tmp_path) == 1
    assert "README.md: stale" in capsys.readouterr().out and readme.read_text() != good[readme]
    assert docs_tables.main(docs_tables.Args(), tmp_path) == 0
    assert {p: p.read_text() for p in (readme, urlb, maze)} == good
    assert docs_tables.main(docs_tables.Args(check=True), tmp_path) == 0


def test_a_maze_table_row_or_column_the_report_lacks_is_an_error():
    """A maze_cells row must name a run set of summary.json and each column a metric: the error names the page and
    what is wrong (lambda 7 was never trained; 'speed' is no metric)."""
    from tools import docs_tables

    head = "<!-- maze_cells: results/maze/summary.json maze=square_a -->\n\n| lambda | coverage |\n|---|---|\n"
    with pytest.raises(KeyError, match="p.md, results/maze/summary.json: square_a/husd_lambda7 is no run set"):
        docs_tables.refresh(head + "| 7 | 0.5 |\n", "p.md")
    with pytest.raises(KeyError, match="no metric for the column 'speed'"):
        docs_tables.refresh(head.replace("coverage", "speed") + "| 15 | 0.5 |\n", "p.md")
    agg = json.loads((ROOT / "results/maze/summary.json").read_text())["aggregate"]
    cover = agg["square_a/husd"]["coverage_all_0.5"]
    assert f"| 15 (default) | {maze_report.fmt(cover)} |" in docs_tables.refresh(head + "| 15 (default) | 0 |\n")


def test_every_comparison_of_a_quoted_report_is_in_the_docs():
    """A page's verdict table chooses its rows, but across README and the docs each comparison of a report they
    quote appears in some table: no awkward row of the report is left out."""
    shown: dict[str, set[str]] = {}
    for page in PAGES:
        for target, rows, _ in verdict_tables(page.read_text()):
            shown.setdefault(target, set()).update(r["comparison"] for r in rows)
    assert shown, "no verdict table in the docs"
    for target, names in shown.items():
        comps = [c["name"] for c in json.loads((ROOT / target).read_text())["comparisons"]]
        assert not [c for c in comps if c not in names], f"{target}: comparisons in no docs table"


def husd_row_cells(exp_name: str, display: str) -> tuple[str, str, str]:
    """The seeds, end-of-training MMD shares and mean finetuning scores (as the docs list them: "0, 1 and 2") of a
    HUSD row's quadruped runs with a finetuning score (comparisons.json's mmd_share), after checking the seed count
    against report.md's."""
    folder = ROOT / "results" / "urlb_reduced" / "quadruped"
    saved = json.loads((folder / "comparisons.json").read_text())
    rows = sorted((r for r in saved["mmd_share"]["runs"] if r["exp_name"] == exp_name
                   and r.get("finetune_score") is not None), key=lambda r: r["seed"])
    assert rows, f"no {display} run with its finetuning in the quadruped report"
    assert f"| {display} | {len(rows)} |" in (folder / "report.md").read_text()
    return (and_list(str(r["seed"]) for r in rows), and_list(f"{r['ratio']:.2f}" for r in rows),
            and_list(f"{r['finetune_score']:.3f}" for r in rows))


def test_husd_lambda_100_seeds_and_shares_are_the_reports():
    """docs/urlb.md's HUSD (λ=100) on quadruped: the seeds the report keeps (report.md's count), each seed's
    end-of-training MMD share and mean finetuning score (comparisons.json's mmd_share)."""
    seeds, shares, scores = husd_row_cells("husd_ddpg_lam100", "HUSD (λ=100)")
    page = " ".join((ROOT / "docs" / "urlb.md").read_text().split())
    assert f"HUSD at quadruped's own lambda, 100 (its pilot's choice, the paper's estimator), has seeds {seeds}" in page
    assert f"HUSD (λ=100): seeds {seeds};" in " ".join((ROOT / "README.md").read_text().split())
    assert (f"MMD shares at the end of training are {shares} (seeds {seeds}, `quadruped/report.md`), beside the mean "
            f"normalised final score of each seed's finetuning runs ({scores})") in page


def test_husd_hsic_seeds_and_shares_are_the_reports():
    """docs/urlb.md's and README's HUSD (λ=1000, HSIC) on quadruped: the seeds the report keeps (report.md's count),
    each seed's end-of-training MMD share and mean finetuning score (comparisons.json's mmd_share)."""
    seeds, shares, scores = husd_row_cells("husd_ddpg_lam1000_hsic", "HUSD (λ=1000, HSIC)")
    page = docs_text.plain((ROOT / "docs" / "urlb.md").read_text())
    assert "(`husd_ddpg_lam1000_hsic`), pretrained and finetuned on the four tasks: " in page
    assert f" ({seeds})." in page
    assert f"HUSD (λ=1000, HSIC): seeds {seeds};" in docs_text.plain((ROOT / "README.md").read_text())
    assert (f"MMD share at the end of pretraining (per seed, `quadruped/report.md`): {shares}; mean normalised final "
            f"score of each seed's finetuning runs: {scores}.") in page
