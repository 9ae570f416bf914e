"""The paper's claims against this project's reports, in one table: `python -m tools.ledger`.

    python -m tools.ledger          # writes docs/ledger.md and README.md's block between LEDGER_START and LEDGER_END
    python -m tools.ledger --check    # writes nothing; exits 1 when either file is not what the reports give

Each claim of the paper (its words, short, and where it is) is tied to rows of the committed reports' JSON under
`results/` (tools/maze_report.py's `results/maze/summary.json`, tools/maze_mmd.py's `results/maze/mmd_vs_mi.json`,
tools/urlb_report.py's `results/urlb_reduced/comparisons.json`, `walker/` and `quadruped/comparisons.json`) and to the
`config.json` of the HUSD runs those rows compare (the lambda, the estimator, the width, the frames) and the seeds
the report keeps (those with a finished finetuning run on every task of the report).
Nothing is recomputed: the ledger's verdict is the report's verdict word read against the claim's direction
(`claim_verdict`), several rows combined by `combine`, a count of per-task verdicts by `count_verdict`.
tests/test_ledger.py checks that the committed page and README block are what this writes.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import tyro

from tools.urlb_names import PAPER_ESTIMATOR

ROOT = Path(__file__).resolve().parent.parent  # the repository root (this file is in tools/)
PAGE = Path("docs/ledger.md")
README = Path("README.md")
LEDGER_START, LEDGER_END = "<!-- ledger -->", "<!-- /ledger -->"

SUPPORTED, CONTRADICTED, CANNOT_TELL, UNTESTED = "supported", "contradicted", "cannot tell", "not yet tested"
OPPOSITE = {"ahead": "behind", "behind": "ahead"}
SYNONYMS = {"agree": "ahead", "disagree": "behind"}
"""tools/maze_mmd.py's words for a rank correlation whose interval lies above (below) 0"""
ESTIMATORS = {"incomplete": "incomplete U-statistic", "hsic": "HSIC U-statistic"}

MAPPING = (f"A claim says which way a comparison of a report should come out (A ahead of B, or A behind B). The "
           f"report's verdict, by the rule of `tools/verdicts.py`, in that direction makes the claim "
           f"**{SUPPORTED}**, in the other direction **{CONTRADICTED}**, and \"cannot tell\" leaves it "
           f"**{CANNOT_TELL}**; a claim with no report row (no run at that scale, domain or input) is "
           f"**{UNTESTED}**. tools/maze_mmd.py's \"agree\" and \"disagree\" (the rank correlation's interval "
           f"above or below 0) count as ahead and behind. A claim "
           f"read from several rows is {SUPPORTED} when every row supports it, {CONTRADICTED} when any row "
           f"contradicts it, {UNTESTED} when no row exists, and {CANNOT_TELL} otherwise. A claim of \"k of n "
           f"tasks\" read from m tasks' per-task verdicts allows m - ceil(k m / n) tasks to fall short: "
           f"{SUPPORTED} when at least ceil(k m / n) tasks support it, {CONTRADICTED} when more than m - ceil(k m "
           f"/ n) contradict it, {CANNOT_TELL} otherwise. \"Cannot tell\" on a claim of equal standing (\"as "
           f"much as\") means that the rule found no difference either way, which it cannot turn into equality.")


def claim_verdict(report: str | None, expect: str = "ahead") -> str:
    """The claim's verdict from a report's verdict word (None: no such row) when the claim expects `expect`."""
    if report is None:
        return UNTESTED
    word = SYNONYMS.get(report, report)
    if word == "cannot tell":
        return CANNOT_TELL
    if word not in OPPOSITE or expect not in OPPOSITE:
        raise ValueError(f"no claim verdict for the report's {report!r} against the expected {expect!r}")
    return SUPPORTED if word == expect else CONTRADICTED


def combine(found: list[str]) -> str:
    """One claim's verdict from the verdicts of its rows."""
    if not found or all(v == UNTESTED for v in found):
        return UNTESTED
    if CONTRADICTED in found:
        return CONTRADICTED
    if all(v == SUPPORTED for v in found):
        return SUPPORTED
    return CANNOT_TELL


