"""Launch the URLB protocol as a grid of runs on SLURM or on this machine, through submitit.

    python -m tools.sweep --dry-run                                   # print the full protocol's commands
    python -m tools.sweep --launcher slurm --partition gpu       # 5 methods x 3 domains x 12 seeds, finetuning, control
    python -m tools.sweep --launcher local --workers 2 --domains walker --seeds 0 1 --pretrain-frames 6000 ...

The grid: every script x domain x seed pretrains (`runs/urlb/pretrain/<domain>/<exp_name>/seed<k>/`),
then every script x task x seed finetunes from that run's snapshot
(`runs/urlb/finetune/<task>/<exp_name>/seed<k>/`, the folders `tools/urlb_report.py` reads), and the
from-scratch control `ddpg` finetunes every task x seed with no snapshot. A finetuning job
depends on its pretraining job: on SLURM through `--dependency=afterok`, locally it starts once that job
has succeeded. A run that is complete (done.json, and for pretraining its final snapshot) is skipped;
every other one is started with `--resume`, so an interrupted run continues from its checkpoint and the
same command can be re-submitted after failures or a time limit. Locally, each run holds a lock file
(`launch.lock`, tools/runlock.py) while it trains: a second sweep over the same runs folder reports such a run
"busy" and leaves it, and the finetuning runs that wait on it, to the sweep that has it.
"""

from __future__ import annotations

import shlex
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import tyro

import urlb_env
from tools.runlock import LOCK, release_lock, take_lock

ROOT = Path(__file__).resolve().parent.parent  # the repository root (this file is in tools/)
SCRIPTS = ("husd_ddpg.py", "cic_ddpg.py", "apt_ddpg.py", "becl_ddpg.py", "moss_ddpg.py")
CONTROL = "ddpg"
"""the from-scratch control: no pretraining job; each task and seed finetunes `CONTROL_SCRIPT --from-scratch`"""
CONTROL_SCRIPT = "husd_ddpg.py"
OWNED_FLAGS = {"--mode", "--env-id", "--seed", "--run-dir", "--snapshot-path", "--num-train-frames", "--resume",
               "--snapshot-frames", "--checkpoint-every", "--threads", "--exp-name"}


@dataclass
class Args:
    scripts: tuple[str, ...] = (*SCRIPTS, CONTROL)
    """algorithm scripts to run (each one's exp_name is its file name without .py), and `ddpg`: the
    from-scratch control (finetuning only, no snapshot)"""
    domains: tuple[str, ...] = tuple(urlb_env.DOMAINS)
    """URLB domains to pretrain on"""
    tasks: tuple[str, ...] = ()
    """tasks to finetune on (default: every task of the chosen domains)"""
    seeds: tuple[int, ...] = tuple(range(12))
    """seeds (the paper: 12 per method and task)"""
    stage: Literal["both", "pretrain", "finetune"] = "both"
    """which part of the grid to submit"""
    pretrain_frames: int = 2_000_000
    """pretraining budget (the protocol: 2M)"""
    finetune_frames: int = 100_000
    """finetuning budget (the protocol: 100k)"""
    snapshot_frame: int | None = None
    """which pretraining snapshot finetuning loads (default: the last, pretrain_frames)"""
    script_args: str = ""
    """extra flags for every run, e.g. "--hidden-dim 64 --batch-size 64" for a reduced demonstration"""
    exp_name_suffix: str = ""
    """appended to every method's exp_name (not the control's) and passed to it as --exp-name, so that a
    setting trains as its own row beside the default one, e.g. "_lam100" with --script-args="--mmd-lambda 100"
    (the runs go to .../husd_ddpg_lam100/seed<k>/)"""
    runs_dir: str = "runs/urlb"
    """root of the run folders"""
    checkpoint_every: int = 100_000
    """frames between checkpoints (what a resumed run loses at most)"""
    launcher: Literal["slurm", "local", "debug"] = "local"
    """slurm: a SLURM cluster; local: subprocesses on this machine; debug: in this process, one at a time"""
    workers: int = 2
    """local: runs at a time"""
    threads: int = 0
    """torch threads per run (0: the script's default; locally, give each of the workers its share of cores)"""
    partition: str | None = None
    """SLURM partition"""
    gpus_per_job: int = 1
    """SLURM GPUs per run"""
    cpus_per_job: int = 8
    """SLURM CPUs per run"""
    mem_gb: float = 32.0
    """SLURM memory per run (the 1M-transition replay arrays of a quadruped run come to ~0.63 GB)"""
    time_min: int = 24 * 60
    """SLURM time limit per run in minutes (a resubmitted sweep resumes runs that hit it)"""
    dry_run: bool = False
    """print the commands and what would be skipped; submit nothing"""


