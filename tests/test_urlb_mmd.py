"""tools/urlb_mmd.py (the MMD term's share of HUSD's reward, from scalars.csv) against a hand computation, its
copy of TensorBoard events into scalars.csv, and tools/sweep.py's --exp-name-suffix (a setting as its own row)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from tools import sweep, urlb_mmd

ROOT = Path(__file__).resolve().parent.parent


def write_run(d, lam, space, steps, ent_std, mmd_std, frames, mode="pretrain", exp_name="husd_ddpg_x",
              env_id="walker", estimator=None):
    d.mkdir(parents=True)
    cfg = {"mode": mode, "exp_name": exp_name, "env_id": env_id, "seed": 0, "mmd_lambda": lam,
           "mmd_skill_space": space, "num_train_frames": frames}
    if estimator is not None:  # runs from before --mmd-estimator have none: the paper's
        cfg["mmd_estimator"] = estimator
    (d / "config.json").write_text(json.dumps(cfg))
    rows = ["tag,step,value"]
    for tag, vals in (("charts/r_entropy", np.ones(len(steps))), ("charts/r_mmd", np.full(len(steps), 1e-3)),
                      ("charts/r_entropy_std", ent_std), ("charts/lambda_r_mmd_std", mmd_std)):
        rows += [f"{tag},{s},{v:.6g}" for s, v in zip(steps, vals, strict=True)]
    (d / "scalars.csv").write_text("\n".join(rows) + "\n")


def test_share_is_the_ratio_of_the_spreads_over_the_last_tenth(tmp_path):
    steps = np.arange(1000, 20001, 1000)
    ent = np.linspace(0.2, 0.4, len(steps))
    mmd = np.linspace(1.0, 3.0, len(steps))
    write_run(tmp_path / "a" / "seed0", 100.0, "raw", steps, ent, mmd, frames=20000)
    write_run(tmp_path / "b" / "seed0", 100.0, "raw", steps, ent, mmd, frames=20000, mode="finetune")
    write_run(tmp_path / "c" / "seed0", 0.0, "raw", steps, ent, mmd, frames=20000, exp_name="cic_ddpg")
    shares = urlb_mmd.find_shares([tmp_path])
    assert [s.run for s in shares] == ["a/seed0"]  # finetuning runs and other methods are not HUSD pretraining
    tail = steps >= 20000 - 2000  # logs in the last 10% of the 20,000 frames: 18,000, 19,000, 20,000
    assert shares[0].end["ratio"] == pytest.approx(np.mean(mmd[tail] / ent[tail]), rel=1e-5)
    assert shares[0].end["charts/r_entropy_std"] == pytest.approx(ent[tail].mean(), rel=1e-5)
    np.testing.assert_allclose(shares[0].curve[1], mmd / ent, rtol=1e-5)
    urlb_mmd.report(shares, tmp_path / "out", maze=1.5)
    out = json.loads((tmp_path / "out" / "mmd_share.json").read_text())
    assert out["runs"][0]["ratio"] == pytest.approx(shares[0].end["ratio"], abs=1e-6)
    assert "| a/seed0 | 100 | incomplete | raw | 20,000 |" in (tmp_path / "out" / "mmd_share.md").read_text()


def test_share_rejects_a_scalars_file_without_the_spreads(tmp_path):
    d = tmp_path / "r"
    write_run(d, 15.0, "raw", [1000], [0.3], [0.1], frames=1000)
    (d / "scalars.csv").write_text("tag,step,value\ncharts/r_entropy,1000,1\n")
    with pytest.raises(ValueError, match="lacks"):
        urlb_mmd.find_shares([tmp_path])


def test_events_become_the_same_scalars_csv(tmp_path):
    """A run without scalars.csv (trained before runs wrote one) gets it from its TensorBoard events when collected."""
    from torch.utils.tensorboard import SummaryWriter

    src = tmp_path / "runs" / "pretrain" / "walker" / "husd_ddpg" / "seed0"
    src.mkdir(parents=True)
    w = SummaryWriter(str(src))
    for step in (1000, 2000):
        w.add_scalar("charts/r_entropy_std", 0.25 * step / 1000, step)
        w.add_scalar("losses/critic_loss", 1.0 / step, step)
        w.add_scalar("eval/episode_reward", 5.0, step)  # not a training scalar
    w.add_scalar("charts/r_entropy_std", 0.75, 2000)  # a step logged twice keeps its last value
    w.close()
    for name in ("eval.csv", "done.json", "snapshot_100.pt", "checkpoint.pt"):
        (src / name).write_text(name)
    torch.save({"frame": 2000, "args": {"run_dir": "runs/x"}}, src / "snapshot_2000.pt")
    # made by a script that recorded the --cuda flag, with a CPU build of torch: the copy says the device
    cfg = {"exp_name": "husd_ddpg", "mode": "pretrain", "num_train_frames": 2000, "cuda": True,
           "versions": {"torch": "2.13.0+cpu"}, "track": True}
    (src / "config.json").write_text(json.dumps(cfg, indent=2))
    gpu = tmp_path / "runs" / "pretrain" / "walker" / "husd_ddpg" / "seed1"  # a CUDA build: left as it is
    gpu.mkdir()
    (gpu / "config.json").write_text(json.dumps({**cfg, "versions": {"torch": "2.13.0+cu128"}}, indent=2))
    (gpu / "done.json").write_text("{}")
    copied = urlb_mmd.collect_runs(tmp_path / "runs", tmp_path / "results")
    assert json.loads((copied[0] / "config.json").read_text()) == {**cfg, "cuda": False}
    assert (copied[1] / "config.json").read_text() == (gpu / "config.json").read_text()
    copied = copied[:1]
    assert copied == [tmp_path / "results" / "pretrain" / "walker" / "husd_ddpg" / "seed0"]
    assert (copied[0] / "scalars.csv").read_text() == (
        "tag,step,value\ncharts/r_entropy_std,1000,0.25\ncharts/r_entropy_std,2000,0.75\n"
        "losses/critic_loss,1000,0.001\nlosses/critic_loss,2000,0.0005\n")
    assert (copied[0] / "eval.csv").read_text() == "eval.csv"
    # a pretraining run keeps its last snapshot (what finetuning starts from), not the earlier ones or the checkpoint
    assert sorted(p.name for p in copied[0].iterdir()) == ["config.json", "done.json", "eval.csv", "scalars.csv",
                                                           "snapshot_2000.pt"]
    assert (copied[0] / "snapshot_2000.pt").read_bytes() == (src / "snapshot_2000.pt").read_bytes()  # no path to fix


def test_sweep_suffix_makes_its_own_row_and_leaves_the_control(tmp_path):
    a = sweep.Args(scripts=("husd_ddpg.py", "ddpg"), domains=("walker",), tasks=("walker_run",), seeds=(0,),
                   runs_dir=str(tmp_path), exp_name_suffix="_lam100", script_args="--mmd-lambda 100")
    jobs = {j.name: j for j in sweep.build_jobs(a)}
    assert set(jobs) == {"pretrain/walker/husd_ddpg_lam100/seed0", "finetune/walker_run/husd_ddpg_lam100/seed0",
                         "finetune/walker_run/ddpg/seed0"}
    pre, ft = jobs["pretrain/walker/husd_ddpg_lam100/seed0"], jobs["finetune/walker_run/husd_ddpg_lam100/seed0"]
    for j in (pre, ft):  # the script is told its name, so that its snapshot and config carry the row's name
        assert j.command[j.command.index("--exp-name") + 1] == "husd_ddpg_lam100"
    assert ft.depends_on == pre.name and str(pre.run_dir) in ft.command[ft.command.index("--snapshot-path") + 1]
    assert "--exp-name" not in jobs["finetune/walker_run/ddpg/seed0"].command
    assert "--exp-name" not in {j.name: j for j in sweep.build_jobs(sweep.Args(
        scripts=("husd_ddpg.py",), domains=("walker",), seeds=(0,), runs_dir=str(tmp_path)))
    }["pretrain/walker/husd_ddpg/seed0"].command


@pytest.mark.parametrize("bad, match", [({"exp_name_suffix": "/x"}, "exp-name-suffix"),
                                        ({"script_args": "--exp-name foo"}, "must not set")])
def test_sweep_rejects_a_bad_row_name(tmp_path, bad, match):
    with pytest.raises(ValueError, match=match):
        sweep.build_jobs(sweep.Args(runs_dir=str(tmp_path), **bad))


def test_skills_picture_finds_the_script_of_a_suffixed_row():
    from tools import urlb_skills

    assert urlb_skills.script_of("husd_ddpg_lam100") == "husd_ddpg" and urlb_skills.script_of("cic_ddpg") == "cic_ddpg"
    with pytest.raises(ValueError, match="names none of the scripts"):
        urlb_skills.script_of("husd_ddpgx")


def test_skill_kernel_of_scaled_uniform_skills_matches_its_closed_form():
    """E|z - z'|^2 = 2 after scaling; at a bandwidth of 1 the kernel's mean is E exp(-D / 2), which for a sum of
    64 iid terms is the 64th power of one term's expectation (computed here by quadrature)."""
    rows = urlb_mmd.skill_kernel_rows(bandwidths=(1.0,), n=200_000)
    u = (np.arange(4000) + 0.5) / 4000  # midpoint rule over (u1, u2) in [0, 1]^2
    diff2 = (u[:, None] - u[None, :]) ** 2 * 12 / 64
    one = np.exp(-diff2 / 2).mean()
    assert rows[0]["urlb_mean"] == pytest.approx(one ** 64, rel=2e-3)
    assert rows[0]["maze_other_skill"] == pytest.approx(np.exp(-1.0))


