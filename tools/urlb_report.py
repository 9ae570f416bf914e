"""Aggregate URLB finetuning runs the way the paper does (rliable: IQM, mean, median, optimality gap), and
compare the methods by one verdict rule.

    python -m tools.urlb_report --runs runs/urlb --out results/urlb
    python -m tools.urlb_report --runs new/ old/ --labels new old --tasks walker_stand --out compare/   # two versions

Reads every finetuning run under --runs (a folder with config.json, mode "finetune", and eval.csv);
takes each run's final evaluation return (the row at the run's last frame), divides it by the expert
score of its task, and builds one (seeds x tasks) matrix per method (config's exp_name). rliable's
stratified bootstrap gives 95% intervals of IQM, mean, median and optimality gap (gamma = 1): its draws and
its intervals to the last digit, all replications computed at once (`verdicts.aggregate_intervals`).

The comparisons (`tools/verdicts.py`): HUSD against every other method and every other method against the
control `ddpg` (with --labels: each method of the first folder against the same method of the others), each
as the IQM difference and the probability of improvement with their stratified-bootstrap intervals, the
verdict of `verdicts.RULE` with its tail probability (the share of replications on the wrong side of the rule's
cutoff, its Monte Carlo error, and "borderline" where the cutoff lies within two errors of it), the same on the
mean of each run's last three evaluations (a robustness check; the protocol's score is the final one), the same
by a cluster bootstrap that resamples each method's pretraining seeds with the tasks that share a snapshot kept
together (`snapshot_blocks`, `verdicts.cluster_compare`; a second robustness check: a seed's runs on a domain's
tasks are not independent), and per task the difference of the means with its standard error and the verdict
rule on that task's final scores alone.
Beside the paper: per task, the order of the methods here and in the paper's Table 4 (normalised by the
same expert scores).

Writes `OUT/aggregates.json` ({exp_name: {"IQM": [point, low, high], ...}}, normalised scores as
fractions), `OUT/comparisons.json` (the rule, the --runs folders, every comparison, the paper's order), `OUT/report.md`,
`OUT/runs.md` / `OUT/runs.json` (every finished run under --runs, pretraining included, with its commit,
minutes and CPU, and the totals per stage, domain and method: `tools/urlb_costs.py`),
`OUT/per_task.md` (Table 4 style: mean return +- standard error per task, with the uniform random policy's
return from --random-returns as a reference row), `OUT/aggregates.png` (Fig. 1 style), the learning curves
`OUT/curves.png` and `OUT/curves.md` (normalised evaluation return against finetuning frames, mean +- standard
error over seeds, one panel per task) and `OUT/per_task.png` (each task's final normalised return per method:
every seed and the mean +- standard error; the random policy's mean a dashed line), and prints the report.
With --labels, the methods of each --runs folder are named "exp_name (label)", so that runs of two versions of
the code can be set side by side. A HUSD setting is named by its lambda and, where it is not the paper's, its MMD
estimator ("HUSD (λ=1000)", "HUSD (λ=1000, HSIC)": `tools/urlb_names.py`). For the HUSD pretraining runs under
--runs with a logged MMD share: `OUT/mmd_share.md`, `.json` and `.png` (`tools/urlb_mmd.py`), and the share against
the finetuning outcome in report.md and comparisons.json (`tools/urlb_mmd_outcome.py`).
--combine NAME=DOMAIN:EXP,... adds to the report over several domains a row made of one method per domain (HUSD
at each domain's own lambda: "HUSD (λ: walker 1000, quadruped 100)"); the domain reports show each EXP as itself,
and a combined row is not compared with a method whose runs it shares.

A method must have the same seeds on every task: a missing run is an error that names it (or, with
--allow-missing, the seeds it lacks are dropped for that method, a method with no seed finished on every
task is left out, and the report says so). Runs whose eval.csv stops before their last frame count as
missing; runs of different budgets are an error.
"""

from __future__ import annotations

import csv
import json
import math
import sys
import textwrap
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path, PurePosixPath
from types import MappingProxyType
from typing import Literal

import numpy as np
import tyro

import urlb_env
from tools import urlb_costs, urlb_mmd_outcome, verdicts
from tools.urlb_names import (
    CONTROL,
    DISPLAY_NAMES,
    FOCUS,
    PAPER_ESTIMATOR,
    HusdSetting,
    HusdSettings,
    by_name,
    display,
    is_husd,
)

# ---------------------------------------------------------------------------------------------
# Constants: the paper's numbers, the report's settings, its tables' columns
# ---------------------------------------------------------------------------------------------
# The paper's Table 4 (mean +- standard error of the final return over 12 seeds; 2M pretraining frames,
# 100k finetuning frames). Columns in urlb_env.TASKS order. None: the cell is illegible in our copy of the
# paper's text (the extraction garbled it), not a missing result.
_T4_COLUMNS = ("walker_flip", "walker_run", "walker_stand", "walker_walk", "quadruped_jump", "quadruped_run",
               "quadruped_stand", "quadruped_walk", "jaco_reach_bottom_left", "jaco_reach_bottom_right",
               "jaco_reach_top_left", "jaco_reach_top_right")
_T4_ROWS = {
    "icm": "426±14 232±18 851±22 545±31 181±30 102±13 255±39 110±16 101±8 115±10 116±10 114±8",
    "disagreement": "365±13 203±8 749±31 585±23 470±31 368±15 644±49 419±32 147±9 148±11 150±12 159±10",
    "rnd": "439±19 416±24 915±7 824±24 633±15 420±10 789±23 567±30 104±9 124±10 101±7 122±10",
    "proto": "504±17 353±30 914±18 831±25 550±56 393±36 716±54 663±68 126±10 129±11 142±5 156±7",
    "apt_ddpg": "688±37 505±22 966±2 919±18 600±53 422±29 785±54 674±82 116±9 122±6 122±10 133±10",
    "smm": "472±16 394±32 854±25 686±32 178±37 194±34 336±76 176±30 50±6 57±8 45±4 52±8",
    "diayn": "331±11 ? ? 444±36 493±51 391±33 ? 472±63 ? 29±3 14±4 16±2",
    "aps": "462±36 161±27 ? 601±49 433±44 311±28 ? 464±66 ? 86±11 71±7 78±6",
    "cic_ddpg": "566±31 418±25 938±7 826±42 590±8 428±9 763±17 608±21 144±6 148±11 141±13 159±8",
    "moss_ddpg": "772±35 478±14 956±4 924±7 313±21 250±15 421±20 202±6 115±9 132±6 105±9 120±9",
    "becl_ddpg": "? 430±20 952±4 801±34 584±49 ? ? ? ? 135±8 125±12 132±12",
    "husd_ddpg": "625±25 394±36 964±4 874±34 660±44 502±25 852±30 740±62 158±5 151±5 152±5 166±7",
}
PAPER_TABLE4: dict[str, dict[str, tuple[float, float] | None]] = {
    m: {t: None if c == "?" else tuple(float(v) for v in c.split("±")) for t, c in zip(_T4_COLUMNS, row.split(),
                                                                                     strict=True)}
    for m, row in _T4_ROWS.items()}
PAPER_AGGREGATES = {  # the paper's Fig. 1 / Sec. 4.2, point estimates as fractions of the expert score
    "husd_ddpg": {"IQM": 0.7962, "OG": 0.2233}, "cic_ddpg": {"IQM": 0.7378, "OG": 0.2732},
    "apt_ddpg": {"IQM": 0.7332, "OG": 0.2810}, "becl_ddpg": {"IQM": 0.7058, "OG": 0.3098}}
METRICS = ("IQM", "Mean", "Median", "OG")
EVAL_COLUMNS = ("frame", "episode_reward", "normalized_score")
LAST_EVALUATIONS = 3
"""the robustness check scores a run by the mean of its last this many evaluations"""
RANDOM_RETURNS = "results/urlb_random/random_returns.json"
"""the committed random-policy returns; a relative path is looked up beside this script when it is not in the
working directory"""
COMPARISON_COLUMNS = ("comparison", "IQM difference [95% CI]", "P(A > B) [95% CI]", "verdict",
                      "tail ± MC error", "borderline",
                      *(f"last {LAST_EVALUATIONS}: {c}" for c in ("IQM difference [95% CI]", "P(A > B) [95% CI]",
                                                                  "verdict")),
                      *(f"seeds resampled: {c}" for c in ("IQM difference [95% CI]", "P(A > B) [95% CI]", "verdict")))
"""report.md's comparison table; "seeds resampled": the cluster bootstrap (`comparisons`)"""
PER_TASK_COLUMNS = ("comparison", "difference of the means [95% CI]", "P(A > B) [95% CI]", "verdict",
                    "tail ± MC error", "borderline")
WIDE_SEEDS = 5
"""with at most this many seeds on a side, the report says how coarse the cluster bootstrap's intervals are and in
how many comparisons they are the wider"""
METRIC_TITLES = {"IQM": "IQM (higher is better)", "Mean": "Mean (higher is better)",
                 "Median": "Median (higher is better)", "OG": "Optimality gap (lower is better)"}


