"""tools/urlb_report.py: rliable aggregates against direct formulas, the learning curves, every error path."""

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import trim_mean

import urlb_env
from tools import urlb_names, urlb_report
from tools.urlb_names import HusdSetting


def finetune_run(root: Path, method: str, task: str, seed: int, ret: float, frames=1000, last=None, header=None,
                 earlier=(1.0,), snapshot=None):
    """A finished finetuning run whose evaluations return `earlier` (at evenly spaced frames), then `ret` at
    frame `last` (default: the budget, `frames`); `snapshot` its config's snapshot_path."""
    d = root / task / method / f"seed{seed}"
    d.mkdir(parents=True)
    (d / "config.json").write_text(json.dumps({"exp_name": method, "env_id": task, "seed": seed, "mode": "finetune",
                                               "num_train_frames": frames,
                                               **({"snapshot_path": snapshot} if snapshot else {})}))
    header = header or "frame,episode_reward,normalized_score"
    rows = [f"{frames * (i + 1) // (len(earlier) + 1)},{v},0.0" for i, v in enumerate(earlier)]
    (d / "eval.csv").write_text("\n".join([header, *rows, f"{last or frames},{ret},0.0"]) + "\n")
    return d


def grid(root: Path, methods=("husd_ddpg", "cic_ddpg"), tasks=("walker_run", "walker_stand"), seeds=(0, 1, 2)):
    rng = np.random.default_rng(0)
    scores = {}
    for m in methods:
        for t in tasks:
            for s in seeds:
                ret = rng.uniform(0.2, 1.0) * urlb_env.expert_score(t, "husd")
                scores[(m, t, s)] = ret / urlb_env.expert_score(t, "husd")
                finetune_run(root, m, t, s, ret)
    return scores


def test_urlb_aggregates_match_direct_formulas(tmp_path):
    scores = grid(tmp_path / "runs")
    aggs = urlb_report.main(urlb_report.Args(runs=str(tmp_path / "runs"), out=str(tmp_path / "out"), reps=500))
    for m in ("husd_ddpg", "cic_ddpg"):
        x = np.array([[scores[(m, t, s)] for t in ("walker_stand", "walker_run")] for s in range(3)])
        assert aggs[m]["IQM"][0] == pytest.approx(trim_mean(x.ravel(), 0.25))
        assert aggs[m]["Mean"][0] == pytest.approx(x.mean())
        assert aggs[m]["Median"][0] == pytest.approx(np.median(x.mean(0)))  # rliable: median of the task means
        assert aggs[m]["OG"][0] == pytest.approx(np.mean(np.maximum(1 - x, 0)))
        for name in urlb_report.METRICS:
            point, lo, hi = aggs[m][name]
            assert lo <= point <= hi
    saved = json.loads((tmp_path / "out" / "aggregates.json").read_text())
    assert set(saved) == {"husd_ddpg", "cic_ddpg"} and len(saved["husd_ddpg"]["IQM"]) == 3
    report = (tmp_path / "out" / "report.md").read_text()
    assert "0.7962" in report and "964 ± 4" in report  # the paper's numbers beside ours
    rows = [line.split(" | ")[0] for line in report.split("## Aggregates")[1].split("##")[0].splitlines()
            if line.startswith("| ") and "---" not in line][1:]
    assert rows == ["| " + urlb_names.display(m, {}) for m in sorted(aggs, key=lambda m: -aggs[m]["IQM"][0])]
    assert (tmp_path / "out" / "aggregates.png").stat().st_size > 0
    again = urlb_report.main(urlb_report.Args(runs=str(tmp_path / "runs"), out=str(tmp_path / "out2"), reps=500))
    assert again == aggs  # seeded bootstrap
    husd_alone = urlb_report.aggregates({"husd_ddpg": urlb_report.build_matrices(
        urlb_report.collect(tmp_path / "runs")[0], "husd", False)[0]["husd_ddpg"]}, reps=500, seed=0)
    assert husd_alone["husd_ddpg"] == aggs["husd_ddpg"]  # a method's intervals do not depend on the others


