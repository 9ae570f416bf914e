"""tools/skill_sweep.py: the back-to-back sweep and the sweep from a reset against hand computations on a toy
environment, and the back-to-back sweep against what a real finetuning run logged."""

from __future__ import annotations

import json
import shutil
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from conftest import run, sweep_flags

from tools import skill_sweep

EPISODE = 7
"""the toy environment's episode length (steps), shorter than a sweep, so that the sweep crosses episode ends"""


class Line:
    """x on a line; an action moves it; the reward is -|x - 1|; reset(seed) draws x from that seed, reset()
    from the environment's own stream; episodes end after EPISODE steps."""

    def __init__(self, seed):
        self.rng = np.random.default_rng(seed)

    def reset(self, seed=None):
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.x, self.t = float(self.rng.uniform(-1, 1)), 0
        return np.array([self.x]), {}

    def step(self, action):
        self.x += float(action[0])
        self.t += 1
        return np.array([self.x]), -abs(self.x - 1.0), False, self.t >= EPISODE, {}

    def close(self):
        pass


class Pushes:
    """the action: the skill's first entry plus exploration noise of std 0.1 from the loop's generator"""

    def act(self, obs, skill, gen, explore_):
        return np.array([skill[0] + 0.1 * float(torch.randn((), generator=gen))])


TOY = SimpleNamespace(make_env=lambda args, seed: Line(seed))
ARGS = SimpleNamespace(sweep_steps_per_skill=3)
CANDIDATES = np.array([[0.5], [-0.2], [0.1], [0.3]], np.float32)


def noise(seed, n):
    gen = torch.Generator().manual_seed(seed)
    return np.array([0.1 * float(torch.randn((), generator=gen)) for _ in range(n)])


