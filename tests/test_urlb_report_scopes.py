"""tools/urlb_report.py over HUSD settings, several domains and the MMD share of the pretraining runs."""

import json
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

import urlb_env
from tools import urlb_costs, urlb_mmd, urlb_mmd_outcome, urlb_report

REPS = 300


def run(root: Path, method: str, task: str, seed: int, score: float, lam=None, frames=1000, estimator=None):
    """A finished finetuning run scoring `score` x the expert score at its last frame; `estimator` its config's
    mmd_estimator (None: none, as in the configs from before the flag)."""
    d = root / "finetune" / task / method / f"seed{seed}"
    d.mkdir(parents=True)
    cfg = {"exp_name": method, "env_id": task, "seed": seed, "mode": "finetune", "num_train_frames": frames}
    if lam is not None:
        cfg["mmd_lambda"] = lam
    if estimator is not None:
        cfg["mmd_estimator"] = estimator
    (d / "config.json").write_text(json.dumps(cfg))
    ret = score * urlb_env.expert_score(task, "husd")
    (d / "eval.csv").write_text(f"frame,episode_reward,normalized_score\n{frames // 2},1.0,0.0\n{frames},{ret},0.0\n")


def pretrain_run(root: Path, method: str, domain: str, seed: int, lam: float, ent_std, mmd_std, frames=1000,
                 estimator=None):
    """A HUSD pretraining run whose scalars.csv logs these spreads at steps 100, 200, ...; `estimator` as in run()."""
    d = root / "pretrain" / domain / method / f"seed{seed}"
    d.mkdir(parents=True)
    (d / "config.json").write_text(json.dumps({"exp_name": method, "env_id": domain, "seed": seed, "mode": "pretrain",
                                               "num_train_frames": frames, "mmd_lambda": lam,
                                               **({"mmd_estimator": estimator} if estimator else {})}))
    rows = []
    for tag, vals in (("charts/r_entropy", ent_std), ("charts/r_mmd", mmd_std), ("charts/r_entropy_std", ent_std),
                      ("charts/lambda_r_mmd_std", mmd_std)):
        rows += [f"{tag},{100 * (i + 1)},{v}" for i, v in enumerate(vals)]
    (d / "scalars.csv").write_text("\n".join(["tag,step,value", *rows]) + "\n")
    return d


def report(root, out, **kw):
    return urlb_report.main(urlb_report.Args(runs=(str(root),), out=str(out), reps=REPS, **kw))


def test_husd_settings_are_named_by_lambda_and_compared(tmp_path):
    rng = np.random.default_rng(1)
    for s in range(3):
        for t in ("walker_stand", "walker_run"):
            run(tmp_path, "husd_ddpg", t, s, rng.uniform(0.3, 1), lam=15.0)
            run(tmp_path, "husd_ddpg_lam1000", t, s, rng.uniform(0.3, 1), lam=1000.0)
            run(tmp_path, "cic_ddpg", t, s, rng.uniform(0.3, 1))
            run(tmp_path, "ddpg", t, s, rng.uniform(0.3, 1))
    report(tmp_path, tmp_path / "out")
    saved = json.loads((tmp_path / "out" / "comparisons.json").read_text())
    assert saved["display_names"] == {"husd_ddpg": "HUSD (λ=15)", "husd_ddpg_lam1000": "HUSD (λ=1000)",
                                      "cic_ddpg": "CIC", "ddpg": "DDPG, no pretraining"}
    assert saved["husd_lambdas"] == {"husd_ddpg": 15.0, "husd_ddpg_lam1000": 1000.0}
    assert "husd_estimators" not in saved  # every setting uses the paper's estimator
    assert [(c["a"], c["b"]) for c in saved["comparisons"]] == [
        ("husd_ddpg", "cic_ddpg"), ("husd_ddpg", "ddpg"), ("husd_ddpg_lam1000", "husd_ddpg"),
        ("husd_ddpg_lam1000", "cic_ddpg"), ("husd_ddpg_lam1000", "ddpg"), ("cic_ddpg", "ddpg")]
    assert "| HUSD (λ=1000) vs HUSD (λ=15) |" in (tmp_path / "out" / "report.md").read_text()
    # both settings are set beside the paper's HUSD; the ordering table counts HUSD once
    stand = saved["paper"]["walker_stand"]
    assert [m for m, _ in stand["paper"]] == ["husd_ddpg", "cic_ddpg"]
    assert {(f["a"], f["b"]) for f in stand["focus"] if f["paper"] is not None} == {
        ("husd_ddpg", "cic_ddpg"), ("husd_ddpg_lam1000", "cic_ddpg")}
    text = (tmp_path / "out" / "report.md").read_text()
    assert "| walker_stand | HUSD (λ=15) " in text and ("| the paper |" in text)
    assert text.count("| HUSD (paper) |") == 1 and "(λ=15) (paper)" not in text