# ---------------------------------------------------------------------------------------------
# Arguments
# ---------------------------------------------------------------------------------------------
@dataclass
class Args:
    runs: tuple[str, ...] = ("runs/urlb",)
    """folders searched (recursively) for finetuning runs"""
    labels: tuple[str, ...] = ()
    """one label per --runs folder, or none: a labelled folder's methods are reported as "exp_name (label)" """
    tasks: tuple[str, ...] = ()
    """report only these tasks (default: every task with a finished run)"""
    out: str = "results/urlb"
    """where the tables, figure and aggregates.json go"""
    reps: int = 50_000
    """bootstrap replications (the paper / rliable default: 50,000)"""
    seed: int = 0
    """seed of the bootstrap"""
    expert_table: Literal["husd", "urlb"] = "husd"
    """expert scores for normalisation: the HUSD paper's Table 4 row or URLB's (walker_flip 799)"""
    methods: tuple[str, ...] = ()
    """keep only these exp_names (e.g. ddpg, husd_ddpg_lam1000; default: every method found)"""
    allow_missing: bool = False
    """report a study in progress: drop, per method, the seeds that lack a task, and leave out a method with
    no seed finished on every task, instead of stopping (the report lists what it dropped)"""
    label: str = ""
    """a note printed on every output, e.g. "REDUCED BUDGET: 6k pretraining frames" """
    random_returns: str = RANDOM_RETURNS
    """the uniform random policy's returns per task (`results/urlb_random/measure.py` writes them): a reference
    row in the per-task table and a line in per_task.png; "none" for neither"""
    domain_reports: bool = True
    """when the runs span several domains, also write each domain's report into OUT/<domain>/; with
    --no-domain-reports only the report over all tasks (a second all-task report beside a study's domain reports)"""
    combine: tuple[str, ...] = ()
    """rows of the report over several domains made of one method per domain, each NAME=DOMAIN:EXP,DOMAIN:EXP
    (e.g. husd_ddpg_rule=walker:husd_ddpg_lam1000,quadruped:husd_ddpg_lam100): NAME's runs are EXP's runs on its
    DOMAIN's tasks; NAME is a HUSD setting when its EXPs are; with --methods, its EXPs must be among them"""


# ---------------------------------------------------------------------------------------------
# Reading the runs
# ---------------------------------------------------------------------------------------------
@dataclass
class RunResult:
    method: str
    task: str
    seed: int
    frames: int
    final_return: float
    path: Path
    curve: dict[int, float]
    """evaluation return by frame"""
    mmd_lambda: float | None = None
    """a HUSD run's lambda (config.json), None for the other methods"""
    pretrained_in: str | None = None
    """the pretraining run folder its snapshot came from (the folder of config.json's snapshot_path, as the
    training recorded it), None for the control or a config without one"""
    mmd_estimator: str | None = None
    """a HUSD run's --mmd-estimator (config.json; PAPER_ESTIMATOR where it has none), None for the other methods"""