def test_urlb_learning_curves_labels_and_task_filter(tmp_path):
    """Curves: mean and standard error over seeds of return / expert at each frame; --labels keeps two
    versions of one method apart; --tasks restricts the report."""
    rng = np.random.default_rng(1)
    rets = {}
    for version in ("new", "old"):
        for task in ("walker_stand", "walker_run"):
            for s in range(3):
                d = tmp_path / version / task / "ddpg" / f"seed{s}"
                d.mkdir(parents=True)
                (d / "config.json").write_text(json.dumps({"exp_name": "ddpg", "env_id": task, "seed": s,
                                                           "mode": "finetune", "num_train_frames": 20}))
                r = rng.uniform(0, 900, 2)
                rets[(version, task, s)] = r
                (d / "eval.csv").write_text(f"frame,episode_reward,normalized_score\n10,{r[0]},0\n20,{r[1]},0\n")
    with pytest.raises(ValueError, match="one label per --runs folder"):
        urlb_report.main(urlb_report.Args(runs=(str(tmp_path / "new"),), labels=("a", "b"), out=str(tmp_path / "o")))
    with pytest.raises(ValueError, match="unknown task"):
        urlb_report.main(urlb_report.Args(runs=(str(tmp_path / "new"),), tasks=("walker_jog",), out=str(tmp_path)))
    aggs = urlb_report.main(urlb_report.Args(runs=(str(tmp_path / "new"), str(tmp_path / "old")), labels=("a", "b c"),
                                             tasks=("walker_stand",), out=str(tmp_path / "o"), reps=50))
    assert set(aggs) == {"ddpg (a)", "ddpg (b c)"}
    results, _ = urlb_report.collect(tmp_path / "old", "b c")
    curves = urlb_report.learning_curves(results, {"ddpg (b c)": [0, 1, 2]}, ["walker_stand"], "husd")
    frames, mean, se, n = curves[("ddpg (b c)", "walker_stand")]
    x = np.array([rets[("old", "walker_stand", s)] for s in range(3)]) / 984
    assert list(frames) == [10, 20] and n == 3
    np.testing.assert_allclose(mean, x.mean(0))
    np.testing.assert_allclose(se, x.std(0, ddof=1) / np.sqrt(3))
    table = (tmp_path / "o" / "curves.md").read_text()
    row = next(line for line in table.splitlines() if line.startswith("| 20 | "))
    assert row.endswith(f" | {x.mean(0)[1]:.3f} ± {se[1]:.3f} |")  # the columns: ddpg (a), then ddpg (b c)
    assert "walker_run" not in table and '--labels a "b c" --tasks walker_stand' in table
    assert (tmp_path / "o" / "curves.png").stat().st_size > 10_000
    assert (tmp_path / "o" / "per_task.png").stat().st_size > 10_000


