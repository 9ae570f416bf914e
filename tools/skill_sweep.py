"""Finetuning's skill sweep, re-scored: does the chosen skill depend on where the previous candidate left the body?

    python -m tools.skill_sweep --out results/skill_sweep   # every committed finetuning run with a logged sweep

At the start of finetuning every script with skills tries its candidate skills one after the other for
`sweep_steps_per_skill` steps each (80 x 50 = 4,000 steps for the continuous skills of HUSD, CIC and MOSS; 16 x 50
for BeCL's one-hot skills), back to back with no reset (the paper's "grid sweep every 50 steps"), and keeps the one
with the highest mean reward per step. A candidate is then scored from wherever the previous one left the body, and
the environment resets only at its episode ends (every 1,000 steps, i.e. every 20 candidates).

Every finetuning run logs its sweep: each candidate's score (`charts/skill_sweep_reward`, step = the candidate's
index) and the chosen index (`charts/chosen_skill_index`) in its scalars.csv. For each committed finetuning run
with that log and a committed snapshot (its config.json's `snapshot_path`, found under the run's own study folder),
this tool scores the same candidates again, without training, each from a reset: the environment reset to the same
initial state (`reset(seed=<the run's seed>)`) and the exploration noise restarted from the same seed before every
candidate, so that the candidates differ only by their skill (common random numbers), each over the run's
`sweep_steps_per_skill` steps with the snapshot's actor and finetuning's exploration noise. `back_to_back()` is
the sweep as finetuning runs it (the same seeds, streams and episode resets), exact while no update has changed the
actor (the study's runs update from frame 4,000 on, after every sweep); the tests check that it reproduces a
finetuning run's logged scores.

It writes OUT/skill_sweep.json (per run: both score vectors, both choices) and OUT/skill_sweep.md (per domain and
method: how often the choice changes, what the back-to-back choice loses when every candidate is scored from a
reset, the rank correlation of the two score vectors, how often each protocol picks one of the first four
candidates, and how far apart the candidates score: the mean change between consecutive candidates of the
back-to-back sweep, the standard deviation over the candidates from a reset). Finetuning itself keeps the paper's
sweep. A run already in OUT/skill_sweep.json (the same logged sweep, and with --repeat its second reset) is not
scored again: a rerun scores the runs that landed since (--fresh scores every run anew).
"""

from __future__ import annotations

import copy
import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch
import tyro
from scipy.stats import spearmanr

from tools.maze_study import project_path as portable  # a path as committed files store it
from tools.urlb_skills import load_agent

ROOT = Path(__file__).resolve().parent.parent  # the repository root (this file is in tools/)
FIRST = 4
"""'one of the first FIRST candidates': the back-to-back sweep's pattern on quadruped"""
STUDY_DIRS = ("results/urlb_reduced", "results/urlb_reduced_walk")
SWEEP_TAG, CHOSEN_TAG = "charts/skill_sweep_reward", "charts/chosen_skill_index"
PARTIAL = "skill_sweep.partial.jsonl"
"""OUT's record of the runs re-scored so far, read by a rerun of the command and removed at its end"""


@dataclass
class Args:
    runs: tuple[str, ...] = STUDY_DIRS
    """study folders (<study>/finetune/<task>/<exp_name>/seed<k>/, snapshots in <study>/pretrain/)"""
    out: str = "results/skill_sweep"
    """where skill_sweep.json and skill_sweep.md go"""
    domains: tuple[str, ...] = ("walker", "quadruped")
    """only finetuning runs on these domains' tasks"""
    repeat: bool = False
    """also score every candidate from a second reset (seed + 1: another initial state, another noise stream), to
    measure how much one reset's scores and choice are themselves chance"""
    fresh: bool = False
    """score every run anew, even those OUT/skill_sweep.json already holds"""


@dataclass
class Rescored:
    run: str
    """the finetuning run's folder, relative to the repository"""
    snapshot: str
    method: str
    domain: str
    task: str
    seed: int
    logged_choice: int
    back_to_back: list[float]
    """the scores the run logged (the paper's sweep)"""
    reset: list[float]
    """the same candidates, each from the same reset"""
    reset_repeat: list[float] | None = None
    """with --repeat: the same from a reset with seed + 1"""