def test_the_rule_takes_the_smallest_candidate_whose_mmd_term_pulls_as_hard(tmp_path):
    steps = np.arange(1000, 10001, 1000)
    ent = np.full(len(steps), 0.5)
    for lam, ratio, space in ((15.0, 0.1, "raw"), (100.0, 0.9, "raw"), (1000.0, 1.2, "raw"), (10000.0, 9.0, "raw"),
                              (100.0, 5.0, "embedding")):
        write_run(tmp_path / f"{lam:g}_{space}" / "seed0", lam, space, steps, ent, ratio * ent, frames=10000)
    choice = urlb_mmd.choose_lambda(urlb_mmd.find_shares([tmp_path]))
    assert choice["mmd_lambda"] == 1000.0  # 15 is outside the range; 100 falls short; embedding is not the default
    assert choice["ratios"] == {"100": pytest.approx(0.9), "1000": pytest.approx(1.2), "10000": pytest.approx(9.0)}
    write_run(tmp_path / "x" / "seed0", 1000.0, "raw", steps, ent, 0.2 * ent, frames=10000)  # seeds are averaged
    assert urlb_mmd.choose_lambda(urlb_mmd.find_shares([tmp_path]))["mmd_lambda"] == 10000.0


def test_the_rule_is_applied_per_domain_and_estimator_and_reads_a_longer_run_at_the_pilots_length(tmp_path):
    steps = np.arange(1000, 20001, 1000)
    ent = np.full(len(steps), 0.5)
    early = np.where(steps <= 10000, 1.5, 0.5)  # a 20k-frame run whose share is 1.5 up to 10k frames, 0.5 after
    write_run(tmp_path / "w100", 100.0, "raw", steps[:10], ent[:10], 0.5 * ent[:10], frames=10000)
    write_run(tmp_path / "w1000", 1000.0, "raw", steps[:10], ent[:10], 2.0 * ent[:10], frames=10000)
    write_run(tmp_path / "q100", 100.0, "raw", steps, ent, early * ent, frames=20000, env_id="quadruped")
    write_run(tmp_path / "h1000", 1000.0, "raw", steps[:10], ent[:10], 0.3 * ent[:10], frames=10000,
              estimator="hsic")
    write_run(tmp_path / "h10000", 10000.0, "raw", steps[:10], ent[:10], 3.0 * ent[:10], frames=10000,
              estimator="hsic")
    at_end = urlb_mmd.choose_lambdas(urlb_mmd.find_shares([tmp_path]))
    assert at_end["walker"]["incomplete"]["mmd_lambda"] == 1000.0
    assert at_end["walker"]["hsic"]["mmd_lambda"] == 10000.0  # the estimators are not pooled
    assert at_end["quadruped"]["incomplete"]["mmd_lambda"] is None  # 0.5 at its own end (20k)
    # hsic at 1e4 qualifies, and 1e2 (not run) lies below 1e3, whose share is under 1: 1e4 is the choice;
    # quadruped's hsic at 1e3 alone cannot choose, since 1e2 was not run and could qualify
    write_run(tmp_path / "qh1000", 1000.0, "raw", steps[:10], ent[:10], 2.0 * ent[:10], frames=10000,
              env_id="quadruped", estimator="hsic")
    at_end = urlb_mmd.choose_lambdas(urlb_mmd.find_shares([tmp_path]))
    assert at_end["quadruped"]["hsic"]["mmd_lambda"] is None and at_end["quadruped"]["hsic"]["not_run"] == ["100"]
    assert at_end["walker"]["hsic"]["mmd_lambda"] == 10000.0 and "not_run" not in at_end["walker"]["hsic"]
    at_10k = urlb_mmd.choose_lambdas(urlb_mmd.find_shares([tmp_path], at_frames=10000))
    assert at_10k["quadruped"]["incomplete"]["mmd_lambda"] == 100.0  # 1.5 over 9k-10k
    assert at_10k["walker"] == at_end["walker"]  # shorter runs are read at their end