def count_verdict(found: list[str], k: int, n: int) -> str:
    """A "k of n tasks" claim from the verdicts of the m tasks tested (MAPPING)."""
    tested = [v for v in found if v != UNTESTED]
    if not tested:
        return UNTESTED
    need = math.ceil(k * len(tested) / n)
    if tested.count(SUPPORTED) >= need:
        return SUPPORTED
    if tested.count(CONTRADICTED) > len(tested) - need:
        return CONTRADICTED
    return CANNOT_TELL


def tally(found: list[str]) -> str:
    """`3 supported, 1 contradicted of 4`."""
    parts = [f"{found.count(v)} {v}" for v in (SUPPORTED, CONTRADICTED, CANNOT_TELL, UNTESTED) if found.count(v)]
    return f"{', '.join(parts)} of {len(found)}" if found else ""


# ---------------------------------------------------------------------------------------------
# the claims
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Claim:
    words: str
    """the paper's words, short (quoted), or what it shows"""
    where: str
    """section, figure or table"""
    source: str | None = None
    """the report's JSON, relative to the root; None: nothing tested yet"""
    rows: tuple[str, ...] = ()
    """the report's comparisons (their `name`) the claim is read from"""
    expect: str = "ahead"
    tasks_of: str | None = None
    """read the per-task verdicts of this one comparison instead (a comparisons.json)"""
    of: tuple[int, int] | None = None
    """with tasks_of: the claim's "k of n tasks\""""
    untested: str = ""
    """for a claim with no source: the scale it needs"""
    readme: str = ""
    """its short form in README's block; empty: only on docs/ledger.md"""


MAZES = ("square_a", "square_tree")
WALKER, QUADRUPED = "results/urlb_reduced/walker/comparisons.json", "results/urlb_reduced/quadruped/comparisons.json"
ALL = "results/urlb_reduced/comparisons.json"
JACO, TWELVE = "results/urlb_reduced/jaco/comparisons.json", "results/urlb_reduced/all_tasks/comparisons.json"
MAZE, MMD_MI = "results/maze/summary.json", "results/maze/mmd_vs_mi.json"
SWEEP, SWEEP_REPEAT = "results/skill_sweep/skill_sweep.json", "results/skill_sweep/repeat/skill_sweep.json"
SMALL_LAMBDAS, LARGE_LAMBDAS = ("10", "15", "100", "1000"), ("10000", "100000")
RULE = "HUSD (λ: walker 1000, quadruped 100)"  # the all-task report's --combine row: each domain's rule lambda
RULE12 = "HUSD (λ: walker 1000, quadruped 100, jaco 100)"  # the same over all 12 tasks (all_tasks/)
FULL = "12 tasks (walker, quadruped, jaco), 12 seeds, 2M pretraining frames, width 1024"