@dataclass
class Job:
    name: str
    command: list[str]
    run_dir: Path
    complete: bool
    depends_on: str | None = None
    """name of the pretraining job this one needs"""
    snapshot: Path | None = None
    """the snapshot a finetuning job loads"""
    status: str = field(default="pending")


def exp_name(script: str, suffix: str = "") -> str:
    """The row a script's runs form: its file name without .py, plus --exp-name-suffix (not for the control)."""
    stem = Path(script).name.removesuffix(".py")
    return stem if stem == CONTROL else stem + suffix


def validate(a: Args) -> None:
    bad_scripts = [s for s in a.scripts if Path(s).name not in (*SCRIPTS, CONTROL)]
    if bad_scripts:
        raise ValueError(f"unknown script(s) {bad_scripts}; allowed: {', '.join(SCRIPTS)}, {CONTROL}")
    bad = [d for d in a.domains if d not in urlb_env.DOMAINS]
    if bad:
        raise ValueError(f"unknown domain(s) {bad}; allowed: {', '.join(urlb_env.DOMAINS)}")
    bad = [t for t in a.tasks if t not in urlb_env.TASKS]
    if bad:
        raise ValueError(f"unknown task(s) {bad}; allowed: {', '.join(urlb_env.TASKS)}")
    orphans = [t for t in a.tasks if urlb_env.domain_of(t) not in a.domains]
    if orphans:
        raise ValueError(f"task(s) {orphans} belong to no domain in --domains {list(a.domains)}")
    if not a.seeds or any(s < 0 for s in a.seeds) or len(set(a.seeds)) != len(a.seeds):
        raise ValueError(f"--seeds must be distinct non-negative integers, got {list(a.seeds)}")
    for name in ("pretrain_frames", "finetune_frames", "workers", "cpus_per_job", "time_min"):
        if getattr(a, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(a, name)}")
    if a.snapshot_frame is not None and not 0 < a.snapshot_frame <= a.pretrain_frames:
        raise ValueError(f"--snapshot-frame must be in (0, --pretrain-frames={a.pretrain_frames}], "
                         f"got {a.snapshot_frame}")
    if a.checkpoint_every < 0 or a.threads < 0:
        raise ValueError("--checkpoint-every and --threads must be >= 0")
    try:
        words = shlex.split(a.script_args)
    except ValueError as e:
        raise ValueError(f"--script-args cannot be parsed as shell words: {e}") from e
    if a.exp_name_suffix and not all(c.isalnum() or c in "_-." for c in a.exp_name_suffix):
        raise ValueError(f"--exp-name-suffix may hold letters, digits and _ - . only (it names run folders), "
                         f"got {a.exp_name_suffix!r}")
    owned = sorted({w.split("=")[0] for w in words} & OWNED_FLAGS)
    if owned:
        raise ValueError(f"--script-args must not set {owned}: the sweep sets them per run (use its own flags)")


def pretrain_dir(a: Args, script: str, domain: str, seed: int) -> Path:
    return Path(a.runs_dir) / "pretrain" / domain / exp_name(script, a.exp_name_suffix) / f"seed{seed}"


def finetune_dir(a: Args, script: str, task: str, seed: int) -> Path:
    return Path(a.runs_dir) / "finetune" / task / exp_name(script, a.exp_name_suffix) / f"seed{seed}"


