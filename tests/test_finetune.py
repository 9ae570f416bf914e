"""Finetuning on URLB against its definition: the skill sweep picks the best candidate, a snapshot is loaded
part by part, the from-scratch control, resume on URLB bit for bit, BeCL's batches, videos, and the one-line
errors of a run that cannot start."""

import copy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import (
    SCRIPTS,
    WALKER_LOG_EVERY,
    WALKER_PRETRAINING,
    assert_same_weights,
    crash_after,
    load,
    run,
    snapshot_weights,
    sweep_flags,
)

import urlb_env
from tools import maze_study

ROOT = Path(__file__).resolve().parents[1]
FT = {"env_id": "walker_stand", "mode": "finetune", "num_eval_episodes": 1, "buffer_size": 8000}


def record_act(monkeypatch, mod):
    """Patch Agent.act to log (explore, skill) of every call; returns the log."""
    log = []
    real = mod.Agent.act

    def act(self, obs, skill, gen, explore_):
        log.append((explore_, np.array(skill)))
        return real(self, obs, skill, gen, explore_)

    monkeypatch.setattr(mod.Agent, "act", act)
    return log


@pytest.mark.slow
@pytest.mark.parametrize("script", ["husd_ddpg", "cic_ddpg", "becl_ddpg", "moss_ddpg"])
def test_skill_sweep_keeps_the_candidate_with_the_best_reward(script, walker_snapshots, tmp_path, monkeypatch):
    """Rewards that depend on the acting skill only: the sweep must fix the skill whose steps scored best."""
    mod = load(script)
    log = record_act(monkeypatch, mod)
    real_step = urlb_env.URLBEnv.step

    def step(self, action):
        obs, _, term, trunc, info = real_step(self, action)
        z = log[-1][1]
        # continuous skills c * ones: best c = 0.6 of linspace(0, 1, 6); one-hot: best index 5 (1.05; the next,
        # index 15, 0.15: no tie for argmax's first-index rule to break); MOSS's half layout: best the control
        # half at c = 0.5 of linspace(0, 1, 3)
        if script == "moss_ddpg":
            reward = -abs(float(z[16:].mean()) - 0.62) - float(z[:16].mean())
        elif script == "becl_ddpg":
            reward = float(z.argmax() == 5) + 0.01 * z.argmax()
        else:
            reward = -abs(float(z.mean()) - 0.62)
        return obs, reward, term, trunc, info

    monkeypatch.setattr(urlb_env.URLBEnv, "step", step)
    skills = 16 if script == "becl_ddpg" else 6
    run(script, tmp_path, snapshot_path=str(walker_snapshots[script]), num_train_frames=skills * 40 + 200,
        eval_every_frames=10**6, **sweep_flags(script, 6, 40), **FT)
    training = [z for explore_, z in log if explore_]
    swept = np.array(training[: skills * 40])
    after = np.array(training[skills * 40:])
    # the paper's candidates c * ones for c in linspace(0, 1, 6) (64-dim skills); BeCL's 16 one-hot skills
    candidates = np.eye(16) if script == "becl_ddpg" else np.linspace(0, 1, 6)[:, None] * np.ones(64)
    if script == "moss_ddpg":  # [c 1, 0] then [0, c 1], c in linspace(0, 1, 3), halves of 16
        c = np.linspace(0, 1, 3)[:, None] * np.ones(16)
        candidates = np.block([[c, np.zeros_like(c)], [np.zeros_like(c), c]])
    np.testing.assert_allclose(swept, np.repeat(candidates, 40, axis=0), atol=1e-7)  # each candidate for its 40 steps
    best = {"becl_ddpg": 5, "moss_ddpg": 4}.get(script, 3)
    assert len(after) == 200 and np.allclose(after, candidates[best], atol=1e-7)
    assert all(np.allclose(z, candidates[best], atol=1e-7) for explore_, z in log if not explore_)  # evaluation too


