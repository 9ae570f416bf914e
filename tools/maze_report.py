"""The paper's maze study (Sec. 4.1, Fig. 2-4 and the lambda ablation of Fig. 8), with numbers.

    python -m tools.maze_report --launch          # run what is missing (2 at a time), then write figures and tables
    python -m tools.maze_report                   # rebuild figures and tables from the committed trajectories
    python -m tools.maze_report --runs-from DIR   # ... from the trajectory files under DIR instead

The study: HUSD, CIC, MOSS, BeCL and APT on square_a and square_tree (10 skills; APT has no skills, its 10
skills are 10 groups of 20 rollouts of the same policy), HUSD, CIC and MOSS on square_tree with 30 skills,
HUSD's lambda in {0, 10, 1e2, 1e3, 1e4, 1e5} on square_a (the paper's values; the default, 15, is the husd
run), all at one batch for every method (STUDY_BATCH), and the five methods on square_a at the other
batch (the runs <method>_batch<b>: does the batch decide the comparison?); 3 seeds (0, 1, 2) each, the paper's
budget (2,500 episodes x 50 steps), every script's default maze settings otherwise. Each run is the folder
runs/maze/<maze>/<method>/seed<k>/; a finished run (done.json) is skipped, an interrupted one is resumed
from its checkpoint, and a failed one (its exit code and log tail in failed.json) is skipped until the
flag --retry-failed is given. So the same command can be repeated after any interruption. A subset is launched
with --seeds 0, --part core|tree30|lambda|batch, --mazes square_a or --methods cic ...; the order is seed by
seed so that the first seed of every panel finishes first.

Every number comes from the sampled trajectories (exploration noise on) that each run writes, copied to
results/maze/<maze>/<method>/seed<k>/trajectories.npz: coverage of all states and of final states (bins of
side 0.5 and 0.1), 1-NN skill accuracy from final states and from whole trajectories, a lower bound on
I(final state; skill) in nats, and the MMD-Agg test of independence between final states and skills. Means
and standard errors over seeds, a uniform random-policy row, the comparisons (HUSD against each method,
random actions against each, each lambda against lambda 0, each batch against the other: verdicts.RULE on
the per-seed values), the tables (tables.md, summary.json) and the figures go to results/maze/.

The code: tools/maze_study.py (the grid, the launcher, --status, --adopt), tools/maze_metrics.py (every
number), tools/maze_figures.py (the figures); this file writes the tables and reads the command line.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal, NoReturn

import numpy as np
import tyro

from tools import verdicts
from tools.maze_figures import study_figures
from tools.maze_metrics import (
    COLUMNS,
    COMPARISON_REPS,
    CORNER_TOL,
    MODE_LINK,
    PLACES_BATCH,
    PLACES_R,
    aggregate,
    comparisons,
    mean_se,
    mmd_of_places,
    random_policy,
    read_runs,
    trained_before_core_fix,
    trajectory_metrics,
)
from tools.maze_study import (
    CORE_FIX,
    DEFAULT_LAMBDA,
    EXTRA_PARTS,
    LAMBDAS,
    LARGE_LAMBDA,
    MAZES,
    NAMES,
    OTHER_BATCH,
    OUT,
    PAPER_FRAMES,
    PARTS,
    ROOT,
    RUNS,
    SCRIPTS,
    SKILLS30,
    STUDY_BATCH,
    Run,
    adopt,
    collect,
    expected_batch,
    launch_all,
    print_status,
    replace_atomically,
    study_methods,
    study_runs,
)

PROG = "python -m tools.maze_report"
DESCRIPTION = __doc__.partition("\n\nThe study:")[0] + "\n\nThe grid, the metrics and the outputs: docs/maze_study.md."
"""--help's text: the title and the commands (the rest of this docstring is for readers of the code)"""
SIGNIFICANT = 10
"""summary.json keeps this many significant digits: the metrics' last bits vary with the machine's
floating-point reduction order (threads), and a rerun must write the same file"""
HEADLINE = (("coverage_all_0.5", "coverage"), ("final_state_accuracy", "final-state acc."),
            ("mi_final_nats", "I(final; z) nats"))
