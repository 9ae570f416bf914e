"""docs/maze_study.md's prose numbers against the committed files they come from (results/maze/summary.json,
tables.md and mmd_vs_mi.json): each sentence is found on the page and its numbers are read out of it, then
compared with the files' values rounded as the page writes them. The page's tables are generated
(tools/docs_tables.py, tests/test_docs.py)."""

from __future__ import annotations

import functools
import json
import re
from pathlib import Path

import pytest

from tools import maze_report

ROOT = Path(__file__).resolve().parent.parent
MAZE = ROOT / "results" / "maze"
NUMBER = r"(-?\d+(?:\.\d+)?)"
PM = rf"({NUMBER[1:-1]} ± {NUMBER[1:-1]})"  # "0.93 ± 0.01", as one group


def page() -> str:
    return " ".join((ROOT / "docs" / "maze_study.md").read_text().split())


@functools.cache
def agg() -> dict:
    return json.loads((MAZE / "summary.json").read_text())["aggregate"]


def mean(key: str, metric: str, digits: int = 2) -> str:
    return f"{agg()[key][metric][0]:.{digits}f}"


def pm(key: str, metric: str) -> str:
    return maze_report.fmt(agg()[key][metric])


def percent(key: str, metric: str) -> str:
    return f"{100 * agg()[key][metric][0]:.0f}"


def same(*values: str) -> str:
    """The one value a sentence states for several run sets ('6.7 on both mazes'), or what differs."""
    return values[0] if len(set(values)) == 1 else f"differ: {values}"


def numbers(pattern: str) -> list[str]:
    """The groups of the one sentence of the page that `pattern` matches (a missing sentence fails)."""
    found = re.findall(pattern, page())
    assert len(found) == 1, f"{len(found)} sentences match {pattern!r}"
    return list(found[0]) if isinstance(found[0], tuple) else [found[0]]


A, T = "square_a", "square_tree"