def test_back_to_back_carries_the_state_from_candidate_to_candidate():
    seed, steps = 3, ARGS.sweep_steps_per_skill
    got = skill_sweep.back_to_back(TOY, ARGS, Pushes(), CANDIDATES, seed)
    # by hand: one noise stream over the whole sweep; x carried over, redrawn at each episode end
    pushes = np.repeat(CANDIDATES[:, 0], steps) + noise(seed, len(CANDIDATES) * steps)
    env, want = Line(seed), np.zeros(len(CANDIDATES))
    x = env.reset(seed=seed)[0][0]
    for t, p in enumerate(pushes):
        x += p
        want[t // steps] += -abs(x - 1.0) / steps
        if (t + 1) % EPISODE == 0:
            x = env.reset()[0][0]
    np.testing.assert_allclose(got, want, rtol=1e-6)  # float32 skills


def test_from_reset_scores_each_candidate_from_the_same_start_and_noise():
    seed, steps = 3, ARGS.sweep_steps_per_skill
    got = skill_sweep.from_reset(TOY, ARGS, Pushes(), CANDIDATES, seed)
    start, eps = Line(seed).reset(seed=seed)[0][0], noise(seed, steps)
    want = [np.mean([-abs(start + np.cumsum(c[0] + eps)[t] - 1.0) for t in range(steps)]) for c in CANDIDATES]
    np.testing.assert_allclose(got, want, rtol=1e-6)  # float32 skills
    # a candidate's score does not depend on where it sits in the sweep; back to back it does
    order = [2, 0, 3, 1]
    np.testing.assert_allclose(skill_sweep.from_reset(TOY, ARGS, Pushes(), CANDIDATES[order], seed), got[order])
    assert not np.allclose(skill_sweep.back_to_back(TOY, ARGS, Pushes(), CANDIDATES[order], seed),
                           skill_sweep.back_to_back(TOY, ARGS, Pushes(), CANDIDATES, seed)[order])


def test_summary_counts_changed_choices_and_the_loss():
    rows = [skill_sweep.Rescored(run="a", snapshot="s", method="m", domain="walker", task="walker_walk", seed=0,
                                 logged_choice=1, back_to_back=[0.1, 0.5, 0.2], reset=[0.4, 0.3, 0.1]),
            skill_sweep.Rescored(run="b", snapshot="s", method="m", domain="walker", task="walker_run", seed=1,
                                 logged_choice=2, back_to_back=[0.1, 0.2, 0.3], reset=[0.0, 0.1, 0.2])]
    (s,) = skill_sweep.summary(rows)
    assert (s["runs"], s["same_choice"], s["logged_choice_is_argmax"]) == (2, 1, 2)
    assert s["mean_loss"] == pytest.approx(((0.4 - 0.3) + 0.0) / 2)
    assert (s["first_back_to_back"], s["first_reset"]) == (2, 2)  # every index is among the first 4
    assert "repeat_same_choice" not in s  # no second reset scored
    # steps |0.4| + |0.3| over 2 and |0.1| + |0.1| over 2; population sds of the reset scores
    assert s["mean_step_back_to_back"] == pytest.approx((0.35 + 0.1) / 2)
    assert s["mean_spread_reset"] == pytest.approx((np.sqrt(((np.array([0.4, 0.3, 0.1]) - 0.8 / 3) ** 2).mean())
                                                    + np.sqrt(2 / 3) * 0.1) / 2)
    rows[0].reset_repeat, rows[1].reset_repeat = [0.1, 0.3, 0.2], [0.0, 0.1, 0.3]  # choices #1, #2; rho -0.5, 1
    (s,) = skill_sweep.summary(rows)
    assert s["repeat_same_choice"] == 1 and s["median_rho_repeat"] == pytest.approx((-0.5 + 1.0) / 2)


@pytest.mark.slow
def test_a_finetuning_runs_logged_sweep_is_reproduced_and_rescored(tmp_path, walker_pretraining_runs, monkeypatch):
    """A real (tiny) finetuning run's logged sweep is what back_to_back computes from its snapshot; the tool finds
    the run in a study folder and writes its report."""
    study = tmp_path / "study"
    snap = study / "pretrain" / "walker" / "husd_ddpg" / "seed0" / "snapshot_1000.pt"
    snap.parent.mkdir(parents=True)
    shutil.copy(walker_pretraining_runs["husd_ddpg"][0] / "snapshot_1000.pt", snap)
    ft = study / "finetune" / "walker_walk" / "husd_ddpg" / "seed0"
    run("husd_ddpg", ft, mode="finetune", env_id="walker_walk", seed=0, snapshot_path=str(snap),
        num_train_frames=6 * 40 + 200, num_seed_frames=6 * 40, eval_every_frames=10**6,
        **sweep_flags("husd_ddpg", 6, 40))  # the first update after the sweep, as in the study (4,000 = 80 x 50)
    logged, chosen = skill_sweep.logged_sweep(ft / "scalars.csv")
    assert len(logged) == 6
    rows = skill_sweep.main(skill_sweep.Args(runs=(str(study),), out=str(tmp_path / "out"), domains=("walker",)))
    assert [r.run for r in rows] == [skill_sweep.portable(ft)] and rows[0].logged_choice == chosen
    from tools.urlb_skills import load_agent

    mod, args, agent, _ = load_agent(snap)
    a = skill_sweep.finetune_args(args, "walker_walk")
    a.num_sweep_skills, a.sweep_steps_per_skill = 6, 40
    np.testing.assert_allclose(skill_sweep.back_to_back(mod, a, agent, mod.sweep_skills(a), 0), logged, atol=1e-6)
    report = json.loads((tmp_path / "out" / "skill_sweep.json").read_text())
    assert report["summary"][0]["runs"] == 1 and len(report["runs"][0]["reset"]) == 6
    assert "| walker | husd_ddpg | 1 |" in (tmp_path / "out" / "skill_sweep.md").read_text()
    # a rerun takes the run from the report instead of scoring it again, and writes the same files; --fresh scores
    written = {p.name: p.read_text() for p in (tmp_path / "out").iterdir()}

    def rescore(*args, **kwargs):
        raise AssertionError("scored a run the report holds")

    monkeypatch.setattr(skill_sweep, "rescore", rescore)
    again = skill_sweep.Args(runs=(str(study),), out=str(tmp_path / "out"), domains=("walker",))
    assert skill_sweep.main(again) == rows
    assert {p.name: p.read_text() for p in (tmp_path / "out").iterdir()} == written
    with pytest.raises(AssertionError, match="scored a run"):
        skill_sweep.main(skill_sweep.Args(**{**vars(again), "fresh": True}))
    with pytest.raises(AssertionError, match="scored a run"):  # the report has no second reset
        skill_sweep.main(skill_sweep.Args(**{**vars(again), "repeat": True}))


def test_bad_study_folder_is_refused(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such folder"):
        skill_sweep.finetuning_runs((str(tmp_path / "nothing"),), ("walker",))