def test_husd_takes_the_pilots_lambda_per_domain_and_estimator_and_15_on_the_maze(monkeypatch):
    import json as json_
    from pathlib import Path

    import husd_ddpg

    choices = json_.loads((Path(__file__).parent.parent / "results/urlb_pilot/mmd_share.json").read_text())["choices"]
    chosen = {(d, e): c["mmd_lambda"] for d, per in choices.items() for e, c in per.items()
              if c["mmd_lambda"] is not None}
    assert husd_ddpg.URLB_LAMBDA == chosen  # the table is the pilots' choices, all of them
    for (domain, estimator), lam in chosen.items():
        got, _ = husd_ddpg.resolve(husd_ddpg.Args(env_id=domain, hidden_dim=32, batch_size=64,
                                                  mmd_estimator=estimator))
        assert got.mmd_lambda == lam, (domain, estimator)
    # a domain and estimator without a pilot: an error naming the piloted domains (one entry taken out of the table)
    missing = sorted(chosen)[0]
    monkeypatch.delitem(husd_ddpg.URLB_LAMBDA, missing)
    others = sorted({d for d, e in chosen if e == missing[1] and (d, e) != missing})
    args = husd_ddpg.Args(env_id=missing[0], hidden_dim=32, batch_size=64, mmd_estimator=missing[1])
    with pytest.raises(ValueError, match=f"^--mmd-estimator {missing[1]} has no piloted lambda on {missing[0]} "
                                         rf"\(piloted: {', '.join(others)}\); pass --mmd-lambda$"):
        husd_ddpg.resolve(args)
    given, _ = husd_ddpg.resolve(husd_ddpg.Args(env_id=missing[0], hidden_dim=32, batch_size=64,
                                                mmd_estimator=missing[1], mmd_lambda=15.0))
    assert given.mmd_lambda == 15.0  # --mmd-lambda given: no pilot needed
    monkeypatch.undo()
    maze, _ = husd_ddpg.resolve(husd_ddpg.Args(hidden_dim=32, batch_size=64))
    assert maze.mmd_lambda == 15.0
    given, _ = husd_ddpg.resolve(husd_ddpg.Args(env_id="walker", hidden_dim=32, batch_size=64, mmd_lambda=15.0))
    assert given.mmd_lambda == 15.0