CLAIMS = (
    Claim('"HUSD ... maintaining clear distinction between trajectories from multiple skills" (final-state '
          "accuracy above CIC's, MOSS's and BeCL's)", "Sec. 4.1, Figs. 2-3", MAZE,
          tuple(f"{m} final-state accuracy: HUSD vs {b}" for m in MAZES for b in ("CIC", "MOSS", "BeCL")),
          readme="Maze: HUSD's skills more distinguishable than CIC's, MOSS's, BeCL's (Sec. 4.1)"),
    Claim('"HUSD balances state-space coverage" (as much as the entropy-driven CIC and MOSS)', "Sec. 4.1, Figs. 2-3",
          MAZE, tuple(f"{m} coverage: HUSD vs {b}" for m in MAZES for b in ("CIC", "MOSS")),
          readme="Maze: HUSD covers as much as CIC and MOSS (Sec. 4.1)"),
    Claim('"BeCL ... fail[s] to achieve comprehensive state-space coverage" (HUSD\'s coverage above BeCL\'s)',
          "Sec. 4.1, Figs. 2-3", MAZE, tuple(f"{m} coverage: HUSD vs BeCL" for m in MAZES)),
    Claim("30 distinct skills on the tree maze: final-state accuracy above CIC's and MOSS's, 30 skills each",
          "Fig. 4", MAZE, tuple(f"square_tree final-state accuracy: HUSD, 30 skills vs {b}, 30 skills"
                                for b in ("CIC", "MOSS"))),
    Claim("30 skills on the tree maze: coverage above CIC's and MOSS's, 30 skills each", "Fig. 4", MAZE,
          tuple(f"square_tree coverage: HUSD, 30 skills vs {b}, 30 skills" for b in ("CIC", "MOSS"))),
    Claim('"On increasing the value of λ i.e. λ ∈ [10, 10^3], the skills start to differentiate" (final-state '
          "accuracy and I(final; z) against λ = 0)", "App. F (ii), Fig. 8", MAZE,
          tuple(f"square_a {m}: lambda {lam} vs lambda 0" for lam in SMALL_LAMBDAS
                for m in ("final-state accuracy", "I(final; z)"))),
    Claim('"Lower values of λ lead to broader state-space coverage" (every λ > 0 covers less than λ = 0)', "Fig. 8",
          MAZE, tuple(f"square_a coverage: lambda {lam} vs lambda 0" for lam in SMALL_LAMBDAS + LARGE_LAMBDAS),
          expect="behind"),
    Claim('"very large value of λ i.e. λ ∈ [10^4, 10^5] ... comes at the expense of exploration" (coverage below '
          "λ = 0's)", "App. F (iii), Fig. 8", MAZE,
          tuple(f"square_a coverage: lambda {lam} vs lambda 0" for lam in LARGE_LAMBDAS), expect="behind",
          readme="Maze: a very large λ costs coverage (Fig. 8)"),
    Claim('"excessively large λ values result in highly discriminable skills" (final-state accuracy and I(final; z) '
          "above λ = 0's)", "Fig. 8", MAZE,
          tuple(f"square_a {m}: lambda {lam} vs lambda 0" for lam in LARGE_LAMBDAS
                for m in ("final-state accuracy", "I(final; z)")),
          readme="Maze: a very large λ gives highly discriminable skills (Fig. 8)"),
    Claim('"HUSD outperforms all the algorithms" on the IQM: 0.80 against CIC 0.74, APT 0.73, BeCL 0.71 (HUSD\'s IQM '
          "above each)", "Sec. 4.2.2, Fig. 1", WALKER,
          tuple(f"HUSD (λ=1000) vs {b}" for b in ("CIC", "APT", "BeCL")),
          readme="URLB: HUSD (λ=1000)'s IQM above CIC's, APT's, BeCL's (Fig. 1)"),
    Claim("the same, HUSD at the maze's λ", "Sec. 4.2.2, Fig. 1", WALKER,
          tuple(f"HUSD (λ=15) vs {b}" for b in ("CIC", "APT", "BeCL"))),
    Claim("the same at the paper's scale", "Sec. 4.2.2, Fig. 1", untested=FULL),
    Claim('"HUSD consistently surpasses CIC": walker (IQM over its 4 tasks)', "Sec. 4.2.2, Table 4", WALKER,
          ("HUSD (λ=1000) vs CIC",)),
    Claim('"HUSD consistently surpasses CIC": quadruped (IQM over its 4 tasks)', "Sec. 4.2.2, Table 4", QUADRUPED,
          ("HUSD (λ=1000) vs CIC",),
          readme="URLB: HUSD above CIC on quadruped (Table 4), at walker's λ (1000; quadruped's own is 100)"),
    Claim('"HUSD consistently surpasses CIC": quadruped, HUSD at quadruped\'s own λ (100, its pilot\'s choice)',
          "Sec. 4.2.2, Table 4", QUADRUPED, ("HUSD (λ=100) vs CIC",),
          readme="URLB: the same at quadruped's own λ (100)"),
    Claim('"HUSD consistently surpasses CIC": quadruped, HUSD with the HSIC estimator at its rule\'s λ (1000)',
          "Sec. 4.2.2, Table 4", QUADRUPED, ("HUSD (λ=1000, HSIC) vs CIC",),
          readme="URLB: the same with the HSIC estimator (its λ, 1000)"),
    Claim('"HUSD consistently surpasses CIC": jaco (IQM over its 4 tasks), HUSD at jaco\'s own λ (100, its pilot\'s '
          "choice)", "Sec. 4.2.2, Table 4", JACO, ("HUSD (λ=100) vs CIC",), untested="HUSD's runs on jaco's 4 tasks",
          readme="URLB: HUSD above CIC on jaco (Table 4), at jaco's own λ (100)"),
    Claim('"HUSD consistently surpasses CIC": walker and quadruped together (IQM over 8 tasks)',
          "Sec. 4.2.2, Table 4", ALL, ("HUSD (λ=1000) vs CIC",)),
    Claim('"HUSD consistently surpasses CIC": walker and quadruped together, HUSD at each domain\'s own λ (walker '
          "1000, quadruped 100)", "Sec. 4.2.2, Table 4", ALL, (f"{RULE} vs CIC",),
          readme="URLB: HUSD above CIC on walker and quadruped together, each domain at its own λ (Table 4)"),
    Claim('"HUSD consistently surpasses CIC across 11/12 tasks", per task on the tasks tested here',
          "Sec. 4.2.2, Table 4", ALL, tasks_of="HUSD (λ=1000) vs CIC", of=(11, 12)),
    Claim('"HUSD consistently surpasses CIC": all three domains together (IQM over the 12 tasks), HUSD at each '
          "domain's own λ", "Sec. 4.2.2, Table 4", TWELVE, (f"{RULE12} vs CIC",),
          untested="HUSD's runs on all 12 tasks"),
    Claim('"HUSD consistently surpasses CIC across 11/12 tasks", per task over the 12 tasks, HUSD at each '
          "domain's own λ", "Sec. 4.2.2, Table 4", TWELVE, tasks_of=f"{RULE12} vs CIC", of=(11, 12),
          untested="HUSD's runs on all 12 tasks"),
    Claim('"HUSD consistently surpasses CIC across 11/12 tasks"', "Sec. 4.2.2, Table 4", untested=FULL,
          readme='URLB: "surpasses CIC across 11/12 tasks" (Table 4)'),
    Claim('pretrained skills "can be later utilised during finetuning" (URLB\'s premise: HUSD above the '
          "from-scratch control): walker",
          "Sec. 4.2, Fig. 5", WALKER, ("HUSD (λ=1000) vs DDPG, no pretraining",)),
    Claim("pretrained skills help finetuning: quadruped", "Sec. 4.2, Fig. 5", QUADRUPED,
          ("HUSD (λ=1000) vs DDPG, no pretraining",)),
    Claim("pretrained skills help finetuning: quadruped, HUSD at quadruped's own λ (100)", "Sec. 4.2, Fig. 5",
          QUADRUPED, ("HUSD (λ=100) vs DDPG, no pretraining",)),
    Claim("pretrained skills help finetuning: quadruped, HUSD with the HSIC estimator (λ=1000)", "Sec. 4.2, Fig. 5",
          QUADRUPED, ("HUSD (λ=1000, HSIC) vs DDPG, no pretraining",)),
    Claim("pretrained skills help finetuning: walker and quadruped together", "Sec. 4.2, Fig. 5", ALL,
          ("HUSD (λ=1000) vs DDPG, no pretraining",),
          readme="URLB: pretraining helps finetuning, walker and quadruped (Sec. 4.2)"),
    Claim("pretrained skills help finetuning: walker and quadruped together, HUSD at each domain's own λ",
          "Sec. 4.2, Fig. 5", ALL, (f"{RULE} vs DDPG, no pretraining",)),
    Claim("pretrained skills help finetuning: jaco, HUSD at jaco's own λ (100)", "Sec. 4.2, Fig. 5", JACO,
          ("HUSD (λ=100) vs DDPG, no pretraining",), untested="HUSD's runs on jaco's 4 tasks"),
    Claim('open direction: "MMD as an alternative approximation for Mutual Information" (MMD^2 ranks the skill sets '
          "as I(final; z) does: Spearman's rho above 0)", "Sec. 5", MMD_MI, ("final",),
          readme="MMD as an approximation of mutual information (Sec. 5, open)"),
    Claim('open direction: "extending it to pixel-based tasks"', "Sec. 5", untested="URLB from pixels",
          readme="Pixel-based tasks (Sec. 5, open)"),
)