def build_jobs(a: Args) -> list[Job]:
    """The grid as jobs, pretraining first; a finetuning job names the pretraining job it needs."""
    validate(a)
    snap = a.snapshot_frame or a.pretrain_frames
    extra = shlex.split(a.script_args)
    common = ["--resume", "--no-progress", "--checkpoint-every", str(a.checkpoint_every), *extra]
    if a.threads:
        common += ["--threads", str(a.threads)]
    jobs: list[Job] = []
    tasks = a.tasks or tuple(t for t in urlb_env.TASKS if urlb_env.domain_of(t) in a.domains)
    snapshot_frames = sorted({f for f in (100_000, 500_000, 1_000_000) if f < a.pretrain_frames} | {snap})
    for script in a.scripts:
        control = Path(script).name == CONTROL
        path = str(ROOT / (CONTROL_SCRIPT if control else Path(script).name))
        name = exp_name(script, a.exp_name_suffix)
        own = ["--exp-name", name] if name != exp_name(script) else []  # the default name needs no flag
        for seed in a.seeds:
            for domain in a.domains if not control else ():
                d = pretrain_dir(a, script, domain, seed)
                cmd = [sys.executable, path, "--mode", "pretrain", "--env-id", domain, "--seed", str(seed),
                       "--run-dir", str(d), "--num-train-frames", str(a.pretrain_frames),
                       "--snapshot-frames", *map(str, snapshot_frames), *own, *common]
                complete = (d / "done.json").exists() and (d / f"snapshot_{snap}.pt").exists()
                if a.stage in ("both", "pretrain"):
                    jobs.append(Job(f"pretrain/{domain}/{name}/seed{seed}", cmd, d, complete))
            for task in tasks:
                domain = urlb_env.domain_of(task)
                snapshot = None if control else pretrain_dir(a, script, domain, seed) / f"snapshot_{snap}.pt"
                d = finetune_dir(a, script, task, seed)
                start = ["--from-scratch"] if control else ["--snapshot-path", str(snapshot)]
                cmd = [sys.executable, path, "--mode", "finetune", "--env-id", task, "--seed", str(seed),
                       "--run-dir", str(d), *start, "--num-train-frames", str(a.finetune_frames), *own, *common]
                parent = None if control else f"pretrain/{domain}/{name}/seed{seed}"
                if a.stage in ("both", "finetune"):
                    jobs.append(Job(f"finetune/{task}/{name}/seed{seed}", cmd, d,
                                    (d / "done.json").exists(), parent if a.stage == "both" else None, snapshot))
    if a.stage == "finetune":  # nothing to wait for: every snapshot must already exist
        missing = [str(j.snapshot) for j in jobs if not j.complete and j.snapshot and not j.snapshot.exists()]
        if missing:
            raise FileNotFoundError(f"--stage finetune: {len(missing)} snapshot(s) missing, e.g. {missing[0]}; "
                                    "run the pretraining stage first (or --stage both)")
    return jobs


class RunCommand:
    """What a submitit job executes: one training command, its output appended to <run_dir>.log.
    A non-zero exit raises, so that submitit marks the job failed (and SLURM's afterok holds back
    the finetuning jobs that need it); under the debug executor, which would open a debugger on an
    exception, the exit code is returned instead."""

    def __init__(self, command: list[str], log: Path, raise_on_error: bool = True, lock_dir: Path | None = None):
        self.command, self.log, self.raise_on_error, self.lock_dir = command, log, raise_on_error, lock_dir

    def __call__(self) -> int | str:
        """The command's exit code, or BUSY (without running it) when another process holds `lock_dir`."""
        if self.lock_dir is not None and not take_lock(self.lock_dir):
            return BUSY
        try:
            self.log.parent.mkdir(parents=True, exist_ok=True)
            with self.log.open("a") as f:
                rc = subprocess.run(self.command, stdout=f, stderr=subprocess.STDOUT, cwd=ROOT).returncode
        finally:
            if self.lock_dir is not None:
                release_lock(self.lock_dir)
        if rc != 0 and self.raise_on_error:
            raise RuntimeError(f"exit code {rc} from {shlex.join(self.command)}; see {self.log}")
        return rc


BUSY = "busy"
"""a run another launcher on this machine is training (its `launch.lock` names a live process)"""


def make_executor(a: Args, folder: Path):
    import submitit

    ex = submitit.AutoExecutor(folder=folder, cluster=a.launcher)
    if a.launcher == "slurm":
        ex.update_parameters(timeout_min=a.time_min, gpus_per_node=a.gpus_per_job, cpus_per_task=a.cpus_per_job,
                             mem_gb=a.mem_gb, slurm_partition=a.partition)
    elif a.launcher == "local":
        ex.update_parameters(timeout_min=a.time_min)
    return ex


