"""The maze study's grid of runs and its launcher: which runs the study holds, training them, where each
stands, adopting a run made elsewhere, and copying finished runs into the results tree.

The command is `python -m tools.maze_report` (`--launch`, `--status`, `--adopt`); docs/maze_study.md
describes the grid. Each run is `runs/maze/<maze>/<method>/seed<k>/`; a finished run (done.json) is
skipped, an interrupted one is resumed from its checkpoint, and a failed one (its exit code and log tail in
failed.json) is skipped until it is retried. A lock file per run folder (tools/runlock.py) keeps two
launchers off each other's runs.
"""

from __future__ import annotations

import importlib
import json
import os
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, fields
from pathlib import Path

import torch

from tools.runlock import LOCK, lock_is_live, release_lock, take_lock

ROOT = Path(__file__).resolve().parent.parent  # the repository root (this file is in tools/)
RUNS = ROOT / "runs" / "maze"
OUT = ROOT / "results" / "maze"
SCRIPTS = {"husd": "husd_ddpg.py", "cic": "cic_ddpg.py", "moss": "moss_ddpg.py", "becl": "becl_ddpg.py",
           "apt": "apt_ddpg.py"}
NAMES = {"husd": "HUSD", "cic": "CIC", "moss": "MOSS", "becl": "BeCL", "apt": "APT"}  # as the papers write them
MAZES = ("square_a", "square_tree")
SKILLS30 = ("husd", "cic", "moss")  # the methods of the 30-skill runs (paper Fig. 4: HUSD and CIC; MOSS added)
LAMBDAS = (0, 10, 100, 1000, 10000, 100000)
DEFAULT_LAMBDA = 15  # husd_ddpg.py's default: the `husd` run, shown in the ablation beside the paper's values
PAPER_FRAMES = 125_000
CORE_FIX = "63033203b57af9acc94f6ecb8ab12993134c9b35"
"""The straight-through action clamp: runs trained by an earlier commit are stale (a saturated action into a
wall got no actor gradient there), and the report refuses them unless told to mark them (--allow-stale)."""
SCRIPT_BATCH = 128  # the scripts' maze default (--batch-size): `python husd_ddpg.py` in about 10 minutes
STUDY_BATCH = 128  # the batch of every run but the batch arm, the same for every method
OTHER_BATCH = 256 if STUDY_BATCH == 128 else 128  # the batch arm (`--part batch`) on square_a
PARTS = ("core", "tree30", "lambda", "batch")
EXTRA_PARTS = ("large_lambda",)  # investigations: launched only when named (--part large_lambda)
# Why the paper's large lambdas collapse on the maze (an investigation; no docs page cites it). Each probe keeps
# lambda's objective with the whole reward x 15 / lambda (the critic then regresses rewards of the default's size)
# and changes one more thing: the MMD on the raw position s' instead of the embedding g(s'), batch 256 (R = 127
# instead of 63: a less noisy MMD estimate), or exploration noise 0.05 instead of 0.2 (do walls have to hold a
# tight skill?).
# (method, flags, label)
LARGE_LAMBDA = tuple(
    (f"husd_lambda{lam}{tag}", ("--mmd-lambda", str(lam), "--intrinsic-reward-scale", str(DEFAULT_LAMBDA / lam),
                                *space), f"lambda = {lam:g}, reward x {DEFAULT_LAMBDA / lam:g}{label}")
    for lam, tag, space, label in ((10000, "_rescaled", (), ""), (100000, "_rescaled", (), ""),
                                   (10000, "_rescaled_rawspace", ("--mmd-space", "raw"), ", MMD on s'"),
                                   (10000, "_rescaled_batch256", ("--batch-size", "256"), ", batch 256"),
                                   (10000, "_rescaled_noise005", ("--stddev", "0.05"), ", exploration noise 0.05")))
