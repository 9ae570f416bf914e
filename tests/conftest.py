"""Test-wide settings: CPU only (the bit-exact tests must never run silently on CUDA), no W&B, a headless
matplotlib backend; the helpers and the tiny walker snapshots the algorithm tests share."""

import dataclasses
import importlib
import os

os.environ["CUDA_VISIBLE_DEVICES"] = ""  # before torch is imported anywhere
os.environ.setdefault("WANDB_MODE", "disabled")
os.environ.setdefault("MPLBACKEND", "Agg")

import pytest  # noqa: E402

SCRIPTS = ["husd_ddpg", "cic_ddpg", "apt_ddpg", "becl_ddpg", "moss_ddpg"]
TINY = {"batch_size": 32, "hidden_dim": 32, "num_seed_frames": 200, "progress": False, "threads": 1, "cuda": False}


def load(script):
    return importlib.import_module(script)


def run(script, run_dir, **kw):
    """main() of a script with the tiny settings; flags a script does not have (APT has no skill sweep) are
    dropped."""
    mod = load(script)
    flags = {f.name for f in dataclasses.fields(mod.Args) if f.init}
    return mod.main(mod.Args(run_dir=str(run_dir), **{k: v for k, v in {**TINY, **kw}.items() if k in flags}))


@pytest.fixture(scope="session")
def walker_snapshots(tmp_path_factory):
    """A tiny walker pretraining run per script (shared by the finetuning, loading and error tests)."""
    out = {}
    for script in SCRIPTS:
        d = tmp_path_factory.mktemp(f"{script}_walker")
        run(script, d, env_id="walker", num_train_frames=1000, eval_every_frames=1000, num_eval_episodes=1,
            buffer_size=5000)
        out[script] = d / "snapshot_1000.pt"
    return out