@pytest.mark.slow
@pytest.mark.parametrize("script", ["apt_ddpg", "husd_ddpg"])
def test_no_sweep_acts_randomly_for_the_seed_frames(script, walker_snapshots, tmp_path, monkeypatch):
    """APT (no skills) and the from-scratch control: uniformly random actions for num_seed_frames, the
    policy afterwards, and no update before then."""
    mod = load(script)
    log = record_act(monkeypatch, mod)
    updates = []
    real_update = mod.Agent.update
    steps = {"n": 0}
    real_step = urlb_env.URLBEnv.step

    def step(self, action):
        steps["n"] += 1
        return real_step(self, action)

    def update(self, *a, **k):
        updates.append(steps["n"])
        return real_update(self, *a, **k)

    monkeypatch.setattr(urlb_env.URLBEnv, "step", step)
    monkeypatch.setattr(mod.Agent, "update", update)
    start = {"snapshot_path": str(walker_snapshots[script])} if script == "apt_ddpg" else {"from_scratch": True}
    run(script, tmp_path, num_train_frames=500, num_seed_frames=300, eval_every_frames=10**6, **start, **FT)
    assert sum(1 for explore_, _ in log if explore_) == 200  # the policy acts only after the 300 random steps
    assert min(updates) == 300 and len(updates) == 101  # steps 300, 302, ..., 500 (every second step)


@pytest.mark.slow
@pytest.mark.parametrize("script", SCRIPTS)
def test_loading_a_snapshot_keeps_actor_and_critic_trunk_and_resets_the_heads(script, walker_snapshots, tmp_path,
                                                                              monkeypatch):
    """The networks as the first update finds them (the run stops there: nothing after it is looked at)."""
    mod = load(script)
    seen = {}

    class FirstUpdate(Exception):
        pass

    def update(self, *a, **k):
        seen.update({n: copy.deepcopy(getattr(self, n).state_dict()) for n in ("actor", "critic", "critic_target")})
        raise FirstUpdate

    monkeypatch.setattr(mod.Agent, "update", update)
    snap = torch.load(walker_snapshots[script], weights_only=False)
    with pytest.raises(FirstUpdate):
        run(script, tmp_path, snapshot_path=str(walker_snapshots[script]), num_train_frames=1000,  # past BeCL's sweep
            eval_every_frames=10**6, **sweep_flags(script, 2, 50), **FT)
    assert all(torch.equal(seen["actor"][k], v) for k, v in snap["actor"].items())
    for k, v in snap["critic"].items():
        if k.startswith("trunk."):
            assert torch.equal(seen["critic"][k], v), k
        else:  # a fresh Q head, weights and biases: weight_init's (zero biases), not the snapshot's trained ones
            assert not torch.equal(seen["critic"][k], v), k
            if k.endswith("bias"):
                assert not seen["critic"][k].any() and v.any(), k
    assert all(torch.equal(seen["critic_target"][k], v) for k, v in seen["critic"].items())  # target = critic


@pytest.mark.slow
@pytest.mark.parametrize("script", SCRIPTS)
def test_snapshot_of_other_dimensions_is_refused(script, walker_snapshots, tmp_path):
    snap = torch.load(walker_snapshots[script], weights_only=False)
    path = tmp_path / "other_dims.pt"
    torch.save({**snap, "obs_dim": snap["obs_dim"] + 1}, path)
    with pytest.raises(ValueError, match="snapshot dims .* do not match walker_stand"):
        run(script, tmp_path / "ft", snapshot_path=str(path), **FT)
    with pytest.raises(ValueError, match="--hidden-dim=64 disagrees with the snapshot's 32"):
        run(script, tmp_path / "ft2", snapshot_path=str(walker_snapshots[script]), **{**FT, "hidden_dim": 64})
    if script == "apt_ddpg":  # the width of its ICM trunk comes from the snapshot too (512 by default)
        with pytest.raises(ValueError, match="--icm-rep-dim=16 disagrees with the snapshot's 512"):
            run(script, tmp_path / "ft3", snapshot_path=str(walker_snapshots[script]), **{**FT, "icm_rep_dim": 16})


@pytest.mark.parametrize("kw,match", [
    ({"from_scratch": True}, "--from-scratch is the finetuning control"),
    ({"from_scratch": True, "snapshot_path": "x.pt", **FT}, "without --snapshot-path"),
    ({"mode": "finetune", "env_id": "walker_run"}, "--snapshot-path PATH .* or --from-scratch"),
])
def test_the_control_refuses_flags_that_contradict_from_scratch(kw, match, tmp_path):
    with pytest.raises(ValueError, match=match):
        run("cic_ddpg", tmp_path, **kw)


