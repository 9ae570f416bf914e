"""How much HUSD's MMD term acts in its reward: the spread of lambda * r_mmd against that of r_entropy.

    python -m tools.urlb_mmd --runs results/urlb_pilot --out results/urlb_pilot        # the lambda pilot
    python -m tools.urlb_mmd --runs results/urlb_reduced --out results/urlb_reduced    # every HUSD run of a grid

The policy feels each term of r = r_entropy + lambda * r_mmd through how much it varies between the
transitions of a batch, so the share of the MMD term is the ratio of the two within-batch standard
deviations that every HUSD run logs (`charts/lambda_r_mmd_std / charts/r_entropy_std`, every 1,000
updates). A ratio near 0 means the reward is CIC's; a ratio near 1 means the two terms pull equally.

Reads every HUSD pretraining run under --runs (config.json with mode "pretrain" and an `exp_name`
starting with "husd", and its scalars.csv), and writes `OUT/mmd_share.json` (per run: lambda, skill
space, and the batch means and spreads at the end of training, with their ratio), `OUT/mmd_share.md`
(one row per run) and `OUT/mmd_share.png` (the ratio against pretraining frames, one line per run,
with the maze's ratio at lambda = 15 for reference, from results/maze/square_a/husd/*/scalars.csv).
"End of training" is the mean over the logs of the last 10% of a run's frames.

`python -m tools.urlb_mmd --collect RUNS --into RESULTS` copies finished runs (done.json) from RUNS into
RESULTS (config.json, eval.csv, done.json and scalars.csv; scalars.csv is written from the run's
TensorBoard events where the run has none of its own; a config.json that holds the --cuda flag where a CPU
build of torch made the run gets "cuda": false, the device it used), so that a study's runs can be committed.
It copies nothing when RESULTS holds a different finished run (another done.json) at one of the runs' paths.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro

ROOT = Path(__file__).resolve().parent.parent  # the repository root (this file is in tools/)
TAGS = ("charts/r_entropy", "charts/r_mmd", "charts/r_entropy_std", "charts/lambda_r_mmd_std")
MAZE_REFERENCE = "results/maze/square_a/husd"
"""the maze runs (lambda = 15, the paper's maze setting) whose ratio is drawn for reference"""
TAIL = 0.1
"""'end of training': the last 10% of a run's frames"""
BANDWIDTHS = (0.1, 0.325, 0.55, 0.775, 1.0)
"""HUSD's kernel bandwidths (husd_ddpg.py --mmd-bandwidths)"""
RULE = ("the smallest lambda of the paper's range {1e2, 1e3, 1e4} at which, with the default raw skill side, the "
        "MMD term varies within a batch at least as much as the entropy term (end-of-training ratio >= 1), as on "
        "the maze at lambda 15; applied per domain and per MMD estimator")
CANDIDATES = (1e2, 1e3, 1e4)


# ---------------------------------------------------------------------------------------------
# Arguments
# ---------------------------------------------------------------------------------------------
@dataclass
class Args:
    runs: tuple[str, ...] = ("results/urlb_pilot",)
    """folders searched (recursively) for HUSD pretraining runs with a scalars.csv"""
    out: str = "results/urlb_pilot"
    """where mmd_share.json, mmd_share.md and mmd_share.png go"""
    collect: str | None = None
    """copy the finished runs under this folder into --into instead of reporting"""
    into: str | None = None
    """with --collect: the results folder (the runs keep their path below --collect)"""
    maze_reference: str = MAZE_REFERENCE
    """maze runs whose end-of-training ratio is drawn for reference ('' for none)"""
    at_frames: int | None = None
    """read every run as if it had stopped at this frame (a longer run of the pilot's configuration beside the
    pilot's runs; default: each run's end)"""


# ---------------------------------------------------------------------------------------------
# Collecting finished runs into a results folder
# ---------------------------------------------------------------------------------------------
def events_scalars_csv(run_dir: Path) -> str:
    """CSV `tag,step,value` of every charts/ and losses/ scalar in a run's TensorBoard events (a step
    logged twice, by a run that resumed, keeps its last value)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run_dir), size_guidance={"scalars": 0})
    acc.Reload()
    rows = []
    for tag in sorted(t for t in acc.Tags()["scalars"] if t.startswith(("charts/", "losses/"))):
        last = {e.step: e.value for e in acc.Scalars(tag)}
        rows += [f"{tag},{step},{value:.6g}" for step, value in sorted(last.items())]
    return "\n".join(["tag,step,value", *rows]) + "\n"


def collect_runs(src_root: Path, dst_root: Path) -> list[Path]:
    """Copy every finished run (done.json) below src_root to the same relative path below dst_root: its
    config.json, eval.csv, done.json and scalars.csv, and for a pretraining run its last snapshot
    (snapshot_<num_train_frames>.pt, what finetuning starts from), so that a new finetuning task does not need
    the pretraining again. A run already below dst_root is copied again only when it is the same run (the same
    done.json); a different finished run there (a new pretraining at a committed run's path) stops the collect
    before anything is copied, so that a committed run is never overwritten by another."""
    if not src_root.is_dir():
        raise FileNotFoundError(f"--collect {src_root} is not a folder")
    runs = {done.parent: dst_root / done.parent.relative_to(src_root) for done in sorted(src_root.rglob("done.json"))}
    clash = [str(dst) for src, dst in runs.items() if (dst / "done.json").is_file()
             and (dst / "done.json").read_bytes() != (src / "done.json").read_bytes()]
    if clash:
        raise FileExistsError(f"--into already holds a different finished run (another done.json) at {len(clash)} "
                              f"path(s), nothing copied: {', '.join(clash[:3])}{' ...' if len(clash) > 3 else ''}; "
                              "collect into another folder, or move those runs away first")
    copied = []
    for src, dst in runs.items():
        dst.mkdir(parents=True, exist_ok=True)
        for name in ("eval.csv", "done.json"):
            if (src / name).exists():
                shutil.copy2(src / name, dst / name)
        if (src / "scalars.csv").exists():
            shutil.copy2(src / "scalars.csv", dst / "scalars.csv")
        elif any(src.glob("events.out.tfevents.*")):
            (dst / "scalars.csv").write_text(events_scalars_csv(src))
        if (src / "config.json").exists():
            cfg = copy_config(src / "config.json", dst / "config.json")
            last = src / f"snapshot_{cfg.get('num_train_frames')}.pt"
            if cfg.get("mode") == "pretrain" and last.exists():
                copy_snapshot(last, dst / last.name)
        copied.append(dst)
    return copied


def copy_config(src: Path, dst: Path) -> dict:
    """Copy a run's config.json and return it as read; a run made with a CPU build of torch (which cannot use
    CUDA) by a script that recorded the --cuda flag instead of the device gets the device, "cuda": false, and
    nothing else changes."""
    text = src.read_text()
    cfg = json.loads(text)
    if cfg.get("cuda") is True and str(cfg.get("versions", {}).get("torch", "")).endswith("+cpu"):
        text = text.replace('"cuda": true', '"cuda": false', 1)
        if json.loads(text) != {**cfg, "cuda": False}:
            raise ValueError(f"{src}: could not set its cuda field to the device used")
    machine = {k: v for k, v in cfg.items() if isinstance(v, str) and v.startswith("/")}
    for v in machine.values():  # a run launched with absolute folders: keep the part from its runs folder on
        text = text.replace(json.dumps(v), json.dumps(portable_path(v)), 1)
    if machine and json.loads(text) != {**cfg, **{k: portable_path(v) for k, v in machine.items()}}:
        raise ValueError(f"{src}: could not rewrite its machine paths")
    dst.write_text(text)
    return cfg


def copy_snapshot(src: Path, dst: Path) -> None:
    """Copy a pretraining snapshot; where the script's arguments it stores (`args`) name a machine's absolute
    folders (a run launched with --runs-dir /abs/...), the copy names them as portable_path does, and every
    weight and other entry is unchanged."""
    import torch

    snap = torch.load(src, map_location="cpu", weights_only=False)
    args = snap.get("args") if isinstance(snap, dict) else None
    machine = {k: v for k, v in (args or {}).items() if isinstance(v, str) and v.startswith("/")}
    if not machine:
        shutil.copy2(src, dst)
        return
    snap["args"] = {**args, **{k: portable_path(v) for k, v in machine.items()}}
    torch.save(snap, dst)
    shutil.copystat(src, dst)


def portable_path(path: str) -> str:
    """A machine's absolute path as the repository names it: relative to the repository when inside it, else
    from its last `runs/` folder on (`/x/y/runs/urlb/...` -> `runs/urlb/...`), else the file's name."""
    p = Path(path)
    if p.is_relative_to(ROOT):
        return str(p.relative_to(ROOT))
    parts = p.parts
    if "runs" in parts:
        return str(Path(*parts[len(parts) - 1 - parts[::-1].index("runs"):]))
    return p.name


# ---------------------------------------------------------------------------------------------
# The share of a run
# ---------------------------------------------------------------------------------------------
def read_scalars(path: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{tag: (steps, values)} from a scalars.csv, steps ascending."""
    by: dict[str, list[tuple[int, float]]] = {}
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        if reader.fieldnames != ["tag", "step", "value"]:
            raise ValueError(f"{path}: expected the header tag,step,value, got {reader.fieldnames}")
        for row in reader:
            by.setdefault(row["tag"], []).append((int(row["step"]), float(row["value"])))
    return {t: (np.array([s for s, _ in sorted(v)]), np.array([x for _, x in sorted(v)])) for t, v in by.items()}


@dataclass
class Share:
    run: str
    """the run folder relative to its --runs root"""
    exp_name: str
    env_id: str
    seed: int
    mmd_lambda: float
    skill_space: str
    frames: int
    end: dict[str, float]
    """end-of-training means of TAGS and of the ratio"""
    curve: tuple[np.ndarray, np.ndarray]
    """(frames, ratio) at every log"""
    run_dir: str | None = None
    """the run folder its config.json names (where it was trained), which a finetuning run's snapshot_path
    points into; None when the config has none"""
    estimator: str = "incomplete"
    """the MMD estimator it trained with (husd_ddpg.py --mmd-estimator; runs from before the flag: the paper's)"""

    @property
    def domain(self) -> str:
        return self.env_id.split("_", 1)[0]


def run_share(run_dir: Path, root: Path, at_frames: int | None = None) -> Share | None:
    """A HUSD pretraining run's MMD share, or None if it is not one or has no scalars.csv; `at_frames`: read as if
    the run had stopped there (its logs after that frame left out), for a longer run beside shorter pilots."""
    cfg = json.loads((run_dir / "config.json").read_text())
    if cfg.get("mode") != "pretrain" or not str(cfg.get("exp_name", "")).startswith("husd"):
        return None
    if not (run_dir / "scalars.csv").exists():
        return None
    sc = read_scalars(run_dir / "scalars.csv")
    missing = [t for t in TAGS if t not in sc]
    if missing:
        raise ValueError(f"{run_dir / 'scalars.csv'} lacks {missing}: was it written by husd_ddpg.py?")
    frames = int(cfg["num_train_frames"])
    if at_frames is not None and at_frames < frames:
        sc = {t: (st[st <= at_frames], v[st <= at_frames]) for t, (st, v) in sc.items()}
        frames = at_frames
    steps, ent_std = sc["charts/r_entropy_std"]
    s2, mmd_std = sc["charts/lambda_r_mmd_std"]
    if not np.array_equal(steps, s2):
        raise ValueError(f"{run_dir / 'scalars.csv'}: the two spreads are logged at different steps")
    if not len(steps):
        return None
    ratio = mmd_std / ent_std
    last = int(steps.max())
    tail = steps >= last - TAIL * frames
    end = {t: float(sc[t][1][sc[t][0] >= last - TAIL * frames].mean()) for t in TAGS}
    end["ratio"] = float(ratio[tail].mean())
    return Share(str(run_dir.relative_to(root)), cfg["exp_name"], cfg["env_id"], int(cfg["seed"]),
                 float(cfg["mmd_lambda"]), cfg.get("mmd_skill_space", "raw"), last, end, (steps, ratio),
                 cfg.get("run_dir"), cfg.get("mmd_estimator", "incomplete"))


def name_base(root: Path, roots: list[Path]) -> Path:
    """The folder a run under `root` is named from: `root` itself, or the folder above it when a report reads
    several roots (two roots can hold the same run path, `pretrain/walker/husd_ddpg/seed0`)."""
    return root.parent if len(roots) > 1 else root


def find_shares(roots: list[Path], unlogged: list[tuple[str, str]] | None = None,
                at_frames: int | None = None) -> list[Share]:
    """The share of every HUSD pretraining run under `roots`; the HUSD pretraining runs without a scalars.csv go
    into `unlogged` as (run folder relative to its name_base, env_id) when a list is given."""
    shares = []
    for root in roots:
        if not root.is_dir():
            raise FileNotFoundError(f"--runs {root} is not a folder")
        base = name_base(root, roots)
        for cfg in sorted(root.rglob("config.json")):
            s = run_share(cfg.parent, base, at_frames)
            if s is not None:
                shares.append(s)
            elif unlogged is not None and not (cfg.parent / "scalars.csv").exists():
                c = json.loads(cfg.read_text())
                if c.get("mode") == "pretrain" and str(c.get("exp_name", "")).startswith("husd"):
                    unlogged.append((str(cfg.parent.relative_to(base)), str(c.get("env_id"))))
    return sorted(shares, key=lambda s: (s.env_id, s.estimator, s.skill_space, s.mmd_lambda, s.exp_name, s.seed))


def maze_ratio(folder: Path) -> float | None:
    """Mean end-of-training ratio over the maze reference runs, or None if there are none."""
    vals = []
    for p in sorted(folder.glob("seed*/scalars.csv")):
        sc = read_scalars(p)
        steps, e = sc["charts/r_entropy_std"]
        _, m = sc["charts/lambda_r_mmd_std"]
        tail = steps >= steps.max() * (1 - TAIL)
        vals.append(float((m[tail] / e[tail]).mean()))
    return float(np.mean(vals)) if vals else None


# ---------------------------------------------------------------------------------------------
# What the skill kernel can tell apart
# ---------------------------------------------------------------------------------------------
def skill_kernel_rows(bandwidths=BANDWIDTHS, skill_dim: int = 64, n: int = 100_000, seed: int = 0) -> list[dict]:
    """What the skill side of the MMD can tell apart, per bandwidth: the Gaussian kernel between two skills.
    URLB: two independent U[0,1]^skill_dim skills scaled by sqrt(12 / skill_dim) (husd_ddpg.raw_skill_scale;
    squared distance 2 on average), its mean and standard deviation over n draws; a batch almost never holds
    two samples of one skill. Maze: one-hot skills, where two different skills are exactly sqrt(2) apart and
    one pair in K shares its skill (kernel 1)."""
    rng = np.random.default_rng(seed)
    scale = math.sqrt(12.0 / skill_dim)
    d2 = (((rng.random((n, skill_dim)) - rng.random((n, skill_dim))) * scale) ** 2).sum(1)
    rows = []
    for b in bandwidths:
        k = np.exp(-d2 / (2 * b * b))
        rows.append({"bandwidth": b, "urlb_mean": float(k.mean()), "urlb_std": float(k.std()),
                     "maze_other_skill": math.exp(-1.0 / (b * b)), "maze_same_skill": 1.0})
    return rows


# ---------------------------------------------------------------------------------------------
# Lambda's rule
# ---------------------------------------------------------------------------------------------
def choose_lambda(shares: list[Share], domain: str | None = None, estimator: str = "incomplete") -> dict:
    """RULE applied to the runs of one domain (None: all the runs given) and estimator: {"rule", "mmd_lambda"
    (None if no candidate qualifies), "ratios" (candidate -> mean end-of-training ratio over seeds, raw side)}."""
    ratios = {}
    for lam in CANDIDATES:
        vals = [s.end["ratio"] for s in shares if s.mmd_lambda == lam and s.skill_space == "raw"
                and s.estimator == estimator and (domain is None or s.domain == domain)]
        if vals:
            ratios[lam] = float(np.mean(vals))
    chosen = next((lam for lam in sorted(ratios) if ratios[lam] >= 1.0), None)
    # a smaller candidate that was not run could qualify: only one below a run candidate whose share is under 1
    # counts as under 1 too (the share grows with lambda in every pilot)
    below = [c for c in CANDIDATES if chosen is not None and c < chosen and c not in ratios
             and not any(r < 1.0 and c < lam for lam, r in ratios.items())]
    return {"rule": RULE, "mmd_lambda": None if below else chosen,
            "ratios": {f"{k:g}": round(v, 6) for k, v in ratios.items()},
            **({"not_run": [f"{c:g}" for c in below]} if below else {})}


def choose_lambdas(shares: list[Share]) -> dict[str, dict[str, dict]]:
    """domain -> estimator -> choose_lambda, for every pair that has runs at a candidate lambda."""
    out: dict[str, dict[str, dict]] = {}
    for d, e in sorted({(s.domain, s.estimator) for s in shares if s.mmd_lambda in CANDIDATES}):
        out.setdefault(d, {})[e] = choose_lambda(shares, d, e)
    return out


# ---------------------------------------------------------------------------------------------
# mmd_share.md, .json and .png
# ---------------------------------------------------------------------------------------------
def share_table(payload: dict) -> list[str]:
    """The runs of an mmd_share.json as a Markdown table: domain, estimator, skill side, lambda, seed, the two
    spreads and their ratio (what docs/urlb.md shows; tests/test_docs.py ties the two)."""
    lines = ["| domain | estimator | skill side | lambda | seed | frames | std of r_entropy | std of lambda r_mmd "
             "| ratio |", "|---|---|---|---|---|---|---|---|---|"]
    for r in payload["runs"]:
        lines.append(f"| {r['env_id'].split('_', 1)[0]} | {r['mmd_estimator']} | {r['mmd_skill_space']} | "
                     f"{r['mmd_lambda']:g} | {r['seed']} | {r['frames']:,} | {r['r_entropy_std']:.3g} | "
                     f"{r['lambda_r_mmd_std']:.3g} | {r['ratio']:.3g} |")
    return lines


def choice_table(payload: dict) -> list[str]:
    """The rule's choices of an mmd_share.json as a Markdown table, per domain and estimator."""
    lines = ["| domain | estimator | ratio at each candidate lambda (raw skill side, mean over seeds) | chosen |",
             "|---|---|---|---|"]
    for d, per in payload["choices"].items():
        for est, c in per.items():
            none = ("none yet: lambda " + ", ".join(c["not_run"]) + " not piloted") if "not_run" in c \
                else "none qualifies"
            lines.append(f"| {d} | {est} | " + ", ".join(f"lambda {k}: {v:.3g}" for k, v in c["ratios"].items())
                         + " | " + (f"{c['mmd_lambda']:g}" if c["mmd_lambda"] is not None else none) + " |")
    return lines


def share_payload(shares: list[Share], maze: float | None, pilot: bool) -> dict:
    """mmd_share.json of these runs: the tail, the maze's ratio, the rule's choices (`pilot` only), the skill
    kernel's rows and each run's end-of-training means."""
    return {"tail_fraction": TAIL, "maze_reference_ratio": maze,
            **({"rule": RULE, "choices": choose_lambdas(shares)} if pilot else {}),
            "skill_kernel": skill_kernel_rows(),
            "runs": [{"run": s.run, "exp_name": s.exp_name, "env_id": s.env_id, "seed": s.seed,
                      "mmd_lambda": s.mmd_lambda, "mmd_estimator": s.estimator, "mmd_skill_space": s.skill_space,
                      "frames": s.frames,
                      **{k.removeprefix("charts/"): round(v, 6) for k, v in s.end.items()}} for s in shares]}


def share_lines(shares: list[Share], maze: float | None, payload: dict, pilot: bool, command: str) -> list[str]:
    """mmd_share.md of these runs (`payload`: their share_payload)."""
    lines = ["# HUSD's MMD term against its entropy term", "",
             f"Generated by `{command}` (see tools/urlb_mmd.py's docstring). End-of-training means over the logs of "
             "the last "
             f"{TAIL:.0%} of each run's frames: the batch means of `r_entropy` and `r_mmd` (before lambda), the "
             "within-batch standard deviations of `r_entropy` and of `lambda * r_mmd`, and their ratio (the MMD "
             "term's share of what the policy feels)."]
    if maze is not None:
        lines += ["", f"Reference: HUSD on the maze square_a at lambda = 15 (`{MAZE_REFERENCE}`, mean over seeds), "
                      f"ratio {maze:.2f}."]
    lines += ["", "| run | lambda | estimator | skill space | frames | r_entropy | r_mmd | std r_entropy | "
                  "std lambda r_mmd | ratio |", "|---|---|---|---|---|---|---|---|---|---|"]
    for s in shares:
        e = s.end
        lines.append(f"| {s.run} | {s.mmd_lambda:g} | {s.estimator} | {s.skill_space} | {s.frames:,} | "
                     f"{e['charts/r_entropy']:.3g} "
                     f"| {e['charts/r_mmd']:.3g} | {e['charts/r_entropy_std']:.3g} | "
                     f"{e['charts/lambda_r_mmd_std']:.3g} | {e['ratio']:.3g} |")
    if pilot:
        lines += ["", f"Rule for HUSD's URLB setting: {RULE}.", "", *choice_table(payload)]
    lines += ["", "## What the skill kernel can tell apart", "",
              "The skill side of the MMD, `k(z, z') = exp(-|z - z'|^2 / (2 sigma^2))` at HUSD's bandwidths. URLB: two "
              "independent 64-dim U[0,1] skills, scaled so that they lie sqrt(2) apart on average (mean and standard "
              "deviation over 100,000 draws, numpy seed 0); a replay batch almost never holds two samples of one "
              "skill. "
              "Maze: 10 one-hot skills, two different ones exactly sqrt(2) apart, one pair in 10 the same skill. The "
              "MMD grows with the contrast between the kernel of matching and of non-matching skills.", "",
              "| bandwidth | URLB: kernel of two skills, mean | URLB: standard deviation | maze: two different skills "
              "| maze: the same skill |", "|---|---|---|---|---|"]
    return lines + [f"| {r['bandwidth']:g} | {r['urlb_mean']:.3g} | {r['urlb_std']:.3g} | "
                    f"{r['maze_other_skill']:.3g} | {r['maze_same_skill']:g} |" for r in payload["skill_kernel"]]


def plot_shares(shares: list[Share], maze: float | None, path: Path) -> None:
    """mmd_share.png: each run's ratio against pretraining frames, one panel per skill side, the maze's ratio
    dashed."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    spaces = sorted({s.skill_space for s in shares})
    fig, axes = plt.subplots(1, len(spaces), figsize=(5 * len(spaces), 3.6), squeeze=False, sharey=True)
    lams = sorted({s.mmd_lambda for s in shares})
    cmap = plt.get_cmap("viridis")
    for ax, space in zip(axes[0], spaces, strict=True):
        for s in (s for s in shares if s.skill_space == space):
            colour = cmap(lams.index(s.mmd_lambda) / max(1, len(lams) - 1))
            ax.plot(s.curve[0], s.curve[1], color=colour, lw=1.2,
                    label=f"lambda {s.mmd_lambda:g}, {s.exp_name} seed {s.seed}")
        if maze is not None:
            ax.axhline(maze, color="k", ls="--", lw=0.8, label=f"maze, lambda 15 ({maze:.2f})")
        ax.axhline(1.0, color="grey", ls=":", lw=0.8)
        ax.set_yscale("log")
        ax.set_title(f"skill side of the MMD: {space}", fontsize=9)
        ax.set_xlabel("pretraining frames")
        ax.legend(fontsize=6)
    axes[0][0].set_ylabel("std(lambda r_mmd) / std(r_entropy)")
    fig.tight_layout()
    fig.savefig(path, dpi=120, metadata={"Software": None})
    plt.close(fig)


def report(shares: list[Share], out: Path, maze: float | None, pilot: bool = True,
           command: str = "python -m tools.urlb_mmd"
           ) -> None:
    """mmd_share.json, .md and .png of these runs into `out`; `pilot`: the runs are the lambda pilot, and the
    rule's choice is part of the outputs (a study's grid chooses nothing)."""
    out.mkdir(parents=True, exist_ok=True)
    payload = share_payload(shares, maze, pilot)
    (out / "mmd_share.json").write_text(json.dumps(payload, indent=2) + "\n")
    (out / "mmd_share.md").write_text("\n".join(share_lines(shares, maze, payload, pilot, command)) + "\n")
    plot_shares(shares, maze, out / "mmd_share.png")

# ---------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------
def main(a: Args) -> None:
    if a.collect is not None:
        if a.into is None:
            raise SystemExit("--collect needs --into: the results folder the runs are copied to")
        for d in collect_runs(Path(a.collect), Path(a.into)):
            print(d)
        return
    if a.at_frames is not None and a.at_frames < 1:
        raise SystemExit(f"error: --at-frames must be a positive frame count, got {a.at_frames}")
    shares = find_shares([Path(r) for r in a.runs], at_frames=a.at_frames)
    if not shares:
        raise SystemExit(f"no HUSD pretraining run with a scalars.csv under {', '.join(a.runs)}")
    maze = maze_ratio(ROOT / a.maze_reference) if a.maze_reference else None
    report(shares, Path(a.out), maze, command=" ".join(["python -m tools.urlb_mmd --runs", *a.runs, "--out", a.out]
                                                       + ([f"--at-frames {a.at_frames}"] if a.at_frames else [])))
    for s in shares:
        print(f"{s.run}: lambda {s.mmd_lambda:g} {s.skill_space}: ratio {s.end['ratio']:.3g}"
              f"{'' if math.isfinite(s.end['ratio']) else ' (not finite)'}")


if __name__ == "__main__":
    try:
        main(tyro.cli(Args, prog="python -m tools.urlb_mmd"))
    except (FileExistsError, FileNotFoundError) as e:
        sys.exit(f"error: {e}")