def test_urlb_missing_runs_are_named_or_dropped(tmp_path):
    grid(tmp_path / "runs")
    missing = tmp_path / "runs" / "walker_run" / "cic_ddpg" / "seed2"
    for f in missing.iterdir():
        f.unlink()
    missing.rmdir()
    with pytest.raises(ValueError, match="cic_ddpg walker_run seed 2"):
        urlb_report.main(urlb_report.Args(runs=str(tmp_path / "runs"), out=str(tmp_path / "out"), reps=100))
    aggs = urlb_report.main(urlb_report.Args(runs=str(tmp_path / "runs"), out=str(tmp_path / "out"), reps=100,
                                             allow_missing=True))
    assert "cic_ddpg" in aggs
    assert "seeds [2] dropped" in (tmp_path / "out" / "report.md").read_text()
    # a method half-way through its first seed: an error naming what it lacks, or left out with a note
    finetune_run(tmp_path / "runs", "moss_ddpg", "walker_stand", 0, 500.0)
    with pytest.raises(ValueError, match=r"moss_ddpg has no finished run on task\(s\) \['walker_run'\]"):
        urlb_report.main(urlb_report.Args(runs=str(tmp_path / "runs"), out=str(tmp_path / "o2"), reps=100))
    with_moss = urlb_report.main(urlb_report.Args(runs=str(tmp_path / "runs"), out=str(tmp_path / "o2"), reps=100,
                                                  allow_missing=True))
    assert with_moss == aggs  # the others' numbers do not move
    report = (tmp_path / "o2" / "report.md").read_text()
    assert "moss_ddpg: left out (has no finished run on task(s) ['walker_run']" in report
    assert "| MOSS |" not in report
    assert f"--out {tmp_path / 'o2'} --reps 100 --allow-missing`" in report  # the command that reproduces it
    alone = tmp_path / "alone"
    finetune_run(alone, "moss_ddpg", "walker_stand", 0, 500.0)
    finetune_run(alone, "moss_ddpg", "walker_run", 1, 500.0)
    with pytest.raises(ValueError, match="no method has a seed with a finished run on every task"):
        urlb_report.main(urlb_report.Args(runs=str(alone), out=str(tmp_path / "o3"), reps=100, allow_missing=True))


def test_urlb_report_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        urlb_report.main(urlb_report.Args(runs=str(tmp_path / "nope"), out=str(tmp_path / "o")))
    with pytest.raises(FileNotFoundError, match="no finished finetuning runs"):
        urlb_report.main(urlb_report.Args(runs=str(tmp_path), out=str(tmp_path / "o")))
    a = tmp_path / "a"
    finetune_run(a, "husd_ddpg", "walker_run", 0, 500.0)
    finetune_run(a, "husd_ddpg", "walker_stand", 0, 500.0, frames=2000)
    with pytest.raises(ValueError, match="different finetuning budgets"):
        urlb_report.main(urlb_report.Args(runs=str(a), out=str(tmp_path / "o")))
    b = tmp_path / "b"
    finetune_run(b, "husd_ddpg", "walker_run", 0, 500.0, header="frame,return")
    with pytest.raises(ValueError, match="lacks the column"):
        urlb_report.main(urlb_report.Args(runs=str(b), out=str(tmp_path / "o")))
    c = tmp_path / "c"
    finetune_run(c, "husd_ddpg", "walker_run", 0, 500.0)
    finetune_run(c, "cic_ddpg", "walker_stand", 0, 500.0)
    with pytest.raises(ValueError, match="no finished run on task"):
        urlb_report.main(urlb_report.Args(runs=str(c), out=str(tmp_path / "o")))
    d = tmp_path / "d"
    finetune_run(d, "husd_ddpg", "walker_run", 0, 500.0)
    finetune_run(d, "husd_ddpg", "walker_run", 1, 500.0, last=600)  # stopped early: listed, not averaged
    finetune_run(d, "husd_ddpg", "walker_run", 2, 400.0)
    urlb_report.main(urlb_report.Args(runs=str(d), out=str(tmp_path / "o"), reps=100))
    assert "frame 600 of 1000 (unfinished)" in (tmp_path / "o" / "report.md").read_text()
    e = tmp_path / "e"
    finetune_run(e, "husd_ddpg", "cartpole_swingup", 0, 500.0)
    with pytest.raises(ValueError, match="not a URLB task"):
        urlb_report.main(urlb_report.Args(runs=str(e), out=str(tmp_path / "o")))


def test_paper_reference_table():
    assert urlb_report.PAPER_TABLE4["husd_ddpg"]["walker_flip"] == (625.0, 25.0)
    assert urlb_report.PAPER_TABLE4["cic_ddpg"]["jaco_reach_top_right"] == (159.0, 8.0)
    assert urlb_report.PAPER_TABLE4["moss_ddpg"]["walker_flip"] == (772.0, 35.0)  # MOSS's row, under its exp_name
    assert set(urlb_report.PAPER_AGGREGATES) == {"husd_ddpg", "cic_ddpg", "apt_ddpg", "becl_ddpg"}