@pytest.mark.slow
def test_from_scratch_control_is_the_same_run_from_every_script(tmp_path):
    """The control is URLB's ddpg row: no snapshot, no skill, exp_name ddpg; every script runs it identically."""
    csvs = set()
    for script in SCRIPTS:
        run(script, tmp_path / script, from_scratch=True, num_train_frames=600, eval_every_frames=300,
            **{**FT, "num_seed_frames": 300})
        cfg = (tmp_path / script / "config.json").read_text()
        assert '"exp_name": "ddpg"' in cfg and '"skill_dim": 0' in cfg
        csvs.add((tmp_path / script / "eval.csv").read_text())
    assert len(csvs) == 1 and len(csvs.pop().splitlines()) == 3  # header, frames 300 and 600


def final_weights(monkeypatch, mod):
    """Patch Agent.update to remember the agent; returns a function giving copies of its networks' weights."""
    holder = {}
    real = mod.Agent.update

    def update(self, *a, **k):
        holder["agent"] = self
        return real(self, *a, **k)

    monkeypatch.setattr(mod.Agent, "update", update)
    return lambda: {n: copy.deepcopy(getattr(holder["agent"], n).state_dict()) for n in ("actor", "critic",
                                                                                         "critic_target")}


@pytest.mark.slow
@pytest.mark.parametrize("script", SCRIPTS)
def test_urlb_finetuning_resumes_bit_for_bit(script, walker_snapshots, tmp_path, monkeypatch):
    """Killed twice, resumed twice: mid-sweep (checkpoint at 1000, sweep until 1600), then, in the resumed process,
    after the sweep (checkpoint at 2000, after the evaluation of that frame, before the log of step 2198); the
    second resume ends with the uninterrupted run's eval.csv, scalars.csv and final weights."""
    kw = {**FT, "snapshot_path": str(walker_snapshots[script]), "num_train_frames": 2400, "eval_every_frames": 1000,
          **sweep_flags(script, 4, 100 if script == "becl_ddpg" else 400)}
    mod = load(script)
    weights_now = final_weights(monkeypatch, mod)
    run(script, tmp_path / "full", checkpoint_every=1000, **kw)
    full = weights_now()
    # step calls: training steps + 1000 per evaluation (one episode at 1000, 2000); from 0, killed at step 1300;
    # from the checkpoint at 1000, killed at step 2300
    for calls, ckpt_step in ((2300, 1000), (2300, 2000)):
        undo = crash_after(monkeypatch, urlb_env.URLBEnv, calls)
        with pytest.raises(KeyboardInterrupt):
            run(script, tmp_path / "split", checkpoint_every=1000, resume=ckpt_step > 1000, **kw)
        undo()
        assert torch.load(tmp_path / "split" / "checkpoint.pt", weights_only=False)["step"] == ckpt_step
    run(script, tmp_path / "split", checkpoint_every=1000, resume=True, **kw)
    for f in ("eval.csv", "scalars.csv"):
        assert (tmp_path / "split" / f).read_text() == (tmp_path / "full" / f).read_text(), f
    assert_same_weights(full, weights_now())
    assert "losses/critic_loss,2198," in (tmp_path / "full" / "scalars.csv").read_text()


def scalars_of(csv_text, tags):
    """The rows of a scalars.csv whose tag is in `tags`, in the order of `tags` (maze_study's order)."""
    rows = [line for line in csv_text.splitlines()[1:] if line.split(",")[0] in tags]
    return "\n".join(["tag,step,value", *sorted(rows, key=lambda r: tags.index(r.split(",")[0]))]) + "\n"


