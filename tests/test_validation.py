"""Bad input never trains and never leaves a half-made run folder: each invocation that cannot do what was asked
stops with one `error:` line that names the flag, before the run folder exists (issue 53's table, case by case);
--resume says what it does with a folder that holds no run, and refuses changed flags on a finished run."""

import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from conftest import SCRIPTS, TINY, crash_after, load, run

import maze_env
import urlb_env

ROOT = Path(__file__).resolve().parents[1]


def has_flag(script, flag):
    return any(f.name == flag for f in dataclasses.fields(load(script).Args) if f.init)


def refused(script, tmp_path, match, **kw):
    """The run with these flags stops with a ValueError matching `match`, and no run folder exists."""
    run_dir = tmp_path / "r"
    with pytest.raises(ValueError, match=match):
        run(script, run_dir, **kw)
    assert not run_dir.exists(), "a refused command left a run folder"


@pytest.mark.parametrize("script", SCRIPTS)
@pytest.mark.parametrize("kw,match", [
    ({"batch_size": 5000, "num_train_frames": 500},
     r"--batch-size 5000 is more than the replay buffer holds \(560 rows, .*allowed: --batch-size <= 560"),
    ({"batch_size": 128, "buffer_size": 100},
     r"--batch-size 128 is more than the replay buffer holds \(--buffer-size 100\); allowed: --batch-size <= 100"),
    ({"num_train_frames": 500, "num_seed_frames": 600},
     r"--num-seed-frames 600 leaves no update: .*--num-train-frames 500; allowed: --num-seed-frames <= 500"),
    ({"num_train_frames": 501, "num_seed_frames": 501}, r"--num-seed-frames 501 leaves no update"),  # the last at 500
    ({"num_train_frames": 300, "update_every_steps": 400}, r"--update-every-steps 400 is more than --num-train-frames"),
    ({"snapshot_path": "x.pt"}, r"--snapshot-path is read only by finetuning \(--mode finetune\)"),
    ({"stddev_clip": -1.0}, r"--stddev-clip must be finite and >= 0, got -1.0"),
    ({"stddev": float("nan")}, r"--stddev must be finite and >= 0, got nan"),
    ({"threads": -1}, r"these flags must be integers >= 0: --threads=-1"),
    ({"lr": float("inf")}, r"--lr must be finite and > 0, got inf"),
    ({"lr": 0.0}, r"--lr must be finite and > 0, got 0.0"),
    ({"gamma": 1.5}, r"--gamma must be finite and in \(0, 1\], got 1.5"),
    ({"critic_target_tau": 0.0}, r"--critic-target-tau must be finite and in \(0, 1\]"),
    ({"seed": -1}, r"these flags must be integers >= 0: --seed=-1"),
    ({"checkpoint_every": -5}, r"--checkpoint-every=-5"),
    ({"cpc_temperature": 0.0}, r"--cpc-temperature must be finite and > 0, got 0.0"),
    ({"becl_temperature": -1.0}, r"--becl-temperature must be finite and > 0, got -1.0"),
    ({"knn_clip": float("inf")}, r"--knn-clip must be finite and >= 0, got inf"),
    ({"skill_type": "none"}, r"--skill-type none is only for --from-scratch, which sets it; allowed: auto, uniform"),
    ({"env_id": "walker_run", "mode": "finetune", "from_scratch": True, "skill_type": "onehot"},
     r"--from-scratch has no skills; drop --skill-type=onehot"),  # was trained as the control, the flag ignored
    ({"env_id": "walker_run", "mode": "finetune", "from_scratch": True, "skill_dim": 8},
     r"--from-scratch has no skills; drop --skill-dim=8"),
    ({"eval_every_frames": 500, "capture_video": True},
     r"--eval-every-frames, --capture-video: read only on URLB, not by this run on square_a: drop them"),
    ({"env_id": "walker", "num_eval_trajectories": 3},
     r"--num-eval-trajectories: read only on the maze, not by this run on walker: drop it"),
    ({"snapshot_frames": (500,)},
     r"--snapshot-frames is read only by URLB pretraining; maze pretraining writes one snapshot, at its end: drop"),
    ({"env_id": "walker_run", "mode": "finetune", "from_scratch": True, "snapshot_frames": (500,)},
     r"--snapshot-frames is read only by URLB pretraining; finetuning writes none: drop --snapshot-frames"),
    ({"env_id": "walker", "num_train_frames": 2000, "snapshot_frames": (0, 1000, 3000)},
     r"--snapshot-frames 0 3000 lies outside the run, so no snapshot would be written there; allowed: 1 to "
     r"--num-train-frames 2000"),
])
def test_bad_flags_are_refused_before_the_run_folder(script, tmp_path, kw, match):
    missing = sorted(k for k in kw if not has_flag(script, k))
    if missing:
        pytest.skip(f"{script} has no flag {missing}")
    refused(script, tmp_path, match, **kw)