def test_urlb_comparisons_verdicts_and_the_robustness_check(tmp_path):
    """HUSD is above the control at every evaluation of every seed: ahead on both scores. CIC ends level with the
    control but was far above it just before: cannot tell on the final score, ahead on the mean of the last three
    evaluations, and the report says that the two differ."""
    root = tmp_path / "runs"
    tasks = ("walker_stand", "walker_run")
    for t in tasks:
        e = urlb_env.expert_score(t, "husd")
        for s in range(3):
            finetune_run(root, "husd_ddpg", t, s, (0.85 + 0.01 * s) * e, earlier=(0.8 * e,) * 3)
            finetune_run(root, "ddpg", t, s, (0.40 + 0.02 * s) * e, earlier=(0.4 * e,) * 3)
            finetune_run(root, "cic_ddpg", t, s, (0.41 + 0.02 * s) * e, earlier=(0.4 * e, 0.9 * e, 0.9 * e))
    urlb_report.main(urlb_report.Args(runs=str(root), out=str(tmp_path / "out"), reps=500))
    saved = json.loads((tmp_path / "out" / "comparisons.json").read_text())
    comps = {c["name"]: c for c in saved["comparisons"]}
    assert list(comps) == ["HUSD vs CIC", "HUSD vs DDPG, no pretraining", "CIC vs DDPG, no pretraining"]
    husd, ctl = comps["HUSD vs DDPG, no pretraining"], comps["CIC vs DDPG, no pretraining"]
    assert husd["final"]["verdict"] == husd["last_mean"]["verdict"] == "ahead" and not husd["verdicts_differ"]
    assert (ctl["final"]["verdict"], ctl["last_mean"]["verdict"], ctl["verdicts_differ"]) == ("cannot tell", "ahead",
                                                                                             True)
    assert comps["HUSD vs CIC"]["final"]["verdict"] == "ahead"
    # the points against direct formulas: IQM difference, probability of improvement, per-task mean difference
    x = np.array([[0.85 + 0.01 * s] * 2 for s in range(3)])
    y = np.array([[0.40 + 0.02 * s] * 2 for s in range(3)])
    assert husd["final"]["difference"][0] == pytest.approx(trim_mean(x.ravel(), 0.25) - trim_mean(y.ravel(), 0.25))
    assert husd["final"]["improvement"][0] == 1.0
    assert ctl["final"]["improvement"][0] == pytest.approx(6 / 9)  # 0.41, 0.43, 0.45 against 0.40, 0.42, 0.44
    diff = husd["per_task"]["walker_run"]
    assert diff["difference"] == pytest.approx(0.45 - 0.01, abs=1e-9)
    assert diff["se"] == pytest.approx(np.sqrt(x[:, 0].var(ddof=1) / 3 + y[:, 0].var(ddof=1) / 3))
    # per task, the rule on that task's runs alone: every HUSD run above every control run, so P(A > B) is 1 in
    # every resample and the resampled mean differences lie between min(x) - max(y) and max(x) - min(y)
    by_rule = diff["by_rule"]
    assert by_rule["verdict"] == "ahead" and by_rule["improvement"] == [1.0, 1.0, 1.0]
    assert by_rule["difference"][0] == pytest.approx(0.44) and 0.41 - 1e-9 <= by_rule["difference"][1]
    assert by_rule["difference"][1] < by_rule["difference"][0] < by_rule["difference"][2] <= 0.47 + 1e-9
    overlap = ctl["per_task"]["walker_run"]["by_rule"]  # 0.41, 0.43, 0.45 against 0.40, 0.42, 0.44
    assert overlap["improvement"][0] == pytest.approx(6 / 9) and overlap["verdict"] == "cannot tell"
    run = next(r for r in urlb_report.collect(root)[0] if (r.method, r.task, r.seed) == ("cic_ddpg", "walker_run", 0))
    assert urlb_report.last_mean_score(run) == pytest.approx(np.mean([0.9, 0.9, 0.41]) * 796)  # the last three
    report = (tmp_path / "out" / "report.md").read_text()
    assert saved["rule"] == urlb_report.verdicts.RULE and saved["rule"] in report
    for c in saved["comparisons"]:  # every comparison is a row of report.md, cell by cell
        assert "| " + " | ".join(urlb_report.comparison_cells(c).values()) + " |" in report
        for cells in urlb_report.per_task_cells(c).values():  # and each task's verdict a row of its own
            assert "| " + " | ".join(cells.values()) + " |" in report
    assert "| HUSD vs DDPG, no pretraining on walker_run | +0.440 [" in report
    assert "| CIC vs DDPG, no pretraining |" in report and "ahead (differs)" in report
    assert "Verdicts that differ between the two: CIC vs DDPG, no pretraining." in report


