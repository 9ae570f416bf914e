"""Numbers the docs state against the committed files they come from: each test finds the docs sentence (a missing
sentence fails), parses its numbers and compares them with the file's values, rounded as the sentence writes them."""

from __future__ import annotations

import csv
import json
import re
from decimal import ROUND_HALF_DOWN, ROUND_HALF_UP, Decimal
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
HUSD_DEFAULT = ROOT / "results" / "husd_default"
NUMBER_WORDS = {"one": 1, "two": 2, "three": 3, "four": 4}


def page(name: str) -> str:
    """The page's text with every run of whitespace (line breaks included) made one space."""
    return " ".join((ROOT / name).read_text().split())


def sentence(pattern: str, text: str, where: str) -> re.Match:
    m = re.search(pattern, text)
    assert m, f"{where}: the sentence is gone or reworded: {pattern}"
    return m


def roundings(value: float, written: str) -> set[str]:
    """`value` rounded to as many decimals as `written` has. A file's value that lies exactly halfway at that
    precision (83.5, written to 0 decimals) may itself be rounded from either side, so both neighbours count."""
    step = Decimal(1).scaleb(-len(written.partition(".")[2]))
    stored = Decimal(repr(value))
    return {str(stored.quantize(step, ROUND_HALF_DOWN)), str(stored.quantize(step, ROUND_HALF_UP))}


def test_number_helpers():
    assert roundings(0.8529411764705882, "0.85") == {"0.85"} and roundings(609.2240760326385, "609") == {"609"}
    assert roundings(1.0, "1.00") == {"1.00"} and roundings(0.1, "0.10") == {"0.10"}
    assert roundings(0.87, "0.9") == {"0.9"} and roundings(83.5, "84") == {"83", "84"}
    assert roundings(307.3, "307") == {"307"} and roundings(996.6, "997") == {"997"}
    with pytest.raises(AssertionError, match="the sentence is gone"):
        sentence(r"coverage (\d)", "no such words", "here")


# ---------------------------------------------------------------------------------------------------------------------
# results/husd_default: the README's main job
# ---------------------------------------------------------------------------------------------------------------------

def husd_default() -> tuple[dict, dict, dict]:
    return tuple(json.loads((HUSD_DEFAULT / f).read_text()) for f in ("config.json", "done.json", "metrics.json"))


def test_husd_default_files_agree():
    """done.json repeats metrics.json's numbers; the docs tests below read either."""
    _, done, metrics = husd_default()
    assert {k: done[k] for k in metrics} == metrics


def effective_threads(config: dict) -> int | None:
    """The torch threads a run used, from its config.json: `threads`, or 0 for one on the maze and torch's default
    (not recorded) on URLB, as husd_ddpg.seed_everything sets them."""
    if config["threads"] > 0:
        return config["threads"]
    return 1 if config["is_maze"] else None


def test_husd_md_experiment_results_are_husd_default():
    """docs/husd.md's "Experiment results": seconds, minutes, threads, coverage (and its bins), both accuracies and
    chance are results/husd_default's done.json and config.json."""
    config, done, _ = husd_default()
    text = page("docs/husd.md")
    section = text[text.index("## Experiment results"):]
    m = sentence(r"`python husd_ddpg\.py`, exactly as the README runs it \(`results/husd_default/`: [^)]*\): "
                 r"(\d+) s \(([\d.]+) min\) of (\w+) threads?, coverage ([\d.]+) of the maze \(bins ([\d.]+)\), "
                 r"skill accuracy ([\d.]+) from final states and ([\d.]+) from whole trajectories "
                 r"\(chance ([\d.]+)\)\.", section, "docs/husd.md, Experiment results")
    seconds, minutes, threads, coverage, bins, final, trajectory, chance = m.groups()
    assert seconds in roundings(done["time_s"], seconds)
    assert minutes in roundings(done["time_s"] / 60, minutes)
    assert NUMBER_WORDS.get(threads) == effective_threads(config)
    assert f"coverage_{bins}" in done, f"done.json has no coverage at bins {bins}"
    assert coverage in roundings(done[f"coverage_{bins}"], coverage)
    assert final in roundings(done["final_state_accuracy"], final)
    assert trajectory in roundings(done["trajectory_accuracy"], trajectory)
    assert chance in roundings(done["chance"], chance)


def test_husd_default_is_the_readme_command():
    """"exactly as the README runs it": every flag the run's config.json records, outside the run-control flags
    (which change nothing computed), is what `python husd_ddpg.py` resolves today. Flags added after the run are
    not in its config.json and are not compared."""
    import dataclasses

    import husd_ddpg

    config, _, _ = husd_default()
    args, _ = husd_ddpg.resolve(husd_ddpg.Args())
    now = json.loads(json.dumps(dataclasses.asdict(args)))  # tuples as JSON lists, as config.json holds them
    differ = {k: (v, config[k]) for k, v in now.items() if k in config and k not in husd_ddpg.RUN_CONTROL_FLAGS
              and config[k] != v}
    assert not differ, f"results/husd_default/config.json is no longer `python husd_ddpg.py`: {differ}"
    assert config["mode"] == "pretrain" and config["env_id"] == "square_a"