def test_one_exp_name_at_two_lambdas_is_refused(tmp_path):
    run(tmp_path, "husd_ddpg", "walker_stand", 0, 0.5, lam=15.0)
    run(tmp_path, "husd_ddpg", "walker_stand", 1, 0.5, lam=1000.0)
    with pytest.raises(ValueError, match="different --mmd-lambda.*--exp-name-suffix"):
        report(tmp_path, tmp_path / "out")


def test_one_exp_name_at_two_lambdas_in_two_folders_is_refused_unless_labelled(tmp_path):
    """Two --runs folders whose HUSD runs share an exp_name but not a lambda would merge into one row: refused;
    with --labels they are two methods, each at its own lambda."""
    for s in range(2):
        run(tmp_path / "a", "husd_ddpg", "walker_stand", s, 0.5, lam=15.0)
        run(tmp_path / "b", "husd_ddpg", "walker_stand", s + 2, 0.6, lam=1000.0)
    roots = (str(tmp_path / "a"), str(tmp_path / "b"))
    with pytest.raises(ValueError, match=r"different --mmd-lambda on one domain: \{'husd_ddpg': \[15.0, 1000.0\]\}"):
        urlb_report.main(urlb_report.Args(runs=roots, out=str(tmp_path / "out"), reps=REPS))
    assert not (tmp_path / "out").exists()
    urlb_report.main(urlb_report.Args(runs=roots, labels=("a", "b"), out=str(tmp_path / "out"), reps=REPS))
    saved = json.loads((tmp_path / "out" / "comparisons.json").read_text())
    assert saved["husd_lambdas"] == {"husd_ddpg (a)": 15.0, "husd_ddpg (b)": 1000.0}


def test_a_setting_trained_with_hsic_is_named_by_its_estimator(tmp_path):
    """Two HUSD settings at lambda 1000: the paper's estimator (no mmd_estimator in config.json, or "incomplete")
    keeps the plain name, the one trained with --mmd-estimator hsic is named "HUSD (λ=1000, HSIC)" in every output:
    comparisons.json, report.md, runs.md and the MMD section."""
    rng = np.random.default_rng(3)
    for s in range(3):
        for t in ("walker_stand", "walker_run"):
            run(tmp_path, "husd_ddpg_lam1000", t, s, rng.uniform(0.3, 1), lam=1000.0,
                estimator="incomplete" if s == 2 else None)  # an explicit paper's estimator is the absent one
            run(tmp_path, "husd_ddpg_lam1000_hsic", t, s, rng.uniform(0.3, 1), lam=1000.0, estimator="hsic")
            run(tmp_path, "ddpg", t, s, rng.uniform(0.3, 1))
    pre = pretrain_run(tmp_path, "husd_ddpg_lam1000_hsic", "walker", 0, 1000.0, [0.2] * 10, [0.1] * 10,
                       estimator="hsic")
    (pre / "done.json").write_text(json.dumps({"frames": 1000, "time_s": 60.0}))
    report(tmp_path, tmp_path / "out")
    saved = json.loads((tmp_path / "out" / "comparisons.json").read_text())
    assert saved["display_names"] == {"husd_ddpg_lam1000": "HUSD (λ=1000)",
                                      "husd_ddpg_lam1000_hsic": "HUSD (λ=1000, HSIC)", "ddpg": "DDPG, no pretraining"}
    assert saved["husd_lambdas"] == {"husd_ddpg_lam1000": 1000.0, "husd_ddpg_lam1000_hsic": 1000.0}
    assert saved["husd_estimators"] == {"husd_ddpg_lam1000": "incomplete", "husd_ddpg_lam1000_hsic": "hsic"}
    assert [c["name"] for c in saved["comparisons"]] == [
        "HUSD (λ=1000) vs DDPG, no pretraining", "HUSD (λ=1000, HSIC) vs HUSD (λ=1000)",
        "HUSD (λ=1000, HSIC) vs DDPG, no pretraining"]
    text = (tmp_path / "out" / "report.md").read_text()
    assert "| HUSD (λ=1000, HSIC) | 3 |" in text and "| HUSD (λ=1000) | 3 |" in text  # the aggregates' rows
    (share,) = saved["mmd_share"]["runs"]
    assert share["mmd_estimator"] == "hsic"
    assert "| pretrain/walker/husd_ddpg_lam1000_hsic/seed0 | HUSD (λ=1000, HSIC) | 0 | 0.5 | " in text
    runs = json.loads((tmp_path / "out" / "runs.json").read_text())
    assert [g["method"] for g in runs["groups"]] == ["HUSD (λ=1000, HSIC)"]
    assert "| pretrain/walker/husd_ddpg_lam1000_hsic/seed0 | HUSD (λ=1000, HSIC) |" in \
        (tmp_path / "out" / "runs.md").read_text()