def test_urlb_cluster_bootstrap_column_and_the_tails(tmp_path):
    """HUSD's seed 0 is low on every walker task (0.4 of the expert score), its seeds 1-4 high (0.9); the control is
    level at 0.5. Task by task, a resample rarely draws seed 0 into enough cells to matter: "ahead". Seed by seed,
    3 or more copies of seed 0 (6% of the resamples) bring P(A > B) to 0.5 or below: "cannot tell", flagged as
    differing. walker_walk starts from another pretraining of each seed than the other three tasks: its own block;
    the control (no snapshot) keeps a seed's four tasks together."""
    root = tmp_path / "runs"
    tasks = ("walker_stand", "walker_walk", "walker_run", "walker_flip")
    for i, t in enumerate(tasks):
        e = urlb_env.expert_score(t, "husd")
        for s in range(5):
            where = "runs/walk" if t == "walker_walk" else "runs/first"
            finetune_run(root, "husd_ddpg", t, s, (0.4 if s == 0 else 0.9 + 0.001 * s) * e,
                         snapshot=f"{where}/pretrain/walker/husd_ddpg/seed{s}/snapshot_250000.pt")
            finetune_run(root, "ddpg", t, s, (0.5 + 0.002 * s + 0.0003 * i) * e)
    urlb_report.main(urlb_report.Args(runs=str(root), out=str(tmp_path / "out"), reps=4000))
    saved = json.loads((tmp_path / "out" / "comparisons.json").read_text())
    assert saved["clusters"] == {"husd_ddpg": [["walker_stand", "walker_run", "walker_flip"], ["walker_walk"]],
                                 "ddpg": [list(tasks)]}
    (c,) = saved["comparisons"]
    assert c["final"]["verdict"] == "ahead" and c["cluster"]["verdict"] == "cannot tell" and c["cluster_differs"]
    assert c["cluster"]["difference"][0] == c["final"]["difference"][0]  # the same point, wider intervals
    assert c["cluster"]["improvement"][1] < c["final"]["improvement"][1]
    # the tails: P(A > B) decides the cluster's verdict (its share at or below 0.5: 3 or more copies of seed 0 in
    # the block of three tasks, or more in walker_walk's); the main verdict is clear of the cutoff
    t = c["final"]["tail"]
    assert t["side"] == "ahead" and max(t["difference"][0], t["improvement"][0]) < 0.025 and not t["borderline"]
    for k in ("difference", "improvement"):
        assert t[k][1] == pytest.approx(np.sqrt(t[k][0] * (1 - t[k][0]) / 4000))
    assert c["cluster"]["tail"]["decisive"] == "improvement" and c["cluster"]["tail"]["improvement"][0] > 0.025
    report = (tmp_path / "out" / "report.md").read_text()
    cells = urlb_report.comparison_cells(c)
    assert cells["seeds resampled: verdict"] == "cannot tell (differs)" and cells["borderline"] == "no"
    k = t["decisive"]
    what = "P(A > B) ≤ 0.5" if k == "improvement" else "difference ≤ 0"
    assert cells["tail ± MC error"] == f"{t[k][0]:.2%} ± {t[k][1]:.2%} ({what})"
    assert "| " + " | ".join(cells.values()) + " |" in report
    assert "HUSD: walker_stand, walker_run, walker_flip | walker_walk" in report
    assert "Verdicts that differ from the main ones: HUSD vs DDPG, no pretraining." in report
    assert "With 5 seeds on a side there are only 126 distinct resamples" in report
    wider = c["cluster"]["difference"][2] - c["cluster"]["difference"][1] > c["final"]["difference"][2] - c[
        "final"]["difference"][1]
    assert (f"the cluster interval of the IQM difference is wider than the stratified one in {int(wider)} of 1 "
            f"comparisons and narrower in {1 - int(wider)}") in report
    assert "Borderline verdicts: none." in report