def test_husd_default_minutes_elsewhere_are_done_json():
    """The same run's minutes and numbers where docs/husd.md's maze defaults and the README quote them, and that
    they name no CPU: its config.json and done.json record none."""
    config, done, _ = husd_default()
    assert "cpu_info" not in config and "cpu_info" not in done and "cpu" not in config
    m = sentence(r"ran in ([\d.]+) minutes on a CPU its files do not record \(`results/husd_default/done\.json`\)",
                 page("docs/husd.md"), "docs/husd.md, maze defaults")
    assert m.group(1) in roundings(done["time_s"] / 60, m.group(1))
    m = sentence(r"Measured once \(`results/husd_default/`, on a CPU its files do not record\): ([\d.]+) minutes, "
                 r"coverage ([\d.]+) \(bins ([\d.]+)\), skill accuracy ([\d.]+) from final states "
                 r"\(chance ([\d.]+)\)\.", page("README.md"), "README.md, Get started")
    minutes, coverage, bins, final, chance = m.groups()
    assert minutes in roundings(done["time_s"] / 60, minutes)
    assert coverage in roundings(done[f"coverage_{bins}"], coverage)
    assert final in roundings(done["final_state_accuracy"], final)
    assert chance in roundings(done["chance"], chance)


# ---------------------------------------------------------------------------------------------------------------------
# docs/urlb.md: the control on quadruped_stand and the random policy
# ---------------------------------------------------------------------------------------------------------------------

def final_eval(run: Path) -> dict[str, str]:
    """The last row of a run's eval.csv; the run's config.json must ask for that row's frame (a finished run)."""
    with (run / "eval.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert rows, f"{run}: eval.csv has no rows"
    assert int(rows[-1]["frame"]) == json.loads((run / "config.json").read_text())["num_train_frames"], run
    return rows[-1]


def test_control_final_quadruped_stand_returns_are_its_eval_csv():
    """docs/urlb.md's "The control's final quadruped_stand returns": each seed's last `episode_reward` of
    results/urlb_reduced/finetune/quadruped_stand/ddpg/seedN/eval.csv, rounded as written."""
    m = sentence(r"The control's final quadruped_stand returns are (\d+), (\d+) and (\d+) "
                 r"\(seeds (\d+), (\d+), (\d+); each run's `eval\.csv`\)\.", page("docs/urlb.md"), "docs/urlb.md")
    returns, seeds = m.groups()[:3], m.groups()[3:]
    folder = ROOT / "results" / "urlb_reduced" / "finetune" / "quadruped_stand" / "ddpg"
    assert sorted(p.name for p in folder.glob("seed*")) == [f"seed{s}" for s in seeds], "the doc names other seeds"
    for written, seed in zip(returns, seeds, strict=True):
        run = folder / f"seed{seed}"
        assert json.loads((run / "config.json").read_text())["from_scratch"] is True, run
        assert written in roundings(float(final_eval(run)["episode_reward"]), written), f"seed {seed}"


def test_random_policy_returns_are_random_returns_json():
    """docs/urlb.md's uniform random policy: mean ± standard error on two quadruped tasks, the episode count and
    the range on quadruped_stand are results/urlb_random/random_returns.json's, rounded as written."""
    m = sentence(r"a uniform random policy scores ([\d.]+) ± ([\d.]+) on (\w+) and ([\d.]+) ± ([\d.]+) on (\w+) "
                 r"\(mean ± standard error over (\d+) episodes; `python results/urlb_random/measure\.py`, "
                 r"`results/urlb_random/random_returns\.md`\), and its return is bimodal "
                 r"\(([\d.]+) to ([\d.]+) on (\w+)\)", page("docs/urlb.md"), "docs/urlb.md")
    mean1, se1, task1, mean2, se2, task2, episodes, low, high, task3 = m.groups()
    data = json.loads((ROOT / "results" / "urlb_random" / "random_returns.json").read_text())
    for mean, se, task in ((mean1, se1, task1), (mean2, se2, task2)):
        assert mean in roundings(data[task]["mean"], mean), task
        assert se in roundings(data[task]["se"], se), task
        assert int(episodes) == data[task]["episodes"], task
    assert low in roundings(data[task3]["min"], low) and high in roundings(data[task3]["max"], high)


def test_the_z_prime_noise_ranges_are_noise_json():
    """docs/urlb.md's and README's share of a sample's MMD-reward variance due to the z' draw, and the two draws'
    correlation, over the paper's estimator's rows of results/mmd_noise/noise.json (every committed snapshot)."""
    rows = [r for r in json.loads((ROOT / "results" / "mmd_noise" / "noise.json").read_text())["summary"]
            if r["estimator"] == "incomplete"]
    share = [100 * r["zprime_share"] for r in rows]
    corr = [r["reliability_zprime"] for r in rows]
    docs = page("docs/urlb.md")
    m = sentence(r"two draws give per-sample rewards that correlate ([\d.]+) to ([\d.]+), and (\d+)% to (\d+)% of a "
                 r"sample's variance is the draw's", docs, "docs/urlb.md")
    lo, hi, slo, shi = m.groups()
    assert lo in roundings(min(corr), lo) and hi in roundings(max(corr), hi)
    assert slo in roundings(min(share), slo) and shi in roundings(max(share), shi)
    readme = page("README.md")
    m = sentence(r"(\d+)% to (\d+)% of its variance is the draw of `z'`", readme, "README.md")
    assert m.groups() == (slo, shi)