# ---------------------------------------------------------------------------------------------
# reading the reports
# ---------------------------------------------------------------------------------------------


@dataclass
class Row:
    """One claim as read from its report."""
    claim: Claim
    verdict: str
    scale: str = ""
    husd: str = ""
    last3: str = "—"
    cluster: str = "—"
    borderline: str = "—"
    note: str = ""
    evidence: str | None = None
    rows: list[str] = field(default_factory=list)


def load(root: Path, rel: str) -> dict | None:
    path = root / rel
    return json.loads(path.read_text()) if path.exists() else None


def configs(root: Path, folders: list[str], domain: str, exp: str) -> list[dict]:
    """The config.json of every pretraining run of `exp` on `domain` under the report's run folders."""
    found = []
    for folder in folders:
        for path in sorted((root / folder / "pretrain" / domain / exp).glob("seed*/config.json")):
            found.append(json.loads(path.read_text()))
    return found


def kept_seeds(root: Path, folders: list[str], tasks: list[str], exp: str) -> set[int]:
    """The seeds of `exp` with a finished finetuning run on every one of `tasks` in the report's run folders: the
    seeds the report keeps (a seed still missing a task is left out of it)."""
    def seeds(task: str) -> set[int]:
        return {int(p.parent.name.removeprefix("seed")) for folder in folders
                for p in (root / folder / "finetune" / task / exp).glob("seed*/done.json")}
    return set.intersection(*(seeds(t) for t in tasks)) if tasks else set()


