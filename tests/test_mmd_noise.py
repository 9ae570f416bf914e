"""tools/mmd_noise.py: the replay emulation against the buffer it stands for, and the tool end to end on a tiny
snapshot."""

import json

import numpy as np
import pytest
from conftest import run

from tools import mmd_noise


def pool(episodes=60, T=100, seg=10):
    skill = np.repeat(np.arange(episodes * T // seg, dtype=np.float32).reshape(episodes, T // seg, 1), seg, axis=1)
    return {"next_obs": np.zeros((episodes, T, 3), np.float32), "skill": skill, "T": T, "seg_len": seg}


def test_batches_hold_the_same_segment_pairs_of_a_buffer_of_that_size_and_never_merge_segments():
    # A buffer of 20,000 rows in 100-step episodes and 10-step segments: 2,000 segments, so a batch of 64
    # holds 64 * 63 / 2 / 2000 = 1.008 same-segment pairs on average (the pool has only 60 episodes).
    p, rng = pool(), np.random.default_rng(0)
    counts = []
    for _ in range(600):
        ep, step, vseg, info = mmd_noise.draw_rows(p, 20_000, 64, rng)
        real = p["skill"][ep, step, 0]  # a rollout segment's id
        same_v = vseg[:, None] == vseg[None, :]
        same_r = real[:, None] == real[None, :]
        assert (same_v == same_r).all()  # two rows share a rollout segment exactly when they share a virtual one
        assert (step // 10 == (vseg % 11)).all()  # each row keeps its place in its episode
        counts.append((same_v.sum() - 64) // 2)
        assert 0 <= info["same_episode_pairs_kept"] <= info["same_episode_pairs"]
    counts = np.array(counts)
    expected = 64 * 63 / 2 / 2000
    assert abs(counts.mean() - expected) < 4 * counts.std(ddof=1) / np.sqrt(len(counts))


def test_a_pool_too_small_for_the_batch_is_refused():
    with pytest.raises(ValueError, match="--pool-episodes"):
        mmd_noise.draw_rows(pool(episodes=2), 1_000_000, 64, np.random.default_rng(0))


@pytest.mark.slow
def test_the_tool_end_to_end_on_a_tiny_husd_snapshot(tmp_path):
    run("husd_ddpg", tmp_path / "run", env_id="square_a", num_train_frames=600, num_eval_trajectories=2)
    snap = tmp_path / "run" / "snapshot_600.pt"
    out = tmp_path / "out"
    rows = mmd_noise.main(mmd_noise.Args(snapshots=[str(snap)], out=str(out), batches=3, permutations=4,
                                         pool_episodes=60, buffer_frames=600))
    data = json.loads((out / "noise.json").read_text())
    assert data["runs"] == json.loads(json.dumps(rows)) and data["summary"] == mmd_noise.summarise(data["runs"])
    (r,) = rows
    assert r["domain"] == "square_a" and r["frame"] == 600 and r["buffer_frames"] == 600
    inc, hs = r["estimators"]["incomplete"], r["estimators"]["hsic"]
    assert 0 <= inc["zprime_share"] <= 1 and -1 <= inc["reliability_zprime"] <= 1
    assert hs["reliability_zprime"] == 1.0 and inc["std"] > 0 and hs["std"] > 0
    md = (out / "noise.md").read_text()
    assert (f"`python -m tools.mmd_noise --out {out} --batches 3 --permutations 4 --pool-episodes 60 "
            f"--buffer-frames 600 --snapshots {snap}`") in md and "| husd_ddpg | square_a |" in md
    (out / "noise.md").unlink()
    mmd_noise.main(mmd_noise.Args(out=str(out), render=True))  # measures nothing, writes the same page
    assert (out / "noise.md").read_text() == md
    with pytest.raises(ValueError, match="--batches"):
        mmd_noise.main(mmd_noise.Args(snapshots=[str(snap)], out=str(tmp_path / "x"), batches=1))
