"""The square_a runs behind HUSD's maze defaults: lambda and the MMD's embedding spaces.

    python husd_maze_choices.py            # run what is missing (2 at a time), then write the table
    python husd_maze_choices.py --report   # only rebuild the table from finished runs

Each configuration is one `husd_ddpg.py` run (the paper's maze budget, 125,000 frames) in
`runs/husd_choices/<name>/`; a finished run (done.json) is skipped and an interrupted one resumed, so
the command can be repeated after an interruption. The table and each run's metrics, trajectories and
picture go to `results/husd_choices/`.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent
RUNS = ROOT / "runs" / "husd_choices"
OUT = ROOT / "results" / "husd_choices"

# name -> (flags, what it tests). Session 1 compared lambda and the MMD spaces at batch 256, lambda 10 (the
# defaults then); session 2 moved the maze batch to 128 for the 15-minute budget and re-chose lambda there.
OLD = ["--batch-size", "256"]
CONFIGS: dict[str, tuple[list[str], str]] = {
    "default": ([*OLD, "--mmd-lambda", "10"], "session 1's defaults: batch 256, lambda 10, MMD on normalised g(s'), "
                                              "raw one-hot skills, hidden 128"),
    "lambda0": ([*OLD, "--mmd-lambda", "0"], "no MMD term: CIC's reward alone"),
    "lambda100": ([*OLD, "--mmd-lambda", "100"], "the low end of the paper's range"),
    "space_key": ([*OLD, "--mmd-lambda", "10", "--mmd-space", "key"], "MMD on the CPC key pred_net(g(s), g(s'))"),
    "skill_embedding": ([*OLD, "--mmd-lambda", "10", "--mmd-skill-space", "embedding"],
                        "skill kernel on the learned skill embedding"),
    "lambda30": ([*OLD, "--mmd-lambda", "30"], "larger lambda"),
    "b128_lambda10": (["--batch-size", "128", "--mmd-lambda", "10"], "batch 128 (R = 63), lambda 10"),
    "b128_lambda10_seed2": (["--batch-size", "128", "--mmd-lambda", "10", "--seed", "2"], "the same, seed 2"),
    "b128_lambda15": (["--batch-size", "128", "--mmd-lambda", "15"], "the defaults since session 2"),
    "b128_lambda15_seed2": (["--batch-size", "128", "--mmd-lambda", "15", "--seed", "2"], "the same, seed 2"),
}


def launch(name: str) -> int:
    run_dir = RUNS / name
    if (run_dir / "done.json").exists():
        return 0
    flags, _ = CONFIGS[name]
    cmd = [sys.executable, str(ROOT / "husd_ddpg.py"), "--run-dir", str(run_dir), "--threads", "1", "--no-progress",
           "--resume", "--checkpoint-every", "25000", *flags]
    with (RUNS / f"{name}.log").open("a") as log:
        return subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT).returncode


def report() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    rows, table = {}, ["| run | flags | what | coverage 0.5 | coverage 0.1 | final-state acc. | trajectory acc. | "
                       "minutes |", "|---|---|---|---|---|---|---|---|"]
    for name, (flags, what) in CONFIGS.items():
        done = RUNS / name / "done.json"
        if not done.exists():
            table.append(f"| {name} | `{' '.join(flags)}` | {what} | not run | | | | |")
            continue
        m = json.loads(done.read_text())
        rows[name] = {"flags": flags, **m}
        for f in ("metrics.json", "trajectories.npz", "skills.png", "config.json"):
            (OUT / name).mkdir(exist_ok=True)
            shutil.copy2(RUNS / name / f, OUT / name / f)
        shown = " ".join(flags) or "(none)"
        minutes = "-" if m["time_s"] is None else f"{m['time_s'] / 60:.1f}"  # None: a resume lost a share
        table.append(f"| {name} | `{shown}` | {what} | {m['coverage_0.5']:.2f} | {m['coverage_0.1']:.2f} | "
                     f"{m['final_state_accuracy']:.2f} | {m['trajectory_accuracy']:.2f} | {minutes} |")
    (OUT / "results.json").write_text(json.dumps(rows, indent=2) + "\n")
    text = "\n".join(["HUSD on square_a, seed 1 unless the flags say otherwise, 125,000 frames, 20 sampled "
                      "trajectories per skill, chance accuracy "
                      "0.10. These runs shared the 2 cores with 1 to 3 other runs (1 thread each): the minutes are "
                      "those of a busy machine, not of a run alone.",
                      "", *table])
    (OUT / "table.md").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    RUNS.mkdir(parents=True, exist_ok=True)
    if "--report" not in sys.argv:
        names = [n for n in sys.argv[1:] if not n.startswith("--")] or list(CONFIGS)
        unknown = [n for n in names if n not in CONFIGS]
        if unknown:
            sys.exit(f"unknown configuration(s) {unknown}; allowed: {', '.join(CONFIGS)}")
        with ThreadPoolExecutor(max_workers=2) as pool:
            codes = dict(zip(names, pool.map(launch, names), strict=True))
        failed = {n: c for n, c in codes.items() if c}
        if failed:
            print(f"failed runs (see runs/husd_choices/<name>.log): {failed}")
    report()
