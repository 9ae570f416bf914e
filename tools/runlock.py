"""A lock file per run folder, so that two launchers on one machine never train the same run at once.

`take_lock(run_dir)` creates `run_dir/launch.lock` holding this process's id, atomically (O_EXCL); it fails
while that id names a live process and takes over a lock left by a process that died. Used by the maze
study's launcher (tools/maze_study.py, `python -m tools.maze_report --launch`) and by `tools/sweep.py`'s local and
debug launchers. The process ids are this machine's: on a cluster, where jobs of one sweep run on different nodes,
SLURM's own bookkeeping applies.
"""

from __future__ import annotations

import os
from pathlib import Path

LOCK = "launch.lock"


def lock_is_live(lock: Path) -> bool:
    """Whether the pid in `lock` names a running process (a missing, empty or garbled lock is not live)."""
    try:
        pid = int(lock.read_text().strip())
    except (ValueError, FileNotFoundError):
        return False
    if pid <= 0:  # os.kill(0 or -1, ...) would address a whole process group
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # a live process of another user
    return True


def take_lock(run_dir: Path) -> bool:
    """Claim a run folder for this process (`launch.lock` holds the pid); False if a live process holds it.

    Two launchers started side by side (say `--seeds 0` and `--seeds 1`, or the same command twice) thus
    never train the same run at once; a lock left by a killed launcher is taken over."""
    lock = Path(run_dir) / LOCK
    lock.parent.mkdir(parents=True, exist_ok=True)
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            if lock_is_live(lock):
                return False
            lock.unlink(missing_ok=True)  # stale: its launcher died
            continue
        with os.fdopen(fd, "w") as f:
            f.write(f"{os.getpid()}\n")
        return True
    return False


def release_lock(run_dir: Path) -> None:
    """Remove this process's lock on `run_dir` (a lock another process holds is left alone)."""
    lock = Path(run_dir) / LOCK
    try:
        mine = int(lock.read_text().strip()) == os.getpid()
    except (ValueError, FileNotFoundError):
        return
    if mine:
        lock.unlink(missing_ok=True)