def test_urlb_snapshot_blocks():
    """Tasks share a block when one seed's runs on them start from one snapshot, even if another seed's do not."""
    def r(m, t, s, snap):
        return urlb_report.RunResult(m, t, s, 10, 0.0, Path("."), {}, None, snap)
    tasks = ["walker_stand", "walker_walk", "walker_run"]
    results = [r("cic_ddpg", "walker_stand", 0, "p/0"), r("cic_ddpg", "walker_walk", 0, "q/0"),
               r("cic_ddpg", "walker_run", 0, "q/0"), r("cic_ddpg", "walker_stand", 1, "p/1"),
               r("cic_ddpg", "walker_walk", 1, "q/1"), r("cic_ddpg", "walker_run", 1, "p/1"),
               *(r("ddpg", t, s, None) for t in tasks for s in (0, 1)),
               *(r("apt_ddpg", t, 0, f"{t}/0") for t in tasks)]
    got = urlb_report.snapshot_blocks(results, {"cic_ddpg": [0, 1], "ddpg": [0, 1], "apt_ddpg": [0]}, tasks)
    assert got == {"cic_ddpg": [[0, 1, 2]], "ddpg": [[0, 1, 2]], "apt_ddpg": [[0], [1], [2]]}
    only_first = urlb_report.snapshot_blocks(results, {"cic_ddpg": [0]}, tasks)
    assert only_first == {"cic_ddpg": [[0], [1, 2]]}
    assert urlb_report.distinct_resamples(3) == 10 and urlb_report.distinct_resamples(1) == 1


def test_urlb_comparison_pairs():
    methods = ["ddpg", "moss_ddpg", "husd_ddpg", "cic_ddpg"]
    assert urlb_report.comparison_pairs(methods) == [("husd_ddpg", "cic_ddpg"), ("husd_ddpg", "moss_ddpg"),
                                                     ("husd_ddpg", "ddpg"), ("cic_ddpg", "ddpg"), ("moss_ddpg", "ddpg")]
    assert urlb_report.comparison_pairs(["cic_ddpg", "apt_ddpg"]) == []  # neither HUSD nor the control
    labelled = ["ddpg (new)", "ddpg (old)", "cic_ddpg (old)", "cic_ddpg (new)", "apt_ddpg (new)"]
    assert urlb_report.comparison_pairs(labelled, ("new", "old")) == [("cic_ddpg (new)", "cic_ddpg (old)"),
                                                                      ("ddpg (new)", "ddpg (old)")]
    assert urlb_names.display("ddpg (hard clamp)", {}) == "DDPG, no pretraining (hard clamp)"
    assert urlb_names.display("husd_ddpg_lam100", {}) == "husd_ddpg_lam100"  # a setting whose lambda is unknown