@pytest.fixture
def fake_snapshot(tmp_path):
    """script -> a walker snapshot of untrained tiny networks (what finetuning's checks read; nothing trains)."""
    def make(script):
        mod = load(script)
        args, _ = mod.resolve(mod.Args(env_id="walker", hidden_dim=32, batch_size=32))
        d = tmp_path / f"{script}_snap"
        d.mkdir()
        mod.save_snapshot(mod.Agent(args, 24, 6, torch.device("cpu")), args, 24, 6, 0, d)
        return str(d / "snapshot_0.pt")
    return make


@pytest.mark.parametrize("script", [s for s in SCRIPTS if s != "apt_ddpg"])  # APT has no sweep
def test_finetuning_shorter_than_the_skill_sweep_is_refused(script, tmp_path, fake_snapshot):
    skills = 16 if script == "becl_ddpg" else 80  # BeCL sweeps its 16 one-hot skills, the others 80 candidates
    kw = {"env_id": "walker_run", "mode": "finetune", "snapshot_path": fake_snapshot(script), "num_seed_frames": 100,
          "sweep_steps_per_skill": 50, "batch_size": 32}
    refused(script, tmp_path, rf"--num-train-frames {skills * 50} ends inside the skill sweep \({skills} skills x "
            rf"--sweep-steps-per-skill 50 = {skills * 50} frames\), so no skill would be chosen; allowed: "
            rf"--num-train-frames > {skills * 50}", num_train_frames=skills * 50, **kw)
    mod = load(script)
    args, _ = mod.resolve(mod.Args(num_train_frames=skills * 50 + 1, **kw))  # one frame past the sweep: a skill
    assert args.num_train_frames == skills * 50 + 1


def test_the_from_scratch_control_has_no_sweep_to_outlast(tmp_path):
    mod = load("husd_ddpg")
    args, _ = mod.resolve(mod.Args(env_id="walker_run", mode="finetune", from_scratch=True, num_train_frames=300,
                                   num_seed_frames=100, hidden_dim=32, batch_size=32))
    assert args.skill_type == "none"


@pytest.mark.parametrize("value", ["egl", "osmesa", "glfw", "", "off", "disable", "0"])
def test_every_mujoco_gl_that_mujoco_and_dm_control_accept_passes(monkeypatch, value):
    monkeypatch.setenv("MUJOCO_GL", value)
    urlb_env.check_mujoco_gl()


def test_mujoco_gl_values_are_those_dm_control_knows():
    from dm_control._render import constants

    known = set(constants.GLFW + constants.EGL + constants.OSMESA + constants.NO_RENDERER)
    assert set(urlb_env.MUJOCO_GL_VALUES) <= known


@pytest.mark.parametrize("value", ["bogus", "EGL", "glx"])  # dm_control is case-sensitive and knows no glx
def test_an_unknown_mujoco_gl_is_one_clear_error(monkeypatch, value):
    monkeypatch.setenv("MUJOCO_GL", value)
    with pytest.raises(ValueError, match=rf"MUJOCO_GL='{value}' is not a rendering backend .* allowed: egl, osmesa"):
        urlb_env.check_mujoco_gl()


@pytest.mark.slow
@pytest.mark.parametrize("flags,env,match", [
    (["--env-id", "walker"], {"MUJOCO_GL": "bogus"}, "error: MUJOCO_GL='bogus' is not a rendering backend"),
    (["--threads", "-1"], {}, "error: these flags must be integers >= 0: --threads=-1"),
    (["--lr", "inf"], {}, "error: --lr must be finite and > 0, got inf"),
    (["--skill-type", "none"], {}, "error: --skill-type none is only for --from-scratch"),  # a value of the Literal
])
def test_the_command_line_prints_one_error_line_and_writes_nothing(tmp_path, flags, env, match):
    out = subprocess.run([sys.executable, str(ROOT / "husd_ddpg.py"), *flags, "--run-dir", str(tmp_path / "r"),
                          "--no-progress"], capture_output=True, text=True, timeout=120, cwd=tmp_path,
                         env={**os.environ, **env})
    assert out.returncode == 1
    assert out.stderr.strip().splitlines() == [out.stderr.strip()] and out.stderr.startswith(match), out.stderr
    assert not (tmp_path / "r").exists()


