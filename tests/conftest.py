"""Test-wide settings: no CUDA for a test that does not ask for it (the bit-exact tests must never run silently
on a GPU), no W&B, a headless matplotlib backend; the helpers and the tiny walker snapshots the algorithm tests
share."""

import dataclasses
import importlib
import os

os.environ.setdefault("WANDB_MODE", "disabled")
os.environ.setdefault("MPLBACKEND", "Agg")

import pytest  # noqa: E402
import torch  # noqa: E402

SCRIPTS = ["husd_ddpg", "cic_ddpg", "apt_ddpg", "becl_ddpg", "moss_ddpg"]
TINY = {"batch_size": 32, "hidden_dim": 32, "num_seed_frames": 200, "progress": False, "threads": 1, "cuda": False}


def pytest_configure(config):
    config.addinivalue_line("markers", "cuda: sees the GPU (every other test runs with CUDA hidden); skipped without")


@pytest.fixture(autouse=True)
def cuda_hidden_unless_asked(request, monkeypatch):
    """A test not marked `cuda` sees no GPU, in this process (torch.cuda.is_available) and in the processes it
    starts (CUDA_VISIBLE_DEVICES)."""
    if request.node.get_closest_marker("cuda") is None:
        monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "")
        monkeypatch.setattr(torch.cuda, "is_available", lambda: False)


def load(script):
    return importlib.import_module(script)


def run(script, run_dir, **kw):
    """main() of a script with the tiny settings. A flag the script does not have is an error, so that a renamed
    flag cannot leave a test testing nothing; pass script-specific flags only to the scripts that have them."""
    mod = load(script)
    flags = {f.name for f in dataclasses.fields(mod.Args) if f.init}
    unknown = sorted(set(kw) - flags)
    if unknown:
        raise TypeError(f"{script} has no flag(s) {unknown}")
    return mod.main(mod.Args(run_dir=str(run_dir), **{**TINY, **kw}))


def sweep_flags(script, skills, steps):
    """The flags of a short finetuning sweep of `skills` candidates, `steps` steps each: BeCL sweeps its one-hot
    skills (only the steps are set), APT has no sweep."""
    return {"apt_ddpg": {}, "becl_ddpg": {"sweep_steps_per_skill": steps}}.get(
        script, {"num_sweep_skills": skills, "sweep_steps_per_skill": steps})


def crash_after(monkeypatch, env_class, calls):
    """Make the calls-th `env_class.step` (training and evaluation steps together) raise KeyboardInterrupt, as a
    kill would; returns a function that puts the real step back."""
    real = env_class.step
    n = {"k": 0}

    def step(self, action):
        n["k"] += 1
        if n["k"] == calls:
            raise KeyboardInterrupt("killed")
        return real(self, action)

    monkeypatch.setattr(env_class, "step", step)
    return lambda: monkeypatch.setattr(env_class, "step", real)


def snapshot_weights(path, parts=("actor", "critic")):
    """{part: state dict} of a snapshot file."""
    snap = torch.load(path, weights_only=False)
    return {part: snap[part] for part in parts}


def assert_same_weights(a, b):
    """Two {part: state dict} hold the same tensors, bit for bit."""
    assert a.keys() == b.keys()
    for part, sd in a.items():
        assert sd.keys() == b[part].keys(), part
        differ = [k for k in sd if not torch.equal(sd[k], b[part][k])]
        assert not differ, f"{part}: {differ} differ"


# The tiny walker pretraining every script runs once per session: evaluations at 1000 and 1400 (the end), a
# snapshot at 1000 (what the finetuning tests load) and the final one at 1400. Its losses are logged every
# WALKER_LOG_EVERY updates instead of the scripts' LOG_EVERY (1000), so that the resume test's kill after the
# checkpoint at 1000 falls after a log (update 500, step 1198) whose sums the checkpoint carried half-way.
WALKER_PRETRAINING = {"env_id": "walker", "num_train_frames": 1400, "eval_every_frames": 1000, "num_eval_episodes": 1,
                      "buffer_size": 5000, "snapshot_frames": (1000,)}
WALKER_LOG_EVERY = 250


class WalkerPretraining(dict):
    """script -> (run folder, done.json) of its WALKER_PRETRAINING run, made the first time it is asked for."""

    def __init__(self, tmp_path_factory):
        super().__init__()
        self.tmp_path_factory = tmp_path_factory

    def __missing__(self, script):
        d = self.tmp_path_factory.mktemp(f"{script}_walker")
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(load(script), "LOG_EVERY", WALKER_LOG_EVERY)
            self[script] = d, run(script, d, **WALKER_PRETRAINING)
        return self[script]


@pytest.fixture(scope="session")
def walker_pretraining_runs(tmp_path_factory):
    return WalkerPretraining(tmp_path_factory)


@pytest.fixture
def walker_pretraining(request, walker_pretraining_runs):
    """script -> (run folder, done.json) of the tiny walker pretraining of each script, one per session (shared by
    the pretraining resume test, which must not write into it, and walker_snapshots). The runs a test needs (its
    `script` parameter's, or all) are made before the test starts, so that they never see what it patches."""
    params = getattr(request.node, "callspec", None)
    script = params.params.get("script") if params else None
    for s in [script] if script in SCRIPTS else SCRIPTS:
        walker_pretraining_runs[s]
    return walker_pretraining_runs


@pytest.fixture
def walker_snapshots(walker_pretraining):
    """script -> the snapshot at frame 1000 of its tiny walker pretraining (shared by the finetuning, loading and
    error tests)."""
    return {s: d / "snapshot_1000.pt" for s, (d, _) in walker_pretraining.items()}