def test_urlb_display_same_lambda():
    """Two HUSD settings trained at one lambda with one estimator get two names: the first exp_name the plain one,
    the other its exp_name beside the lambda; a setting at another lambda, with another estimator, or in another
    labelled folder, keeps the plain one; the paper's estimator is not named, another one is."""
    settings = {"husd_ddpg": HusdSetting(15.0), "husd_ddpg_lam15": HusdSetting(15.0, "incomplete"),
                "husd_ddpg_lam1000": HusdSetting(1000.0), "husd_ddpg_lam15 (new)": HusdSetting(15.0),
                "husd_ddpg_lam15_hsic": HusdSetting(15.0, "hsic"), "husd_ddpg_lam15_hsic2": HusdSetting(15.0, "hsic")}
    names = {m: urlb_names.display(m, settings) for m in settings}
    assert names == {"husd_ddpg": "HUSD (λ=15)", "husd_ddpg_lam15": "HUSD (λ=15, husd_ddpg_lam15)",
                     "husd_ddpg_lam1000": "HUSD (λ=1000)", "husd_ddpg_lam15 (new)": "HUSD (λ=15) (new)",
                     "husd_ddpg_lam15_hsic": "HUSD (λ=15, HSIC)",
                     "husd_ddpg_lam15_hsic2": "HUSD (λ=15, HSIC, husd_ddpg_lam15_hsic2)"}
    assert urlb_names.display("husd_ddpg", {}) == "HUSD"  # only the settings given name a setting by its lambda


def test_per_task_order_beside_table4_uses_the_same_expert_scores():
    """Per task, the order here and in Table 4 over the methods both have, normalised by the same expert score."""
    finals = {"husd_ddpg": np.array([[0.90, 0.50], [0.92, 0.52]]), "cic_ddpg": np.array([[0.95, 0.60], [0.97, 0.62]]),
              "ddpg": np.array([[0.5, 0.2], [0.5, 0.2]])}  # the control has no row in Table 4
    got = urlb_report.paper_order(finals, ["walker_stand", "walker_run"], "husd")
    stand, run = got["walker_stand"], got["walker_run"]
    assert [m for m, _ in stand["ours"]] == ["cic_ddpg", "husd_ddpg"] and stand["ours"][0][1] == pytest.approx(0.96)
    assert stand["paper"] == [("husd_ddpg", pytest.approx(964 / 984)), ("cic_ddpg", pytest.approx(938 / 984))]
    assert stand["pairs_same_order"] == [0, 1] and run["pairs_same_order"] == [1, 1]  # Table 4: CIC 418, HUSD 394
    cic = stand["focus"][0]
    assert cic["b"] == "cic_ddpg" and cic["order"] == "reversed" and cic["ours"][0] == pytest.approx(-0.05)
    assert cic["paper"] == pytest.approx([(964 - 938) / 984, np.hypot(4, 7) / 984])
    assert run["focus"][0]["order"] == "same"
    assert stand["focus"][1] == {"a": "husd_ddpg", "b": "ddpg", "ours": [pytest.approx(0.41), pytest.approx(0.01)],
                                 "paper": None, "order": "?"}


STUDY = Path(__file__).resolve().parents[1] / "results" / "urlb_reduced"


# the reduced study's reports: one per domain, and the one over all tasks; walker_walk's second pretrainings
STUDY_REPORTS = [STUDY / d for d in ("walker", "quadruped")] + [STUDY, STUDY.with_name("urlb_reduced_walk")]


@pytest.mark.parametrize("report", STUDY_REPORTS, ids=lambda p: p.name)
def test_committed_study_verdicts_do_not_hang_on_the_bootstrap_seed(report):
    """The reduced study's verdicts are the same for bootstrap seeds 0-4, on both scores; and the committed
    comparisons.json is what the code computes from the committed runs."""
    saved = json.loads((report / "comparisons.json").read_text())
    combine = tuple(f"{name}=" + ",".join(f"{d}:{e}" for d, e in parts.items())  # its --combine rows
                    for name, parts in saved.get("combined", {}).items())
    results, _, settings = urlb_report.collect_all(urlb_report.Args(  # its --runs, and the tasks it covers (--tasks)
        runs=tuple(str(STUDY.parents[1] / root) for root in saved["runs"]), tasks=tuple(saved["tasks"]),
        combine=combine))
    results += urlb_report.combined_runs(results, urlb_report.parse_combine(combine))
    finals, kept, tasks, _ = urlb_report.build_matrices(results, saved["expert_table"], True)
    assert tasks == saved["tasks"]
    lasts = urlb_report.score_matrices(results, kept, tasks, saved["expert_table"], urlb_report.last_mean_score)
    pairs = urlb_report.distinct_pairs(results, kept)
    blocks = urlb_report.snapshot_blocks(results, kept, tasks)
    assert saved["clusters"] == {m: [[tasks[i] for i in b] for b in blocks[m]] for m in urlb_names.by_name(kept)}
    assert [(c["a"], c["b"]) for c in saved["comparisons"]] == pairs
    want = [(c["final"]["verdict"], c["last_mean"]["verdict"]) for c in saved["comparisons"]]
    for seed in range(5):
        comps = urlb_report.comparisons(finals, lasts, pairs, tasks, saved["reps"], seed, settings, blocks)
        assert [(c["final"]["verdict"], c["last_mean"]["verdict"]) for c in comps] == want, f"bootstrap seed {seed}"
        if seed == saved["seed"]:
            assert json.loads(json.dumps(comps)) == saved["comparisons"]