def test_collect_never_overwrites_a_different_committed_run(tmp_path):
    """Collecting again copies the same runs again; a new run at a committed run's path (another done.json) stops
    the collect before anything is copied, and the command says so in one line."""
    def run(root, seed, time_s):
        d = root / "pretrain" / "walker" / "cic_ddpg" / f"seed{seed}"
        d.mkdir(parents=True, exist_ok=True)
        (d / "config.json").write_text(json.dumps({"exp_name": "cic_ddpg", "mode": "pretrain", "num_train_frames": 10}))
        (d / "eval.csv").write_text(f"frame\n{time_s}\n")
        (d / "scalars.csv").write_text("tag,step,value\n")
        (d / "done.json").write_text(json.dumps({"frames": 10, "time_s": time_s}))
        return d
    src, results = tmp_path / "runs", tmp_path / "results"
    run(src, 0, 1.0)
    urlb_mmd.collect_runs(src, results)
    assert urlb_mmd.collect_runs(src, results) == [results / "pretrain" / "walker" / "cic_ddpg" / "seed0"]  # again
    run(src, 0, 2.0)  # a new pretraining at the committed run's path
    run(src, 1, 3.0)
    before = {p: p.read_bytes() for p in results.rglob("*") if p.is_file()}
    with pytest.raises(FileExistsError, match="different finished run .* nothing copied: .*seed0"):
        urlb_mmd.collect_runs(src, results)
    assert {p: p.read_bytes() for p in results.rglob("*") if p.is_file()} == before
    assert not (results / "pretrain" / "walker" / "cic_ddpg" / "seed1").exists()
    out = subprocess.run([sys.executable, "-m", "tools.urlb_mmd", "--collect", str(src), "--into", str(results)],
                         capture_output=True, text=True, cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode != 0 and out.stderr.strip().count("\n") == 0 and "nothing copied" in out.stderr


def test_collect_writes_no_machine_path_into_a_committed_config(tmp_path):
    src = tmp_path / "src" / "pretrain" / "walker" / "husd_ddpg" / "seed0"
    src.mkdir(parents=True)
    cfg = {"exp_name": "husd_ddpg", "mode": "pretrain", "num_train_frames": 10, "seed": 0,
           "run_dir": "/home/someone/study/runs/urlb/pretrain/walker/husd_ddpg/seed0",
           "snapshot_path": str(urlb_mmd.ROOT / "results" / "x" / "snapshot_10.pt"), "env_id": "walker"}
    (src / "config.json").write_text(json.dumps(cfg, indent=1))
    (src / "done.json").write_text("{}")
    urlb_mmd.collect_runs(tmp_path / "src", tmp_path / "dst")
    got = json.loads((tmp_path / "dst" / "pretrain" / "walker" / "husd_ddpg" / "seed0" / "config.json").read_text())
    assert got == {**cfg, "run_dir": "runs/urlb/pretrain/walker/husd_ddpg/seed0",
                   "snapshot_path": "results/x/snapshot_10.pt"}
    assert urlb_mmd.portable_path("/tmp/elsewhere/file.pt") == "file.pt"


def test_collect_writes_no_machine_path_into_a_committed_snapshot(tmp_path):
    """A pretraining snapshot stores the script's arguments: the copy's absolute run folder becomes the runs-relative
    one, its weights and other entries stay as they were."""
    src = tmp_path / "src" / "pretrain" / "walker" / "cic_ddpg" / "seed0"
    src.mkdir(parents=True)
    cfg = {"exp_name": "cic_ddpg", "mode": "pretrain", "num_train_frames": 10, "seed": 0, "env_id": "walker",
           "run_dir": "/home/someone/runs/urlb/pretrain/walker/cic_ddpg/seed0"}
    (src / "config.json").write_text(json.dumps(cfg))
    (src / "done.json").write_text("{}")
    weights = {"w": torch.arange(6.0).reshape(2, 3), "b": torch.tensor([0.5, -1.0])}
    torch.save({"frame": 10, "args": {**cfg, "seed": 0, "snapshot_path": None}, "actor": weights},
               src / "snapshot_10.pt")
    urlb_mmd.collect_runs(tmp_path / "src", tmp_path / "dst")
    dst = tmp_path / "dst" / "pretrain" / "walker" / "cic_ddpg" / "seed0" / "snapshot_10.pt"
    got = torch.load(dst, weights_only=False)
    assert got["args"] == {**cfg, "run_dir": "runs/urlb/pretrain/walker/cic_ddpg/seed0", "snapshot_path": None}
    assert got["frame"] == 10 and got["actor"].keys() == weights.keys()
    assert all(torch.equal(got["actor"][k], v) for k, v in weights.items())
    assert b"/home/someone" not in dst.read_bytes()


def test_the_docs_jaco_choice_is_the_pilots():
    """docs/urlb.md's jaco sentence: the smallest candidate already qualifies, and the value is the JSON's."""
    choice = json.loads((Path(__file__).parent.parent / "results/urlb_pilot/mmd_share.json").read_text())[
        "choices"]["jaco"]["incomplete"]
    smallest = min(choice["ratios"], key=float)
    assert float(smallest) == choice["mmd_lambda"] and choice["ratios"][smallest] >= 1
    page = " ".join((Path(__file__).parent.parent / "docs" / "urlb.md").read_text().split())
    assert (f"On jaco the paper's estimator at lambda {choice['mmd_lambda']:g} already reaches the rule's ratio, so "
            f"jaco's rule value is {choice['mmd_lambda']:g}") in page