CHECKPOINT_EVERY = "25000"  # frames between a run's checkpoints (--checkpoint-every): what an interruption costs
LOG_TAIL = 15  # lines of a failed run's log kept in its failed.json
RUN_FILES = ("trajectories.npz", "metrics.json", "skills.png", "config.json", "done.json", "adopted_from.json")
"""what `collect` copies from a finished run folder into the results tree"""
SCALARS = ("charts/r_entropy", "charts/r_mmd", "charts/r_entropy_std", "charts/lambda_r_mmd_std", "charts/r_becl",
           "charts/batch_reward", "charts/control_fraction", "losses/critic_loss", "losses/cpc_loss")
"""The training curves a claim may cite, kept beside each committed run as scalars.csv (the TensorBoard
events themselves stay in runs/)."""


# ---------------------------------------------------------------------------------------------
# The grid
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Run:
    maze: str
    method: str
    seed: int
    flags: tuple[str, ...] = ()

    @property
    def script(self) -> str:
        return SCRIPTS[self.method.split("_")[0]]

    @property
    def rel(self) -> Path:
        return Path(self.maze) / self.method / f"seed{self.seed}"


def study_runs(seeds: list[int], parts: tuple[str, ...] = PARTS) -> list[Run]:
    """Every run of the study, seed by seed (all panels of seed 0 first)."""
    def batch(b: int) -> tuple[str, ...]:
        return () if b == SCRIPT_BATCH else ("--batch-size", str(b))

    runs = []
    for seed in seeds:
        if "core" in parts:
            runs += [Run(maze, method, seed, batch(STUDY_BATCH)) for maze in MAZES for method in SCRIPTS]
        if "lambda" in parts:
            runs += [Run("square_a", f"husd_lambda{lam}", seed, ("--mmd-lambda", str(lam), *batch(STUDY_BATCH)))
                     for lam in LAMBDAS if lam != DEFAULT_LAMBDA]
        if "tree30" in parts:  # MOSS: two halves of 30 one-hot skills
            runs += [Run("square_tree", f"{m}_30skills", seed,
                         ("--skill-dim", "60" if m == "moss" else "30", *batch(STUDY_BATCH))) for m in SKILLS30]
        if "batch" in parts:  # does the batch decide the comparison?
            runs += [Run("square_a", f"{m}_batch{OTHER_BATCH}", seed, batch(OTHER_BATCH)) for m in SCRIPTS]
        if "large_lambda" in parts:
            runs += [Run("square_a", method, seed, flags) for method, flags, _ in LARGE_LAMBDA]
    return runs


def study_methods() -> list[str]:
    """The name of every run group of the grid, investigations included, sorted."""
    return sorted({r.method for r in study_runs([0], PARTS + EXTRA_PARTS)})


def expected_batch(method: str) -> int | None:
    """The batch size of the grid's runs named `method` (None: not a run of the grid)."""
    for run in study_runs([0], PARTS + EXTRA_PARTS):
        if run.method == method:
            flags = run.flags
            return int(flags[flags.index("--batch-size") + 1]) if "--batch-size" in flags else SCRIPT_BATCH
    return None


def script_module(run: Run):
    """The training script of `run`, imported (for its `Args`, `resolve` and `RUN_CONTROL_FLAGS`)."""
    return importlib.import_module(run.script.removesuffix(".py"))


def resolved_config(run: Run, extra: tuple[str, ...] = ()) -> dict:
    """The settings the study's command for `run` resolves to (the script's own defaults filled in)."""
    import tyro

    mod = script_module(run)
    args = tyro.cli(mod.Args, args=["--env-id", run.maze, "--seed", str(run.seed), *run.flags, *extra])
    args, _ = mod.resolve(args)
    return {k: v for k, v in vars(args).items() if k not in mod.RUN_CONTROL_FLAGS}


# ---------------------------------------------------------------------------------------------
# Launching
# ---------------------------------------------------------------------------------------------
def launch(run: Run, runs_dir: Path, out_dir: Path, retry_failed: bool, extra: tuple[str, ...]) -> str:
    """Run (or resume) one training run; returns 'done', 'skipped', 'busy' (another launcher has it) or 'failed'."""
    run_dir = runs_dir / run.rel
    failed = run_dir / "failed.json"
    if (run_dir / "done.json").exists():
        collect(run, runs_dir, out_dir)
        return "skipped"
    if failed.exists() and not retry_failed:
        return "failed"
    if not take_lock(run_dir):
        print(f"busy {run.rel}: another launcher is training it (if none is, delete {run_dir / LOCK})",
              flush=True)
        return "busy"
    try:
        return _train(run, runs_dir, out_dir, extra)
    finally:
        release_lock(run_dir)


