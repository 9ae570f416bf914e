"""results/urlb_random: the uniform random policy's committed returns against its summary and against an episode
run again (results/urlb_random/measure.py)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

import urlb_env

ROOT = Path(__file__).resolve().parent.parent
FOLDER = ROOT / "results" / "urlb_random"


def measure():
    spec = importlib.util.spec_from_file_location("measure", FOLDER / "measure.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def committed() -> dict:
    return json.loads((FOLDER / "random_returns.json").read_text())


def test_every_task_is_measured_and_its_summary_is_its_returns():
    data = committed()
    assert list(data) == list(urlb_env.TASKS)
    for task, row in data.items():
        r = np.array(row["returns"])
        assert len(r) == row["episodes"] == measure().EPISODES, task
        assert row["mean"] == pytest.approx(r.mean(), abs=1e-5), task
        assert row["se"] == pytest.approx(r.std(ddof=1) / np.sqrt(len(r)), abs=1e-5), task
        assert (row["min"], row["max"]) == (pytest.approx(r.min(), abs=1e-6), pytest.approx(r.max(), abs=1e-6))
        assert row["normalised_mean"] == pytest.approx(r.mean() / urlb_env.expert_score(task, "husd"), abs=1e-5)


def test_the_table_is_the_json():
    lines = (FOLDER / "random_returns.md").read_text().splitlines()
    for task, row in committed().items():
        want = (f"| {task} | {row['mean']:.1f} ± {row['se']:.1f} | {row['min']:.1f} | {row['max']:.1f} | "
                f"{row['normalised_mean']:.3f} |")
        assert want in lines, task


@pytest.mark.parametrize("task", ["jaco_reach_bottom_left", "walker_stand"])
def test_an_episode_run_again_returns_what_the_json_holds(task):
    """Episode 1 (environment and action seed 1) of a jaco task (250 steps) and of walker_stand (1,000 steps):
    the physics is the same on another CPU to well within this tolerance."""
    got = measure().episode_return(task, 1)
    assert got == pytest.approx(committed()[task]["returns"][1], rel=1e-4)


def test_the_docs_jaco_random_level_is_the_json():
    page = " ".join((ROOT / "docs" / "urlb.md").read_text().split())
    levels = [committed()[t]["normalised_mean"] for t in urlb_env.TASKS if t.startswith("jaco_")]
    assert (f"the uniform random policy scores {min(levels):.3f} to {max(levels):.3f} of the expert on the four "
            f"jaco tasks" in page)