def test_urlb_random_policy_reference_row_and_its_errors(tmp_path):
    grid(tmp_path / "runs")
    measured = {"walker_stand": {"episodes": 7, "mean": 130.2, "se": 2.6, "min": 1.0, "max": 2.0},
                "cartpole_swingup": {"episodes": 7, "mean": 1.0, "se": 0.1}}  # a task outside the report: ignored
    path = tmp_path / "random.json"
    path.write_text(json.dumps(measured))
    out = tmp_path / "out"
    urlb_report.main(urlb_report.Args(runs=str(tmp_path / "runs"), out=str(out), reps=100,
                                      random_returns=str(path)))
    rows = (out / "per_task.md").read_text().splitlines()
    tasks = rows[0].strip("| ").split(" | ")[1:]
    assert sorted(tasks) == ["walker_run", "walker_stand"]
    cells = {"walker_stand": "130 ± 3", "walker_run": "-"}  # walker_run is not in the file
    assert rows[-1] == "| uniform random policy (7 episodes) | " + " | ".join(cells[t] for t in tasks) + " |"
    assert rows[-1] in (out / "report.md").read_text()
    saved = json.loads((out / "comparisons.json").read_text())
    assert saved["random_policy"] == {"walker_stand": {k: float(measured["walker_stand"][k])
                                                       for k in ("episodes", "mean", "se")}}
    assert f"--random-returns {path}" in (out / "report.md").read_text()
    urlb_report.main(urlb_report.Args(runs=str(tmp_path / "runs"), out=str(tmp_path / "none"), reps=100,
                                      random_returns="none"))
    assert "random policy" not in (tmp_path / "none" / "per_task.md").read_text()
    assert "random_policy" not in json.loads((tmp_path / "none" / "comparisons.json").read_text())
    with pytest.raises(FileNotFoundError, match="--random-returns .*no such file; allowed"):
        urlb_report.main(urlb_report.Args(runs=str(tmp_path / "runs"), out=str(tmp_path / "o"), reps=100,
                                          random_returns=str(tmp_path / "missing.json")))
    path.write_text(json.dumps({"walker_stand": {"mean": 1.0}}))
    with pytest.raises(ValueError, match="not the JSON of results/urlb_random/measure.py"):
        urlb_report.main(urlb_report.Args(runs=str(tmp_path / "runs"), out=str(tmp_path / "o"), reps=100,
                                          random_returns=str(path)))
    assert not (tmp_path / "o").exists()  # stopped before writing anything


def test_urlb_default_random_reference_is_the_committed_measurement():
    committed = json.loads((Path(urlb_report.__file__).parents[1] / urlb_report.RANDOM_RETURNS).read_text())
    ref = urlb_report.random_reference(urlb_report.Args(), ["walker_stand", "quadruped_stand"])
    assert ref == {t: {k: float(committed[t][k]) for k in ("episodes", "mean", "se")}
                   for t in ("walker_stand", "quadruped_stand")}