def _train(run: Run, runs_dir: Path, out_dir: Path, extra: tuple[str, ...]) -> str:
    run_dir = runs_dir / run.rel
    failed = run_dir / "failed.json"
    failed.unlink(missing_ok=True)
    cmd = [sys.executable, str(ROOT / run.script), "--env-id", run.maze, "--seed", str(run.seed),
           "--run-dir", str(run_dir), "--threads", "1", "--no-progress", "--resume", "--checkpoint-every",
           CHECKPOINT_EVERY, *run.flags, *extra]
    log_path = run_dir.parent / f"seed{run.seed}.log"
    print(f"start {run.rel}: {' '.join(cmd[1:])}", flush=True)
    with log_path.open("a") as log:
        rc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT).returncode
    if rc != 0:
        tail = log_path.read_text().splitlines()[-LOG_TAIL:]
        failed.write_text(json.dumps({"returncode": rc, "command": cmd, "log_tail": tail}, indent=2) + "\n")
        print(f"FAILED {run.rel} (exit {rc}); see {log_path}", flush=True)
        return "failed"
    collect(run, runs_dir, out_dir)
    print(f"done {run.rel}", flush=True)
    return "done"


def launch_all(todo: list[Run], runs_dir: Path, out_dir: Path, retry_failed: bool, workers: int,
               extra: tuple[str, ...]) -> list[str]:
    """`launch` every run of `todo`, `workers` at a time, then one line that counts how each went; returns
    each run's status in the order of `todo`."""
    with ThreadPoolExecutor(max_workers=workers) as pool:
        status = list(pool.map(lambda r: launch(r, runs_dir, out_dir, retry_failed, extra), todo))
    failed = [str(r.rel) for r, s in zip(todo, status, strict=True) if s == "failed"]
    print(f"{len(todo)} runs: {status.count('done')} trained, {status.count('skipped')} already done, "
          f"{status.count('busy')} busy in another launcher, "
          f"{len(failed)} failed {failed if failed else ''}")
    return status


# ---------------------------------------------------------------------------------------------
# Where each run stands
# ---------------------------------------------------------------------------------------------
def run_state(run: Run, runs_dir: Path) -> str:
    """One line on where a run stands: done, failed, training (locked), at a checkpoint, or not started."""
    run_dir = runs_dir / run.rel
    if (run_dir / "done.json").exists():
        return "done"
    if (run_dir / "failed.json").exists():
        return "failed (see failed.json; --retry-failed reruns it)"
    training = lock_is_live(run_dir / LOCK)
    ckpt = run_dir / "checkpoint.pt"
    where = ""
    if ckpt.exists():
        try:
            step = torch.load(ckpt, map_location="cpu", weights_only=False)["step"]
            where = f"checkpoint at {step:,} frames"
        except Exception as e:  # a checkpoint being written, or corrupt: say so, do not stop the listing
            where = f"unreadable checkpoint ({type(e).__name__})"
    if training:
        return "training" + (f", last {where}" if where else "")
    return f"interrupted, {where}" if where else "not started"


def print_status(todo: list[Run], runs_dir: Path) -> None:
    """One line per run of `todo` on where it stands, then how many are done."""
    states = [run_state(r, runs_dir) for r in todo]
    width = max(len(str(r.rel)) for r in todo) + 1
    for r, st in zip(todo, states, strict=True):
        print(f"{str(r.rel):{width}s} {st}")
    n_done = sum(st == "done" for st in states)
    print(f"{n_done}/{len(todo)} runs done under {runs_dir}")