@pytest.mark.slow
@pytest.mark.parametrize("script", SCRIPTS)
def test_urlb_pretraining_resumes_bit_for_bit(script, walker_pretraining, tmp_path, monkeypatch):
    """Killed after the checkpoint at 1000 and the log of step 1198 (update 500; losses logged every
    WALKER_LOG_EVERY = 250 updates, so the checkpoint carried the sums of updates 251-401), resumed: the same
    eval.csv, scalars.csv and snapshots as the uninterrupted run (the session's walker_pretraining); scalars.csv
    holds what the TensorBoard events hold."""
    full_dir, full = walker_pretraining[script]
    monkeypatch.setattr(load(script), "LOG_EVERY", WALKER_LOG_EVERY)
    undo = crash_after(monkeypatch, urlb_env.URLBEnv, 2300)  # 1300 training steps and the evaluation at 1000
    with pytest.raises(KeyboardInterrupt):
        run(script, tmp_path / "split", checkpoint_every=1000, **WALKER_PRETRAINING)
    undo()
    assert torch.load(tmp_path / "split" / "checkpoint.pt", weights_only=False)["step"] == 1000
    split = run(script, tmp_path / "split", checkpoint_every=1000, resume=True, **WALKER_PRETRAINING)
    # done.json: the evaluations (an episode of 1000 steps each) take some, not all, of the run's seconds
    for res in (full, split):
        assert 0 < res["eval_time_s"] < res["time_s"]
    for f in ("eval.csv", "scalars.csv"):
        assert (tmp_path / "split" / f).read_text() == (full_dir / f).read_text(), f
    for frame in (1000, 1400):
        assert_same_weights(*(snapshot_weights(d / f"snapshot_{frame}.pt") for d in (full_dir, tmp_path / "split")))
    # scalars.csv: what the events hold (the resumed run's events have the steps logged twice), every tag logged
    tags = list(maze_study.SCALARS)
    for d in (full_dir, tmp_path / "split"):
        text = (d / "scalars.csv").read_text()
        assert scalars_of(text, tags) == maze_study.training_scalars(d)
        logged = {line.split(",")[0] for line in text.splitlines()[1:]}
        assert {"losses/critic_loss", "losses/actor_loss", "charts/batch_reward", "charts/episodic_return"} <= logged
        assert "charts/SPS" not in logged and not any(t.startswith("eval/") for t in logged)
    assert "losses/critic_loss,1198," in (full_dir / "scalars.csv").read_text()


@pytest.mark.slow
def test_becl_contrastive_steps_use_three_fresh_batches_and_the_agent_the_third(tmp_path, monkeypatch):
    """BeCL's update: three replay draws, one contrastive step on each in turn, then the reward and the DDPG step on
    the third draw, and no fourth draw."""
    mod = load("becl_ddpg")
    calls = []  # (what, the observations it got), in call order
    real = {n: getattr(cls, n) for cls, n in ((mod.ReplayBuffer, "sample"), (mod.Agent, "update_representation"),
                                              (mod.Agent, "intrinsic_reward"), (mod.Agent, "update_critic"))}

    def sample(self, n, rng):
        out = real["sample"](self, n, rng)
        calls.append(("sample", torch.as_tensor(out["obs"])))
        return out

    def update_representation(self, b):
        calls.append(("representation", b["obs"]))
        return real["update_representation"](self, b)

    def intrinsic_reward(self, b):
        calls.append(("reward", b["obs"]))
        return real["intrinsic_reward"](self, b)

    def update_critic(self, x, *a):
        calls.append(("critic", x[:, :2]))  # the maze's observation: the first 2 columns of [obs, skill]
        return real["update_critic"](self, x, *a)

    monkeypatch.setattr(mod.ReplayBuffer, "sample", sample)
    for name, fn in (("update_representation", update_representation), ("intrinsic_reward", intrinsic_reward),
                     ("update_critic", update_critic)):
        monkeypatch.setattr(mod.Agent, name, fn)
    run("becl_ddpg", tmp_path, env_id="square_a", num_train_frames=400, num_eval_trajectories=2)
    updates = [calls[i:i + 8] for i in range(0, len(calls), 8)]
    assert len(calls) == 8 * 101 and len(updates) == 101  # steps 200, 202, ..., 400
    for u in updates:
        assert [what for what, _ in u] == ["sample"] * 3 + ["representation"] * 3 + ["reward", "critic"]
        drawn = [obs for _, obs in u[:3]]
        assert all(torch.equal(u[3 + k][1], drawn[k]) for k in range(3))  # one step on each draw, in turn
        assert torch.equal(u[6][1], drawn[2]) and torch.equal(u[7][1], drawn[2])  # reward and DDPG: the third
        assert not torch.equal(drawn[0], drawn[1]) and not torch.equal(drawn[1], drawn[2])