def maze_configs(root: Path, exp: str) -> list[dict]:
    return [json.loads(p.read_text()) for m in MAZES for p in sorted((root / "results/maze" / m / exp).glob(
        "seed*/config.json"))]


def one(values: set, what: str):
    if len(values) != 1:
        raise ValueError(f"the HUSD runs disagree on {what}: {sorted(map(str, values))}")
    return next(iter(values))


def husd_label(cfgs: list[dict], per_domain: dict[str, dict] | None = None) -> str:
    """`HUSD (λ=1000), incomplete U-statistic` from the runs' configs (several lambdas: listed); with `per_domain`
    ({domain: a config.json of that domain's runs}, a row made of one setting per domain) each domain's lambda:
    `HUSD (λ: walker 1000, quadruped 100), incomplete U-statistic`."""
    if not cfgs:
        raise ValueError("no config.json for a HUSD row of the ledger")
    lams = sorted({float(c["mmd_lambda"]) for c in cfgs})
    # a config.json without `mmd_estimator` predates the flag: its run used the one estimator there was, the paper's
    est = one({c.get("mmd_estimator", PAPER_ESTIMATOR) for c in cfgs}, "the estimator")
    shown = (": " + ", ".join(f"{d} {float(c['mmd_lambda']):g}" for d, c in per_domain.items()) if per_domain
             else "=" + ", ".join(f"{lam:g}" for lam in lams))
    return f"HUSD (λ{shown}), {ESTIMATORS.get(est, est)}"


def frames(n: int) -> str:
    return f"{n / 1e6:g}M" if n >= 1_000_000 else f"{n // 1000}k"


def seeds_text(counts: set[int]) -> str:
    lo, hi = min(counts), max(counts)
    return f"{lo} seeds" if lo == hi else f"{lo}-{hi} seeds"


