"""HUSD's MMD share against the finetuning outcome: the section "HUSD's MMD term and the finetuning outcome" of
`python -m tools.urlb_report`'s report.md and the `mmd_share` entry of its comparisons.json.

Per HUSD pretraining run under --runs with a logged share (`tools/urlb_mmd.py`: std(lambda r_mmd) / std(r_entropy)
at the end of pretraining), the mean normalised final score of its finetuning runs, and per domain Spearman's rho
between the two with its exact permutation p-value from MMD_MIN_RUNS runs of the domain on.

This is a module of its own, not a part of tools/urlb_mmd.py, although that module computes the share: urlb_mmd
reads pretraining runs alone (the lambda pilot, which has no finetuning, and `--collect`), while the relation needs
the report's finetuning runs (tools/urlb_report.RunResult), its expert scores and its sections. So the report
depends on urlb_mmd through this module, and urlb_mmd depends on no part of the report.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

import urlb_env
from tools import urlb_mmd
from tools.urlb_names import PAPER_ESTIMATOR, setting_name

if TYPE_CHECKING:
    from tools.urlb_report import RunResult

MMD_MIN_RUNS = 4
"""fewer HUSD pretraining runs with a logged share than this: the relation to finetuning is not computed"""
EXACT_MAX_PAIRS = 8
"""Spearman's exact permutation p-value is computed up to this many pairs (8! permutations)"""


# ---------------------------------------------------------------------------------------------
# The shares and their relation to the finetuning scores
# ---------------------------------------------------------------------------------------------
def mmd_share(results: list[RunResult], roots: list[Path]) -> tuple[list[urlb_mmd.Share], list[str]]:
    """The MMD share (urlb_mmd) of every HUSD pretraining run under `roots` whose domain the report covers, and
    the HUSD pretraining runs that logged no scalars.csv (their share is unknown)."""
    domains = {urlb_env.domain_of(r.task) for r in results}
    unlogged: list[tuple[str, str]] = []
    shares = urlb_mmd.find_shares(roots, unlogged)
    return ([s for s in shares if urlb_env.domain_of(s.env_id) in domains],
            [run for run, env_id in unlogged if urlb_env.domain_of(env_id) in domains])


def mmd_outcome(shares: list[urlb_mmd.Share], results: list[RunResult], expert_table: str) -> dict:
    """Per HUSD pretraining run with a logged share: its end-of-training ratio and the mean normalised final
    score of its finetuning runs (the same exp_name and seed, started from its snapshot where both record the
    folder, every task of its domain that the report covers: a second pretraining of the same seed elsewhere
    does not take the first one's finetuning); per domain (shares and scores of two domains do not compare),
    Spearman's rho between the two with its exact permutation p-value when the domain has MMD_MIN_RUNS such
    runs or more. A run's estimator is in its row where it is not the paper's."""
    rows = []
    for s in shares:
        tasks = sorted({r.task for r in results if urlb_env.domain_of(r.task) == s.env_id})
        mine = {r.task: r.final_return / urlb_env.expert_score(r.task, expert_table) for r in results
                if r.method == s.exp_name and r.seed == s.seed and r.task in tasks
                and (r.pretrained_in is None or s.run_dir is None or r.pretrained_in == s.run_dir)}
        score = float(np.mean([mine[t] for t in tasks])) if tasks and set(mine) == set(tasks) else None
        rows.append({"run": s.run, "exp_name": s.exp_name, "domain": s.env_id, "seed": s.seed,
                     "mmd_lambda": s.mmd_lambda,
                     **({"mmd_estimator": s.estimator} if s.estimator != PAPER_ESTIMATOR else {}),
                     "ratio": round(s.end["ratio"], 6), "tasks": tasks,
                     "finetune_score": None if score is None else round(score, 6)})
    out = {"runs": rows, "min_runs": MMD_MIN_RUNS, "domains": {}}
    for domain in sorted({r["domain"] for r in rows}):  # shares and scores of different domains do not compare
        pairs = [(r["ratio"], r["finetune_score"]) for r in rows
                 if r["domain"] == domain and r["finetune_score"] is not None]
        out["domains"][domain] = {"n": len(pairs)} | (spearman_exact(pairs) if len(pairs) >= MMD_MIN_RUNS else {})
    return out


