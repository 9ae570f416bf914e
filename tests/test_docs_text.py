"""tools/docs_text.py: each sentence kind against texts worked out by hand from small made-up files, and the spans'
rewriting and errors."""

import json

import pytest

from tools import docs_text


def run(stage, exp, method, task, seed, minutes):
    domain = task.split("_")[0]
    return {"stage": stage, "exp_name": exp, "method": method, "env_id": task if stage == "finetune" else domain,
            "domain": domain, "seed": seed, "minutes": minutes}


QUAD = ("quadruped_stand", "quadruped_walk", "quadruped_run", "quadruped_jump")


def made_up_runs() -> dict:
    """CIC: seeds 0, 1 on every quadruped task, seed 2 on stand and walk only; the control: seed 0 everywhere; a
    walker run that no quadruped sentence may count."""
    runs = [run("pretrain", "cic_ddpg", "CIC", "quadruped", s, 100.0 + 20 * s) for s in range(3)]
    runs += [run("finetune", "cic_ddpg", "CIC", t, s, 20.0) for t in QUAD for s in (0, 1)]
    runs += [run("finetune", "cic_ddpg", "CIC", t, 2, 26.0) for t in QUAD[:2]]
    runs += [run("finetune", "ddpg", "DDPG, no pretraining", t, 0, 15.0) for t in QUAD]
    runs += [run("finetune", "cic_ddpg", "CIC", "walker_run", 0, 999.0)]
    return {"runs": runs}


def test_runs_list_groups_each_method_s_seeds_by_the_tasks_that_have_them():
    assert docs_text.runs_list(made_up_runs(), "quadruped") == (
        "CIC: seeds 0, 1, 2 on quadruped_stand, quadruped_walk; seeds 0, 1 on quadruped_run, quadruped_jump. "
        "DDPG, no pretraining: seed 0 on the four quadruped tasks")


def test_runs_cost_sums_the_domain_and_prices_the_grid_at_the_medians():
    # quadruped: 3 pretrainings (100 + 120 + 140) + 10 CIC finetunes (8 x 20 + 2 x 26) + 4 control runs (4 x 15)
    # = 632 minutes = 10.5 hours over 17 runs; medians: pretraining 120, pretrained finetuning 20, control 15; the
    # grid: 12 x 15 + 5 x (3 x 120 + 12 x 20) = 180 + 3000 = 3180 minutes = 53 hours
    assert docs_text.runs_cost(made_up_runs(), "quadruped") == (
        "The 17 quadruped runs so far took 10.5 hours of one core; at their median minutes (pretraining 120, "
        "finetuning 20 for a pretrained method and 15 for the control) the full quadruped grid, the control's 12 "
        "finetuning runs and each of the five methods' 3 pretrainings and 12 finetunings, takes about 53 hours of "
        "one core")
    with pytest.raises(ValueError, match="runs_cost needs jaco pretraining"):
        docs_text.runs_cost(made_up_runs(), "jaco")
    with pytest.raises(KeyError, match="no URLB domain 'cheetah'; allowed: walker, quadruped, jaco"):
        docs_text.runs_list(made_up_runs(), "cheetah")


def comparisons() -> dict:
    share = [{"exp_name": "husd_ddpg_x", "seed": 2, "ratio": 4.126, "finetune_score": 0.5},
             {"exp_name": "husd_ddpg_x", "seed": 0, "ratio": 12.0, "finetune_score": 0.4444},
             {"exp_name": "husd_ddpg_x", "seed": 1, "ratio": 3.0},  # still finetuning: no score yet
             {"exp_name": "husd_ddpg_y", "seed": 0, "ratio": 1.0, "finetune_score": 0.9}]
    return {"mmd_share": {"runs": share}}