PLACES_GRID, SPREADS = (1, 2, 3, 4, 5, 10), (0.03, 0.27)  # spreads: those of lambda >= 1e3 and of the default
COMPARISON_COLUMNS = ("comparison", "seeds", "difference of the means [95% CI]", "P(A > B) [95% CI]", "verdict")


@dataclass
class Args:
    launch: bool = False
    """train the missing runs first (skip done ones, resume interrupted ones), then write the report"""
    adopt: Annotated[tuple[Path, str] | None, tyro.conf.arg(metavar="SRC RUN")] = None
    """adopt the finished run SRC as RUN (<maze>/<method>/seed<k>) if its config.json is the study's, then stop"""
    status: bool = False
    """list where each run of --seeds, --part and --mazes stands under --runs-dir, then stop"""
    runs_from: Path | None = None
    """read the trajectories from DIR/<maze>/<method>/seed<k>/ instead of from --out"""
    runs_dir: Path = RUNS.relative_to(ROOT)
    """where --launch puts the run folders (a relative path is under the repository root)"""
    out: Path = OUT.relative_to(ROOT)
    """figures, tables and copied trajectories (the report reads the runs copied here; a relative path is under the
    repository root)"""
    seeds: tuple[int, ...] = (0, 1, 2)
    """seeds to launch or list"""
    part: tuple[Literal["core", "tree30", "lambda", "batch", "large_lambda"], ...] = PARTS
    """parts of the study to launch or list (large_lambda, an investigation, only when named)"""
    methods: Annotated[tuple[str, ...], tyro.conf.arg(help_behavior_hint="(default: all of the study's)")] = ()
    """launch, or with --status list, only these methods, e.g. cic husd_lambda0"""
    mazes: tuple[Literal["square_a", "square_tree"], ...] = MAZES
    """launch (or list with --status) only the runs on these mazes"""
    workers: int = 2
    """runs at a time (1 torch thread each)"""
    retry_failed: bool = False
    """rerun runs that failed before"""
    allow_stale: bool = False
    """report runs trained before the core fix (commit 6303320), marked as stale, instead of refusing them"""
    num_train_frames: int | None = None
    """reduced budget for a quick check (None: the study's, the scripts' default 125,000)"""


# ---------------------------------------------------------------------------------------------
# Tables
# ---------------------------------------------------------------------------------------------
def fmt(ms: tuple[float, float]) -> str:
    m, se = ms
    return f"{m:.2f}" if math.isnan(se) else f"{m:.2f} ± {se:.2f}"


def table(title: str, rows: dict[str, dict]) -> list[str]:
    head = "| method | seeds | frames | " + " | ".join(c for _, c in COLUMNS) + " | MMD-Agg rejects | minutes |"
    lines = [f"### {title}", "", head, "|" + "---|" * (len(COLUMNS) + 5)]
    for name, r in rows.items():
        cells = " | ".join(fmt(r[k]) for k, _ in COLUMNS)
        minutes = "-" if "minutes" not in r or math.isnan(r["minutes"][0]) else f"{r['minutes'][0]:.0f}"
        lines.append(f"| {name} | {r['n']} | {r['frames']} | {cells} | {r['mmd_rejections']}/{r['n']} | {minutes} |")
    return [*lines, ""]