def read_maze(root: Path, claim: Claim, report: dict, row: Row) -> None:
    comps = {c["name"]: c for c in report["comparisons"]}
    found = [comps.get(name) for name in claim.rows]
    verdicts = [claim_verdict(c["verdict"] if c else None, claim.expect) for c in found]
    row.verdict, row.rows = combine(verdicts), verdicts
    present = [c for c in found if c]
    husd = sorted({side for c in present for side in (c["a"], c["b"]) if side.startswith("husd")})
    cfgs = [c for exp in husd for c in maze_configs(root, exp)]
    if cfgs:
        row.husd = husd_label(cfgs)
        skills = one({c["skill_dim"] for c in cfgs}, "the skills")
        train = one({c["num_train_frames"] for c in cfgs}, "the frames")
        counts = {n for c in present for n in c["seeds"]}
        mazes = " + ".join(m for m in MAZES if any(c["maze"] == m for c in present))
        row.scale = f"maze ({mazes}), {skills} skills, {frames(train)} frames, {seeds_text(counts)} a side"
        if any(c["a"].startswith("husd_lambda") for c in present):
            row.scale += ", this code's λ scale"
    row.note = tally(verdicts)


def read_mmd_mi(claim: Claim, report: dict, row: Row) -> None:
    spearman = report["spearman"]
    final, traj = spearman["final"]["all runs"], spearman["trajectory"]["all runs"]
    row.verdict = claim_verdict(report.get("verdict"), claim.expect)
    row.scale = f"maze, the {final['n']} committed runs of every method"
    s = report["settings"]
    row.husd = (f"HUSD's statistic, {ESTIMATORS['incomplete']} (HUSD's R = {s['husd_R']}, rounded down to a multiple "
                f"of K); no λ, no training")
    row.note = (f"rho {final['rho']:.2f} [{final['lo']:.2f}, {final['hi']:.2f}] on final states (an association); "
                f"whole trajectories: {claim_verdict(report.get('verdict_trajectory'), claim.expect)}, rho "
                f"{traj['rho']:.2f} [{traj['lo']:.2f}, {traj['hi']:.2f}]")


def read_urlb(root: Path, claim: Claim, report: dict, row: Row) -> None:
    comps = {c["name"]: c for c in report["comparisons"]}
    names = (claim.tasks_of,) if claim.tasks_of else claim.rows
    found = [comps.get(name) for name in names]
    present = [c for c in found if c]
    husd = sorted({side for c in present for side in (c["a"], c["b"]) if side.startswith("husd")})
    domains = sorted({t.split("_")[0] for t in report["tasks"]}, key=["walker", "quadruped", "jaco"].index)
    combined = report.get("combined", {})  # a --combine row: each domain's runs are those of its own exp_name
    parts = [(d, combined.get(exp, {}).get(d, exp)) for exp in husd for d in domains]
    found_cfgs = [(d, c) for d, exp in parts for c in configs(root, report["runs"], d, exp)]
    cfgs = [c for _, c in found_cfgs]
    if cfgs:
        row.husd = husd_label(cfgs, dict(found_cfgs) if any(exp in combined for exp in husd) else None)
        width = one({c["hidden_dim"] for c in cfgs}, "the width")
        train = one({c["num_train_frames"] for c in cfgs}, "the frames")
        seeds = set.union(*(set.intersection(*(kept_seeds(root, report["runs"], [
            t for t in report["tasks"] if t.startswith(d + "_")], combined.get(exp, {}).get(d, exp)) for d in domains))
            for exp in husd))
        n = len(report["tasks"])
        row.scale = (f"{' + '.join(domains)} ({n} task{'s' if n != 1 else ''}), width {width}, {frames(train)} "
                     f"pretraining frames, {len(seeds)} seed{'s' if len(seeds) != 1 else ''}")
    if claim.tasks_of:
        c = found[0]
        per = [c["per_task"][t]["by_rule"] for t in report["tasks"]] if c else []
        verdicts = [claim_verdict(p["verdict"], claim.expect) for p in per]
        row.verdict = count_verdict(verdicts, *claim.of) if claim.of else combine(verdicts)
        row.borderline = flag([p.get("tail") for p in per])
        if c:
            row.note = f"per task, means over runs: {tally(verdicts)} tasks"
        row.rows = verdicts
        return
    verdicts = [claim_verdict(c["final"]["verdict"] if c else None, claim.expect) for c in found]
    row.verdict, row.rows = combine(verdicts), verdicts
    row.note = tally(verdicts) if len(verdicts) > 1 else ""
    for attr, key in (("last3", "last_mean"), ("cluster", "cluster")):
        if present and all(key in c for c in present):
            alt = combine([claim_verdict(c[key]["verdict"] if c else None, claim.expect) for c in found])
            setattr(row, attr, alt + (" (differs)" if alt != row.verdict else ""))
    row.borderline = flag([c["final"].get("tail") for c in present])


