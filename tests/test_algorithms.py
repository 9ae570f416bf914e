"""End-to-end tests of the algorithm scripts on tiny budgets: pretraining on the maze and on walker,
finetuning from the snapshot, every error path, resume equality, NaN handling, and learning."""

import csv
import dataclasses
import json
import math
import os
import time

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from conftest import SCRIPTS, assert_same_weights, crash_after, load, run, snapshot_weights, sweep_flags

import maze_env
import mmd


@pytest.mark.slow
@pytest.mark.parametrize("script", SCRIPTS)
def test_maze_pretraining_end_to_end(script, tmp_path):
    # --cuda asked for where the tests hide CUDA: the run is on the CPU, and config.json says so
    res = run(script, tmp_path, env_id="square_a", num_train_frames=600, num_eval_trajectories=3, cuda=True)
    for f in ("config.json", "trajectories.npz", "skills.png", "metrics.json", "snapshot_600.pt", "done.json",
              "scalars.csv"):
        assert (tmp_path / f).is_file(), f
    assert not (tmp_path / "checkpoint.pt").exists()
    cfg = json.loads((tmp_path / "config.json").read_text())
    for k in ("exp_name", "env_id", "seed", "mode", "snapshot_path", "versions", "git_commit"):
        assert k in cfg
    assert cfg["cuda"] is False
    if os.path.exists("/proc/cpuinfo"):  # Linux: the model name the kernel reports
        with open("/proc/cpuinfo") as f:
            assert cfg["cpu"] and f"model name\t: {cfg['cpu']}" in f.read()
    # the machine in full, in config.json (the process that began the run) and done.json (the one that ended it)
    assert cfg["cpu_info"] == json.loads((tmp_path / "done.json").read_text())["cpu_info"] == load(script).cpu_info()
    assert cfg["exp_name"] == script and cfg["mode"] == "pretrain"
    data = maze_env.load_trajectories(tmp_path / "trajectories.npz")
    assert data["positions"].shape == (10, 3, 51, 2) and data["positions_det"].shape == (10, 1, 51, 2)
    assert maze_env.LAYOUTS["square_a"].contains(data["positions"]).all()
    # the reported coverage is that of the saved sampled trajectories, and more than the start's bin
    assert res["coverage_0.5"] == maze_env.coverage(data["positions"], "square_a", 0.5)
    assert res["coverage_0.5"] > maze_env.coverage(data["positions"][:, :, :1], "square_a", 0.5)
    assert res["chance"] == 0.1
    assert list(tmp_path.glob("events.out.tfevents.*"))