def test_one_exp_name_with_two_estimators_is_refused(tmp_path):
    run(tmp_path, "husd_ddpg_lam1000", "walker_stand", 0, 0.5, lam=1000.0)
    run(tmp_path, "husd_ddpg_lam1000", "walker_stand", 1, 0.5, lam=1000.0, estimator="hsic")
    with pytest.raises(ValueError, match=r"different --mmd-estimator: \{'husd_ddpg_lam1000': \['hsic', 'incomplete'\]"):
        report(tmp_path, tmp_path / "out")


def per_domain_grid(root: Path, rng) -> dict:
    """Walker and quadruped runs of CIC, the control and two HUSD settings (husd_ddpg_lam1000 on both domains,
    husd_ddpg_lam100 on quadruped only), 3 seeds; {(method, task, seed): score}."""
    scores = {}
    for s in range(3):
        for t in ("walker_stand", "walker_run", "quadruped_stand", "quadruped_walk"):
            rows = [("husd_ddpg_lam1000", 1000.0), ("cic_ddpg", None), ("ddpg", None)]
            rows += [("husd_ddpg_lam100", 100.0)] if t.startswith("quadruped") else []
            for m, lam in rows:
                scores[(m, t, s)] = rng.uniform(0.3, 1)
                run(root, m, t, s, scores[(m, t, s)], lam=lam)
    return scores


def test_combined_row_takes_each_domain_own_setting(tmp_path):
    """--combine: a row over all tasks made of husd_ddpg_lam1000's walker runs and husd_ddpg_lam100's quadruped
    runs, named by each domain's lambda, its IQM that of those runs' scores, compared with CIC and the control but
    not with the setting whose runs it shares; the domain reports show each setting as itself."""
    scores = per_domain_grid(tmp_path, np.random.default_rng(4))
    out = tmp_path / "out"
    report(tmp_path, out, allow_missing=True, combine=("husd_ddpg_rule=walker:husd_ddpg_lam1000,"
                                                       "quadruped:husd_ddpg_lam100",))
    saved = json.loads((out / "comparisons.json").read_text())
    assert saved["display_names"]["husd_ddpg_rule"] == "HUSD (λ: walker 1000, quadruped 100)"
    assert saved["husd_lambdas"]["husd_ddpg_rule"] == {"walker": 1000.0, "quadruped": 100.0}
    assert saved["combined"] == {"husd_ddpg_rule": {"walker": "husd_ddpg_lam1000", "quadruped": "husd_ddpg_lam100"}}
    pairs = {(c["a"], c["b"]) for c in saved["comparisons"]}
    assert {("husd_ddpg_rule", "cic_ddpg"), ("husd_ddpg_rule", "ddpg")} <= pairs
    assert not {p for p in pairs if "husd_ddpg_rule" in p and "husd_ddpg_lam1000" in p}  # they share walker's runs
    mine = [scores[("husd_ddpg_lam1000" if t.startswith("walker") else "husd_ddpg_lam100", t, s)]
            for t in saved["tasks"] for s in range(3)]
    aggs = json.loads((out / "aggregates.json").read_text())
    assert aggs["husd_ddpg_rule"]["IQM"][0] == pytest.approx(stats.trim_mean(mine, 0.25))
    assert "| HUSD (λ: walker 1000, quadruped 100) vs CIC |" in (out / "report.md").read_text()
    for d in ("walker", "quadruped"):
        assert "husd_ddpg_rule" not in json.loads((out / d / "aggregates.json").read_text())