def spearman_exact(pairs: list[tuple[float, float]]) -> dict:
    """Spearman's rho of (x, y) pairs and its exact two-sided permutation p-value (None above EXACT_MAX_PAIRS
    pairs)."""
    from scipy.stats import rankdata
    x, y = (rankdata(v) for v in zip(*pairs, strict=True))

    def rho(yy):
        return float(np.corrcoef(x, yy)[0, 1])

    r0 = rho(y)
    perms = [rho(np.array(p)) for p in itertools.permutations(y)] if len(y) <= EXACT_MAX_PAIRS else None
    p = None if perms is None else float(np.mean([abs(v) >= abs(r0) - 1e-12 for v in perms]))
    return {"spearman_rho": round(r0, 6), "p_value": None if p is None else round(p, 6)}


def write_shares(results: list[RunResult], roots: list[Path], out: Path, expert_table: str, command: str
                 ) -> tuple[dict, list[str]]:
    """OUT/mmd_share.md, .json and .png of the HUSD pretraining runs under `roots` that have a share (urlb_mmd.report,
    as a grid: no lambda chosen; nothing when none has one), and their relation to the finetuning (mmd_outcome)
    with the runs that logged no share."""
    shares, unlogged = mmd_share(results, roots)
    if shares:
        urlb_mmd.report(shares, out, urlb_mmd.maze_ratio(urlb_mmd.ROOT / urlb_mmd.MAZE_REFERENCE), pilot=False,
                        command=command)
    return mmd_outcome(shares, results, expert_table), unlogged


def mmd_of_domain(mmd: dict, unlogged: list[str], domain: str) -> tuple[dict, list[str]]:
    """mmd_outcome's rows and relation for one domain's runs, and the runs of that domain without a share."""
    return ({"runs": [r for r in mmd["runs"] if r["domain"] == domain], "min_runs": mmd["min_runs"],
             "domains": {d: rel for d, rel in mmd["domains"].items() if d == domain}},
            [u for u in unlogged if f"/{domain}/" in f"/{u}"])


# ---------------------------------------------------------------------------------------------
# The section of report.md
# ---------------------------------------------------------------------------------------------
def mmd_section(mmd: dict, unlogged: list[str], up: str = "") -> list[str]:
    """The report's MMD section; `up` the path from the report's folder to the one holding mmd_share.md."""
    if not mmd["runs"] and not unlogged:
        return []
    lines = ["## HUSD's MMD term and the finetuning outcome", "",
             "Per HUSD pretraining run: the MMD term's share of the reward at the end of pretraining (std(lambda "
             "r_mmd) / std(r_entropy) over the last 10% of its frames" + ("; curves and spreads in "
             f"[mmd_share.md]({up}mmd_share.md)" if mmd["runs"] else "") + ") and the mean normalised final score of "
             "its finetuning runs on the report's tasks of its domain.", ""]
    if mmd["runs"]:
        lines += ["| run | setting | seed | share | finetuning score |", "|---|---|---|---|---|"]
        for r in mmd["runs"]:
            score = "-" if r["finetune_score"] is None else f"{r['finetune_score']:.3f}"
            setting = setting_name(r["mmd_lambda"], r.get("mmd_estimator", PAPER_ESTIMATOR))
            lines.append(f"| {r['run']} | {setting} | {r['seed']} | {r['ratio']:.3g} | {score} |")
        lines.append("")
    for domain, rel in mmd["domains"].items():  # one relation per domain
        if "spearman_rho" in rel:
            p = (f"not computed (more than {EXACT_MAX_PAIRS} runs)" if rel["p_value"] is None
                 else f"{rel['p_value']:.3f}")
            lines += [f"{domain}: Spearman's rho between the share and the finetuning score over {rel['n']} runs: "
                      f"{rel['spearman_rho']:+.2f} (exact permutation p = {p}).", ""]
        else:
            lines += [f"{domain}: {rel['n']} run(s) with both a share and every finetuning run: the relation is not "
                      f"computed (it needs {mmd['min_runs']}).", ""]
    if unlogged:
        lines += ["Without a logged share (no scalars.csv): " + ", ".join(unlogged) + ".", ""]
    return lines