def flag(tails: list[dict | None]) -> str:
    """yes / no from the verdicts' tails (borderline: the cutoff within two Monte Carlo errors), with "on ties"
    where a verdict hangs on the replications exactly at the cutoff; — where the report has no tails."""
    if not tails or any(t is None for t in tails):
        return "—"
    word = "yes" if any(t["borderline"] for t in tails) else "no"
    return word + ("; on ties" if any(t.get("on_ties") for t in tails) else "")


def ledger(root: Path = ROOT, claims: tuple[Claim, ...] = CLAIMS) -> list[Row]:
    rows = []
    for claim in claims:
        row = Row(claim, UNTESTED, scale=claim.untested or "", husd="—")
        report = load(root, claim.source) if claim.source else None
        if report is not None:
            row.evidence = claim.source
            if claim.source.endswith("mmd_vs_mi.json"):
                read_mmd_mi(claim, report, row)
            elif claim.source.endswith("summary.json"):
                read_maze(root, claim, report, row)
            else:
                read_urlb(root, claim, report, row)
            if row.verdict == UNTESTED:
                row.evidence = None
        rows.append(row)
    return rows


# ---------------------------------------------------------------------------------------------
# the page and the README block
# ---------------------------------------------------------------------------------------------


def link(rel: str | None, page: Path) -> str:
    if rel is None:
        return "—"
    up = "../" * (len(page.parent.parts))
    return f"[{rel}]({up}{rel})"


def scale_text(r: Row) -> str:
    return f"not run: needs {r.scale}" if r.verdict == UNTESTED and r.claim.untested else r.scale or "—"


def sweep_note(root: Path) -> list[str]:
    """The ledger's note on the finetuning sweep, from tools/skill_sweep.py's committed files (none without them)."""
    path, again = root / SWEEP, root / SWEEP_REPEAT
    if not path.is_file() or not again.is_file():
        return []
    runs, twice = json.loads(path.read_text())["runs"], json.loads(again.read_text())["runs"]
    return ["", f"**The finetuning sweep.** Every URLB row finetunes the skill that the paper's back-to-back sweep "
            f"chose. Scored again from a reset before every candidate (`{SWEEP}`, "
            "[urlb.md](urlb.md#finetunings-skill-sweep-back-to-back-and-from-a-reset)), that choice is kept in "
            f"{sum(r['same'] for r in runs)} of the {len(runs)} committed walker and quadruped runs that logged "
            f"their sweep, and two resets from different initial states agree in {sum(r['repeat_same'] for r in twice)}"
            f" of {len(twice)} quadruped runs (`{SWEEP_REPEAT}`): at this scale the finetuned skill is close to a "
            "draw among the candidates, whichever protocol scores them."]