# ---------------------------------------------------------------------------------------------
# The two sweeps
# ---------------------------------------------------------------------------------------------
def finetune_args(args, task: str):
    """The finetuning run's settings for `task` from the snapshot's (pretraining) settings."""
    a = copy.copy(args)
    a.env_id, a.mode = task, "finetune"
    return a


def back_to_back(mod, args, agent, candidates: np.ndarray, seed: int) -> np.ndarray:
    """Each candidate's mean reward per step in the sweep as finetuning runs it (no reset between candidates)."""
    env = mod.make_env(args, seed)
    gen = torch.Generator().manual_seed(seed)
    scores = np.zeros(len(candidates))
    steps = args.sweep_steps_per_skill
    obs, _ = env.reset(seed=seed)
    for t in range(len(candidates) * steps):
        with torch.no_grad():
            action = agent.act(obs, candidates[t // steps], gen, explore_=True)
        obs, reward, term, trunc, _ = env.step(action)
        scores[t // steps] += float(reward) / steps
        if term or trunc:
            obs, _ = env.reset()
    env.close()
    return scores


def from_reset(mod, args, agent, candidates: np.ndarray, seed: int) -> np.ndarray:
    """Each candidate's mean reward per step from the same initial state and the same noise stream."""
    env = mod.make_env(args, seed)
    scores = np.zeros(len(candidates))
    steps = args.sweep_steps_per_skill
    for k, skill in enumerate(candidates):
        obs, _ = env.reset(seed=seed)
        gen = torch.Generator().manual_seed(seed)
        for _ in range(steps):
            with torch.no_grad():
                action = agent.act(obs, skill, gen, explore_=True)
            obs, reward, term, trunc, _ = env.step(action)
            scores[k] += float(reward) / steps
            if term or trunc:
                break
    env.close()
    return scores


# ---------------------------------------------------------------------------------------------
# The committed runs
# ---------------------------------------------------------------------------------------------
def logged_sweep(scalars: Path) -> tuple[list[float], int] | None:
    """(the candidates' logged scores in index order, the logged choice), or None without a sweep log."""
    scores: dict[int, float] = {}
    chosen = None
    for line in scalars.read_text().splitlines()[1:]:
        tag, step, value = line.split(",")
        if tag == SWEEP_TAG:
            scores[int(step)] = float(value)
        elif tag == CHOSEN_TAG:
            chosen = int(float(value))
    if chosen is None or not scores:
        return None
    return [scores[k] for k in range(len(scores))], chosen


def finetuning_runs(studies: tuple[str, ...], domains: tuple[str, ...]) -> list[tuple[Path, Path]]:
    """(finetuning run folder, its committed snapshot) for every run with a sweep log and a committed snapshot."""
    import urlb_env

    found = []
    for study in studies:
        root = Path(study) if Path(study).is_absolute() else ROOT / study
        if not root.is_dir():
            raise FileNotFoundError(f"--runs {study}: no such folder; allowed: study folders holding finetune/")
        for scalars in sorted(root.glob("finetune/*/*/seed*/scalars.csv")):
            run = scalars.parent
            if urlb_env.domain_of(run.parts[-3]) not in domains or logged_sweep(scalars) is None:
                continue
            used = json.loads((run / "config.json").read_text()).get("snapshot_path")
            snapshot = root / "pretrain" / Path(*Path(used).parts[-4:]) if used else None
            if snapshot is not None and snapshot.is_file():
                found.append((run, snapshot))
    return found


def rescore(run: Path, snapshot: Path, repeat: bool = False) -> Rescored:
    config = json.loads((run / "config.json").read_text())
    mod, args, agent, snap = load_agent(snapshot)
    a = finetune_args(args, config["env_id"])
    for k in ("sweep_steps_per_skill", "num_sweep_skills"):  # BeCL sweeps its one-hot skills: no num_sweep_skills
        if k in config:
            setattr(a, k, config[k])
    candidates = mod.sweep_skills(a)
    logged, chosen = logged_sweep(run / "scalars.csv")
    if len(logged) != len(candidates):
        raise ValueError(f"{run}: {len(logged)} logged sweep scores, but its settings give {len(candidates)} "
                         "candidates")
    seed = int(config["seed"])
    reset = from_reset(mod, a, agent, candidates, seed)
    again = from_reset(mod, a, agent, candidates, seed + 1) if repeat else None
    return Rescored(run=portable(run), snapshot=portable(snapshot), method=config["exp_name"],
                    domain=snap["domain"], task=config["env_id"], seed=seed, logged_choice=chosen,
                    back_to_back=logged, reset=[round(float(v), 6) for v in reset],
                    reset_repeat=None if again is None else [round(float(v), 6) for v in again])


# ---------------------------------------------------------------------------------------------
# The summary
# ---------------------------------------------------------------------------------------------
def rank_corr(x: np.ndarray, y: np.ndarray) -> float:
    return float(spearmanr(x, y).statistic) if np.ptp(x) > 0 and np.ptp(y) > 0 else float("nan")


def pair_stats(r: Rescored) -> dict:
    b, z = np.asarray(r.back_to_back), np.asarray(r.reset)
    ib, iz = int(np.argmax(b)), int(np.argmax(z))
    rho = rank_corr(b, z)
    extra = {}
    if r.reset_repeat is not None:
        z2 = np.asarray(r.reset_repeat)
        extra = {"repeat_same": iz == int(np.argmax(z2)), "rho_repeat": rank_corr(z, z2)}
    return extra | {"back_to_back_choice": ib, "reset_choice": iz, "same": ib == iz,
                    "logged_matches": ib == r.logged_choice, "loss": float(z[iz] - z[ib]),
                    "reset_best": float(z[iz]), "rho": float(rho), "first_back_to_back": ib < FIRST,
                    "first_reset": iz < FIRST, "candidates": len(b),
                    "step_back_to_back": float(np.abs(np.diff(b)).mean()), "spread_reset": float(z.std())}


def summary(rows: list[Rescored]) -> list[dict]:
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        groups.setdefault((r.domain, r.method), []).append(pair_stats(r))
    out = []
    for (domain, method), stats in sorted(groups.items()):
        out.append({"domain": domain, "method": method, "runs": len(stats),
                    "same_choice": sum(s["same"] for s in stats),
                    "logged_choice_is_argmax": sum(s["logged_matches"] for s in stats),
                    "mean_loss": float(np.mean([s["loss"] for s in stats])),
                    "mean_reset_best": float(np.mean([s["reset_best"] for s in stats])),
                    "median_rho": float(np.nanmedian([s["rho"] for s in stats])),
                    "first_back_to_back": sum(s["first_back_to_back"] for s in stats),
                    "first_reset": sum(s["first_reset"] for s in stats),
                    "mean_step_back_to_back": float(np.mean([s["step_back_to_back"] for s in stats])),
                    "mean_spread_reset": float(np.mean([s["spread_reset"] for s in stats]))})
        if all("repeat_same" in s for s in stats):
            out[-1] |= {"repeat_same_choice": sum(s["repeat_same"] for s in stats),
                        "median_rho_repeat": float(np.nanmedian([s["rho_repeat"] for s in stats]))}
    return out


def summary_table(table: list[dict]) -> list[str]:
    """The per-method table of skill_sweep.md (docs/urlb.md shows it under a `sweep` marker)."""
    lines = ["| domain | method | runs | same choice | logged choice = argmax | mean loss | mean reset best | "
             f"median rank corr. | first {FIRST}: back to back | first {FIRST}: reset | mean step: back to back | "
             "spread: reset |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    return lines + [f"| {s['domain']} | {s['method']} | {s['runs']} | {s['same_choice']} | "
                    f"{s['logged_choice_is_argmax']} | {s['mean_loss']:.4f} | {s['mean_reset_best']:.4f} | "
                    f"{s['median_rho']:+.2f} | {s['first_back_to_back']} | {s['first_reset']} | "
                    f"{s['mean_step_back_to_back']:.4f} | {s['mean_spread_reset']:.4f} |" for s in table]


def repeat_table(table: list[dict]) -> list[str]:
    """With --repeat: each method's two resets against each other (a `sweep_repeat` marker in docs/urlb.md)."""
    return ["| domain | method | runs | same choice | median rank corr. |", "|---|---|---|---|---|",
            *[f"| {s['domain']} | {s['method']} | {s['runs']} | {s['repeat_same_choice']} | "
              f"{s['median_rho_repeat']:+.2f} |" for s in table]]


def write(rows: list[Rescored], out: Path, command: str) -> None:
    table = summary(rows)
    (out / "skill_sweep.json").write_text(json.dumps(
        {"command": command, "first": FIRST, "summary": table,
         "runs": [asdict(r) | pair_stats(r) for r in rows]}, indent=1) + "\n")
    lines = ["# The finetuning sweep, back to back and from a reset", "",
             f"Generated by `{command}` (see tools/skill_sweep.py's docstring): for each committed finetuning run "
             "with a logged sweep, its candidates' logged scores (back to back, the paper's sweep) against the "
             "same candidates each scored from the same reset with the same noise, no training. 'loss': the "
             "reset-scored best minus the reset score of the back-to-back choice (mean reward per step; 0 when "
             f"they agree); 'first {FIRST}': choices among the first {FIRST} candidates; 'mean step': the mean "
             "absolute change of the logged score from one candidate to the next; 'spread': the standard deviation "
             "of the reset scores over the candidates (each a mean over runs).", "",
             *summary_table(table)]
    if table and all("repeat_same_choice" in t for t in table):
        lines += ["", "Two resets (seed and seed + 1: another initial state and noise stream) against each other: how "
                  "much of one reset's choice is chance.", "", *repeat_table(table)]
    lines += ["", "## Per run", "", "| run | back to back: choice | reset: choice | loss | rank corr. |",
              "|---|---|---|---|---|"]
    for r in rows:
        s = pair_stats(r)
        lines.append(f"| {r.run} | #{s['back_to_back_choice']} | #{s['reset_choice']} | {s['loss']:.4f} | "
                     f"{s['rho']:+.2f} |")
    (out / "skill_sweep.md").write_text("\n".join(lines) + "\n")


def reported(path: Path, repeat: bool) -> dict[str, Rescored]:
    """The runs an earlier report at `path` scored ({} if there is none), with --repeat only those it scored from
    both resets."""
    if not path.is_file():
        return {}
    names = {f.name for f in fields(Rescored)}
    rows = [Rescored(**{k: v for k, v in r.items() if k in names}) for r in json.loads(path.read_text())["runs"]]
    return {r.run: r for r in rows if r.reset_repeat is not None or not repeat}


def main(a: Args) -> list[Rescored]:
    torch.set_num_threads(1)
    pairs = finetuning_runs(a.runs, a.domains)
    if not pairs:
        raise SystemExit(f"no finetuning run with a logged sweep and a committed snapshot under {', '.join(a.runs)}")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    partial = out / PARTIAL  # the runs re-scored so far: an interrupted command goes on from there
    done = {} if a.fresh else reported(out / "skill_sweep.json", a.repeat)
    if partial.exists():
        done |= {r["run"]: Rescored(**r) for r in map(json.loads, partial.read_text().splitlines())}
    rows = []
    for run, snapshot in pairs:
        old = done.get(portable(run))
        if old is not None and old.back_to_back == logged_sweep(run / "scalars.csv")[0]:
            rows.append(old)
            continue
        rows.append(rescore(run, snapshot, a.repeat))
        with partial.open("a") as f:
            f.write(json.dumps(asdict(rows[-1])) + "\n")
        s = pair_stats(rows[-1])
        print(f"{rows[-1].run}: back to back #{s['back_to_back_choice']}, from a reset #{s['reset_choice']}",
              flush=True)
    opts = [] if a.runs == STUDY_DIRS else ["--runs", *a.runs]
    opts += [] if a.domains == ("walker", "quadruped") else ["--domains", *a.domains]
    opts += ["--repeat"] if a.repeat else []
    write(rows, out, " ".join(["python -m tools.skill_sweep", *opts, "--out", a.out]))
    partial.unlink(missing_ok=True)
    return rows


if __name__ == "__main__":
    try:
        main(tyro.cli(Args, prog="python -m tools.skill_sweep"))
    except (FileNotFoundError, ValueError) as e:
        raise SystemExit(f"error: {e}") from None