# ---------------------------------------------------------------------------------------------
# Adopting a run made elsewhere
# ---------------------------------------------------------------------------------------------
def adopt(src: Path, rel: str, runs_dir: Path, out_dir: Path, extra: tuple[str, ...] = ()) -> Run:
    """Take a finished run made elsewhere (e.g. by a plain `python husd_ddpg.py`) as the study's run `rel`
    (<maze>/<method>/seed<k>), after checking that its config.json holds exactly the settings the study
    would have used: the runs are deterministic, so training again would give the same trajectories."""
    rel = rel.rstrip("/")
    seed = rel.rsplit("/seed", 1)[-1]
    run = {str(r.rel): r for r in study_runs([int(seed)])}.get(rel) if seed.isdigit() else None
    if run is None:
        raise ValueError(f"--adopt: {rel!r} is not a run of the study; write it as <maze>/<method>/seed<k>, "
                         f"e.g. square_a/husd/seed2")
    for name in ("done.json", "config.json", "trajectories.npz"):
        if not (src / name).exists():
            raise FileNotFoundError(f"--adopt: {src} has no {name}: only a finished run can be adopted")
    dest = runs_dir / run.rel
    if dest.exists() and any(dest.iterdir()):
        raise FileExistsError(f"--adopt: {dest} already holds a run; it is left as it is")
    try:
        saved = json.loads((src / "config.json").read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{src / 'config.json'} is not valid JSON: {e}") from e
    want = json.loads(json.dumps(resolved_config(run, extra), default=str))  # as config.json writes it
    # a flag added to the script after SRC was made reads as its default there
    defaults = {f.name: f.default for f in fields(script_module(run).Args)}
    saved = {**json.loads(json.dumps(defaults, default=str)), **saved}
    differ = {k: (saved.get(k), v) for k, v in want.items() if saved.get(k) != v}
    if differ:
        raise ValueError(f"--adopt: {src} was not made with the study's settings for {rel}: "
                         + ", ".join(f"{k} = {a!r} there, {b!r} here" for k, (a, b) in differ.items()))
    shutil.copytree(src, dest, dirs_exist_ok=True)
    note = {"source": project_path(src), "git_commit": saved.get("git_commit"), "checked": sorted(want)}
    (dest / "adopted_from.json").write_text(json.dumps(note, indent=2) + "\n")
    collect(run, runs_dir, out_dir)
    return run


def project_path(path: Path) -> str:
    """A path as committed files store it: relative to the project when inside it, else absolute."""
    full = path.resolve()
    return str(full.relative_to(ROOT)) if full.is_relative_to(ROOT) else str(full)


# ---------------------------------------------------------------------------------------------
# The results tree
# ---------------------------------------------------------------------------------------------
def replace_atomically(path: Path, write) -> None:
    """Call `write(tmp)` on a temporary file beside `path`, then rename it onto `path`.

    Two launchers finishing at once (or a report interrupted half-way) thus leave every output either
    whole and old or whole and new, never interleaved or truncated; a failed write leaves `path` as it was."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def training_scalars(run_dir: Path) -> str:
    """CSV `tag,step,value` of the SCALARS a run logged (each logged every 1,000 updates), from its
    TensorBoard events; a step logged twice (by a run that resumed) keeps its last value."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run_dir), size_guidance={"scalars": 0})
    acc.Reload()
    rows = []
    for tag in SCALARS:
        if tag in acc.Tags()["scalars"]:
            last = {e.step: e.value for e in acc.Scalars(tag)}
            rows += [f"{tag},{step},{value:.6g}" for step, value in sorted(last.items())]
    return "\n".join(["tag,step,value", *rows]) + "\n"


def collect(run: Run, runs_dir: Path, out_dir: Path) -> None:
    """Copy a finished run's trajectories, metrics, picture and config into the results tree, with its
    training scalars (scalars.csv)."""
    src, dst = runs_dir / run.rel, out_dir / run.rel
    if src.resolve() == dst.resolve():
        return
    dst.mkdir(parents=True, exist_ok=True)
    for name in RUN_FILES:
        if (src / name).exists():
            replace_atomically(dst / name, lambda tmp, name=name: shutil.copy2(src / name, tmp))
    if any(src.glob("events.out.tfevents.*")):
        csv_text = training_scalars(src)
        replace_atomically(dst / "scalars.csv", lambda tmp: tmp.write_text(csv_text))
