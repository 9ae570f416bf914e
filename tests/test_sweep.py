"""tools/sweep.py: the grid, skipping, dependencies, locks, a tiny sweep through submitit and its report."""

import os
import subprocess
from pathlib import Path

import pytest

from tools import sweep, urlb_report


def test_sweep_grid_dependencies_and_skipping(tmp_path):
    a = sweep.Args(runs_dir=str(tmp_path), seeds=(0, 1), domains=("walker", "jaco"), dry_run=True)
    jobs = sweep.build_jobs(a)
    assert len(jobs) == 5 * 2 * (2 + 8) + 2 * 8  # 5 methods pretrain and finetune; the control finetunes only
    by_name = {j.name: j for j in jobs}
    control = by_name["finetune/walker_flip/ddpg/seed1"]
    assert control.depends_on is None and control.snapshot is None and "--from-scratch" in control.command
    assert "--snapshot-path" not in control.command and control.run_dir == tmp_path / "finetune/walker_flip/ddpg/seed1"
    assert not any(j.name.startswith("pretrain/") and "/ddpg/" in j.name for j in jobs)
    ft = by_name["finetune/jaco_reach_top_left/becl_ddpg/seed1"]
    assert ft.depends_on == "pretrain/jaco/becl_ddpg/seed1"
    snap = ft.command[ft.command.index("--snapshot-path") + 1]
    assert snap == str(sweep.pretrain_dir(a, "becl_ddpg.py", "jaco", 1) / "snapshot_2000000.pt")
    assert "--resume" in ft.command and ft.command[ft.command.index("--num-train-frames") + 1] == "100000"
    pre = by_name["pretrain/walker/husd_ddpg/seed0"]
    i = pre.command.index("--snapshot-frames")
    assert pre.command[i + 1:i + 5] == ["100000", "500000", "1000000", "2000000"]
    # a complete pretraining run (done.json and its final snapshot) is skipped; done.json alone is not enough
    pre.run_dir.mkdir(parents=True)
    (pre.run_dir / "done.json").write_text("{}")
    assert not {j.name: j for j in sweep.build_jobs(a)}[pre.name].complete
    (pre.run_dir / "snapshot_2000000.pt").write_bytes(b"")
    assert {j.name: j for j in sweep.build_jobs(a)}[pre.name].complete
    status = sweep.main(a)
    assert status[pre.name] == "complete" and status[ft.name] == "dry-run"


@pytest.mark.parametrize("bad, match", [
    ({"scripts": ("dqn.py",)}, "unknown script"), ({"domains": ("cheetah",)}, "unknown domain"),
    ({"tasks": ("walker_jump",)}, "unknown task"), ({"tasks": ("jaco_reach_top_left",), "domains": ("walker",)},
                                                    "belong to no domain"),
    ({"seeds": (0, 0)}, "distinct"), ({"pretrain_frames": 0}, "pretrain-frames"),
    ({"snapshot_frame": 3_000_000}, "snapshot-frame"), ({"script_args": "--a 'b"}, "shell words"),
    ({"script_args": "--hidden-dim 64 --seed=3"}, "must not set")])
def test_sweep_rejects_bad_flags(tmp_path, bad, match):
    with pytest.raises(ValueError, match=match):
        sweep.build_jobs(sweep.Args(runs_dir=str(tmp_path), **bad))


def test_sweep_finetune_stage_needs_snapshots(tmp_path):
    with pytest.raises(FileNotFoundError, match="snapshot"):
        sweep.build_jobs(sweep.Args(runs_dir=str(tmp_path), stage="finetune", domains=("walker",), seeds=(0,)))


@pytest.mark.slow
def test_tiny_sweep_through_submitit_then_report(tmp_path):
    """The study's whole path on a tiny budget: pretraining then finetuning of one script and the from-scratch
    control on walker, 2 seeds, through submitit's debug executor; a second submission skips everything;
    urlb_report aggregates and draws the curves, per-task and aggregate figures; urlb_skills pictures a snapshot
    (where OpenGL works)."""
    import urlb_env
    from tools import urlb_skills

    tiny = ("--hidden-dim 16 --batch-size 32 --num-seed-frames 100 --eval-every-frames 150 "
            "--num-eval-episodes 1 --buffer-size 2000 --num-sweep-skills 2 --sweep-steps-per-skill 50")
    # pretraining: 150 frames, so one evaluation (nothing here reads its eval.csv); finetuning: two, the curves' rows
    a = sweep.Args(scripts=("cic_ddpg.py", "ddpg"), domains=("walker",), tasks=("walker_run",), seeds=(0, 1),
                   pretrain_frames=150, finetune_frames=300, script_args=tiny, runs_dir=str(tmp_path / "runs"),
                   launcher="debug", threads=1, checkpoint_every=0)
    status = sweep.main(a)
    assert set(status.values()) == {"done"} and len(status) == 6
    snapshot = tmp_path / "runs" / "pretrain" / "walker" / "cic_ddpg" / "seed1" / "snapshot_150.pt"
    assert snapshot.exists()
    assert set(sweep.main(a).values()) == {"complete"}
    aggs = urlb_report.main(urlb_report.Args(runs=str(tmp_path / "runs"), out=str(tmp_path / "out"), reps=100))
    assert list(aggs) == ["cic_ddpg", "ddpg"]
    curves = (tmp_path / "out" / "curves.md").read_text()
    assert "| 150 | " in curves and "| 300 | " in curves
    for figure in ("curves.png", "per_task.png", "aggregates.png"):
        assert (tmp_path / "out" / figure).stat().st_size > 10_000, figure
    try:
        res = urlb_skills.main(urlb_skills.Args(snapshot=str(snapshot), out=str(tmp_path / "out"), num_skills=2,
                                                steps=10, columns=2, size=32))
    except urlb_env.RenderingUnavailable as e:  # the rest passed; the picture cannot be checked on this machine
        pytest.skip(f"the sweep and its report pass; urlb_skills' picture needs rendering, unavailable here: {e}")
    assert Path(res["png"]).name == "skills_walker_cic_ddpg.png"