def finished_run(script, run_dir, **kw):
    """A finished run's folder as the run leaves it for the --resume check (config.json, done.json), untrained."""
    mod = load(script)
    args, _ = mod.resolve(mod.Args(run_dir=str(run_dir), **{**TINY, **kw}))
    run_dir.mkdir()
    mod.write_config(args, run_dir, torch.device("cpu"), None)
    (run_dir / "done.json").write_text(json.dumps({"frames": args.num_train_frames}))
    return {p.name: p.read_bytes() for p in run_dir.iterdir()}


@pytest.mark.parametrize("script", SCRIPTS)
def test_resume_on_a_finished_run_refuses_changed_flags(script, tmp_path, capsys):
    d = tmp_path / "done"
    files = finished_run(script, d, num_train_frames=300)
    with pytest.raises(ValueError, match=r"--resume: --lr \(0.0001 there, 0.001 here\) differ from the finished run"):
        run(script, d, num_train_frames=300, resume=True, lr=1e-3)
    with pytest.raises(ValueError, match=r"--num-train-frames \(300 there, 600 here\) differ"):
        run(script, d, num_train_frames=600, resume=True)
    # the run-control flags may change: nothing to do
    assert run(script, d, num_train_frames=300, resume=True, threads=2, checkpoint_every=100) == {"frames": 300}
    assert "already complete (done.json); nothing to do" in capsys.readouterr().out
    assert {p.name: p.read_bytes() for p in d.iterdir()} == files  # nothing written


@pytest.mark.parametrize("script", SCRIPTS)
@pytest.mark.parametrize("before,says", [
    ({}, "--resume: no run in {} yet; it starts from frame 0"),
    ({"launch.lock": "123"}, "--resume: no run in {} yet; it starts from frame 0"),  # a launcher's lock only
    ({"config.json": "{}"}, "--resume: {} holds no checkpoint.pt (stopped before its first); the run starts again"),
])
def test_resume_without_a_checkpoint_says_it_starts_from_frame_0(script, tmp_path, capsys, before, says):
    mod = load(script)
    d = tmp_path / "r"
    for name, text in before.items():
        d.mkdir(exist_ok=True)
        (d / name).write_text(text)
    assert mod.open_run_dir(mod.Args(resume=True), d) is None
    assert capsys.readouterr().out.strip().startswith(says.format(d))
    assert d.exists() == bool(before)  # the folder is made by the run's log, after every check


def test_without_resume_nothing_is_said(tmp_path, capsys):
    mod = load("husd_ddpg")
    assert mod.open_run_dir(mod.Args(), tmp_path / "r") is None
    assert capsys.readouterr().out == ""


@pytest.mark.slow
def test_done_json_counts_the_last_evaluation(tmp_path, monkeypatch):
    """The last frame is no evaluation frame: its evaluation runs before done.json is filled, inside its timings."""
    mod = load("husd_ddpg")
    real = mod.evaluate

    def slow_evaluate(*a, **k):
        time.sleep(0.5)
        return real(*a, **k)

    monkeypatch.setattr(mod, "evaluate", slow_evaluate)
    res = run("husd_ddpg", tmp_path, env_id="walker", num_train_frames=300, num_seed_frames=100, buffer_size=5000,
              eval_every_frames=10**6, num_eval_episodes=1)
    assert [line.split(",")[0] for line in (tmp_path / "eval.csv").read_text().splitlines()] == ["frame", "300"]
    assert json.loads((tmp_path / "done.json").read_text()) == res
    assert res["eval_time_s"] >= 0.5 and res["time_s"] > res["eval_time_s"]  # before: 0.0, and time_s without it


@pytest.mark.slow
def test_tensorboard_after_a_resume_holds_each_step_once(tmp_path, monkeypatch):
    """The killed process's events after the checkpoint are purged: each episode's return appears once."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    mod = load("husd_ddpg")
    logs = []
    real_init = mod.RunLog.__init__

    def keep(self, *a, **k):
        real_init(self, *a, **k)
        logs.append(self)

    monkeypatch.setattr(mod.RunLog, "__init__", keep)
    kw = {"env_id": "square_a", "num_train_frames": 1000, "num_eval_trajectories": 2, "checkpoint_every": 300}
    undo = crash_after(monkeypatch, maze_env.MazeEnv, 780)
    with pytest.raises(KeyboardInterrupt):
        run("husd_ddpg", tmp_path, **kw)
    undo()
    logs[0].writer.close()  # what the killed process had logged reached the disk (its checkpoint: frame 600)
    run("husd_ddpg", tmp_path, resume=True, **kw)
    acc = EventAccumulator(str(tmp_path))
    acc.Reload()
    assert [e.step for e in acc.Scalars("charts/episodic_return")] == list(range(50, 1001, 50))