# (the sentence, with a group per number; the file's values, as the page rounds them)
SENTENCES = {
    "HUSD's and CIC's final places": (
        rf"Its 10 skills end in {NUMBER} and {NUMBER} distinct places, CIC's in {NUMBER} on both mazes",
        lambda: [mean(f"{A}/husd", "final_modes", 1), mean(f"{T}/husd", "final_modes", 1),
                 same(*(mean(f"{m}/cic", "final_modes", 1) for m in (A, T)))]),
    "CIC's coverage and accuracies": (
        rf"CIC covers {PM} and {PM} .*? Its final states name the skill {NUMBER} and {NUMBER} of the time, its "
        rf"whole trajectories {NUMBER} and {NUMBER}\.",
        lambda: [pm(f"{A}/cic", "coverage_all_0.5"), pm(f"{T}/cic", "coverage_all_0.5"),
                 mean(f"{A}/cic", "final_state_accuracy"), mean(f"{T}/cic", "final_state_accuracy"),
                 mean(f"{A}/cic", "trajectory_accuracy"), mean(f"{T}/cic", "trajectory_accuracy")]),
    "MOSS's coverage, places, corners and accuracies": (
        rf"Coverage {PM} and {PM}, but the skills end in {NUMBER} and {NUMBER} places, {NUMBER}% and {NUMBER}% of "
        rf"the final states in a corner, so the final state names the skill {NUMBER} and {NUMBER} of the time "
        rf"\(chance 0.10\)\..*?Whole trajectories are still told apart \({NUMBER} and {NUMBER}\)",
        lambda: [pm(f"{A}/moss", "coverage_all_0.5"), pm(f"{T}/moss", "coverage_all_0.5"),
                 mean(f"{A}/moss", "final_modes", 1), mean(f"{T}/moss", "final_modes", 1),
                 percent(f"{A}/moss", "final_in_corner"), percent(f"{T}/moss", "final_in_corner"),
                 mean(f"{A}/moss", "final_state_accuracy"), mean(f"{T}/moss", "final_state_accuracy"),
                 mean(f"{A}/moss", "trajectory_accuracy"), mean(f"{T}/moss", "trajectory_accuracy")]),
    "BeCL's coverage, purity, spots and accuracy": (
        rf"Coverage {PM} and {PM} \(against HUSD's.*?\(mode purity {NUMBER} and {NUMBER}\), but the 10 skills "
        rf"share {NUMBER} and {NUMBER} spots, so final-state accuracy is {NUMBER} and {NUMBER}\.",
        lambda: [pm(f"{A}/becl", "coverage_all_0.5"), pm(f"{T}/becl", "coverage_all_0.5"),
                 mean(f"{A}/becl", "mode_purity"), mean(f"{T}/becl", "mode_purity"),
                 mean(f"{A}/becl", "final_modes", 1), mean(f"{T}/becl", "final_modes", 1),
                 mean(f"{A}/becl", "final_state_accuracy"), mean(f"{T}/becl", "final_state_accuracy")]),
    "APT's coverage and one place": (
        rf"coverage {PM} and {PM}, one final place\)",
        lambda: [pm(f"{A}/apt", "coverage_all_0.5"), pm(f"{T}/apt", "coverage_all_0.5")]),
    "random actions' coverage with 30 and 10 skills": (
        rf"\(random actions: {NUMBER} here, {NUMBER} with 10 skills\)",
        lambda: [mean(f"{T}/random_30skills", "coverage_all_0.5"), mean(f"{T}/random", "coverage_all_0.5")]),
    "30 skills: HUSD's places and accuracy, MOSS's places": (
        rf"they end in {NUMBER} places, about two skills to a place, and the final state names the skill {PM} of "
        rf"the time \(chance 0.03\)\. MOSS's 30 skills end in {NUMBER} places \(its 10: {NUMBER}\)",
        lambda: [mean(f"{T}/husd_30skills", "final_modes", 1), pm(f"{T}/husd_30skills", "final_state_accuracy"),
                 mean(f"{T}/moss_30skills", "final_modes", 1), mean(f"{T}/moss", "final_modes", 1)]),
    "lambda 0 (i)": (
        rf"coverage {PM}, final-state accuracy {PM}, the 10 skills ending in {NUMBER} places; its whole "
        rf"trajectories are told apart {PM} of the time",
        lambda: [pm(f"{A}/husd_lambda0", "coverage_all_0.5"), pm(f"{A}/husd_lambda0", "final_state_accuracy"),
                 mean(f"{A}/husd_lambda0", "final_modes", 1), pm(f"{A}/husd_lambda0", "trajectory_accuracy")]),
    "lambda 10 to 1e3 (ii)": (
        rf"Beside them: {NUMBER}, {NUMBER} and {NUMBER} final places at lambda 0, 10 and 15; at 100 the final "
        rf"spread is {NUMBER} \({NUMBER} at 15\) and coverage {PM}; at 1e3 coverage is {PM} and final-state "
        rf"accuracy {PM}, {NUMBER} places",
        lambda: [mean(f"{A}/husd_lambda0", "final_modes", 1), mean(f"{A}/husd_lambda10", "final_modes", 1),
                 mean(f"{A}/husd", "final_modes", 1), mean(f"{A}/husd_lambda100", "final_spread"),
                 mean(f"{A}/husd", "final_spread"), pm(f"{A}/husd_lambda100", "coverage_all_0.5"),
                 pm(f"{A}/husd_lambda1000", "coverage_all_0.5"), pm(f"{A}/husd_lambda1000", "final_state_accuracy"),
                 mean(f"{A}/husd_lambda1000", "final_modes", 1)]),
    "lambda 1e4 and 1e5 (iii)": (
        rf"\(mode purity {NUMBER}, final spread {NUMBER}\), and coverage is {NUMBER} and {NUMBER}; the 10 skills "
        rf"share {NUMBER} and {NUMBER} spots, and the final state names the skill {NUMBER} and {NUMBER} of the time",
        lambda: [same(*(mean(f"{A}/husd_lambda{x}", "mode_purity") for x in (10000, 100000))),
                 same(*(mean(f"{A}/husd_lambda{x}", "final_spread") for x in (10000, 100000))),
                 *(mean(f"{A}/husd_lambda{x}", "coverage_all_0.5") for x in (10000, 100000)),
                 *(mean(f"{A}/husd_lambda{x}", "final_modes", 1) for x in (10000, 100000)),
                 *(mean(f"{A}/husd_lambda{x}", "final_state_accuracy") for x in (10000, 100000))]),
}


@pytest.mark.parametrize("name", SENTENCES)
def test_a_results_sentence_is_the_summarys(name):
    pattern, want = SENTENCES[name]
    assert numbers(pattern) == want(), name


def test_lambda_zero_is_cic_seed_by_seed():
    """'At lambda 0 ... every metric equals CIC's, seed by seed': summary.json's per-seed metrics."""
    assert "every metric equals CIC's, seed by seed" in page()
    per_seed = json.loads((MAZE / "summary.json").read_text())["per_seed"]
    for seed in (0, 1, 2):
        zero, cic = per_seed[f"{A}/husd_lambda0"][str(seed)], per_seed[f"{A}/cic"][str(seed)]
        assert {k: v for k, v in zero.items() if k not in ("minutes", "config")} == \
               {k: v for k, v in cic.items() if k not in ("minutes", "config")}


def places_row(spread: str) -> dict[str, str]:
    lines = (MAZE / "tables.md").read_text().split("### What the MMD term alone prefers")[1].splitlines()
    head = [c.strip() for c in next(line for line in lines if line.startswith("| spread")).strip("|").split("|")]
    row = next(line for line in lines if line.startswith(f"| {spread} |"))
    return dict(zip(head, (c.strip() for c in row.strip("|").split("|")), strict=True))


def test_the_mmd_terms_preference_is_tables_md():
    got = numbers(rf"\"What the MMD term alone prefers\": {NUMBER} against {NUMBER} for tight spots\)")
    row = places_row("0.03")  # tight spots: the spread of the large lambdas' skills
    assert got == [row["G = 10"], row["G = 3"]]