def headline(agg: dict) -> list[str]:
    """The study in one table: every method on both mazes, 10 skills, at the study's batch."""
    methods = [*SCRIPTS, "random"]
    if not any(f"{maze}/{m}" in agg for maze in MAZES for m in SCRIPTS):
        return []
    cols = [f"{maze}: {label}" if i == 0 else label for maze in MAZES for i, (_, label) in enumerate(HEADLINE)]
    lines = [f"### Headline: 10 skills, both mazes, batch {STUDY_BATCH}", "",
             "Coverage: all sampled states, bins 0.5; final-state accuracy: 1-NN, chance 0.10; I(final; z): at "
             "most ln 10 = 2.30 nats. Mean ± standard error over the seeds in the 'seeds' column (square_a, "
             "square_tree).", "",
             "| method | seeds | " + " | ".join(cols) + " |", "|---|---|" + "---|" * len(cols)]
    for m in methods:
        cells, seeds = [], []
        for maze in MAZES:
            a = agg.get(f"{maze}/{m}")
            seeds.append("-" if a is None else str(a["n"]))
            cells += ["-" if a is None else fmt(a[key]) for key, _ in HEADLINE]
        name = "uniform random actions" if m == "random" else NAMES[m]
        lines.append(f"| {name} | {', '.join(seeds)} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def places_table() -> list[str]:
    """The MMD term's preference, computed: its value for K = 10 skills in G places of a given spread."""
    head = "| spread of each spot | " + " | ".join(f"G = {G}" for G in PLACES_GRID) + " |"
    lines = ["### What the MMD term alone prefers (computed, no training)", "",
             "HUSD's batch-mean MMD reward (`mmd.skill_mmd_reward` on raw positions, one-hot skills, the default "
             f"bandwidths, batch {PLACES_BATCH}, R = {PLACES_R}) when the 10 skills end in G spots, 3 apart "
             "(skill z at spot z mod G), each spot a Gaussian of the given spread (compare the column 'final "
             "spread' above).", "",
             head, "|---|" + "---|" * len(PLACES_GRID)]
    for spread in SPREADS:
        lines.append(f"| {spread} | " + " | ".join(f"{mmd_of_places(G, spread):.4f}" for G in PLACES_GRID) + " |")
    return [*lines, ""]


def comparison_cells(c: dict) -> dict[str, str]:
    """One comparison of summary.json as the cells of its row in tables.md, by column (the docs quote them)."""
    return dict(zip(COMPARISON_COLUMNS, (c["name"], f"{c['seeds'][0]} vs {c['seeds'][1]}",
                                         verdicts.interval(c["difference"], 2), verdicts.interval(c["improvement"],
                                                                                                  2, sign=False),
                                         c["verdict"]), strict=True))


def comparisons_table(comps: list[dict]) -> list[str]:
    if not comps:
        return []
    lines = ["### Comparisons", "", f"Verdict rule: {verdicts.RULE} Here each run is one sample: A - B is the "
             "difference of the means over seeds of the metric (higher is better for each); "
             f"{COMPARISON_REPS:,} bootstrap replications, seed 0.", "",
             "| " + " | ".join(COMPARISON_COLUMNS) + " |", "|" + "---|" * len(COMPARISON_COLUMNS)]
    return [*lines, *("| " + " | ".join(comparison_cells(c).values()) + " |" for c in comps), ""]


# ---------------------------------------------------------------------------------------------
# The report, step by step
# ---------------------------------------------------------------------------------------------
def rounded(x):
    """x with every float (numpy's too) rounded to SIGNIFICANT significant digits, recursively."""
    if isinstance(x, dict):
        return {k: rounded(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [rounded(v) for v in x]
    if isinstance(x, float | np.floating):
        return float(f"{float(x):.{SIGNIFICANT}g}")
    return x


def check_runs(runs: dict, src: Path, allow_stale: bool) -> list[str]:
    """Refuse an empty results tree, runs trained before CORE_FIX (unless `allow_stale`) and runs trained at
    another batch than their place in the grid; returns the stale runs (<maze>/<method>/seed<k>)."""
    if not runs:
        raise FileNotFoundError(f"no finished runs under {src} (expected <maze>/<method>/seed<k>/trajectories.npz)")
    stale = sorted(f"{maze}/{method}/seed{s}" for (maze, method), seeds in runs.items() for s, d in seeds.items()
                   if trained_before_core_fix(d["commit"]))
    if stale and not allow_stale:
        raise ValueError(f"{len(stale)} run(s) under {src} were trained before the straight-through action clamp "
                         f"(commit {CORE_FIX[:7]}) or name no commit in config.json, e.g. {stale[0]}; retrain them "
                         "(python -m tools.maze_report --launch) or pass --allow-stale to report them, marked")
    wrong = []
    for (maze, method), seeds in sorted(runs.items()):
        grid = expected_batch(method)
        wrong += [f"{maze}/{method}/seed{s} (batch {d['batch_size']}, the grid's is {grid})"
                  for s, d in sorted(seeds.items())
                  if d["batch_size"] is not None and grid not in (None, d["batch_size"])]
    if wrong:
        raise ValueError(f"{len(wrong)} run(s) under {src} were trained at another batch than their place in the "
                         f"study's grid (STUDY_BATCH = {STUDY_BATCH}): {', '.join(wrong)}; move them out or retrain")
    return stale


def copy_runs(runs: dict, src: Path, out: Path) -> None:
    """Copy every run read from `src` into the results tree `out` (nothing to do when they are one folder)."""
    out.mkdir(parents=True, exist_ok=True)
    if src.resolve() != out.resolve():
        for (maze, method), seeds in runs.items():
            for seed in seeds:
                collect(Run(maze, method, seed), src, out)


def intro(stale: list[str], n_runs: int) -> list[str]:
    """The title of tables.md, the stale-runs warning if any, and the paragraph that defines every column."""
    warning = [f"**Stale: {len(stale)} of {n_runs} runs were trained before the straight-"
               f"through action clamp (commit {CORE_FIX[:7]}); their numbers are not what the current scripts "
               f"produce: {', '.join(stale)}.**", ""] if stale else []
    return ["# Maze study", "", *warning,
            "Generated by `python -m tools.maze_report` from the sampled trajectories (exploration noise on, 20 per "
            "skill) of each run; mean ± standard error over seeds. Coverage: fraction of free-space bins "
            "visited (bin side 0.5 or 0.1) by all states or by final states only. Accuracy: held-out 1-NN "
            "skill classification (chance 1/K). I(final; z): Barber-Agakov lower bound with a kernel-density "
            "posterior, held out (at most ln K = 2.30 nats for 10 skills, 3.40 for 30). Final modes: the number of "
            f"distinct places the skills end in (single-linkage clusters of the final states, link {MODE_LINK}; a "
            "skill's place is the cluster holding most of its final states; at most K); mode purity: the fraction "
            "of final states in their skill's place (1: each skill always ends in the same place); final spread: "
            "the mean distance of a skill's final states to their centroid; final in corner: the fraction of final "
            f"states within {CORNER_TOL} of a vertical and a horizontal wall. MMD-Agg: largest "
            "per-bandwidth MMD^2 between (final state, skill) pairs and pairs with shuffled skills; "
            "'rejects' counts the seeds where the test rejects independence at level 0.05. Minutes: mean wall-clock "
            "training time of a run, summed over its resumes; runs shared the 2 cores with at least one other run, "
            "one thread each.", ""]


def summarise_runs(runs: dict, summary: dict) -> None:
    """Every run's metrics (summary["per_seed"]) and each run group's means over seeds (summary["aggregate"])."""
    for (maze, method), seeds in sorted(runs.items()):
        metrics = {s: trajectory_metrics(d["positions"].astype(np.float64), maze, s) for s, d in seeds.items()}
        frames = sorted({d["meta"].get("frames") for d in seeds.values()}, key=str)
        agg = {**aggregate(metrics), "frames": ", ".join(map(str, frames)),
               "reduced_budget": frames != [PAPER_FRAMES],
               "minutes": mean_se([d["minutes"] for d in seeds.values()])}
        summary["per_seed"][f"{maze}/{method}"] = metrics
        summary["aggregate"][f"{maze}/{method}"] = agg


def method_tables(runs: dict, summary: dict) -> list[str]:
    """A table per maze and number of skills, each with its uniform-random-policy row (added to `summary` as
    <maze>/random and <maze>/random_30skills)."""
    lines = []
    for maze in MAZES:
        for K, suffix, methods in ((10, "", list(SCRIPTS)), (30, "_30skills", list(SKILLS30))):
            rows = {m + suffix: summary["aggregate"][f"{maze}/{m}{suffix}"] for m in methods
                    if f"{maze}/{m}{suffix}" in summary["aggregate"]}
            if not rows:
                continue
            shape = next(iter(runs[(maze, next(iter(rows)))].values()))["positions"].shape
            n_seeds = max(r["n"] for r in rows.values())
            rnd = random_policy(maze, K, shape[1], shape[2] - 1, list(range(max(n_seeds, 1))))
            rows["random policy"] = {**aggregate(rnd), "frames": "-"}
            summary["per_seed"][f"{maze}/random{suffix}"] = rnd
            summary["aggregate"][f"{maze}/random{suffix}"] = rows["random policy"]
            lines += table(f"{maze}, {K} skills", rows)
    return lines


def lambda_tables(agg: dict) -> list[str]:
    """HUSD's lambda on square_a (the large-lambda probes too, where they ran), then what the MMD term alone
    prefers; nothing without a lambda run."""
    lam_rows = {}
    for lam in sorted({*LAMBDAS, DEFAULT_LAMBDA}):
        key = "square_a/husd" if lam == DEFAULT_LAMBDA else f"square_a/husd_lambda{lam}"
        if key in agg:
            lam_rows[f"lambda = {lam:g}" + (" (husd)" if lam == DEFAULT_LAMBDA else "")] = agg[key]
    for method, _, label in LARGE_LAMBDA:  # --part large_lambda
        if (key := f"square_a/{method}") in agg:
            lam_rows[label] = agg[key]
    if not lam_rows:
        return []
    return table("HUSD's lambda on square_a", lam_rows) + places_table()


def batch_table(agg: dict) -> list[str]:
    """Each method on square_a at the study's batch and the other, where any ran at the other batch."""
    batch_rows = {f"{m}, batch {b}": agg[key] for m in SCRIPTS for b, key in
                  sorted([(STUDY_BATCH, f"square_a/{m}"), (OTHER_BATCH, f"square_a/{m}_batch{OTHER_BATCH}")])
                  if key in agg}
    if not any(f"batch {OTHER_BATCH}" in k for k in batch_rows):
        return []
    return table(f"Batch size on square_a (the study's batch is {STUDY_BATCH})", batch_rows)


def reduced_budget_note(agg: dict) -> list[str]:
    """A line naming the run groups trained on another budget than the paper's, if any."""
    reduced = sorted(k for k, a in agg.items() if a.get("reduced_budget"))
    return [f"Reduced budget (not the paper's {PAPER_FRAMES:,} frames): {', '.join(reduced)}.", ""] if reduced else []


def write_outputs(out: Path, lines: list[str], summary: dict) -> None:
    """tables.md and summary.json (floats rounded to SIGNIFICANT digits), each replaced whole."""
    replace_atomically(out / "tables.md", lambda tmp: tmp.write_text("\n".join(lines) + "\n"))
    replace_atomically(out / "summary.json",
                       lambda tmp: tmp.write_text(json.dumps(rounded(summary), indent=2, default=float) + "\n"))


def report(src: Path, out: Path, allow_stale: bool = False) -> dict:
    """Figures, tables.md and summary.json under `out` from the trajectory files under `src`. Runs trained
    before CORE_FIX are refused, or with `allow_stale` reported under a warning that names them."""
    runs = read_runs(src)
    stale = check_runs(runs, src, allow_stale)
    copy_runs(runs, src, out)
    summary: dict = {"per_seed": {}, "aggregate": {}, "stale_runs": stale}
    summarise_runs(runs, summary)
    tables = method_tables(runs, summary)  # adds the random-policy rows that the headline shows
    agg = summary["aggregate"]
    lines = intro(stale, sum(map(len, runs.values()))) + headline(agg) + tables + lambda_tables(agg) + batch_table(agg)
    summary["rule"], summary["reps"], summary["comparison_seed"] = verdicts.RULE, COMPARISON_REPS, 0
    summary["comparisons"] = comparisons(summary["per_seed"], COMPARISON_REPS, 0)
    lines += comparisons_table(summary["comparisons"]) + reduced_budget_note(agg)
    summary["figures"] = study_figures(runs, summary["per_seed"], out)
    lines += ["### Figures", ""] + [f"- `figure_{name}.png`: {f['caption']}" for name, f in summary["figures"].items()]
    write_outputs(out, lines, summary)
    print("\n".join(lines))
    return summary


# ---------------------------------------------------------------------------------------------
# The command line
# ---------------------------------------------------------------------------------------------
def usage_error(message: str) -> NoReturn:
    """What is wrong with the command line, on one line of stderr; exit status 2, as tyro's own parse errors."""
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


def check_args(a: Args) -> None:
    """The checks tyro's types cannot make: counts and seeds in range, no empty selection."""
    if a.workers < 1:
        usage_error(f"--workers must be >= 1, got {a.workers}")
    if not a.seeds or any(s < 0 for s in a.seeds) or len(set(a.seeds)) != len(a.seeds):
        usage_error(f"--seeds must be distinct non-negative integers, got {list(a.seeds)}")
    for name, allowed in (("part", PARTS + EXTRA_PARTS), ("mazes", MAZES)):
        if not getattr(a, name):
            usage_error(f"--{name} needs at least one of {', '.join(allowed)}")
    if a.num_train_frames is not None and a.num_train_frames < 1:
        usage_error(f"--num-train-frames must be >= 1, got {a.num_train_frames}")


def selected_runs(a: Args) -> list[Run]:
    """The runs of the grid that --seeds, --part and --mazes select."""
    return [r for r in study_runs(list(a.seeds), tuple(a.part)) if r.maze in a.mazes]


def runs_to_launch(a: Args) -> list[Run]:
    """selected_runs narrowed to --methods; an unknown method or an empty selection is a usage error."""
    todo = selected_runs(a)
    if a.methods:
        known = study_methods()
        unknown = sorted(set(a.methods) - set(known))
        if unknown:
            usage_error(f"unknown --methods {unknown}; the study's methods are {known}")
        todo = [r for r in todo if r.method in a.methods]
    if not todo:
        usage_error(f"no run of the study has --methods {list(a.methods) or None}, --part {list(a.part)} and "
                    f"--mazes {list(a.mazes)}")
    return todo


def main(argv: list[str] | None = None) -> None:
    a = tyro.cli(Args, args=argv, prog=PROG, description=DESCRIPTION, config=(tyro.conf.FlagCreatePairsOff,))
    a.runs_dir, a.out = ROOT / a.runs_dir, ROOT / a.out  # an absolute path stays as it is
    check_args(a)
    extra = () if a.num_train_frames is None else ("--num-train-frames", str(a.num_train_frames))
    if a.adopt:
        try:
            run = adopt(a.adopt[0], a.adopt[1], a.runs_dir, a.out, extra)
        except (FileNotFoundError, FileExistsError, ValueError) as e:
            sys.exit(f"error: {e}")
        print(f"adopted {a.adopt[0]} as {run.rel} (settings checked)")
        return
    if a.status:
        print_status(runs_to_launch(a), a.runs_dir)
        return
    if a.launch:
        launch_all(runs_to_launch(a), a.runs_dir, a.out, a.retry_failed, a.workers, extra)
    try:
        report(a.runs_from or a.out, a.out, allow_stale=a.allow_stale)
    except (FileNotFoundError, ValueError) as e:
        sys.exit(f"error: {e}")


if __name__ == "__main__":
    main()