def submit(a: Args, jobs: list[Job]) -> dict[str, str]:
    """Submit the jobs that are not complete; returns {job name: final status} ('complete', 'done',
    'failed', 'blocked' (its pretraining failed), 'busy' (another launcher on this machine is training it,
    or the pretraining it needs), or 'submitted' for SLURM, which returns at once)."""
    folder = Path(a.runs_dir) / "submitit"
    ex = make_executor(a, folder)
    by_name = {j.name: j for j in jobs}
    for j in jobs:
        if j.complete:
            j.status = "complete"
    todo = [j for j in jobs if not j.complete]
    if a.launcher == "slurm":
        ids: dict[str, str] = {}
        for j in todo:
            parent = by_name.get(j.depends_on) if j.depends_on else None
            extra = {"dependency": f"afterok:{ids[parent.name]}"} if parent is not None and parent.name in ids else {}
            ex.update_parameters(name=j.name.replace("/", "_"), slurm_additional_parameters=extra)
            ids[j.name] = ex.submit(RunCommand(j.command, j.run_dir.with_suffix(".log"))).job_id
            j.status = "submitted"
            print(f"submitted {j.name} as {ids[j.name]}" + (f" after {extra['dependency']}" if extra else ""))
        return {j.name: j.status for j in jobs}
    # local / debug: at most `workers` at a time; a finetuning job waits for its pretraining job
    running: dict[str, object] = {}
    while True:
        for name, job in list(running.items()):
            if job.done():
                try:
                    rc, why = job.result(), ""
                except Exception as e:  # the training command failed: report it, carry on with the rest
                    rc, why = -1, str(e).strip().splitlines()[-1]
                if rc == BUSY:  # another launcher holds its lock: the job declined to run
                    by_name[name].status = BUSY
                    print(busy_message(by_name[name]), flush=True)
                else:
                    by_name[name].status = "done" if rc == 0 else "failed"
                    print(f"done {name}" if rc == 0 else f"FAILED {name}: {why or f'exit code {rc}'}", flush=True)
                del running[name]
        for j in todo:
            if j.status != "pending":
                continue
            parent = by_name.get(j.depends_on) if j.depends_on else None
            if parent is not None and parent.status in ("failed", "blocked", BUSY):
                j.status = "blocked" if parent.status != BUSY else BUSY
            elif (parent is None or parent.status in ("done", "complete")) and len(running) < a.workers:
                print(f"start {j.name}", flush=True)
                running[j.name] = ex.submit(RunCommand(j.command, j.run_dir.with_suffix(".log"),
                                                       raise_on_error=a.launcher != "debug", lock_dir=j.run_dir))
                j.status = "running"
        if not running and all(j.status != "pending" for j in todo):
            return {j.name: j.status for j in jobs}
        time.sleep(0.2 if a.launcher == "debug" else 2.0)


def busy_message(j: Job) -> str:
    return (f"busy {j.name}: another launcher is training it, so it and the runs that need it are left to that "
            f"one (if none is, delete {j.run_dir / LOCK})")


def main(a: Args) -> dict[str, str]:
    jobs = build_jobs(a)
    n_done = sum(j.complete for j in jobs)
    print(f"{len(jobs)} runs in the grid, {n_done} already complete (skipped), {len(jobs) - n_done} to run "
          f"(interrupted ones resume)")
    if a.dry_run:
        for j in jobs:
            wait = f"  # after {j.depends_on}" if j.depends_on and not j.complete else ""
            print(("# complete: " if j.complete else "") + shlex.join(j.command) + wait)
        return {j.name: "complete" if j.complete else "dry-run" for j in jobs}
    status = submit(a, jobs)
    counts = {s: list(status.values()).count(s) for s in sorted(set(status.values()))}
    print("sweep:", ", ".join(f"{n} {s}" for s, n in counts.items()))
    bad = [n for n, s in status.items() if s in ("failed", "blocked")]
    if bad:
        print(f"failed or blocked: {bad}; see each run's .log beside its folder, then re-run the same command")
    busy = [n for n, s in status.items() if s == BUSY]
    if busy:
        print(f"busy: {busy}; another launcher has them (or the runs they need): re-run once it has finished")
    return status


if __name__ == "__main__":
    cli = tyro.cli(Args, prog="python -m tools.sweep")
    try:
        result = main(cli)
    except (ValueError, FileNotFoundError) as e:
        sys.exit(f"error: {e}")
    sys.exit(1 if any(s in ("failed", "blocked") for s in result.values()) else 0)