def read_run(run_dir: Path, label: str = "") -> RunResult | str:
    """One finetuning run's final return, or a string saying why it does not count (incomplete)."""
    cfg_path = run_dir / "config.json"
    try:
        cfg = json.loads(cfg_path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{cfg_path} is not valid JSON: {e}") from e
    missing = [k for k in ("exp_name", "env_id", "seed", "mode", "num_train_frames") if k not in cfg]
    if missing:
        raise ValueError(f"{cfg_path} lacks {missing}; it must come from one of the algorithm scripts")
    task = str(cfg["env_id"]).lower()
    if task not in urlb_env.TASKS:
        raise ValueError(f"{cfg_path}: env_id {cfg['env_id']!r} is not a URLB task; allowed: "
                         f"{', '.join(urlb_env.TASKS)}")
    eval_path = run_dir / "eval.csv"
    if not eval_path.exists():
        return f"{run_dir}: no eval.csv yet"
    with eval_path.open(newline="") as f:
        reader = csv.DictReader(f)
        absent = [c for c in EVAL_COLUMNS if c not in (reader.fieldnames or [])]
        if absent:
            raise ValueError(f"{eval_path} lacks the column(s) {absent}; expected the header {','.join(EVAL_COLUMNS)}")
        rows = list(reader)
    try:
        last = max(rows, key=lambda r: int(r["frame"])) if rows else None
        final_return = float(last["episode_reward"]) if last else math.nan
    except ValueError as e:
        raise ValueError(f"{eval_path} has a non-numeric frame or episode_reward: {e}") from e
    if last is None or int(last["frame"]) < int(cfg["num_train_frames"]):
        reached = 0 if last is None else int(last["frame"])
        return f"{run_dir}: evaluated up to frame {reached} of {cfg['num_train_frames']} (unfinished)"
    if not math.isfinite(final_return):
        raise ValueError(f"{eval_path}: the final return is {final_return}")
    method = f"{cfg['exp_name']} ({label})" if label else cfg["exp_name"]
    curve = {int(r["frame"]): float(r["episode_reward"]) for r in rows}
    lam = float(cfg["mmd_lambda"]) if is_husd(method) and "mmd_lambda" in cfg else None
    estimator = str(cfg.get("mmd_estimator", PAPER_ESTIMATOR)) if is_husd(method) else None
    snap = cfg.get("snapshot_path")
    return RunResult(method, task, int(cfg["seed"]), int(cfg["num_train_frames"]), final_return, run_dir, curve, lam,
                     str(PurePosixPath(snap).parent) if snap else None, estimator)


def collect(root: Path, label: str = "") -> tuple[list[RunResult], list[str]]:
    """Every finished finetuning run under root, and a note for each unfinished one."""
    if not root.is_dir():
        raise FileNotFoundError(f"--runs {root} is not a folder")
    results, unfinished = [], []
    for cfg_path in sorted(root.rglob("config.json")):
        try:
            mode = json.loads(cfg_path.read_text()).get("mode")
        except json.JSONDecodeError as e:
            raise ValueError(f"{cfg_path} is not valid JSON: {e}") from e
        if mode != "finetune":
            continue
        r = read_run(cfg_path.parent, label)
        (unfinished if isinstance(r, str) else results).append(r)
    return results, unfinished


def husd_settings(results: list[RunResult]) -> HusdSettings:
    """{HUSD method: its HusdSetting (lambda and MMD estimator)}, read-only, for display(); a method whose runs were
    trained with different estimators, or at different lambdas on one domain, is an error. A method with one lambda
    a domain that is not the same on every domain (the sweep's default lambdas, or a --combine row) is a per-domain
    setting."""
    seen: dict[str, dict[str, set[HusdSetting]]] = {}
    for r in results:
        if r.mmd_lambda is not None:
            seen.setdefault(r.method, {}).setdefault(urlb_env.domain_of(r.task), set()).add(
                HusdSetting(r.mmd_lambda, r.mmd_estimator or PAPER_ESTIMATOR))
    for what, flag, suffix, within in (("mmd_lambda", "--mmd-lambda", "_lam<value>", True),
                                       ("estimator", "--mmd-estimator", "_hsic", False)):
        mixed = {m: vals for m, by in seen.items()
                 for v in (by.values() if within else [set().union(*by.values())])
                 if len(vals := sorted({getattr(s, what) for s in v})) > 1}
        if mixed:
            raise ValueError(f"runs of one exp_name at different {flag}{' on one domain' if within else ''}: "
                             f"{mixed}; give each setting its own exp_name (tools/sweep.py --exp-name-suffix "
                             f"{suffix})")
    out = {}
    for m, by in seen.items():
        one = {d: next(iter(v)) for d, v in by.items()}
        lams = {s.mmd_lambda for s in one.values()}
        est = next(iter(one.values())).estimator
        out[m] = (next(iter(one.values())) if len(lams) == 1 else HusdSetting(
            math.nan, est, tuple((d, one[d].mmd_lambda) for d in urlb_env.DOMAINS if d in one)))
    return MappingProxyType(out)


def parse_combine(specs: tuple[str, ...]) -> dict[str, dict[str, str]]:
    """--combine's rows, {NAME: {domain: exp_name}}; a malformed one is an error that says what is allowed."""
    out: dict[str, dict[str, str]] = {}
    form = "NAME=DOMAIN:EXP,DOMAIN:EXP (e.g. husd_ddpg_rule=walker:husd_ddpg_lam1000,quadruped:husd_ddpg_lam100)"
    for spec in specs:
        name, eq, rest = spec.partition("=")
        parts = [p.partition(":") for p in rest.split(",")] if rest else []
        if not eq or not name or not parts or any(not d or not c or not e for d, c, e in parts):
            raise ValueError(f"--combine {spec!r} is not of the form {form}")
        bad = sorted({d for d, _, _ in parts} - set(urlb_env.DOMAINS))
        if bad:
            raise ValueError(f"--combine {spec!r}: unknown domain(s) {bad}; allowed: {', '.join(urlb_env.DOMAINS)}")
        domains = [d for d, _, _ in parts]
        if len(set(domains)) != len(domains) or len(domains) < 2:
            raise ValueError(f"--combine {spec!r} must name two or more domains, each once; got {domains}")
        if any(is_husd(e) != is_husd(name) for _, _, e in parts):
            raise ValueError(f"--combine {spec!r}: NAME starts with {FOCUS} exactly when its methods do (a HUSD "
                             "row is made of HUSD settings)")
        if name in out:
            raise ValueError(f"--combine names {name!r} twice")
        out[name] = {d: e for d, _, e in parts}
    return out


def combined_runs(results: list[RunResult], combos: dict[str, dict[str, str]]) -> list[RunResult]:
    """The runs of --combine's rows: each one's EXP's runs on its DOMAIN's tasks, under NAME; a NAME that is the
    exp_name of a run is an error."""
    clash = sorted(set(combos) & {r.method for r in results})
    if clash:
        raise ValueError(f"--combine names {clash} are exp_names of runs under --runs; choose other names")
    return [replace(r, method=name) for name, parts in combos.items() for r in results
            if parts.get(urlb_env.domain_of(r.task)) == r.method]


def build_matrices(results: list[RunResult], expert_table: str, allow_missing: bool
                   ) -> tuple[dict[str, np.ndarray], dict[str, list[int]], list[str], list[str]]:
    """{method: (seeds, tasks) normalised final scores}, the seeds each method keeps, the tasks
    (columns, in urlb_env.TASKS order) and notes on what was dropped. Raises on mixed budgets, tasks
    with no runs and (without allow_missing) missing runs."""
    if not results:
        raise FileNotFoundError("no finished finetuning runs (config.json with mode finetune and a complete eval.csv)")
    budgets = sorted({r.frames for r in results})
    if len(budgets) > 1:
        by = {b: sorted({r.method for r in results if r.frames == b}) for b in budgets}
        raise ValueError(f"runs of different finetuning budgets cannot be aggregated together: {by}; point --runs "
                         "at one budget's folder")
    tasks = [t for t in urlb_env.TASKS if any(r.task == t for r in results)]
    methods = sorted({r.method for r in results})
    table: dict[tuple[str, str, int], RunResult] = {}
    for r in results:
        key = (r.method, r.task, r.seed)
        if key in table:
            raise ValueError(f"two runs of {r.method} on {r.task} with seed {r.seed}: {table[key].path} and {r.path}")
        table[key] = r
    kept, notes, missing = {}, [], []
    for m in methods:
        no_runs = [t for t in tasks if not any(k[0] == m and k[1] == t for k in table)]
        seeds = sorted({k[2] for k in table if k[0] == m})
        full = [s for s in seeds if all((m, t, s) in table for t in tasks)]
        if no_runs or not full:
            why = (f"has no finished run on task(s) {no_runs} that other methods have" if no_runs
                   else f"has no seed with a finished run on every task {tasks}")
            if not allow_missing:
                raise ValueError(f"{m} {why}; run them, point --runs at a folder with a common set of tasks, or "
                                 "pass --allow-missing to leave the method out")
            notes.append(f"{m}: left out ({why})")  # e.g. a method half-way through its first seed's runs
            continue
        holes = [(t, s) for s in seeds for t in tasks if (m, t, s) not in table]
        missing += [f"{m} {t} seed {s}" for t, s in holes]
        if holes:
            notes.append(f"{m}: seeds {sorted({s for _, s in holes})} dropped (missing {len(holes)} run(s))")
        kept[m] = full
    if not kept:
        raise ValueError(f"no method has a seed with a finished run on every task {tasks}: {'; '.join(notes)}")
    if missing and not allow_missing:
        more = " ..." if len(missing) > 20 else ""
        raise ValueError(f"{len(missing)} run(s) missing: {', '.join(missing[:20])}{more}; "
                         "finish them (tools/sweep.py resumes them) or pass --allow-missing to drop those seeds")
    return score_matrices(results, kept, tasks, expert_table, final_score), kept, tasks, notes


def final_score(r: RunResult) -> float:
    """The protocol's score of a run: its final evaluation return."""
    return r.final_return


def last_mean_score(r: RunResult) -> float:
    """The robustness check's score of a run: the mean return of its last LAST_EVALUATIONS evaluations."""
    return float(np.mean([r.curve[f] for f in sorted(r.curve)[-LAST_EVALUATIONS:]]))


def score_matrices(results: list[RunResult], kept: dict[str, list[int]], tasks: list[str], expert_table: str,
                   score=final_score) -> dict[str, np.ndarray]:
    """{method: (kept seeds, tasks) matrix of score(run) / expert score}."""
    by = {(r.method, r.task, r.seed): r for r in results}
    expert = np.array([urlb_env.expert_score(t, expert_table) for t in tasks])
    return {m: np.array([[score(by[(m, t, s)]) for t in tasks] for s in seeds]) / expert for m, seeds in kept.items()}


def random_reference(a: Args, tasks: list[str]) -> dict[str, dict]:
    """The uniform random policy's return on each of `tasks` that --random-returns has ({task: {episodes, mean,
    se}}), {} with "none"."""
    if a.random_returns == "none":
        return {}
    path = Path(a.random_returns)
    if not path.is_absolute() and not path.exists():
        path = Path(__file__).resolve().parent.parent / path
    if not path.is_file():
        raise FileNotFoundError(f"--random-returns {a.random_returns}: no such file; allowed: the JSON that "
                                "results/urlb_random/measure.py writes, or none")
    try:
        rows = json.loads(path.read_text())
        return {t: {k: float(rows[t][k]) for k in ("episodes", "mean", "se")} for t in tasks if t in rows}
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        raise ValueError(f"--random-returns {a.random_returns}: not the JSON of results/urlb_random/measure.py "
                         f"({{task: {{episodes, mean, se, ...}}}}): {e!r}") from None


# ---------------------------------------------------------------------------------------------
# The paper's rows and the pairs compared
# ---------------------------------------------------------------------------------------------
def paper_key(method: str) -> str:
    """The method's row in the paper's tables: every HUSD setting is the paper's HUSD."""
    return FOCUS if is_husd(method) else method


def paper_name(method: str) -> str:
    """The name of the method's row in the paper ("HUSD" for every HUSD setting)."""
    return DISPLAY_NAMES.get(paper_key(method.partition(" (")[0]), method)


def comparison_pairs(methods, labels: tuple[str, ...] = ()) -> list[tuple[str, str]]:
    """The pairs the report compares: each HUSD setting against every other method (a later setting against an
    earlier one, in by_name order), then every other method against CONTROL; with labels, each method of the
    first labelled folder against the same method of each other."""
    methods = by_name(methods)
    if labels:
        first = [m for m in methods if m.endswith(f" ({labels[0]})")]
        return [(m, other) for m in first for lab in labels[1:]
                if (other := m.removesuffix(f" ({labels[0]})") + f" ({lab})") in methods]
    focus = [m for m in methods if is_husd(m)]
    pairs = [(f, m) for i, f in enumerate(focus) for m in methods if m != f and m not in focus[i + 1:]]
    return pairs + [(m, CONTROL) for m in methods if CONTROL in methods and m != CONTROL and m not in focus]


def distinct_pairs(results: list[RunResult], methods, labels: tuple[str, ...] = ()) -> list[tuple[str, str]]:
    """comparison_pairs without the pairs of two methods that share runs (a --combine row and a method it is made
    of): a difference between them is partly a method against itself."""
    paths: dict[str, set[Path]] = {}
    for r in results:
        paths.setdefault(r.method, set()).add(r.path)
    return [(x, y) for x, y in comparison_pairs(methods, labels) if not paths.get(x, set()) & paths.get(y, set())]


# ---------------------------------------------------------------------------------------------
# Statistics: comparisons, aggregates, the paper's order, learning curves
# ---------------------------------------------------------------------------------------------
def snapshot_blocks(results: list[RunResult], kept: dict[str, list[int]], tasks: list[str]
                    ) -> dict[str, list[list[int]]]:
    """{method: its blocks of task columns for the cluster bootstrap}: two tasks are in one block when a kept seed's
    runs on both start from the same pretraining snapshot (RunResult.pretrained_in); a run that records none (the
    control, which has no pretraining) counts as its seed's, so the control's seed keeps all its tasks together.
    Blocks in the order of their first task."""
    by = {(r.method, r.task, r.seed): r for r in results}
    out = {}

    def root(parent: list[int], i: int) -> int:
        while parent[i] != i:
            i = parent[i]
        return i

    for m, seeds in kept.items():
        parent = list(range(len(tasks)))
        for s in seeds:
            first: dict = {}
            for i, t in enumerate(tasks):
                key = by[(m, t, s)].pretrained_in or ("seed", s)
                if key in first:
                    parent[root(parent, i)] = root(parent, first[key])
                else:
                    first[key] = i
        blocks: dict[int, list[int]] = {}
        for i in range(len(tasks)):
            blocks.setdefault(root(parent, i), []).append(i)
        out[m] = sorted(blocks.values())
    return out


def comparisons(finals: dict[str, np.ndarray], lasts: dict[str, np.ndarray], pairs: list[tuple[str, str]],
                tasks: list[str], reps: int, seed: int, settings: HusdSettings,
                blocks: dict[str, list[list[int]]] | None = None) -> list[dict]:
    """Every pair by the verdict rule on the final scores and on the mean of the last evaluations, each with its
    tail probability (`verdicts.tail`); on the final scores by the cluster bootstrap over each method's `blocks`
    (snapshot_blocks; default: one block of every task, a seed's runs all kept together), flagged where its verdict
    differs; and per task the difference of the final means with its standard error and the verdict rule on that
    task's final scores alone (`by_rule`: the difference of the means, P(A > B), their intervals over runs, the
    verdict, its tail). A pair is named by display() with the HUSD `settings`. Each pair is seeded on its own, so its
    intervals do not change when other methods join the report."""
    out = []
    for a, b in pairs:
        final = verdicts.compare(finals[a], finals[b], reps, seed, tails=True)
        last = verdicts.compare(lasts[a], lasts[b], reps, seed, tails=True)
        every = [list(range(len(tasks)))]
        cluster = verdicts.cluster_compare(finals[a], finals[b], (blocks or {}).get(a, every),
                                           (blocks or {}).get(b, every), reps, seed)
        per_task = {t: {**dict(zip(("difference", "se"), mean_difference(finals[a][:, i], finals[b][:, i]),
                                   strict=True)),
                        "by_rule": verdicts.compare(finals[a][:, [i]], finals[b][:, [i]], reps, seed, "mean",
                                                    tails=True)}
                    for i, t in enumerate(tasks)}
        out.append({"name": f"{display(a, settings)} vs {display(b, settings)}", "a": a, "b": b, "final": final,
                    "last_mean": last, "verdicts_differ": final["verdict"] != last["verdict"], "cluster": cluster,
                    "cluster_differs": final["verdict"] != cluster["verdict"], "per_task": per_task})
    return out


def mean_difference(a: np.ndarray, b: np.ndarray) -> tuple[float, float | None]:
    """verdicts.mean_difference with None for the standard error a side with one run does not have (JSON has no
    nan)."""
    d, se = verdicts.mean_difference(a, b)
    return d, None if math.isnan(se) else se


def distinct_resamples(n: int) -> int:
    """The number of distinct resamples (multisets) of n seeds drawn with replacement: C(2n - 1, n)."""
    return math.comb(2 * n - 1, n)


def paper_order(finals: dict[str, np.ndarray], tasks: list[str], expert_table: str) -> dict[str, dict]:
    """Per task of the paper's Table 4, the methods here and there (mean final score / the same expert score),
    highest first, over the methods both have (of several HUSD settings, the first in by_name order); the pairs
    of them in the same order; and each HUSD setting against each other method in both ({"a", "b", "ours":
    [difference, se], "paper": [difference, se] or None, "order"})."""
    out = {}
    methods = by_name(finals)
    ordered = [m for i, m in enumerate(methods) if paper_key(m) not in map(paper_key, methods[:i])]
    for i, t in enumerate(tasks):
        expert = urlb_env.expert_score(t, expert_table)

        def paper_of(m: str, t=t, expert=expert):
            v = PAPER_TABLE4.get(paper_key(m), {}).get(t)
            return None if v is None else (v[0] / expert, v[1] / expert)

        paper = {m: paper_of(m) for m in ordered if paper_of(m) is not None}
        ours = {m: float(finals[m][:, i].mean()) for m in paper}
        both = sorted(paper)
        same = sum((ours[x] - ours[y]) * (paper[x][0] - paper[y][0]) > 0 for j, x in enumerate(both)
                   for y in both[j + 1:])
        focus = []
        for f in (m for m in methods if is_husd(m)):
            for m in methods:
                if m == f or is_husd(m):
                    continue
                d = mean_difference(finals[f][:, i], finals[m][:, i])
                pf, pm = paper_of(f), paper_of(m)
                p = [pf[0] - pm[0], math.hypot(pf[1], pm[1])] if pf is not None and pm is not None else None
                order = "?" if p is None else "same" if d[0] * p[0] > 0 else "reversed" if d[0] * p[0] < 0 else "tied"
                focus.append({"a": f, "b": m, "ours": list(d), "paper": p, "order": order})
        out[t] = {"ours": sorted(ours.items(), key=lambda kv: -kv[1]),
                  "paper": sorted(((m, v[0]) for m, v in paper.items()), key=lambda kv: -kv[1]),
                  "pairs_same_order": [int(same), len(both) * (len(both) - 1) // 2], "focus": focus}
    return out


def aggregates(matrices: dict[str, np.ndarray], reps: int, seed: int) -> dict[str, dict[str, list[float]]]:
    """rliable's stratified-bootstrap point estimates and 95% intervals of IQM, mean, median, OG
    (`verdicts.aggregate_intervals`: rliable's draws and intervals to the last digit, all replications at once).
    Each method is seeded on its own, so its intervals do not change when other methods join the report."""
    out = {}
    for m, x in matrices.items():
        point, interval = verdicts.aggregate_intervals(x, reps, seed)
        out[m] = {name: [float(point[i]), float(interval[0, i]), float(interval[1, i])]
                  for i, name in enumerate(METRICS)}
    return out


def learning_curves(results: list[RunResult], kept: dict[str, list[int]], tasks: list[str], expert_table: str
                    ) -> dict[tuple[str, str], tuple[np.ndarray, np.ndarray, np.ndarray, int]]:
    """{(method, task): (frames, mean, standard error, seeds)} of the normalised evaluation return, over the
    frames that every kept seed evaluated."""
    out = {}
    for m in sorted(kept):
        for t in tasks:
            runs = [r for r in results if r.method == m and r.task == t and r.seed in kept[m]]
            frames = sorted(set.intersection(*(set(r.curve) for r in runs)))
            v = np.array([[r.curve[f] for f in frames] for r in runs]) / urlb_env.expert_score(t, expert_table)
            se = v.std(0, ddof=1) / math.sqrt(len(runs)) if len(runs) > 1 else np.full(len(frames), np.nan)
            out[(m, t)] = (np.array(frames), v.mean(0), se, len(runs))
    return out


def mean_se_cell(mean: float, se: float | None) -> str:
    """`0.612 ± 0.304`; `0.844` without a standard error (one seed: None or nan)."""
    return f"{mean:.3f}" + ("" if se is None or np.isnan(se) else f" ± {se:.3f}")


def interval_cell(v: list[float]) -> str:
    """A point and its interval, `0.723 [0.661, 0.820]`."""
    return f"{v[0]:.3f} [{v[1]:.3f}, {v[2]:.3f}]"


def final_scores(curves: dict) -> dict[str, dict[str, list]]:
    """{method: {task: [mean, standard error (None with one seed), seeds]}} of the normalised return at the last
    frame of each learning curve (curves.md's last row: the final evaluation every kept seed reached)."""
    out: dict[str, dict[str, list]] = {}
    for (m, t), (_, mean, se, n) in sorted(curves.items()):
        out.setdefault(m, {})[t] = [float(mean[-1]), None if np.isnan(se[-1]) else float(se[-1]), n]
    return out


def score_table(comps: dict, aggs: dict, paper: tuple[str, ...] = ()) -> list[str]:
    """The docs' table of a report's final scores (`comps` its comparisons.json, `aggs` its aggregates.json): per
    method, highest IQM first, its seeds, each task's final normalised return (mean ± standard error over seeds, as
    curves.md's last row), the IQM and OG with their intervals; then a row per method of `paper` (exp_names): the
    paper's Table 4 means over the same expert scores and its Fig. 1 aggregates, which cover all 12 tasks."""
    tasks, names = comps["tasks"], comps["display_names"]
    lines = ["| method | seeds | " + " | ".join(tasks) + f" | IQM over the {len(tasks)} tasks [95% CI] | OG [95% CI] |",
             "|" + "---|" * (len(tasks) + 4)]
    for m in sorted(aggs, key=lambda m: (-aggs[m]["IQM"][0], names[m])):
        finals = [comps["final"][m][t] for t in tasks]
        cells = [mean_se_cell(mean, se) for mean, se, _ in finals] + [interval_cell(aggs[m][k]) for k in ("IQM", "OG")]
        lines.append(f"| {names[m]} | {', '.join(map(str, comps['seeds'][m]))} | " + " | ".join(cells) + " |")
    for m in paper:
        if m not in PAPER_AGGREGATES:
            raise KeyError(f"{m!r} has no aggregates in the paper (those that have: {', '.join(PAPER_AGGREGATES)})")
        ref = PAPER_TABLE4[m]
        cells = ["?" if ref[t] is None else f"{ref[t][0] / urlb_env.expert_score(t, comps['expert_table']):.3f}"
                 for t in tasks]
        cells += [f"{PAPER_AGGREGATES[m][k]} (12 tasks)" for k in ("IQM", "OG")]
        lines.append(f"| {DISPLAY_NAMES[m]} in the paper (Table 4 / expert score, 2M frames, 12 seeds) | | "
                     + " | ".join(cells) + " |")
    return lines


# ---------------------------------------------------------------------------------------------
# Tables and text of report.md
# ---------------------------------------------------------------------------------------------
def per_task_table(results: list[RunResult], kept: dict[str, list[int]], tasks: list[str], settings: HusdSettings,
                   random: dict[str, dict] | None = None) -> list[str]:
    """Table 4 style: each method's final return per task (mean ± standard error over seeds), the paper's row
    under each method, and last the uniform random policy's return (mean ± standard error over its episodes)."""
    head = "| method | " + " | ".join(tasks) + " |"
    lines, done = [head, "|" + "---|" * (len(tasks) + 1)], []
    for m in by_name(kept):
        cells = []
        for t in tasks:
            v = np.array([r.final_return for r in results if r.method == m and r.task == t and r.seed in kept[m]])
            se = v.std(ddof=1) / math.sqrt(len(v)) if len(v) > 1 else float("nan")
            cells.append(f"{v.mean():.0f} ± {se:.0f}" if len(v) > 1 else f"{v.mean():.0f}")
        lines.append(f"| {display(m, settings)} | " + " | ".join(cells) + " |")
        ref = PAPER_TABLE4.get(paper_key(m))
        if ref and not any(paper_key(x) == paper_key(m) for x in done):  # the paper's row once per method
            cells = ["?" if ref[t] is None else f"{ref[t][0]:.0f} ± {ref[t][1]:.0f}" for t in tasks]
            lines.append(f"| {paper_name(m)} (paper) | " + " | ".join(cells) + " |")
        done.append(m)
    if random:
        n = sorted({int(v["episodes"]) for v in random.values()})
        cells = [f"{random[t]['mean']:.0f} ± {random[t]['se']:.0f}" if t in random else "-" for t in tasks]
        lines.append(f"| uniform random policy ({'/'.join(map(str, n))} episodes) | " + " | ".join(cells) + " |")
    return lines


def aggregates_section(aggs: dict, kept: dict[str, list[int]], settings: HusdSettings) -> list[str]:
    lines = ["## Aggregates (highest IQM first)", "",
             "| method | seeds | IQM | Mean | Median | OG (lower is better) | paper IQM | paper OG |",
             "|---|---|---|---|---|---|---|---|"]
    for m in by_iqm(aggs, settings):
        cells = " | ".join(interval_cell(aggs[m][k]) for k in METRICS)
        ref = PAPER_AGGREGATES.get(paper_key(m), {})
        lines.append(f"| {display(m, settings)} | {len(kept[m])} | {cells} | {ref.get('IQM', '-')} | "
                     f"{ref.get('OG', '-')} |")
    return [*lines, ""]


def difference_cell(d: float, se: float | None) -> str:
    """A difference of means and its standard error, `+0.019 ± 0.015`; without one (a side with a single seed),
    `+0.363 (a side with one seed: no SE)`."""
    return f"{d:+.3f} ± {se:.3f}" if se is not None else f"{d:+.3f} (a side with one seed: no SE)"


def tail_cells(v: dict) -> list[str]:
    """The tail cells of a verdict (a comparison of `verdicts.compare` with tails): the deciding share of the
    replications on the wrong side ± its Monte Carlo error, naming the statistic and the side, e.g.
    `2.17% ± 0.07% (difference ≤ 0)`; and "borderline" or "no"."""
    t = v["tail"]
    p, se = t[t["decisive"]]
    op = "≤" if t["side"] == "ahead" else "≥"
    what = f"difference {op} 0" if t["decisive"] == "difference" else f"P(A > B) {op} 0.5"
    return [f"{p:.2%} ± {se:.2%} ({what})", "borderline" if t["borderline"] else "no"]


def comparison_cells(c: dict) -> dict[str, str]:
    """One comparison of comparisons.json as the cells of report.md's table, by column (the docs quote them)."""
    values = [c["name"]]
    for k, flag in (("final", None), ("last_mean", "verdicts_differ"), ("cluster", "cluster_differs")):
        values += [verdicts.interval(c[k]["difference"]), verdicts.interval(c[k]["improvement"], 2, sign=False),
                   c[k]["verdict"] + (" (differs)" if flag and c[flag] else "")]
        if k == "final":
            values += tail_cells(c[k])
    return dict(zip(COMPARISON_COLUMNS, values, strict=True))


def per_task_cells(c: dict) -> dict[str, dict[str, str]]:
    """{"A vs B on TASK": cells} of one comparison: the verdict rule on each task's final scores alone, as
    report.md's per-task verdict table writes them (the docs quote them)."""
    out = {}
    for t, v in c["per_task"].items():
        r = v["by_rule"]
        out[f"{c['name']} on {t}"] = dict(zip(PER_TASK_COLUMNS, (
            f"{c['name']} on {t}", verdicts.interval(r["difference"]), verdicts.interval(r["improvement"], 2, False),
            r["verdict"], *tail_cells(r)), strict=True))
    return out


def cluster_text(comps: list[dict], tasks: list[str], kept: dict[str, list[int]],
                 blocks: dict[str, list[list[int]]], settings: HusdSettings) -> str:
    """report.md's paragraph on the 'seeds resampled' columns."""
    methods = by_name({m for c in comps for m in (c["a"], c["b"])})
    split = [f"{display(m, settings)}: " + " | ".join(", ".join(tasks[i] for i in blk) for blk in blocks[m])
             for m in methods if len(blocks[m]) > 1]
    differ = [c["name"] for c in comps if c["cluster_differs"]]
    fewest = min(len(kept[m]) for m in methods)
    text = ("The 'seeds resampled' columns apply the rule to a cluster bootstrap of the final scores: the "
            "stratified bootstrap resamples each task's runs on their own, but a pretrained method's runs of one "
            "seed on a domain's tasks all start from the same snapshot, so here each method's seeds are resampled "
            "whole, a seed's runs on the tasks that share its snapshot kept together (the control, which has no "
            "snapshot: a seed's runs on every task), each method and each such group of tasks drawn independently. "
            + (f"Groups of tasks that start from different snapshots of a seed: {'; '.join(split)}. " if split else "")
            + f"Verdicts that differ from the main ones: {'; '.join(differ) if differ else 'none'}.")
    if fewest <= WIDE_SEEDS:
        wider = sum(width(c["cluster"]) > width(c["final"]) + 1e-9 for c in comps)
        narrower = sum(width(c["cluster"]) < width(c["final"]) - 1e-9 for c in comps)
        text += (f" With {fewest} seeds on a side there are only {distinct_resamples(fewest)} distinct resamples of a "
                 f"method's seeds in each group, and the spread between seeds is judged from {fewest} values: these "
                 "intervals are coarse and themselves uncertain. They are wide where a seed is high (or low) on "
                 "every task of a group, and narrower than the stratified ones where a seed's scores on its tasks "
                 "vary against each other; here the cluster interval of the IQM difference is wider than the "
                 f"stratified one in {wider} of {len(comps)} comparisons and narrower in {narrower}. A verdict that "
                 "differs says that the grouping of the runs matters; with so few seeds it is no stronger evidence "
                 "than the main one, whichever way it goes.")
    return text


def width(v: dict) -> float:
    """The width of a comparison's interval of the difference."""
    return v["difference"][2] - v["difference"][1]


def tail_text(comps: list[dict], reps: int) -> str:
    """report.md's paragraph on the tail columns of the main verdicts (and the per-task ones)."""
    verdicts_of = [(c["name"], c["final"]) for c in comps] + [
        (f"{c['name']} on {t}", v["by_rule"]) for c in comps for t, v in c["per_task"].items()]
    edge = [n for n, v in verdicts_of if v["tail"]["borderline"]]
    ties = [n for n, v in verdicts_of if v["tail"]["on_ties"]]
    return (f"Tail: the share of the {reps:,} bootstrap replications on the wrong side of the rule's cutoff, for the "
            "statistic that decides the verdict (for 'ahead', the larger of the shares with the difference ≤ 0 and "
            "with P(A > B) ≤ 0.5; for 'behind', ≥; for 'cannot tell', those on the side of the point difference), "
            f"with its Monte Carlo error sqrt(p (1 - p) / {reps:,}); an interval clears the cutoff when the share is "
            f"below {verdicts.CUTOFF:.1%}. Borderline: {verdicts.CUTOFF:.1%} lies within "
            f"{verdicts.BORDERLINE_ERRORS:g} Monte Carlo errors of the share, so another bootstrap seed may give the "
            f"other word. Borderline verdicts: {'; '.join(edge) if edge else 'none'}. Replications exactly at the "
            "cutoff (P(A > B) tied at 0.5, frequent with few seeds) count on the wrong side, since the rule asks for "
            "an interval above it; verdicts that would be 'ahead' or 'behind' with them counted on the right side: "
            f"{'; '.join(ties) if ties else 'none'} (comparisons.json: `tail`, with the shares at the cutoff).")


def comparisons_section(comps: list[dict], tasks: list[str], kept: dict[str, list[int]],
                        blocks: dict[str, list[list[int]]], reps: int, settings: HusdSettings) -> list[str]:
    if not comps:
        return []
    differ = [c["name"] for c in comps if c["verdicts_differ"]]
    lines = ["## Comparisons", "", f"Verdict rule: {verdicts.RULE} A vs B: the difference is A - B. The protocol's "
             f"score is each run's final evaluation; the 'last {LAST_EVALUATIONS}' columns score each run by the mean "
             f"of its last {LAST_EVALUATIONS} evaluations instead (a robustness check). Verdicts that differ between "
             f"the two: {'; '.join(differ) if differ else 'none'}.", "",
             cluster_text(comps, tasks, kept, blocks, settings), "", tail_text(comps, reps), "",
             "| " + " | ".join(COMPARISON_COLUMNS) + " |", "|" + "---|" * len(COMPARISON_COLUMNS)]
    lines += ["| " + " | ".join(comparison_cells(c).values()) + " |" for c in comps]
    lines += ["", "### Per task: difference of the final means ± its standard error", "",
              "| comparison | " + " | ".join(tasks) + " |", "|" + "---|" * (len(tasks) + 1)]
    for c in comps:
        lines.append(f"| {c['name']} | " + " | ".join(difference_cell(c["per_task"][t]["difference"],
                                                                     c["per_task"][t]["se"]) for t in tasks) + " |")
    lines += ["", "### Per task: the verdict rule on each task's runs alone", "",
              "The rule above with the mean over runs for the IQM, on one task's final scores (intervals over "
              "runs: few seeds give wide ones).", "",
              "| " + " | ".join(PER_TASK_COLUMNS) + " |", "|" + "---|" * len(PER_TASK_COLUMNS)]
    lines += ["| " + " | ".join(cells.values()) + " |" for c in comps for cells in per_task_cells(c).values()]
    return [*lines, ""]


def paper_order_table(paper: dict[str, dict], name: Callable[[str], str]) -> list[str]:
    """Per task with more than one of the paper's methods here: their order here and in the paper's Table 4 and how
    many pairs the two order alike (comparisons.json's `paper`; `name` gives a method's display name); [] if none."""
    rows = {t: v for t, v in paper.items() if len(v["paper"]) > 1}
    if not rows:
        return []
    lines = ["| task | here | the paper | pairs in the same order |", "|---|---|---|---|"]
    for t, v in rows.items():
        ours = ", ".join(f"{name(m)} {x:.3f}" for m, x in v["ours"])
        theirs = ", ".join(f"{paper_name(m)} {x:.3f}" for m, x in v["paper"])
        lines.append(f"| {t} | {ours} | {theirs} | {v['pairs_same_order'][0]} of {v['pairs_same_order'][1]} |")
    return lines


def paper_focus_table(paper: dict[str, dict], name: Callable[[str], str]) -> list[str]:
    """Per task, every HUSD setting here against each method the paper also has: the difference of the normalised
    means ± its standard error here and in the paper, and whether the two order the pair alike; [] if none."""
    focus = [(t, f) for t, v in paper.items() if len(v["paper"]) > 1 for f in v["focus"] if f["paper"] is not None]
    if not focus:
        return []
    return ["| task | comparison | here | the paper | order |", "|---|---|---|---|---|",
            *[f"| {t} | {name(f['a'])} vs {name(f['b'])} | {difference_cell(*f['ours'])} | "
              f"{f['paper'][0]:+.3f} ± {f['paper'][1]:.3f} | {f['order']} |" for t, f in focus]]


def paper_section(paper: dict[str, dict], settings: HusdSettings) -> list[str]:
    order = paper_order_table(paper, lambda m: display(m, settings))
    if not order:
        return []
    lines = ["## Beside the paper's Table 4, per task", "",
             "Mean final score / expert score (the same expert scores for both), highest first, over the methods "
             "that both have; the paper's are 2M pretraining frames and 12 seeds. 'Pairs in the same order': of "
             "the pairs of these methods, how many the two order alike.", "", *order]
    focus = paper_focus_table(paper, lambda m: display(m, settings))
    if focus:
        lines += ["", "HUSD against each method, difference of the normalised means ± its standard error, here and in "
                  "the paper (every HUSD setting here against the paper's HUSD):", "", *focus]
    return [*lines, ""]


def curves_table(curves: dict, tasks: list[str], settings: HusdSettings) -> list[str]:
    methods = by_name({m for m, _ in curves})
    lines = []
    for t in tasks:
        frames = sorted({int(f) for m in methods for f in curves[(m, t)][0]})
        lines += [f"### {t}", "", "| frame | " + " | ".join(display(m, settings) for m in methods) + " |",
                  "|" + "---|" * (len(methods) + 1)]
        for f in frames:
            cells = []
            for m in methods:
                fr, mean, se, _ = curves[(m, t)]
                i = np.flatnonzero(fr == f)
                cells.append("" if not len(i) else mean_se_cell(mean[i[0]], se[i[0]]))
            lines.append(f"| {f:,} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


# ---------------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------------
def caption_text(label: str, caption: str, width_in: float) -> tuple[str, int]:
    """The label and caption wrapped to a figure `width_in` inches wide at font size 8, and its number of lines."""
    text = "\n".join(textwrap.wrap(" ".join(filter(None, [label, caption])), int(width_in * 15)))
    return text, text.count("\n") + 1


def task_grid(n_tasks: int, panel_width: float) -> tuple[int, int, float]:
    """(columns, rows, figure width in inches) of a figure with one panel per task, at most 4 a row."""
    cols = min(4, n_tasks)
    return cols, math.ceil(n_tasks / cols), max(panel_width * cols, 7.0)


def hide_unused(axes, n_used: int) -> None:
    """Blank the panels after the first `n_used` of a task grid."""
    for ax in list(axes.flat)[n_used:]:
        ax.axis("off")


def by_iqm(aggs: dict[str, dict[str, list[float]]], settings: HusdSettings) -> list[str]:
    """Methods from the highest IQM to the lowest (ties by name)."""
    return sorted(aggs, key=lambda m: (-aggs[m]["IQM"][0], display(m, settings)))


def plot(aggs: dict[str, dict[str, list[float]]], path: Path, label: str, settings: HusdSettings) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = by_iqm(aggs, settings)[::-1]  # bottom to top: the highest IQM on top
    colours = {m: f"C{i}" for i, m in enumerate(by_name(aggs))}
    width = 3.2 * len(METRICS)
    marked = [m for m in methods if paper_key(m) in PAPER_AGGREGATES]
    caption = ("Methods from the highest IQM (top) down. Tick: the aggregate over runs (normalised by the expert "
               "score); bar: its 95% stratified-bootstrap interval." + (
                   " Open diamond: the paper's value (Fig. 1: 12 tasks, 2M pretraining frames, 12 seeds)."
                   if marked else ""))
    text, lines = caption_text(label, caption, width)
    height = 0.5 * len(methods) + 1.3 + 0.18 * lines
    names = [display(m, settings) for m in methods]
    fig, axes = plt.subplots(1, len(METRICS), figsize=(width, height), squeeze=False)
    for ax, name in zip(axes[0], METRICS, strict=True):
        for i, m in enumerate(methods):
            p, lo, hi = aggs[m][name]
            ax.barh(i, hi - lo, left=lo, height=0.6, alpha=0.6, color=colours[m])
            ax.plot([p, p], [i - 0.3, i + 0.3], color="black")
            if name in PAPER_AGGREGATES.get(paper_key(m), {}):
                ax.plot(PAPER_AGGREGATES[paper_key(m)][name], i, "D", ms=6, mfc="none", mec="black")
        ax.set_yticks(range(len(methods)), names if name == METRICS[0] else [""] * len(methods))
        ax.set_ylim(-0.6, len(methods) - 0.4)
        ax.set_title(METRIC_TITLES[name], fontsize=10)
        ax.set_xlabel("expert-normalised score")
    fig.suptitle(text, fontsize=8)
    fig.tight_layout(rect=(0, 0, 1, 1 - (0.18 * lines + 0.1) / height))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_curves(curves: dict, tasks: list[str], path: Path, label: str, expert_table: str, settings: HusdSettings
                ) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = by_name({m for m, _ in curves})
    cols, rows, width = task_grid(len(tasks), 3.6)
    caption = (f"Evaluation return / expert score ({expert_table} table) against finetuning frames; line: mean over "
               "seeds, band: ± standard error; colour: method.")
    text, lines = caption_text(label, caption, width)
    legend_rows = math.ceil(len(methods) / 2)
    height = 2.9 * rows + 0.18 * lines + 0.25 * legend_rows + 0.6
    fig, axes = plt.subplots(rows, cols, figsize=(width, height), squeeze=False)
    for k, t in enumerate(tasks):
        ax = axes[k // cols][k % cols]
        for i, m in enumerate(methods):
            frames, mean, se, n = curves[(m, t)]
            seeds = f"{n} seed" + ("s" if n != 1 else "")
            line, = ax.plot(frames / 1000, mean, marker="o", ms=3, color=f"C{i}",
                            label=f"{display(m, settings)} ({seeds})")
            if n > 1:
                ax.fill_between(frames / 1000, mean - se, mean + se, color=line.get_color(), alpha=0.2)
        ax.set_title(t, fontsize=10)
        ax.set_xlabel("finetuning frames (thousands)")
        ax.set_ylabel("normalised return")
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    hide_unused(axes, len(tasks))
    handles, names = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, names, loc="lower center", ncol=min(len(methods), 2), fontsize=8, frameon=False)
    fig.suptitle(text, fontsize=8)
    fig.tight_layout(rect=(0, (0.25 * legend_rows + 0.15) / height, 1, 1 - (0.18 * lines + 0.1) / height))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_per_task(results: list[RunResult], kept: dict[str, list[int]], tasks: list[str], path: Path, label: str,
                  expert_table: str, order: list[str], settings: HusdSettings,
                  random: dict[str, dict] | None = None) -> None:
    """One panel per task: each method's final normalised return, every seed a dot, mean ± standard error;
    methods in `order`, top to bottom; the random policy's mean return (`random`) a dashed line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = order[::-1]
    colours = {m: f"C{i}" for i, m in enumerate(by_name(kept))}
    cols, rows, width = task_grid(len(tasks), 3.2)
    caption = (f"Final evaluation return / expert score ({expert_table} table) per task; small dots: seeds; "
               "large dot and bar: mean ± standard error over seeds; dotted line: the expert score"
               + ("; dashed line: the uniform random policy's mean return" if random else "")
               + "; methods from the highest IQM (top) down.")
    text, lines = caption_text(label, caption, width)
    height = (0.35 * len(methods) + 1.0) * rows + 0.18 * lines + 0.3
    scores = {(m, t): np.array([r.final_return for r in results if r.method == m and r.task == t
                                and r.seed in kept[m]]) / urlb_env.expert_score(t, expert_table)
              for m in methods for t in tasks}
    right = max(1.05, 1.05 * max(float(v.max()) for v in scores.values()))  # a run may beat the expert score
    names = [display(m, settings) for m in methods]
    fig, axes = plt.subplots(rows, cols, figsize=(width, height), squeeze=False)
    for k, t in enumerate(tasks):
        ax = axes[k // cols][k % cols]
        for i, m in enumerate(methods):
            v = scores[(m, t)]
            ax.plot(v, np.full(len(v), i), "o", ms=3, color=colours[m], alpha=0.5)
            se = v.std(ddof=1) / math.sqrt(len(v)) if len(v) > 1 else 0.0
            ax.errorbar(v.mean(), i, xerr=se, fmt="o", ms=6, color=colours[m], capsize=3)
        ax.set_yticks(range(len(methods)), names if k % cols == 0 else [""] * len(methods))
        ax.set_ylim(-0.6, len(methods) - 0.4)
        ax.set_xlim(0, right)
        ax.axvline(1.0, color="grey", lw=0.8, ls=":")
        if random and t in random:
            ax.axvline(random[t]["mean"] / urlb_env.expert_score(t, expert_table), color="grey", lw=0.8, ls="--")
        ax.set_title(t, fontsize=10)
        ax.set_xlabel("normalised return")
        ax.grid(alpha=0.3, axis="x")
    hide_unused(axes, len(tasks))
    fig.suptitle(text, fontsize=8)
    fig.tight_layout(rect=(0, 0, 1, 1 - (0.18 * lines + 0.1) / height))
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------------------------------
# Writing a report
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Analysis:
    """What one report computes from its runs (`analyse`), before anything is written."""
    results: list[RunResult]
    settings: HusdSettings
    kept: dict[str, list[int]]
    """method -> the seeds it keeps (build_matrices)"""
    tasks: list[str]
    notes: list[str]
    """what build_matrices dropped"""
    aggs: dict[str, dict[str, list[float]]]
    blocks: dict[str, list[list[int]]]
    comps: list[dict]
    paper: dict[str, dict]
    curves: dict
    random: dict[str, dict]
    """the random policy's returns on the report's tasks"""


def analyse(results: list[RunResult], a: Args, random: dict[str, dict], settings: HusdSettings) -> Analysis:
    """The numbers of the report of these runs: its matrices' aggregates, the comparisons (on both scores and by the
    cluster bootstrap), the paper's order and the learning curves; `random` the random policy's returns
    (random_reference), kept for the report's tasks."""
    matrices, kept, tasks, notes = build_matrices(results, a.expert_table, a.allow_missing)
    aggs = aggregates(matrices, a.reps, a.seed)
    lasts = score_matrices(results, kept, tasks, a.expert_table, last_mean_score)
    blocks = snapshot_blocks(results, kept, tasks)
    comps = comparisons(matrices, lasts, distinct_pairs(results, kept, a.labels), tasks, a.reps, a.seed, settings,
                        blocks)
    paper = paper_order(matrices, tasks, a.expert_table)
    curves = learning_curves(results, kept, tasks, a.expert_table)
    return Analysis(results, settings, kept, tasks, notes, aggs, blocks, comps, paper, curves,
                    {t: random[t] for t in tasks if t in random})


def comparisons_json(an: Analysis, a: Args, scope: str, mmd: tuple[dict, list[str]] | None) -> dict:
    """comparisons.json of a report: the rule and the settings, the methods' names (and the HUSD settings' lambdas,
    their estimators where one is not the paper's), the cluster blocks, every comparison, the paper's order, the MMD
    share against the finetuning and the random policy's returns."""
    kept, tasks, settings = an.kept, an.tasks, an.settings
    husd = [m for m in by_name(kept) if m in settings]
    return {
        "rule": verdicts.RULE, "score": "final evaluation return / expert score", "last_evaluations": LAST_EVALUATIONS,
        "reps": a.reps, "seed": a.seed, "expert_table": a.expert_table, "runs": list(roots(a)),
        **({"scope": scope} if scope else {}),
        "tasks": tasks, "display_names": {m: display(m, settings) for m in by_name(kept)},
        **({"husd_lambdas": {m: settings[m].lambdas() for m in husd}} if husd else {}),
        **({"husd_estimators": {m: settings[m].estimator for m in husd}}
           if any(settings[m].estimator != PAPER_ESTIMATOR for m in husd) else {}),
        **({"combined": combined} if (combined := {m: v for m, v in parse_combine(a.combine).items() if m in kept})
           else {}),
        "clusters": {m: [[tasks[i] for i in blk] for blk in an.blocks[m]] for m in by_name(kept)},
        "seeds": {m: kept[m] for m in by_name(kept)}, "final": final_scores(an.curves),
        "comparisons": an.comps, "paper": an.paper, **({"mmd_share": mmd[0]} if mmd and mmd[0]["runs"] else {}),
        **({"random_policy": an.random} if an.random else {})}


def figure_label(a: Args, scope: str) -> str:
    """The note under a report's title and on its figures: --label, and "Walker only." in a domain's report."""
    return " ".join(filter(None, [a.label, f"{scope.capitalize()} only." if scope not in ("", "all") else ""]))


def report_lines(an: Analysis, a: Args, unfinished: list[str], scope: str, domains: dict[str, dict] | None,
                 mmd: tuple[dict, list[str]] | None) -> list[str]:
    """report.md: what it covers, the links to runs.md and the domain reports, then its sections."""
    results, kept, tasks, settings = an.results, an.kept, an.tasks, an.settings
    where = {"": "", "all": " over all tasks"}.get(scope, f": {scope}")
    label = figure_label(a, scope)
    lines = [f"# URLB finetuning: aggregates and comparisons{where}", ""] + ([f"**{label}**", ""] if label else []) + [
        f"Generated by `{command(a)}`: {len(results)} finished runs, "
        f"{results[0].frames:,} finetuning frames each, final evaluation return / expert score ({a.expert_table} "
        f"table), {len(tasks)} task(s): {', '.join(tasks)}. 95% stratified-bootstrap intervals, {a.reps:,} "
        f"replications. The paper's numbers (2M pretraining, 100k finetuning, 12 seeds, 12 tasks) are beside "
        "ours; they are comparable only when the budgets and tasks are the same.", ""]
    if scope in ("", "all"):
        lines += [urlb_costs.RUNS_LINK, ""]
    if domains:
        lines += ["## Per domain", "", "Each domain's own report (its aggregates, comparisons and verdicts over its "
                  "tasks, the paper beside it, per task, curves): " + ", ".join(f"[{d}]({d}/report.md)"
                                                                                for d in domains) + ".", ""]
    lines += [*aggregates_section(an.aggs, kept, settings),
              *comparisons_section(an.comps, tasks, kept, an.blocks, a.reps, settings),
              *paper_section(an.paper, settings),
              *(urlb_mmd_outcome.mmd_section(*mmd, up="" if scope in ("", "all") else "../") if mmd else []),
              "## Per task (final return, mean ± standard error over seeds)", "",
              *per_task_table(results, kept, tasks, settings, an.random), ""]
    if an.notes or unfinished:
        lines += ["## Left out", "", *[f"- {n}" for n in an.notes], *[f"- {u}" for u in unfinished], ""]
    return lines


def write_report(results: list[RunResult], unfinished: list[str], a: Args, out: Path, random: dict[str, dict],
                 settings: HusdSettings, scope: str = "", domains: dict[str, dict] | None = None,
                 mmd: tuple[dict, list[str]] | None = None) -> dict:
    """The report of these runs into `out` (every output file); `random` the random policy's returns
    (random_reference), `settings` the HUSD settings (husd_settings), `scope` names the domain or "all" when the
    runs span several domains, `domains` the per-domain aggregates that the all-task report links to, `mmd` the MMD
    share of the HUSD pretraining runs against their finetuning (urlb_mmd_outcome.write_shares: mmd_outcome, and the
    runs without a logged share)."""
    an = analyse(results, a, random, settings)
    out.mkdir(parents=True, exist_ok=True)
    (out / "aggregates.json").write_text(json.dumps(an.aggs, indent=2) + "\n")
    (out / "comparisons.json").write_text(json.dumps(comparisons_json(an, a, scope, mmd), indent=2) + "\n")
    lines = report_lines(an, a, unfinished, scope, domains, mmd)
    (out / "report.md").write_text("\n".join(lines))
    (out / "per_task.md").write_text("\n".join(per_task_table(results, an.kept, an.tasks, settings, an.random)) + "\n")
    (out / "curves.md").write_text("\n".join([
        "# Learning curves", "", f"Generated by `{command(a)}`: normalised evaluation return (return / expert "
        f"score, {a.expert_table} table) at each evaluation frame, mean ± standard error over seeds.", "",
        *curves_table(an.curves, an.tasks, settings)]))
    label = figure_label(a, scope)
    plot(an.aggs, out / "aggregates.png", label, settings)
    plot_curves(an.curves, an.tasks, out / "curves.png", label, a.expert_table, settings)
    plot_per_task(results, an.kept, an.tasks, out / "per_task.png", label, a.expert_table, by_iqm(an.aggs, settings),
                  settings, an.random)
    print("\n".join(lines))
    return an.aggs


def write_domains(results: list[RunResult], unfinished: list[str], a: Args, out: Path, random: dict[str, dict],
                  settings: HusdSettings, domains: list[str], mmd: tuple[dict, list[str]]) -> dict:
    """Runs that span several domains: one full report per domain in OUT/<domain>/, and the one over all tasks in
    OUT (its aggregates returned); with --allow-missing, when no method has finished every task yet, OUT/report.md
    says why and links the domain reports (write_domains_only), and {} is returned."""
    per_domain = {}
    for d in domains if a.domain_reports else []:
        runs = [r for r in results if urlb_env.domain_of(r.task) == d]
        per_domain[d] = write_report(runs, [u for u in unfinished if f"/{d}_" in u or f"/{d}/" in u], a, out / d,
                                     random, settings, scope=d, mmd=urlb_mmd_outcome.mmd_of_domain(*mmd, d))
    try:
        return write_report(results + combined_runs(results, parse_combine(a.combine)), unfinished, a, out, random,
                            settings, scope="all", domains=per_domain or None, mmd=mmd)
    except ValueError as e:
        if not a.allow_missing or "on every task" not in str(e):
            raise
        write_domains_only(out, a, domains if a.domain_reports else [], str(e))
        return {}

def write_domains_only(out: Path, a: Args, domains: list[str], why: str) -> None:
    """OUT/report.md when no method has finished every task of every domain yet: the reason and the links to the
    domain reports (none with --no-domain-reports)."""
    out.mkdir(parents=True, exist_ok=True)
    for stale in ("aggregates.json", "comparisons.json", "per_task.md", "curves.md", "aggregates.png", "curves.png",
                  "per_task.png"):
        (out / stale).unlink(missing_ok=True)  # an all-task report of fewer runs would be misread as current
    lines = ["# URLB finetuning: aggregates and comparisons", ""] + ([f"**{a.label}**", ""] if a.label else []) + [
        f"Generated by `{command(a)}`. No report over all tasks: {why}.", "",
        urlb_costs.RUNS_LINK, "",
        *(["## Per domain", "", *[f"- [{d}]({d}/report.md)" for d in domains], ""] if domains else [])]
    (out / "report.md").write_text("\n".join(lines))
    print("\n".join(lines))


# ---------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------
def command(a: Args) -> str:
    parts = ["python -m tools.urlb_report --runs", *roots(a)]
    if a.labels:
        parts += ["--labels", *(f'"{x}"' if " " in x else x for x in a.labels)]
    if a.tasks:
        parts += ["--tasks", *a.tasks]
    if a.methods:
        parts += ["--methods", *a.methods]
    parts += ["--out", a.out]
    d = Args()
    parts += [f"--{k.replace('_', '-')} {getattr(a, k)}" for k in ("reps", "seed", "expert_table", "random_returns")
              if getattr(a, k) != getattr(d, k)]
    if a.allow_missing:
        parts.append("--allow-missing")
    if not a.domain_reports:
        parts.append("--no-domain-reports")
    if a.combine:
        parts += ["--combine", *a.combine]
    if a.label:
        parts += ["--label", f'"{a.label}"']
    return " ".join(parts)


def roots(a: Args) -> tuple[str, ...]:
    return (a.runs,) if isinstance(a.runs, str) else tuple(a.runs)


def check_args(a: Args) -> None:
    """Stop on a bad --reps, --labels, --tasks or --combine (one whose methods --methods leaves out) before
    anything is read."""
    if a.reps < 1:
        raise ValueError(f"--reps must be >= 1, got {a.reps}")
    if a.labels and len(a.labels) != len(roots(a)):
        raise ValueError(f"--labels needs one label per --runs folder ({len(roots(a))}), got {len(a.labels)}")
    bad = [t for t in a.tasks if t not in urlb_env.TASKS]
    if bad:
        raise ValueError(f"unknown task(s) {bad}; allowed: {', '.join(urlb_env.TASKS)}")
    for name, parts in parse_combine(a.combine).items():
        left_out = [e for e in parts.values() if a.methods and e not in a.methods]
        if left_out:
            raise ValueError(f"--combine {name} is made of {', '.join(left_out)}, which --methods leaves out; add "
                             f"them to --methods (it keeps: {', '.join(a.methods)}) or drop the --combine")


def collect_all(a: Args) -> tuple[list[RunResult], list[str], HusdSettings]:
    """The finished runs under every --runs folder (its methods labelled by --labels) that --tasks and --methods
    keep, the notes on the unfinished ones, and the HUSD settings of the runs found (husd_settings over every
    folder's runs together: one method's runs from two unlabelled folders at two lambdas are an error, not one row)."""
    results, unfinished = [], []
    for root, label in zip(roots(a), a.labels or [""] * len(roots(a)), strict=True):
        r, u = collect(Path(root), label)
        results += r
        unfinished += u
    settings = husd_settings(results + combined_runs(results, parse_combine(a.combine)))
    if a.tasks:
        results = [r for r in results if r.task in a.tasks]
    if a.methods:
        results = [r for r in results if r.method.partition(" (")[0] in a.methods]
    return results, unfinished, settings


def main(a: Args) -> dict:
    """Every output of the report (see the module's docstring); returns the aggregates of the report over all its
    tasks ({} when, with --allow-missing, there is none yet)."""
    check_args(a)
    random = random_reference(a, list(urlb_env.TASKS))  # a bad --random-returns stops here, before the bootstrap
    results, unfinished, settings = collect_all(a)
    domains = [d for d in urlb_env.DOMAINS if any(urlb_env.domain_of(r.task) == d for r in results)]
    if a.combine and len(domains) < 2:
        raise ValueError(f"--combine needs runs on two or more domains; these cover {', '.join(domains)}")
    out, run_roots = Path(a.out), [Path(r) for r in roots(a)]
    urlb_costs.write_costs(run_roots, out, command(a))
    mmd = urlb_mmd_outcome.write_shares(results, run_roots, out, a.expert_table, command(a))
    if len(domains) < 2:
        return write_report(results, unfinished, a, out, random, settings, mmd=mmd)
    return write_domains(results, unfinished, a, out, random, settings, domains, mmd)


if __name__ == "__main__":
    cli = tyro.cli(Args, prog="python -m tools.urlb_report")
    try:
        main(cli)
    except (ValueError, FileNotFoundError) as e:
        sys.exit(f"error: {e}")