def test_husd_row_lists_the_seeds_with_a_finetuning_score_in_seed_order():
    c = comparisons()
    assert docs_text.husd_row(c, "husd_ddpg_x", "seeds") == "0 and 2"
    assert docs_text.husd_row(c, "husd_ddpg_x", "shares") == "12.00 and 4.13"
    assert docs_text.husd_row(c, "husd_ddpg_x", "scores") == "0.444 and 0.500"
    assert docs_text.husd_row(c, "husd_ddpg_x", "count") == "two seeds"
    assert docs_text.husd_row(c, "husd_ddpg_y", "count") == "one seed"
    with pytest.raises(KeyError, match="no husd_ddpg_z pretraining run with a finetuning score"):
        docs_text.husd_row(c, "husd_ddpg_z", "seeds")
    with pytest.raises(KeyError, match="allowed: seeds, shares, scores, count"):
        docs_text.husd_row(c, "husd_ddpg_x", "lambda")


def test_sweep_counts_and_a_method_s_cells():
    result = {"runs": [{"domain": "quadruped", "method": "a", "seed": s, "same": s == 0, "repeat_same": True}
                       for s in (0, 0, 1)] + [{"domain": "walker", "method": "a", "seed": 5, "same": True,
                                               "repeat_same": False}],
              "summary": [{"domain": "quadruped", "method": "a", "mean_step_back_to_back": 0.12345,
                           "mean_spread_reset": 0.5}]}
    assert [docs_text.sweep(result, s) for s in ("runs", "same", "repeat_same")] == ["4", "3", "3"]
    assert docs_text.sweep(result, "step", "quadruped", "a") == "0.1235"
    assert docs_text.sweep(result, "spread", "quadruped", "a") == "0.5000"
    assert docs_text.sweep(result, "seeds", "quadruped", "a") == "two seeds"
    with pytest.raises(KeyError, match="no walker b in the sweep's summary"):
        docs_text.sweep(result, "step", "walker", "b")


def test_seeds_are_the_report_s_kept_seeds():
    c = {"seeds": {"ddpg": [0, 1, 2], "cic_ddpg": [1]}}
    assert docs_text.seeds(c, "ddpg") == "0, 1 and 2" and docs_text.seeds(c, "cic_ddpg", "count") == "one seed"
    with pytest.raises(KeyError, match="keeps no seed of apt_ddpg; it has ddpg, cic_ddpg"):
        docs_text.seeds(c, "apt_ddpg")


def test_refresh_rewrites_each_span_and_keeps_the_rest(tmp_path):
    (tmp_path / "c.json").write_text(json.dumps(comparisons()))
    page = ("Seeds <!-- text: husd_row c.json exp=husd_ddpg_x show=seeds -->9<!-- /text --> (stale), shares\n"
            "<!-- text: husd_row c.json exp=husd_ddpg_x show=shares -->old\ntext<!-- /text -->.\n")
    new = docs_text.refresh(page, "p.md", tmp_path)
    assert new == ("Seeds <!-- text: husd_row c.json exp=husd_ddpg_x show=seeds -->0 and 2<!-- /text --> (stale), "
                   "shares\n<!-- text: husd_row c.json exp=husd_ddpg_x show=shares -->12.00 and 4.13<!-- /text -->.\n")
    assert docs_text.refresh(new, "p.md", tmp_path) == new
    assert docs_text.plain(new) == "Seeds 0 and 2 (stale), shares 12.00 and 4.13."
    assert [k for k, _, _ in docs_text.spans(new)] == ["husd_row", "husd_row"]
    with pytest.raises(KeyError, match="p.md: no text kind 'nope'; allowed: runs_list"):
        docs_text.refresh("<!-- text: nope c.json -->x<!-- /text -->", "p.md", tmp_path)
    with pytest.raises(KeyError, match="p.md, c.json: bad options for husd_row"):
        docs_text.refresh("<!-- text: husd_row c.json exp=husd_ddpg_x -->x<!-- /text -->", "p.md", tmp_path)
    with pytest.raises(FileNotFoundError):
        docs_text.refresh("<!-- text: husd_row gone.json exp=a show=seeds -->x<!-- /text -->", "p.md", tmp_path)