def test_every_plus_minus_pair_of_the_page_is_a_summary_value():
    """A 'mean ± se' anywhere on the page (prose or table) is some run set's metric in summary.json."""
    values = {maze_report.fmt(v) for a in agg().values() for v in a.values()
              if isinstance(v, list) and len(v) == 2 and all(isinstance(x, float) for x in v)}
    found = re.findall(PM, page())
    assert found and not [f for f in found if f not in values]


def mmd() -> dict:
    return json.loads((MAZE / "mmd_vs_mi.json").read_text())


def test_the_mmd_sections_correlations_and_counts_are_mmd_vs_mi():
    sp, runs = mmd()["spearman"], mmd()["runs"]
    f, t = sp["final"]["all runs"], sp["trajectory"]["all runs"]
    assert numbers(rf"for each of the {NUMBER} runs in `results/maze/`") == [str(len(runs))]
    assert numbers(rf"on final states \(rho {NUMBER} \[{NUMBER}, {NUMBER}\]\) and on whole trajectories "
                   rf"\({NUMBER} \[{NUMBER}, {NUMBER}\]\)") == \
        [f"{x:.2f}" for x in (f["rho"], f["lo"], f["hi"], t["rho"], t["lo"], t["hi"])]
    ten = [r for r in runs if r["skills"] == 10]
    thirty = [r for r in runs if r["skills"] == 30]
    top = max(r["mmd2_final"] for r in thirty)
    husd30 = sorted(r["mi_final_nats"] for r in thirty if r["family"] == "husd")
    assert numbers(rf"The 30-skill runs have MMD\^2 at most {NUMBER}, below {NUMBER} of the {NUMBER} 10-skill runs, "
                   rf"while HUSD's three reach I = {NUMBER} to {NUMBER} nats") == \
        [f"{top:.4f}", str(sum(r["mmd2_final"] > top for r in ten)), str(len(ten)),
         f"{husd30[0]:.2f}", f"{husd30[-1]:.2f}"]
    kept = [r for r in runs if not r["agg_reject"]]
    by_method = {m: sum(r["family"] == m for r in kept) for m in ("apt", "moss")}
    assert numbers(rf"The test rejects independence for {NUMBER} of the {NUMBER} runs; the {NUMBER} it does not are "
                   rf"the {NUMBER} APT runs and {NUMBER} MOSS runs, whose I is at most {NUMBER} nats") == \
        [str(len(runs) - len(kept)), str(len(runs)), str(len(kept)), str(by_method["apt"]), str(by_method["moss"]),
         f"{max(r['mi_final_nats'] for r in kept):.2f}"]
    assert sum(by_method.values()) == len(kept)


def test_the_discordant_pair_is_mmd_vs_mi():
    pair = mmd()["discordant_pair"]
    runs = {r["run"]: r for r in mmd()["runs"]}
    hi_i, hi_mmd = runs[pair["higher_I"]], runs[pair["higher_mmd2"]]
    assert numbers(rf"is `{pair['higher_I']}` \(I ranks {NUMBER}st of {NUMBER}, MMD\^2 {NUMBER}th\) against "
                   rf"`{pair['higher_mmd2']}` \(I {NUMBER}th, MMD\^2 {NUMBER}th\)") == \
        [f"{pair['rank_I'][0]:.0f}", str(pair["n_runs"]), f"{pair['rank_mmd2'][0]:.0f}", f"{pair['rank_I'][1]:.0f}",
         f"{pair['rank_mmd2'][1]:.0f}"]
    assert numbers(rf"skills end in {NUMBER} tight places \(final spread {NUMBER}, within-skill kernel {NUMBER}\) "
                   rf"shared between skills \(between-skill kernel {NUMBER}, accuracy {NUMBER}\); the batch-256 run's "
                   rf"end in {NUMBER} places \(between {NUMBER}, accuracy {NUMBER}\) but spread out \({NUMBER}, within "
                   rf"{NUMBER}\)") == \
        [f"{hi_mmd['final_modes']:.0f}", f"{hi_mmd['final_spread']:.2f}", f"{hi_mmd['kernel_within']:.3f}",
         f"{hi_mmd['kernel_between']:.3f}", f"{hi_mmd['final_state_accuracy']:.2f}", f"{hi_i['final_modes']:.0f}",
         f"{hi_i['kernel_between']:.3f}", f"{hi_i['final_state_accuracy']:.2f}", f"{hi_i['final_spread']:.2f}",
         f"{hi_i['kernel_within']:.3f}"]
    assert numbers(rf"\(within-skill kernel higher by {NUMBER}, between-skill by {NUMBER}\)") == \
        [f"{hi_mmd['kernel_within'] - hi_i['kernel_within']:.3f}",
         f"{hi_mmd['kernel_between'] - hi_i['kernel_between']:.3f}"]