def test_one_exp_name_at_two_lambdas_on_one_domain_is_refused_whichever_domain(tmp_path):
    """Two lambdas on quadruped (read before walker) under one exp_name are refused, as on walker."""
    for s in range(2):
        run(tmp_path, "husd_ddpg", "quadruped_stand", s, 0.5, lam=100.0 if s else 1000.0)
        run(tmp_path, "husd_ddpg", "walker_stand", s, 0.5, lam=1000.0)
    with pytest.raises(ValueError, match=r"different --mmd-lambda on one domain: \{'husd_ddpg': \[100.0, 1000.0\]\}"):
        report(tmp_path, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_one_exp_name_at_each_domain_own_lambda_is_a_per_domain_setting(tmp_path):
    """The sweep's default lambdas (one a domain) under one exp_name: one row, named by each domain's lambda."""
    for s in range(2):
        for t, lam in (("walker_stand", 1000.0), ("quadruped_stand", 100.0)):
            run(tmp_path, "husd_ddpg", t, s, 0.5 + 0.1 * s, lam=lam)
            run(tmp_path, "ddpg", t, s, 0.4)
    report(tmp_path, tmp_path / "out")
    saved = json.loads((tmp_path / "out" / "comparisons.json").read_text())
    assert saved["display_names"]["husd_ddpg"] == "HUSD (λ: walker 1000, quadruped 100)"
    assert saved["husd_lambdas"] == {"husd_ddpg": {"walker": 1000.0, "quadruped": 100.0}}


@pytest.mark.parametrize("spec, message", [
    ("husd_ddpg_rule", "is not of the form NAME=DOMAIN:EXP"),
    ("husd_ddpg_rule=walker:husd_ddpg_lam1000,quadruped", "is not of the form"),
    ("husd_ddpg_rule=walker:husd_ddpg_lam1000,cheetah:husd_ddpg_lam100", r"unknown domain\(s\) \['cheetah'\]"),
    ("husd_ddpg_rule=walker:husd_ddpg_lam1000", "must name two or more domains"),
    ("husd_ddpg_rule=walker:husd_ddpg_lam1000,walker:husd_ddpg_lam100", "must name two or more domains, each once"),
    ("rule=walker:husd_ddpg_lam1000,quadruped:husd_ddpg_lam100", "a HUSD row is made of HUSD settings"),
    ("husd_ddpg_lam1000=walker:husd_ddpg_lam1000,quadruped:husd_ddpg_lam100", "are exp_names of runs"),
])
def test_combine_errors(tmp_path, spec, message):
    per_domain_grid(tmp_path, np.random.default_rng(5))
    with pytest.raises(ValueError, match=message):
        report(tmp_path, tmp_path / "out", allow_missing=True, combine=(spec,))
    assert not (tmp_path / "out").exists()  # refused before anything is written


def test_combine_refuses_methods_that_leave_its_parts_out(tmp_path):
    """--methods filters runs before --combine builds its row: a row whose parts are left out would silently be
    empty, so it is an error that names them; keeping the parts builds the row."""
    per_domain_grid(tmp_path, np.random.default_rng(7))
    spec = ("husd_ddpg_rule=walker:husd_ddpg_lam1000,quadruped:husd_ddpg_lam100",)
    with pytest.raises(ValueError, match="--combine husd_ddpg_rule is made of husd_ddpg_lam100, which --methods "
                                         "leaves out"):
        report(tmp_path, tmp_path / "out", allow_missing=True, combine=spec, methods=("husd_ddpg_lam1000", "cic_ddpg"))
    assert not (tmp_path / "out").exists()
    report(tmp_path, tmp_path / "out", allow_missing=True, combine=spec,
           methods=("husd_ddpg_lam1000", "husd_ddpg_lam100", "cic_ddpg"))
    saved = json.loads((tmp_path / "out" / "comparisons.json").read_text())
    assert "husd_ddpg_rule" in saved["seeds"]


def test_combine_needs_several_domains(tmp_path):
    per_domain_grid(tmp_path, np.random.default_rng(6))
    with pytest.raises(ValueError, match="--combine needs runs on two or more domains; these cover walker"):
        report(tmp_path, tmp_path / "out", tasks=("walker_stand", "walker_run"),
               combine=("husd_ddpg_rule=walker:husd_ddpg_lam1000,quadruped:husd_ddpg_lam100",))
    assert not (tmp_path / "out").exists()


def test_several_domains_report_each_domain_and_all_tasks(tmp_path):
    rng = np.random.default_rng(2)
    walker, quad = ("walker_stand", "walker_run"), ("quadruped_stand", "quadruped_walk")
    for s in range(3):
        for t in walker + quad:
            run(tmp_path, "husd_ddpg", t, s, rng.uniform(0.3, 1), lam=15.0)
            run(tmp_path, "ddpg", t, s, rng.uniform(0.3, 1))
        for t in walker:  # APT on walker only
            run(tmp_path, "apt_ddpg", t, s, rng.uniform(0.3, 1))
    with pytest.raises(ValueError, match="apt_ddpg has no finished run on task"):
        report(tmp_path, tmp_path / "strict")
    out = tmp_path / "out"
    report(tmp_path, out, allow_missing=True)
    for scope, tasks, methods in (("walker", walker, {"husd_ddpg", "apt_ddpg", "ddpg"}),
                                  ("quadruped", quad, {"husd_ddpg", "ddpg"}), ("all", walker + quad,
                                                                                {"husd_ddpg", "ddpg"})):
        folder = out if scope == "all" else out / scope
        saved = json.loads((folder / "comparisons.json").read_text())
        assert saved["scope"] == scope and saved["tasks"] == list(tasks)
        assert set(json.loads((folder / "aggregates.json").read_text())) == methods
        for f in ("report.md", "per_task.md", "curves.md", "aggregates.png", "curves.png", "per_task.png"):
            assert (folder / f).is_file(), (scope, f)
    # a domain's report is the report of that domain's tasks alone
    report(tmp_path, tmp_path / "walker_alone", tasks=walker)
    alone = json.loads((tmp_path / "walker_alone" / "comparisons.json").read_text())
    assert json.loads((out / "walker" / "comparisons.json").read_text())["comparisons"] == alone["comparisons"]
    text = (out / "report.md").read_text()
    assert "[walker](walker/report.md)" in text and "[quadruped](quadruped/report.md)" in text
    assert "apt_ddpg: left out" in text


def test_domain_reports_only_and_stale_all_task_files_removed(tmp_path):
    run(tmp_path, "cic_ddpg", "walker_stand", 0, 0.5)
    run(tmp_path, "ddpg", "quadruped_stand", 0, 0.3)
    out = tmp_path / "out"
    out.mkdir()
    (out / "aggregates.json").write_text("{}")  # from an earlier report
    report(tmp_path, out, allow_missing=True)
    assert not (out / "aggregates.json").exists()
    assert "No report over all tasks: no method has a seed with a finished run on every task" in \
        (out / "report.md").read_text()
    assert set(json.loads((out / "walker" / "aggregates.json").read_text())) == {"cic_ddpg"}
    assert set(json.loads((out / "quadruped" / "aggregates.json").read_text())) == {"ddpg"}


def test_no_domain_reports_writes_the_all_task_report_alone(tmp_path):
    rng = np.random.default_rng(3)
    tasks = ("walker_stand", "quadruped_stand", "jaco_reach_top_left")
    for s in range(2):
        for t in tasks:
            run(tmp_path, "cic_ddpg", t, s, rng.uniform(0.3, 1))
            run(tmp_path, "ddpg", t, s, rng.uniform(0.3, 1))
    both = tmp_path / "both"
    report(tmp_path, both)
    out = tmp_path / "alone"
    report(tmp_path, out, domain_reports=False)
    assert not [p for p in out.iterdir() if p.is_dir()]  # no OUT/<domain>/
    saved, full = (json.loads((d / "comparisons.json").read_text()) for d in (out, both))
    assert saved["scope"] == "all" and saved["tasks"] == list(tasks)
    assert saved["comparisons"] == full["comparisons"]  # the same all-task report as beside the domain reports
    text = (out / "report.md").read_text()
    assert "## Per domain" not in text and "--no-domain-reports" in text
    # and none complete: the reason, without links to domain reports that were not written
    lone = tmp_path / "lone"
    run(lone, "cic_ddpg", "walker_stand", 0, 0.5)
    run(lone, "ddpg", "jaco_reach_top_left", 0, 0.3)
    report(lone, lone / "out", allow_missing=True, domain_reports=False)
    text = (lone / "out" / "report.md").read_text()
    assert "No report over all tasks" in text and "report.md)" not in text.replace("(runs.md)", "")
    assert not [p for p in (lone / "out").iterdir() if p.is_dir()]


def test_mmd_share_beside_the_finetuning_score(tmp_path):
    tasks = ("walker_stand", "walker_run")
    ratios, scores = [0.1, 0.5, 2.0, 4.0, 8.0], {}
    for s, ratio in enumerate(ratios):
        # the spreads: the entropy term's 0.2 throughout, the MMD term's ratio x 0.2 in the last 10% of the frames
        # (the logs at steps 900 and 1000), 0.01 before
        pretrain_run(tmp_path, "husd_ddpg", "walker", s, 1000.0, [0.2] * 10, [0.01] * 8 + [0.2 * ratio] * 2)
        for t in tasks:
            scores[(s, t)] = 0.2 + 0.15 * ((s * 7 + len(t)) % 5)
            run(tmp_path, "husd_ddpg", t, s, scores[(s, t)], lam=1000.0)
            run(tmp_path, "ddpg", t, s, 0.4)
    pretrain_run(tmp_path, "husd_ddpg_lam15", "walker", 0, 15.0, [0.2] * 10, [0.01] * 10).joinpath(
        "scalars.csv").unlink()  # a run whose share was never logged
    out = tmp_path / "out"
    report(tmp_path, out)
    mmd = json.loads((out / "comparisons.json").read_text())["mmd_share"]
    got = {r["seed"]: r for r in mmd["runs"]}
    want_scores = [np.mean([scores[(s, t)] for t in tasks]) for s in range(5)]
    for s in range(5):
        assert got[s]["ratio"] == pytest.approx(ratios[s], rel=1e-5)
        assert got[s]["finetune_score"] == pytest.approx(want_scores[s], rel=1e-5)
    rho = stats.spearmanr(ratios, want_scores).statistic
    p = stats.permutation_test((ratios, want_scores), lambda x, y: stats.spearmanr(x, y).statistic,
                               permutation_type="pairings", n_resamples=np.inf, alternative="two-sided").pvalue
    rel = mmd["domains"]["walker"]
    assert list(mmd["domains"]) == ["walker"]
    assert rel["n"] == 5 and rel["spearman_rho"] == pytest.approx(rho, abs=1e-6)
    assert rel["p_value"] == pytest.approx(p, abs=1e-6)
    text = (out / "report.md").read_text()
    assert "## HUSD's MMD term and the finetuning outcome" in text
    assert "Without a logged share (no scalars.csv): pretrain/walker/husd_ddpg_lam15/seed0." in text
    shares = json.loads((out / "mmd_share.json").read_text())
    assert "choice" not in shares and len(shares["runs"]) == 5  # a grid chooses no lambda


def test_a_second_pretraining_of_a_seed_does_not_take_the_first_ones_finetuning(tmp_path):
    """Two pretrainings of HUSD seed 0 in two --runs folders: each share is set beside the finetuning runs that
    started from its own snapshot (config.json's snapshot_path against the pretraining's run_dir)."""
    for name, tasks in (("a", ("walker_stand", "walker_run")), ("b", ("walker_walk",))):
        pre = pretrain_run(tmp_path / name, "husd_ddpg", "walker", 0, 1000.0, [0.2] * 10, [0.4] * 10)
        cfg = json.loads((pre / "config.json").read_text())
        (pre / "config.json").write_text(json.dumps({**cfg, "run_dir": f"runs/{name}/pretrain/walker/husd_ddpg/seed0"}))
        (pre / "done.json").write_text(json.dumps({"frames": 1000, "time_s": 60.0}))
        for i, t in enumerate(tasks):
            run(tmp_path / name, "husd_ddpg", t, 0, 0.3 + 0.2 * i, lam=1000.0)
            ft = tmp_path / name / "finetune" / t / "husd_ddpg" / "seed0" / "config.json"
            snap = f"runs/{name}/pretrain/walker/husd_ddpg/seed0/snapshot_1000.pt"
            ft.write_text(json.dumps({**json.loads(ft.read_text()), "snapshot_path": snap}))
    urlb_report.main(urlb_report.Args(runs=(str(tmp_path / "a"), str(tmp_path / "b")), out=str(tmp_path / "out"),
                                      reps=REPS, tasks=("walker_stand", "walker_run")))
    rows = json.loads((tmp_path / "out" / "comparisons.json").read_text())["mmd_share"]["runs"]
    assert sorted(r["run"] for r in rows) == ["a/pretrain/walker/husd_ddpg/seed0", "b/pretrain/walker/husd_ddpg/seed0"]
    first, second = sorted(rows, key=lambda r: r["finetune_score"] is None)
    assert first["finetune_score"] == pytest.approx(0.4, rel=1e-5)  # the mean of 0.3 and 0.5, its own runs
    assert second["finetune_score"] is None  # its one finetuning run (walker_walk) is outside the report's tasks
    listed = [r["run"] for r in json.loads((tmp_path / "out" / "runs.json").read_text())["runs"]]
    assert "a/pretrain/walker/husd_ddpg/seed0" in listed and "b/pretrain/walker/husd_ddpg/seed0" in listed


def test_too_few_runs_for_the_relation(tmp_path):
    pretrain_run(tmp_path, "husd_ddpg", "walker", 0, 1000.0, [0.2] * 10, [0.4] * 10)
    run(tmp_path, "husd_ddpg", "walker_stand", 0, 0.5, lam=1000.0)
    report(tmp_path, tmp_path / "out")
    mmd = json.loads((tmp_path / "out" / "comparisons.json").read_text())["mmd_share"]
    assert mmd["domains"] == {"walker": {"n": 1}}
    assert "walker: 1 run(s) with both a share and every finetuning run: the relation is not computed (it needs 4)" \
        in (tmp_path / "out" / "report.md").read_text()


def test_the_relation_is_computed_within_each_domain():
    """Four walker runs and two quadruped ones: walker's rho is that of its four alone, quadruped's is not
    computed."""
    def share(domain, seed, ratio):
        return urlb_mmd.Share(f"pretrain/{domain}/husd_ddpg/seed{seed}", "husd_ddpg", domain, seed,
                              1000.0, "raw", 1000, {"ratio": ratio}, (np.zeros(1), np.zeros(1)))

    def result(task, seed, score):
        return urlb_report.RunResult("husd_ddpg", task, seed, 1000, score * urlb_env.expert_score(task, "husd"),
                                     Path("x"), {}, 1000.0)
    walker = [(0.5, 0.2), (1.0, 0.6), (2.0, 0.4), (4.0, 0.9)]
    quadruped = [(9.0, 0.1), (8.0, 0.3)]  # pooled with walker's, these would change walker's rho
    shares = [share("walker", i, r) for i, (r, _) in enumerate(walker)]
    shares += [share("quadruped", i, r) for i, (r, _) in enumerate(quadruped)]
    results = [result("walker_stand", i, v) for i, (_, v) in enumerate(walker)]
    results += [result("quadruped_walk", i, v) for i, (_, v) in enumerate(quadruped)]
    out = urlb_mmd_outcome.mmd_outcome(shares, results, "husd")
    want = stats.spearmanr(*zip(*walker, strict=True)).statistic
    assert out["domains"]["walker"]["n"] == 4
    assert out["domains"]["walker"]["spearman_rho"] == pytest.approx(want, abs=1e-6)
    assert out["domains"]["quadruped"] == {"n": 2}


def test_runs_and_their_cost_cover_every_finished_run(tmp_path):
    """runs.json lists every run with a done.json (pretraining too, and runs the report leaves out), grouped by
    stage, domain and method with minute ranges and hour totals recomputed here from the inputs."""
    minutes = {}
    zen3 = {"vendor": "AuthenticAMD", "family": "25", "model": "1", "stepping": "1", "model_name": "AMD EPYC"}
    xeon = {"vendor": "GenuineIntel", "family": "6", "model": "143", "stepping": "8", "model_name": "Some Xeon"}
    cpus = [{"cpu": "AMD EPYC", "cpu_info": zen3}, {"cpu": "AMD EPYC"}, {},  # the last: made before either field
            {"cpu": "AMD EPYC", "cpu_info": zen3, "resumed_at": [{"frame": 10, "git_commit": "a"},  # no CPU then
                                                                 {"frame": 20, "cpu": "Some Xeon", "cpu_info": xeon}]}]
    for i, (task, method, seed) in enumerate([("walker_stand", "husd_ddpg_lam1000", 0), ("walker_stand", "ddpg", 0),
                                              ("walker_run", "ddpg", 0), ("quadruped_stand", "ddpg", 1)]):
        run(tmp_path, method, task, seed, 0.5, lam=1000.0 if method.startswith("husd") else None)
        d = tmp_path / "finetune" / task / method / f"seed{seed}"
        minutes[str(d.relative_to(tmp_path))] = 10.0 + 7 * i
        cfg = json.loads((d / "config.json").read_text()) | {"git_commit": f"{i}" * 40} | cpus[i]
        (d / "config.json").write_text(json.dumps(cfg))
        (d / "done.json").write_text(json.dumps({"frames": 1000, "time_s": 60 * minutes[str(d.relative_to(tmp_path))]}))
    pre = pretrain_run(tmp_path, "husd_ddpg_lam1000", "walker", 0, 1000.0, [0.5] * 3, [0.5] * 3)
    (pre / "done.json").write_text(json.dumps({"frames": 1000, "time_s": 3600.0}))
    minutes[str(pre.relative_to(tmp_path))] = 60.0
    run(tmp_path, "cic_ddpg", "walker_stand", 0, 0.5)  # no done.json: unfinished, not listed
    maze = tmp_path / "maze" / "husd" / "seed0"  # not a URLB run: not listed, whatever its files hold
    maze.mkdir(parents=True)
    (maze / "config.json").write_text(json.dumps({"env_id": "square_a"}))
    (maze / "done.json").write_text("{}")
    report(tmp_path, tmp_path / "out", allow_missing=True)
    saved = json.loads((tmp_path / "out" / "runs.json").read_text())
    assert {r["run"]: r["minutes"] for r in saved["runs"]} == minutes
    assert saved["hours"] == pytest.approx(sum(minutes.values()) / 60, abs=0.01)
    groups = [(g["stage"], g["domain"], g["method"], g["runs"], g["minutes_min"], g["minutes_max"], g["hours"])
              for g in saved["groups"]]
    assert groups == [("pretrain", "walker", "HUSD (λ=1000)", 1, 60.0, 60.0, 1.0),
                      ("finetune", "walker", "HUSD (λ=1000)", 1, 10.0, 10.0, round(10 / 60, 2)),
                      ("finetune", "walker", "DDPG, no pretraining", 2, 17.0, 24.0, round(41 / 60, 2)),
                      ("finetune", "quadruped", "DDPG, no pretraining", 1, 31.0, 31.0, round(31 / 60, 2))]
    assert saved["groups"][2]["commits"] == ["1111111", "2222222"]
    text = (tmp_path / "out" / "runs.md").read_text()
    assert "| finetune | walker | DDPG, no pretraining | 2 | walker_run, walker_stand | 0 | 17-24 | 0.7 |" in text
    # the CPU column: cpu_info's kind, else the cpu model name, else "not recorded"; a resume elsewhere adds its own
    assert saved["groups"][2]["cpus"] == ["AMD EPYC", "not recorded"]
    assert "| 1111111, 2222222 | AMD EPYC; not recorded |" in text
    assert "| finetune/walker_stand/husd_ddpg_lam1000/seed0 | HUSD (λ=1000) | 0000000 | 10 | AMD EPYC (AuthenticAMD " \
           "25/1/1) |" in text
    assert "| finetune/walker_run/ddpg/seed0 | DDPG, no pretraining | 2222222 | 24 | not recorded |" in text
    assert "| 31 | AMD EPYC (AuthenticAMD 25/1/1) then Some Xeon (GenuineIntel 6/143/8) |" in text
    assert "| pretrain/walker/husd_ddpg_lam1000/seed0 | HUSD (λ=1000) |  | 60 | not recorded |" in text
    assert "[runs.md](runs.md)" in (tmp_path / "out" / "report.md").read_text()


def test_each_domain_report_holds_its_own_mmd_share(tmp_path):
    """Over two domains, OUT/<domain>/comparisons.json and report.md carry the MMD share of that domain's HUSD
    pretraining runs only (the link to mmd_share.md one folder up); the all-task report keeps every run."""
    for domain, task, ratio in (("walker", "walker_stand", 2.0), ("quadruped", "quadruped_walk", 5.0)):
        pretrain_run(tmp_path, "husd_ddpg", domain, 0, 1000.0, [0.2] * 10, [0.2 * ratio] * 10)
        for seed in (0, 1):
            run(tmp_path, "husd_ddpg", task, seed, 0.3 + 0.2 * seed, lam=1000.0)
            run(tmp_path, "ddpg", task, seed, 0.4)
    pretrain_run(tmp_path, "husd_ddpg_lam15", "quadruped", 0, 15.0, [0.2] * 10, [0.01] * 10).joinpath(
        "scalars.csv").unlink()
    out = tmp_path / "out"
    report(tmp_path, out)
    top = json.loads((out / "comparisons.json").read_text())["mmd_share"]
    assert sorted(r["domain"] for r in top["runs"]) == ["quadruped", "walker"]
    for domain, ratio, score in (("walker", 2.0, 0.3), ("quadruped", 5.0, 0.3)):
        mine = json.loads((out / domain / "comparisons.json").read_text())["mmd_share"]
        assert [(r["domain"], r["seed"]) for r in mine["runs"]] == [(domain, 0)]
        assert mine["runs"][0]["ratio"] == pytest.approx(ratio, rel=1e-5)
        assert mine["runs"][0]["finetune_score"] == pytest.approx(score, rel=1e-5)
        assert list(mine["domains"]) == [domain]
        text = (out / domain / "report.md").read_text()
        assert "## HUSD's MMD term and the finetuning outcome" in text and "(../mmd_share.md)" in text
        unlogged = "Without a logged share (no scalars.csv): pretrain/quadruped/husd_ddpg_lam15/seed0."
        assert (unlogged in text) == (domain == "quadruped")


def test_a_one_seed_side_has_no_standard_error_and_the_json_stays_json(tmp_path):
    """The control with one seed against CIC with two: the per-task difference of the means has no standard error
    (null in comparisons.json, which holds no NaN; "(a side with one seed: no SE)" in report.md), and no verdict
    either way."""
    for t in ("quadruped_stand", "quadruped_walk"):
        for s in (0, 1):
            run(tmp_path, "cic_ddpg", t, s, 0.8 + 0.05 * s)
        run(tmp_path, "ddpg", t, 0, 0.3)
    out = tmp_path / "out"
    report(tmp_path, out)

    def no_nan(c):
        raise ValueError(f"{c} in comparisons.json")
    saved = json.loads((out / "comparisons.json").read_text(), parse_constant=no_nan)
    (c,) = saved["comparisons"]
    stand = c["per_task"]["quadruped_stand"]
    assert {k: stand[k] for k in ("difference", "se")} == {"difference": pytest.approx(0.825 - 0.3), "se": None}
    assert stand["by_rule"]["verdict"] == "cannot tell"  # the per-task rule: one run a side decides nothing
    assert stand["by_rule"]["difference"][0] == pytest.approx(0.825 - 0.3)
    assert c["final"]["verdict"] == "cannot tell"
    cell = "+0.525 (a side with one seed: no SE)"
    assert f"| CIC vs DDPG, no pretraining | {cell} | {cell} |" in (out / "report.md").read_text()


def test_cpu_kind_names_a_run_s_cpu_from_what_its_config_holds():
    import husd_ddpg

    info = husd_ddpg.cpu_info()
    kind = urlb_costs.cpu_kind("AMD EPYC", info)
    if "vendor" in info:  # Linux
        assert kind == f"{info['model_name']} ({info['vendor']} {info['family']}/{info['model']}/{info['stepping']})"
    assert urlb_costs.cpu_kind(None, {"platform": "macOS-14-arm64", "processor": "arm"}) == "arm"
    assert urlb_costs.cpu_kind("AMD EPYC", None) == "AMD EPYC"
    assert urlb_costs.cpu_kind(None, None) == urlb_costs.NO_CPU == "not recorded"