@pytest.mark.slow
def test_local_launcher_runs_the_control_and_reports_a_failed_run(tmp_path):
    """Two control runs through submitit's local executor, one of them with an unreadable checkpoint: the good
    one finishes, the bad one is reported failed with its reason in its log, and the report aggregates ddpg."""
    tiny = ("--hidden-dim 16 --batch-size 32 --num-seed-frames 100 --eval-every-frames 100000 "
            "--num-eval-episodes 1 --buffer-size 2000")
    a = sweep.Args(scripts=("ddpg",), domains=("walker",), tasks=("walker_stand", "walker_run"), seeds=(0,),
                   finetune_frames=300, script_args=tiny, runs_dir=str(tmp_path / "runs"), launcher="local",
                   workers=2, threads=1, checkpoint_every=0)
    bad = sweep.finetune_dir(a, "ddpg", "walker_run", 0)
    bad.mkdir(parents=True)
    (bad / "checkpoint.pt").write_bytes(b"not a checkpoint")
    status = sweep.main(a)
    assert status == {"finetune/walker_stand/ddpg/seed0": "done", "finetune/walker_run/ddpg/seed0": "failed"}
    assert "unreadable" in bad.with_suffix(".log").read_text()
    assert (bad / "checkpoint.pt").read_bytes() == b"not a checkpoint"  # the user's file is left as it was
    aggs = urlb_report.main(urlb_report.Args(runs=str(tmp_path / "runs"), out=str(tmp_path / "out"), reps=100))
    assert list(aggs) == ["ddpg"]


@pytest.mark.slow
def test_sweep_failed_pretraining_blocks_its_finetuning(tmp_path):
    a = sweep.Args(scripts=("apt_ddpg.py",), domains=("walker",), tasks=("walker_run",), seeds=(0,),
                   pretrain_frames=300, finetune_frames=300, script_args="--batch-size 2",
                   runs_dir=str(tmp_path / "runs"), launcher="debug")
    status = sweep.main(a)
    assert status == {"pretrain/walker/apt_ddpg/seed0": "failed", "finetune/walker_run/apt_ddpg/seed0": "blocked"}
    log = (tmp_path / "runs" / "pretrain" / "walker" / "apt_ddpg" / "seed0.log").read_text()
    assert "batch-size" in log


def test_sweep_leaves_a_run_another_launcher_holds(tmp_path):
    """A pretraining run whose launch.lock names a live process is 'busy' and not started, nor is the finetuning
    that needs it; a job whose lock another process holds declines to run; a lock left by a dead
    process is taken over, and released when the command ends."""
    import sys

    from tools import runlock

    a = sweep.Args(scripts=("apt_ddpg.py",), domains=("walker",), tasks=("walker_run",), seeds=(0,),
                   pretrain_frames=300, finetune_frames=300, runs_dir=str(tmp_path / "runs"), launcher="debug")
    held = sweep.pretrain_dir(a, "apt_ddpg.py", "walker", 0)
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        held.mkdir(parents=True)
        (held / runlock.LOCK).write_text(f"{holder.pid}\n")
        status = sweep.main(a)
        assert status == {"pretrain/walker/apt_ddpg/seed0": "busy", "finetune/walker_run/apt_ddpg/seed0": "busy"}
        assert not held.with_suffix(".log").exists() and (held / runlock.LOCK).read_text().strip() == str(holder.pid)
        job = sweep.RunCommand([sys.executable, "-c", "raise SystemExit(3)"], tmp_path / "x.log", lock_dir=held)
        assert job() == sweep.BUSY and not (tmp_path / "x.log").exists()
    finally:
        holder.kill()
        holder.wait()
    # now the holder is dead: its lock is stale
    out = tmp_path / "pid.txt"
    copy_lock = f"open({str(out)!r}, 'w').write(open({str(held / runlock.LOCK)!r}).read())"
    job = sweep.RunCommand([sys.executable, "-c", copy_lock], tmp_path / "x.log", lock_dir=held)
    assert job() == 0 and out.read_text().strip() == str(os.getpid())  # the lock was this process's while it ran
    assert not (held / runlock.LOCK).exists()


def test_sweep_slurm_submission_chains_dependencies(tmp_path, monkeypatch):
    """Without a cluster: a stand-in executor records what tools/sweep.py asks SLURM for."""
    calls = []

    class FakeExecutor:
        def __init__(self):
            self.params = {}

        def update_parameters(self, **kw):
            self.params.update(kw)

        def submit(self, fn):
            calls.append((dict(self.params), fn))
            return type("Job", (), {"job_id": str(100 + len(calls))})()

    monkeypatch.setattr(sweep, "make_executor", lambda a, folder: FakeExecutor())
    a = sweep.Args(scripts=("husd_ddpg.py",), domains=("walker",), tasks=("walker_run", "walker_flip"), seeds=(0,),
                   runs_dir=str(tmp_path), launcher="slurm", partition="gpu")
    status = sweep.main(a)
    assert set(status.values()) == {"submitted"} and len(calls) == 3
    assert calls[0][0]["slurm_additional_parameters"] == {}
    assert calls[1][0]["slurm_additional_parameters"] == {"dependency": "afterok:101"}
    assert calls[2][0]["slurm_additional_parameters"] == {"dependency": "afterok:101"}
    assert calls[1][1].raise_on_error  # a failed run must fail its SLURM job, so that afterok holds