def rendering_works() -> bool:
    try:
        urlb_env.make_env("walker_stand", 0, capture_video=True, video_dir=None).close()
        return True
    except urlb_env.RenderingUnavailable:
        return False


@pytest.mark.slow
def test_capture_video_run_writes_videos(tmp_path):
    if not rendering_works():
        pytest.skip("no offscreen OpenGL here (urlb_env.RenderingUnavailable)")
    run("husd_ddpg", tmp_path, from_scratch=True, num_train_frames=200, eval_every_frames=10**6, capture_video=True,
        **FT)
    gifs = sorted((tmp_path / "videos").glob("walker_stand_episode*.gif"))
    assert len(gifs) == 1 and gifs[0].stat().st_size > 10_000


def test_missing_opengl_is_one_clear_error_before_training(monkeypatch):
    import dm_control.mujoco

    def no_gl(self, *a, **k):
        raise ImportError("Cannot initialize a EGL device display")

    monkeypatch.setattr(dm_control.mujoco.Physics, "render", no_gl)
    with pytest.raises(urlb_env.RenderingUnavailable, match="EGL device display.*libegl1"):
        urlb_env.make_env("walker_stand", 0, capture_video=True)
    urlb_env.make_env("walker_stand", 0).close()  # without videos nothing renders

    def other(self, *a, **k):
        raise ValueError("camera_id 7 out of range")  # not a missing library: not disguised as one

    monkeypatch.setattr(dm_control.mujoco.Physics, "render", other)
    with pytest.raises(ValueError, match="camera_id"):
        urlb_env.make_env("walker_stand", 0, capture_video=True)


@pytest.mark.parametrize("script", SCRIPTS)
def test_networks_larger_than_memory_are_refused_before_allocating(script, tmp_path):
    with pytest.raises(ValueError, match="--hidden-dim 99999999 needs at least .* GiB for its networks"):
        run(script, tmp_path / "r", hidden_dim=99999999)
    assert not (tmp_path / "r").exists()  # refused before the run folder is made


@pytest.mark.slow
@pytest.mark.parametrize("flags", [["--hidden-dim", "99999999"],  # refused by the size check
                                   ["--num-train-frames", str(10**12), "--buffer-size", str(10**12)]])  # numpy fails
def test_impossible_allocation_is_a_one_line_error(flags, tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "cic_ddpg.py"), *flags, "--run-dir", str(tmp_path / "r"),
                          "--no-progress", "--threads", "1"], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert out.returncode == 1
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and ("GiB" in lines[0] or "out of memory" in lines[0])
    assert not (tmp_path / "r").exists() or not any((tmp_path / "r").iterdir())  # nothing half-written


@pytest.mark.slow
@pytest.mark.parametrize("script", ["husd_ddpg", "apt_ddpg", "moss_ddpg", "becl_ddpg"])
def test_skill_pictures_from_a_snapshot(script, walker_snapshots, tmp_path):
    from tools import urlb_skills

    if not rendering_works():
        pytest.skip("no offscreen OpenGL here (urlb_env.RenderingUnavailable)")
    res = urlb_skills.main(urlb_skills.Args(snapshot=str(walker_snapshots[script]), out=str(tmp_path), num_skills=3,
                                            steps=20, columns=3, size=32))
    assert Path(res["png"]).stat().st_size > 5_000 and Path(res["gif"]).stat().st_size > 5_000
    assert res["frames"] == [0, 10, 20]
    z = np.array(res["skills"])
    if script == "apt_ddpg":
        assert z.shape == (3, 0)
    elif script == "becl_ddpg":
        np.testing.assert_array_equal(z, np.eye(16)[:3])  # its first one-hot skills
    elif script == "moss_ddpg":
        assert (z[:, 16:] == 0).all() and (z[:, :16] > 0).all()  # explore halves
    from PIL import Image

    assert Image.open(res["gif"]).n_frames == 11  # every second of the 21 frames
    with pytest.raises(FileNotFoundError, match="no snapshot"):
        urlb_skills.main(urlb_skills.Args(snapshot=str(tmp_path / "nope.pt"), out=str(tmp_path)))