def test_cpu_info_is_what_cpuinfo_and_torch_say(monkeypatch):
    """config.json's and done.json's cpu_info: vendor, family, model, stepping and the speed- or bit-changing
    flags as /proc/cpuinfo's first processor gives them, the threads, torch's code path and MKL version, the
    variables that pin code paths; without /proc/cpuinfo, what `platform` gives."""
    mod = load("husd_ddpg")
    fake = ("processor\t: 0\nvendor_id\t: GenuineIntel\ncpu family\t: 6\nmodel\t\t: 143\nmodel name\t: Some Xeon\n"
            "stepping\t: 8\nflags\t\t: fpu sse4_2 avx avx2 fma avx512f avx512_bf16 amx_bf16 amx_tile\n\n"
            "processor\t: 1\nvendor_id\t: AuthenticAMD\n")
    real = mod.Path.read_text
    monkeypatch.setattr(mod.Path, "read_text", lambda self, *a, **k: fake if str(self) == "/proc/cpuinfo"
                        else real(self, *a, **k))
    monkeypatch.setenv("MKL_CBWR", "COMPATIBLE")
    info = mod.cpu_info()
    assert {k: info[k] for k in ("vendor", "family", "model", "stepping", "model_name", "flags")} == {
        "vendor": "GenuineIntel", "family": "6", "model": "143", "stepping": "8", "model_name": "Some Xeon",
        "flags": ["sse4_2", "avx", "avx2", "fma", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile"]}
    assert info["torch_threads"] == torch.get_num_threads() and info["logical_cpus"] == os.cpu_count()
    assert info["torch"] == torch.__version__ and info["env"]["MKL_CBWR"] == "COMPATIBLE"
    assert info["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    if torch.backends.mkl.is_available():
        assert info["mkl"] and info["mkl"] in torch.__config__.show()

    def no_cpuinfo(self, *a, **k):
        if str(self) == "/proc/cpuinfo":
            raise FileNotFoundError(self)
        return real(self, *a, **k)

    monkeypatch.setattr(mod.Path, "read_text", no_cpuinfo)
    info = mod.cpu_info()
    assert "vendor" not in info and info["platform"] and info["processor"] and info["torch_threads"] >= 1
    json.dumps(info)  # config.json and done.json can hold it


@pytest.mark.slow
@pytest.mark.parametrize("script", SCRIPTS)
def test_walker_finetune_from_snapshot_writes_eval_csv(script, walker_snapshots, tmp_path):
    snap = torch.load(walker_snapshots[script], weights_only=False)
    assert snap["exp_name"] == script and snap["domain"] == "walker" and snap["frame"] == 1000
    run(script, tmp_path, env_id="walker_stand", mode="finetune", snapshot_path=str(walker_snapshots[script]),
        num_train_frames=1000, eval_every_frames=500, num_eval_episodes=1, buffer_size=5000,
        **sweep_flags(script, 4, 50))
    lines = (tmp_path / "eval.csv").read_text().splitlines()
    assert lines[0] == "frame,episode_reward,normalized_score"
    rows = [line.split(",") for line in lines[1:]]
    assert [int(r[0]) for r in rows] == [500, 1000]
    for _, ret, score in rows:
        assert float(score) == pytest.approx(float(ret) / 984, abs=1e-5)  # walker_stand's expert score


@pytest.mark.slow
@pytest.mark.parametrize("script", SCRIPTS)
def test_bad_snapshots_fail_fast_before_any_environment(script, walker_snapshots, tmp_path, monkeypatch):
    mod = load(script)

    def refuse(what):
        def f(*a, **k):
            raise AssertionError(f"{what} before the snapshot was checked")
        return f

    # fast as a count of work, not a wall-clock bound: the checks run in resolve(), so nothing after it may run:
    # no run folder, no seeding or threads, no environment, no networks
    for name, what in (("open_run_dir", "the run folder was opened"), ("seed_everything", "the run was seeded"),
                       ("make_env", "an environment was built"), ("Agent", "the networks were built")):
        monkeypatch.setattr(mod, name, refuse(what))
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(walker_snapshots[script].read_bytes()[:1000])
    other_algo = tmp_path / "other.pt"
    snap = torch.load(walker_snapshots[script], weights_only=False)
    torch.save({**snap, "exp_name": "someone_else"}, other_algo)
    cases = [(tmp_path / "missing.pt", FileNotFoundError, "no snapshot"),
             (corrupt, ValueError, "not a readable snapshot"),
             (other_algo, ValueError, "pretrained by 'someone_else'"),
             (walker_snapshots[script], ValueError, "'walker' domain")]
    for path, err, match in cases:
        env_id = "quadruped_run" if path == walker_snapshots[script] else "walker_run"
        with pytest.raises(err, match=match):
            run(script, tmp_path / "ft", env_id=env_id, mode="finetune", snapshot_path=str(path))
        assert not (tmp_path / "ft").exists()


@pytest.mark.parametrize("script", SCRIPTS)
@pytest.mark.parametrize("kw,err,match", [
    ({"env_id": "square_q"}, ValueError, "allowed: square_a"),
    ({"env_id": "square_a", "mode": "finetune", "snapshot_path": "x.pt"}, ValueError, "no extrinsic reward"),
    ({"env_id": "walker_run", "mode": "finetune"}, ValueError, "needs --snapshot-path"),
    ({"env_id": "walker", "mode": "finetune", "snapshot_path": "x.pt"}, ValueError, "needs a URLB task"),
    ({"batch_size": 0}, ValueError, "--batch-size=0"),
    ({"batch_size": 4}, ValueError, r"--batch-size must be >= 8 for the (kNN|contrastive) "),
])
def test_a_bad_flag_raises_an_error_that_names_it(script, tmp_path, kw, err, match):
    with pytest.raises(err, match=match):
        run(script, tmp_path, **kw)


@pytest.mark.parametrize("script", [s for s in SCRIPTS if s != "becl_ddpg"])  # BeCL's reward has no kNN
def test_knn_k_must_be_below_the_batch_size(script, tmp_path):
    with pytest.raises(ValueError, match=r"--knn-k must be below --batch-size \(32\), got 32"):
        run(script, tmp_path, knn_k=32)


def test_a_flag_the_script_lacks_is_an_error_not_dropped(tmp_path):
    with pytest.raises(TypeError, match=r"apt_ddpg has no flag\(s\) \['num_sweep_skills'\]"):
        run("apt_ddpg", tmp_path, num_sweep_skills=4)  # APT has no skill sweep
    assert not (tmp_path / "config.json").exists()


def test_cuda_is_hidden_from_a_test_that_does_not_ask_for_it():
    assert not torch.cuda.is_available() and os.environ["CUDA_VISIBLE_DEVICES"] == ""


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_a_run_on_cuda_trains_and_writes_finite_weights(tmp_path):
    """The run used the GPU, not a silent fall-back to the CPU: config.json's `cuda` is the device used (not the
    flag), and the snapshot's weights, saved from the device they trained on, load back onto CUDA."""
    run("husd_ddpg", tmp_path, num_train_frames=600, num_eval_trajectories=2, cuda=True)
    assert json.loads((tmp_path / "config.json").read_text())["cuda"] is True
    snap = torch.load(tmp_path / "snapshot_600.pt", weights_only=False)
    weights = [v for part in ("actor", "critic", "cic") for v in snap[part].values()]
    assert {v.device.type for v in weights} == {"cuda"}
    assert all(torch.isfinite(v).all() for v in weights)


def wandb_history(run_file):
    """({(tag, step): value} of the history records, whether the run's exit record is there) of an offline W&B run
    file (a LevelDB-style log of 32 KiB blocks, 7-byte record headers, holding wandb_internal_pb2.Record messages),
    read without W&B's servers."""
    import struct

    from wandb.proto import wandb_internal_pb2

    raw = run_file.read_bytes()
    assert raw[:4] == b":W&B", raw[:7]
    pos, parts, records = 7, b"", []
    while pos + 7 <= len(raw):
        left = 32768 - pos % 32768
        _, length, kind = struct.unpack("<IHB", raw[pos:pos + 7]) if left >= 7 else (0, 0, 0)
        if left < 7 or (length, kind) == (0, 0):  # the rest of a block is padding
            pos += left
            continue
        data, pos = raw[pos + 7:pos + 7 + length], pos + 7 + length
        parts = data if kind in (1, 2) else parts + data  # 1 full, 2 first, 3 middle, 4 last
        if kind in (1, 4):
            records.append(parts)
    out = {}
    kinds = set()
    for data in records:
        rec = wandb_internal_pb2.Record()
        rec.ParseFromString(data)
        kinds.add(rec.WhichOneof("record_type"))
        if rec.WhichOneof("record_type") == "history":
            items = {it.key or "/".join(it.nested_key): json.loads(it.value_json) for it in rec.history.item}
            out.update({(k, items["global_step"]): v for k, v in items.items() if "/" in k})
    return out, "exit" in kinds


@pytest.mark.slow
def test_track_writes_an_offline_wandb_run_with_the_logged_metrics(tmp_path, monkeypatch):
    """--track: a run in W&B's offline mode writes its W&B run, holding every scalar the run logged (scalars.csv)
    at the same step and value, and ends it when the run ends."""
    import wandb

    for var, value in {"WANDB_MODE": "offline", "WANDB_SILENT": "true", "WANDB_CONFIG_DIR": tmp_path / "cfg",
                       "WANDB_CACHE_DIR": tmp_path / "cache", "WANDB_DATA_DIR": tmp_path / "data"}.items():
        monkeypatch.setenv(var, str(value))
    d = tmp_path / "run"
    run("cic_ddpg", d, env_id="square_a", num_train_frames=2200, num_eval_trajectories=2, track=True)
    assert wandb.run is None  # finished with the run
    (run_file,) = d.glob("wandb/offline-run-*/run-square_a__cic_ddpg__1__pretrain.wandb")
    wandb.teardown()  # W&B's service process writes the file after finish() returns; its shutdown flushes it
    deadline = time.monotonic() + 60
    history, ended = wandb_history(run_file)
    while not ended and time.monotonic() < deadline:  # on a loaded machine the last records may still be on the way
        time.sleep(1)
        history, ended = wandb_history(run_file)
    assert ended, "the W&B run file has no exit record: the run was not ended"
    with (d / "scalars.csv").open() as f:
        logged = {(r["tag"], int(r["step"])): float(r["value"]) for r in csv.DictReader(f)}
    assert {tag for tag, _ in logged} >= {"charts/episodic_return", "losses/critic_loss", "losses/cpc_loss",
                                          "charts/r_entropy"}  # episodes and one log of the updates' means
    missing = sorted(set(logged) - set(history))
    assert not missing, missing
    off = {k: (v, history[k]) for k, v in logged.items() if not math.isclose(v, history[k], rel_tol=1e-5, abs_tol=1e-6)}
    assert not off, off


@pytest.mark.parametrize("script", SCRIPTS)
def test_existing_run_folder_is_never_overwritten(script, tmp_path):
    (tmp_path / "notes.txt").write_text("my results")
    with pytest.raises(FileExistsError, match="--resume"):
        run(script, tmp_path, num_train_frames=300)
    assert (tmp_path / "notes.txt").read_text() == "my results"


@pytest.mark.slow
@pytest.mark.parametrize("script", SCRIPTS)
def test_resume_reproduces_the_uninterrupted_run(script, tmp_path, monkeypatch):
    kw = {"env_id": "square_a", "num_train_frames": 1000, "num_eval_trajectories": 2, "seed": 3}
    run(script, tmp_path / "full", **kw)

    undo = crash_after(monkeypatch, maze_env.MazeEnv, 780)
    with pytest.raises(KeyboardInterrupt):
        run(script, tmp_path / "split", checkpoint_every=300, **kw)
    undo()
    ckpt = torch.load(tmp_path / "split" / "checkpoint.pt", weights_only=False)
    assert ckpt["step"] == 600  # checkpoints at 300 and 600 frames (episode ends), the crash at 780
    # a checkpoint written before a flag existed reads that flag as its default: missing "seed" means 0, not 3
    path = tmp_path / "split" / "checkpoint.pt"
    seed = ckpt["args"].pop("seed")
    torch.save(ckpt, path)
    with pytest.raises(ValueError, match=r"--resume: --seed \(1 there, 3 here\) differ"):
        run(script, tmp_path / "split", checkpoint_every=300, resume=True, **kw)
    ckpt["args"]["seed"] = seed
    del ckpt["args"]["stddev"]  # left at its default by this run, so the resume goes on
    torch.save(ckpt, path)
    cfg_path = tmp_path / "split" / "config.json"
    began = json.loads(cfg_path.read_text())
    cfg_path.write_text(json.dumps({**began, "git_commit": "0" * 40, "cpu": "another CPU"}))  # as if begun elsewhere
    res = run(script, tmp_path / "split", checkpoint_every=300, resume=True, **kw)
    # config.json keeps the commit and CPU that began the run and lists the commit, frame and CPU of each resume
    cfg = json.loads(cfg_path.read_text())
    assert cfg["git_commit"] == "0" * 40 and cfg["cpu"] == "another CPU"
    assert cfg["resumed_at"] == [{"frame": 600, "git_commit": began["git_commit"], "cpu": began["cpu"],
                                  "cpu_info": began["cpu_info"]}]
    # the run's time adds the first process's share (up to its last checkpoint) to the resumed one's
    assert ckpt["elapsed_s"] > 0 and res["time_s"] == pytest.approx(ckpt["elapsed_s"] + res["time_s_this_process"])
    assert_same_weights(snapshot_weights(tmp_path / "full" / "snapshot_1000.pt"),
                        snapshot_weights(tmp_path / "split" / "snapshot_1000.pt"))
    assert (tmp_path / "split" / "scalars.csv").read_text() == (tmp_path / "full" / "scalars.csv").read_text()
    # a finished run resumed again does nothing
    assert run(script, tmp_path / "split", checkpoint_every=300, resume=True, **kw)["frames"] == 1000


@pytest.mark.slow
@pytest.mark.parametrize("script", SCRIPTS)
def test_nan_stops_the_run_and_keeps_the_checkpoint(script, tmp_path, monkeypatch):
    mod = load(script)
    real = mod.Agent.update
    state = {"n": 0}

    def poisoned(self, *a, **k):
        m = real(self, *a, **k)
        state["n"] += 1
        if state["n"] > 150:
            m["losses/critic_loss"] = m["losses/critic_loss"] * float("nan")
        return m

    monkeypatch.setattr(mod.Agent, "update", poisoned)
    with pytest.raises(FloatingPointError, match="critic_loss"):
        run(script, tmp_path, num_train_frames=1000, checkpoint_every=300, num_eval_trajectories=2)
    assert (tmp_path / "checkpoint.pt").is_file() and not (tmp_path / "done.json").exists()
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=False)["step"] == 300


def test_husd_reward_has_no_gradient_and_prefers_skill_dependent_states():
    import husd_ddpg as H

    args, _ = H.resolve(H.Args(mmd_space="raw", hidden_dim=32, batch_size=256))
    agent = H.Agent(args, 2, 2, torch.device("cpu"))
    g = torch.Generator().manual_seed(0)
    skill = torch.eye(10)[torch.randint(0, 10, (256,), generator=g)]
    indep = skill[torch.randperm(256, generator=g)]
    obs = torch.randn(256, 2, generator=g)
    dependent = skill @ torch.randn(10, 2, generator=g) * 0.5 + 0.02 * torch.randn(256, 2, generator=g)
    batch = {"obs": obs, "skill": skill, "indep_skill": indep}
    r_dep, m_dep = agent.intrinsic_reward({**batch, "next_obs": dependent})
    _, m_ind = agent.intrinsic_reward({**batch, "next_obs": torch.randn(256, 2, generator=g) * 0.5})
    assert not r_dep.requires_grad and r_dep.shape == (256, 1)
    assert m_dep["charts/r_mmd"] > m_ind["charts/r_mmd"] + 0.01


@pytest.mark.slow
def test_short_maze_run_learns_separable_skills(tmp_path):
    """~1 minute: HUSD's skills on square_a are far above chance (0.1) after 12k frames."""
    res = load("husd_ddpg").main(load("husd_ddpg").Args(run_dir=str(tmp_path), num_train_frames=12_000,
                                                        progress=False, seed=0))
    assert res["final_state_accuracy"] >= 0.5 and res["coverage_0.5"] > 0.3
    assert res["trajectory_accuracy"] >= 2 * res["chance"]


@pytest.mark.parametrize("script", ["husd_ddpg", "cic_ddpg"])
def test_cpc_loss_matches_brute_force_infonce(script):
    mod = load(script)
    g = torch.Generator().manual_seed(1)
    q, k = torch.randn(6, 4, generator=g, dtype=torch.float64), torch.randn(6, 4, generator=g, dtype=torch.float64)
    qn, kn = q / q.norm(dim=1, keepdim=True), k / k.norm(dim=1, keepdim=True)
    ref = 0.0
    for i in range(6):
        logits = [float(qn[i] @ kn[j]) / 0.5 for j in range(6)]
        ref += -(logits[i] - np.log(np.sum(np.exp(logits))))
    assert float(mod.cpc_loss(q, k, 0.5)) == pytest.approx(ref / 6, abs=1e-10)


def test_cic_reward_matches_its_definition_and_husd_at_lambda_0():
    """CIC's reward: for each g(s'_i), the 16 nearest g(s'_j) of the batch (itself included), divided by the
    running variance of those distances, minus 5e-4, floored at 0, averaged, log1p; HUSD at lambda 0 gives it."""
    import cic_ddpg
    import husd_ddpg

    torch.manual_seed(0)
    a_h, _ = husd_ddpg.resolve(husd_ddpg.Args(hidden_dim=32, batch_size=64, mmd_lambda=0.0))
    agent_h = husd_ddpg.Agent(a_h, 2, 2, torch.device("cpu"))
    a_c, _ = cic_ddpg.resolve(cic_ddpg.Args(hidden_dim=32, batch_size=64))
    agent_c = cic_ddpg.Agent(a_c, 2, 2, torch.device("cpu"))
    agent_c.cic.load_state_dict(agent_h.cic.state_dict())
    g = torch.Generator().manual_seed(2)
    skill = torch.eye(10)[torch.randint(0, 10, (64,), generator=g)]
    b = {"obs": torch.randn(64, 2, generator=g), "next_obs": torch.randn(64, 2, generator=g), "skill": skill,
         "indep_skill": skill.flip(0)}
    r_c = agent_c.intrinsic_reward(b)[0].squeeze(1).numpy()
    with torch.no_grad():
        gn = agent_c.cic.state_net(b["next_obs"]).double()
    d = np.array([sorted(float((gn[i] - gn[j]).norm()) for j in range(64))[:16] for i in range(64)])
    ref = np.log1p(np.maximum(d / d.var() - 5e-4, 0).mean(1))  # running variance after one batch (count 1e-4)
    np.testing.assert_allclose(r_c, ref, rtol=1e-3, atol=1e-5)
    torch.testing.assert_close(agent_h.intrinsic_reward(b)[0].squeeze(1).numpy(), r_c)


def test_husd_intrinsic_reward_scale_multiplies_the_whole_reward():
    import husd_ddpg

    g = torch.Generator().manual_seed(3)
    skill = torch.eye(10)[torch.randint(0, 10, (64,), generator=g)]
    b = {"obs": torch.randn(64, 2, generator=g), "next_obs": torch.randn(64, 2, generator=g), "skill": skill,
         "indep_skill": skill.flip(0)}
    rewards = {}
    for scale in (1.0, 0.0015):
        torch.manual_seed(0)
        args, _ = husd_ddpg.resolve(husd_ddpg.Args(hidden_dim=32, batch_size=64, mmd_lambda=1e4,
                                                   intrinsic_reward_scale=scale))
        rewards[scale], m = husd_ddpg.Agent(args, 2, 2, torch.device("cpu")).intrinsic_reward(b)
        assert float(m["charts/r_mmd"]) != 0  # both terms are in the reward
    torch.testing.assert_close(rewards[0.0015], 0.0015 * rewards[1.0])
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="--intrinsic-reward-scale must be finite and > 0"):
            husd_ddpg.resolve(husd_ddpg.Args(intrinsic_reward_scale=bad))


def test_husd_hsic_estimator_is_the_hsic_reward_of_the_batch_and_ignores_z_prime():
    import husd_ddpg

    g = torch.Generator().manual_seed(4)
    skill = torch.eye(10)[torch.randint(0, 10, (64,), generator=g)]
    b = {"obs": torch.randn(64, 2, generator=g), "next_obs": torch.randn(64, 2, generator=g), "skill": skill,
         "indep_skill": skill.flip(0)}
    torch.manual_seed(0)
    args, _ = husd_ddpg.resolve(husd_ddpg.Args(hidden_dim=32, batch_size=64, mmd_estimator="hsic"))
    agent = husd_ddpg.Agent(args, 2, 2, torch.device("cpu"))
    _, m = agent.intrinsic_reward(b)
    _, m2 = agent.intrinsic_reward({**b, "indep_skill": skill})  # z' changes, the reward does not
    with torch.no_grad():
        feat = F.normalize(agent.cic.state_net(b["next_obs"]), dim=1)
    ref = mmd.skill_hsic_reward(feat, skill * husd_ddpg.raw_skill_scale(args), agent.bandwidths)
    torch.testing.assert_close(m["charts/r_mmd"], ref.mean())
    torch.testing.assert_close(m2["charts/r_mmd"], m["charts/r_mmd"], atol=0, rtol=0)
    torch.testing.assert_close(m["charts/lambda_r_mmd_std"], args.mmd_lambda * ref.std())


def test_apt_icm_loss_and_entropy_reward_against_brute_force():
    import apt_ddpg

    args, _ = apt_ddpg.resolve(apt_ddpg.Args(hidden_dim=16, icm_rep_dim=8, batch_size=20))
    agent = apt_ddpg.Agent(args, 3, 2, torch.device("cpu"))
    g = torch.Generator().manual_seed(4)
    b = {"obs": torch.randn(20, 3, generator=g), "next_obs": torch.randn(20, 3, generator=g),
         "action": torch.rand(20, 2, generator=g) * 2 - 1, "skill": torch.zeros(20, 0)}
    with torch.no_grad():
        rep, next_rep_hat, action_hat = agent.icm(b["obs"], b["action"], b["next_obs"])
        fwd = np.mean([float(((rep[i] - next_rep_hat[i]) ** 2).sum().sqrt()) for i in range(20)])
        inv = np.mean([float(((b["action"][i] - action_hat[i]) ** 2).sum().sqrt()) for i in range(20)])
        assert float(apt_ddpg.icm_loss(rep, next_rep_hat, b["action"], action_hat)) == pytest.approx(fwd + inv, 1e-6)
        r, _ = agent.intrinsic_reward(b)
        first = agent.icm.trunk(b["obs"])  # URLB's get_rep(obs, action): the trunk of obs, not of next_obs
        ref, ref_next = [], []
        for i in range(20):  # k = 12 nearest (self included), no normalisation, no clip
            d = sorted(float(((first[i] - first[j]) ** 2).sum().sqrt()) for j in range(20))[:12]
            ref.append(np.log1p(np.mean(d)))
            d = sorted(float(((rep[i] - rep[j]) ** 2).sum().sqrt()) for j in range(20))[:12]
            ref_next.append(np.log1p(np.mean(d)))
    np.testing.assert_allclose(r.squeeze(1).numpy(), ref, atol=1e-5)
    assert np.abs(r.squeeze(1).numpy() - ref_next).max() > 1e-3  # the two inputs are told apart
    assert args.knn_k == 12 and not args.knn_rms and args.skill_dim == 0


def becl_loss_ref(feats, labels, temperature=0.5):
    """BeCL's compute_info_nce_loss, one row at a time: logits of the other samples, shifted by their maximum;
    the positive is the first other sample of the same skill, or else the first other sample."""
    out = []
    for i in range(len(labels)):
        others = [j for j in range(len(labels)) if j != i]
        logits = [float(feats[i] @ feats[j]) / temperature for j in others]
        sim = [math.exp(v - max(logits)) for v in logits]
        same = [k for k, j in enumerate(others) if labels[j] == labels[i]]
        pos = sim[same[0]] if same else sim[0]
        out.append(-math.log(pos / (sum(sim) + 1e-6) + 1e-6))
    return out


def test_becl_loss_and_reward_against_brute_force():
    import becl_ddpg

    g = torch.Generator().manual_seed(5)
    feats = torch.nn.functional.normalize(torch.randn(8, 3, generator=g, dtype=torch.float64), dim=1)
    labels = [4, 1, 0, 2, 1, 0, 0, 3]  # skills 4, 2 and 3 have no other sample (row 0's positive is sample 1)
    got = becl_ddpg.becl_loss(feats, torch.eye(5, dtype=torch.float64)[labels], 0.5)
    np.testing.assert_allclose(got.numpy(), becl_loss_ref(feats, labels), rtol=1e-12)
    args, _ = becl_ddpg.resolve(becl_ddpg.Args(hidden_dim=16, batch_size=16))
    agent = becl_ddpg.Agent(args, 2, 2, torch.device("cpu"))
    labels = torch.randint(0, 10, (16,), generator=g)
    b = {"next_obs": torch.randn(16, 2, generator=g), "skill": torch.eye(10)[labels]}
    r, _ = agent.intrinsic_reward(b)
    with torch.no_grad():  # the reward of the network's features: exp(-loss_i), loss from the loop above
        h = agent.becl.embed(b["next_obs"])
        feats = torch.nn.functional.normalize(agent.becl.project(h), dim=1).double()
    np.testing.assert_allclose(r.squeeze(1).numpy(), np.exp(-np.array(becl_loss_ref(feats, labels.tolist()))),
                               rtol=1e-4)
    assert ((r > 0) & (r <= 1 + 1e-6)).all() and args.skill_dim == 10 and args.sweep_steps_per_skill == 400


@pytest.mark.parametrize("script", SCRIPTS)
def test_replay_nstep_sampling_stays_inside_episodes_and_wraps(script):
    mod = load(script)
    rb = mod.ReplayBuffer(capacity=53, obs_dim=1, act_dim=1, skill_dim=1, nstep=3, gamma=0.5)
    t_global = 0
    for ep in range(4):  # 4 episodes of 20 steps = 84 rows: the buffer wraps around
        for t in range(20):
            rb.add(np.array([t_global]), np.array([t]), float(t), np.array([ep]), t == 0)
            t_global += 1
        rb.add(np.array([t_global]), None, 0.0, np.array([ep]), False)
        t_global += 1
        assert rb.num_valid() == int(rb.valid[: rb.size].sum())
    b = rb.sample(500, np.random.default_rng(0))
    obs, nxt, act = b["obs"][:, 0], b["next_obs"][:, 0], b["action"][:, 0]
    assert (nxt - obs == 3).all()  # next_obs is 3 steps later, never across an episode boundary
    # brute force: the buffer holds the last 53 of the 84 rows (global rows 31..83); episode e's rows are
    # 21e .. 21e + 20 (its final observation last); a start t is valid if t + 3 <= 20 and the row is held
    held = set(range(84 - 53, 84))
    valid = {21 * e + t for e in range(4) for t in range(18) if 21 * e + t in held}
    assert rb.num_valid() == len(valid) == 8 + 18 + 18
    assert set(obs.astype(int)) == valid  # 500 draws reach every valid start, and only those
    assert (b["skill"][:, 0] >= 1).all()
    np.testing.assert_allclose(b["reward"][:, 0], act + 0.5 * (act + 1) + 0.25 * (act + 2))  # r_t = t
    assert (b["discount"] == 0.125).all() and b["indep_skill"].shape == (500, 1)


@pytest.mark.slow
def test_husd_without_its_mmd_term_is_cic(tmp_path):
    """HUSD at lambda = 0 must reproduce CIC exactly (the maze study saw it at the full budget): the
    scripts differ by the MMD reward and by nothing that touches the computation or the random streams."""
    kw = {"env_id": "square_a", "num_train_frames": 1000, "num_eval_trajectories": 2, "seed": 4}
    run("cic_ddpg", tmp_path / "cic", **kw)
    run("husd_ddpg", tmp_path / "husd", mmd_lambda=0.0, **kw)
    a = np.load(tmp_path / "cic" / "trajectories.npz")["positions"]
    b = np.load(tmp_path / "husd" / "trajectories.npz")["positions"]
    np.testing.assert_array_equal(a, b)
    assert_same_weights(*(snapshot_weights(tmp_path / d / "snapshot_1000.pt", ("actor", "critic", "cic"))
                          for d in ("cic", "husd")))
    run("husd_ddpg", tmp_path / "husd15", mmd_lambda=15.0, **kw)  # the MMD term does change the run
    assert not np.array_equal(a, np.load(tmp_path / "husd15" / "trajectories.npz")["positions"])


@pytest.mark.parametrize("script", SCRIPTS)
def test_actor_gradient_passes_straight_through_the_action_clamp(script):
    """URLB's TruncatedNormal: a sample mu + noise beyond [-1, 1] is clamped in value only, so the actor's
    gradient is dQ/da at the clamped action, passed to mu unchanged. Reference: that gradient computed by
    hand from the same noise, with the clamp applied to a detached copy."""
    import copy

    mod = load(script)
    args, _ = mod.resolve(mod.Args(env_id="square_a", hidden_dim=16, batch_size=64))
    torch.manual_seed(0)
    agent = mod.Agent(args, 3, 2, torch.device("cpu"))
    with torch.no_grad():
        agent.actor.policy[-1].weight.mul_(30.0)  # a saturated policy: most samples fall outside [-1, 1]
    g = torch.Generator().manual_seed(1)
    x = torch.randn(64, 3 + args.skill_dim, generator=g)
    actor0 = copy.deepcopy(agent.actor)
    gen = torch.Generator().manual_seed(7)
    agent.update_actor(x, gen)
    got = [p.grad.clone() for p in agent.actor.parameters()]

    gen_ref = torch.Generator().manual_seed(7)
    mu = actor0(x)
    noise = (torch.randn(mu.shape, generator=gen_ref) * args.stddev).clamp(-args.stddev_clip, args.stddev_clip)
    raw = (mu + noise).detach()
    saturated = (raw.abs() > 1).float().mean()
    assert saturated > 0.3  # the case the fix is about
    a = raw.clamp(-1 + 1e-6, 1 - 1e-6).requires_grad_(True)
    dq_da = torch.autograd.grad(-torch.min(*agent.critic(x, a)).mean(), a)[0]
    ref = torch.autograd.grad((mu * dq_da).sum(), list(actor0.parameters()), retain_graph=True)
    for gr, rf in zip(got, ref, strict=True):
        torch.testing.assert_close(gr, rf, rtol=1e-4, atol=1e-6)
    # a hard clamp would give a different gradient (zero through every saturated sample)
    hard = torch.autograd.grad(-torch.min(*agent.critic(x, (mu + noise).clamp(-1, 1))).mean(),
                               list(actor0.parameters()))
    assert not torch.allclose(hard[-1], ref[-1], rtol=1e-3)


def test_moss_skill_layout_and_mode_schedule():
    import moss_ddpg as M

    rng = np.random.default_rng(0)
    a_urlb, _ = M.resolve(M.Args(env_id="walker"))
    a_maze, _ = M.resolve(M.Args(env_id="square_a"))
    assert (a_urlb.skill_dim, a_maze.skill_dim) == (32, 20)
    for _ in range(20):
        e, c = M.sample_skill(a_urlb, rng), M.sample_skill(a_urlb, rng, control=True)
        assert (e[16:] == 0).all() and (e[:16] > 0).all() and (e[:16] < 1).all()
        assert (c[:16] == 0).all() and (c[16:] > 0).all()
        e, c = M.sample_skill(a_maze, rng), M.sample_skill(a_maze, rng, control=True)
        assert e[:10].sum() == 1 and e[10:].sum() == 0 and c[:10].sum() == 0 and c[10:].sum() == 1
    # MOSS's schedule: T // partitions steps per part, explore first
    assert [M.is_control(a_urlb, t, 1000) for t in (0, 499, 500, 999)] == [False, False, True, True]
    assert [M.is_control(a_maze, t, 50) for t in (0, 24, 25, 49)] == [False, False, True, True]
    a4 = dataclasses.replace(a_maze, partitions=4.0)
    assert [M.is_control(a4, t, 50) for t in (0, 12, 24, 36, 48)] == [False, True, False, True, False]
    with pytest.raises(ValueError, match="--skill-dim must be even"):
        M.resolve(M.Args(env_id="walker", skill_dim=31))
    with pytest.raises(ValueError, match="--partitions must be >= 1"):
        M.resolve(M.Args(env_id="walker", partitions=0.5))


def test_moss_reward_is_signed_particle_entropy_of_obs_against_next_obs():
    """Explore rows get +H, control rows -H; H for row i: the 16 nearest g(s'_j) of g(s_i) over the whole batch,
    (d - running mean) / running variance, minus 5e-4, floored at 0, averaged, log1p."""
    import moss_ddpg as M

    args, _ = M.resolve(M.Args(env_id="walker", hidden_dim=16, batch_size=40))
    torch.manual_seed(0)
    agent = M.Agent(args, 3, 2, torch.device("cpu"))
    rng = np.random.default_rng(1)
    control = rng.random(40) < 0.5
    skill = torch.as_tensor(np.stack([M.sample_skill(args, rng, control=bool(c)) for c in control]))
    g = torch.Generator().manual_seed(2)
    b = {"obs": torch.randn(40, 3, generator=g), "next_obs": torch.randn(40, 3, generator=g), "skill": skill}
    r, m = agent.intrinsic_reward(b)
    with torch.no_grad():
        src, tgt = agent.cic.state_net(b["obs"]).double(), agent.cic.state_net(b["next_obs"]).double()
    d = np.array([sorted(float((src[i] - tgt[j]).norm()) for j in range(40))[:16] for i in range(40)])
    mean, var = d.mean(), d.var()  # the running statistics after their first batch (count starts at 1e-4)
    h = np.log1p(np.maximum((d - mean) / var - 5e-4, 0).mean(1))
    np.testing.assert_allclose(r.squeeze(1).numpy(), np.where(control, -h, h), rtol=1e-3, atol=1e-4)
    assert float(m["charts/control_fraction"]) == pytest.approx(control.mean())
    assert (r.squeeze(1).numpy()[control] <= 0).all() and (r.squeeze(1).numpy()[~control] >= 0).all()


@pytest.mark.slow
def test_moss_run_switches_to_the_control_half_mid_episode(tmp_path, monkeypatch):
    import moss_ddpg as M

    seen = []
    real = M.Agent.act

    def act(self, obs, skill, gen, explore_):
        seen.append(np.array(skill))
        return real(self, obs, skill, gen, explore_)

    monkeypatch.setattr(M.Agent, "act", act)
    run("moss_ddpg", tmp_path, env_id="square_a", num_train_frames=300, num_seed_frames=0, num_eval_trajectories=2)
    z = np.array(seen[:300]).reshape(6, 50, 20)  # 6 episodes of 50 steps
    assert (z[:, :25, 10:] == 0).all() and (z[:, :25, :10].sum(2) == 1).all()  # explore: the first half
    assert (z[:, 25:, :10] == 0).all() and (z[:, 25:, 10:].sum(2) == 1).all()  # control: the second half
    assert (z[:, :25] == z[:, :1]).all() and (z[:, 25:] == z[:, 25:26]).all()  # one skill per part