def page(rows: list[Row], root: Path = ROOT) -> str:
    sources = sorted({r.evidence for r in rows if r.evidence})
    out = ["# The paper's claims: the ledger", "",
           "Generated by `python -m tools.ledger` from the committed reports (never edit it by hand; "
           "tests/test_ledger.py checks it): " + ", ".join(f"`{s}`" for s in sources) + ", and the `config.json` "
           "of the HUSD runs they compare.", "",
           "Each row: a claim of *Skill Disentanglement in Reproducing Kernel Hilbert Space* (its words, short, and "
           "where), the scale at which this project tested it, the HUSD row it reads (its lambda and MMD "
           "estimator, read from the runs' `config.json`; one without `mmd_estimator` predates the flag and ran the "
           "paper's incomplete U-statistic, the only one there was), the verdict, the robustness columns of the "
           "report where it has them, and the evidence.", "",
           "**The verdict.** " + MAPPING, "",
           "**Robustness** (URLB reports only): *last 3*, the claim's verdict with each run scored by the mean of "
           "its last three evaluations; *seeds resampled*, by the cluster bootstrap that resamples whole "
           "pretraining seeds with their tasks kept together (with 3 seeds its intervals are wide and coarse); "
           "\"(differs)\" where either differs from the verdict. *Borderline*: the rule's 2.5% cutoff lies within "
           "two Monte Carlo errors of a verdict's deciding tail probability, so another bootstrap seed may give "
           "the other word; \"on ties\": a verdict that hangs on the replications exactly at the cutoff. — : the "
           "report has no such column.", "",
           "| claim | where | tested at | HUSD row | verdict | last 3 | seeds resampled | borderline | rows read "
           "| evidence |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r.claim.words} | {r.claim.where} | {scale_text(r)} | {r.husd} | **{r.verdict}** | {r.last3} | "
                   f"{r.cluster} | {r.borderline} | {r.note or '—'} | {link(r.evidence, PAGE)} |")
    counts = {v: sum(r.verdict == v for r in rows) for v in (SUPPORTED, CONTRADICTED, CANNOT_TELL, UNTESTED)}
    out += ["", f"{len(rows)} claims: " + ", ".join(f"{n} {v}" for v, n in counts.items()) + ".", "",
            "The scale of every URLB row is a reduced one (the paper's: " + FULL + "); a verdict here is the claim at "
            "that scale, not at the paper's. The maze's lambda values are this code's (its rewards are scaled "
            "differently from the paper's: [maze_study.md](maze_study.md)), so only the trend compares. The "
            "paper's first lambda statement (\"When λ is zero ... very similar to CIC\") holds by construction "
            "(lambda 0 is CIC's reward) and has no row. The walker_walk extension's own report "
            "(`results/urlb_reduced_walk/comparisons.json`, one task) is folded into the walker report and read "
            "through it.", *sweep_note(root)]
    return "\n".join(out) + "\n"


def readme_block(rows: list[Row]) -> list[str]:
    out = [LEDGER_START, f"| claim (all of them, with the HUSD row and robustness: [{PAGE}]({PAGE})) | tested at | "
                         "verdict | evidence |", "|---|---|---|---|"]
    for r in rows:
        if r.claim.readme:
            out.append(f"| {r.claim.readme} | {scale_text(r)} | {r.verdict} | {link(r.evidence, README)} |")
    out.append(LEDGER_END)
    return out


def with_block(text: str, block: list[str]) -> str:
    lines = text.splitlines()
    if lines.count(LEDGER_START) != 1 or lines.count(LEDGER_END) != 1:
        raise ValueError(f"README.md needs one {LEDGER_START} line and one {LEDGER_END} line")
    a, b = lines.index(LEDGER_START), lines.index(LEDGER_END)
    if b < a:
        raise ValueError(f"{LEDGER_END} comes before {LEDGER_START} in README.md")
    return "\n".join(lines[:a] + block + lines[b + 1:]) + ("\n" if text.endswith("\n") else "")


def outputs(root: Path = ROOT) -> dict[Path, str]:
    """{file: its text} for docs/ledger.md and README.md as the committed reports give them."""
    rows = ledger(root)
    return {root / PAGE: page(rows, root), root / README: with_block((root / README).read_text(), readme_block(rows))}


@dataclass
class Args:
    check: bool = False
    """write nothing; exit 1 when docs/ledger.md or README.md's block is not what the reports give"""


def main(args: Args, root: Path = ROOT) -> int:
    stale = []
    for path, text in outputs(root).items():
        if not path.exists() or path.read_text() != text:
            stale.append(path.relative_to(root))
            if not args.check:
                path.write_text(text)
    verb = "stale" if args.check else "rewritten"
    print("; ".join(f"{p}: {verb}" for p in stale) or "docs/ledger.md and README.md's block: current")
    return 1 if args.check and stale else 0


if __name__ == "__main__":
    try:
        sys.exit(main(tyro.cli(Args, prog="python -m tools.ledger")))
    except (FileNotFoundError, KeyError, ValueError, json.JSONDecodeError) as e:
        sys.exit(f"error: {e}")
