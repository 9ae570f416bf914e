"""The paper's maze study (Sec. 4.1, Fig. 2-4 and the lambda ablation of Fig. 8), with numbers.

    python -m tools.maze_report --launch          # run what is missing (2 at a time), then write figures and tables
    python -m tools.maze_report                   # rebuild figures and tables from the committed trajectories
    python -m tools.maze_report --runs-from DIR   # ... from the trajectory files under DIR instead

The study: HUSD, CIC, MOSS, BeCL and APT on square_a and square_tree (10 skills; APT has no skills, its 10
"skills" are 10 groups of 20 rollouts of the same policy), HUSD, CIC and MOSS on square_tree with 30
skills, HUSD's lambda in {0, 10, 1e2, 1e3, 1e4, 1e5} on square_a (the paper's values; the default, 15, is
the `husd` run), all at one batch for every method (STUDY_BATCH), and the five methods on square_a at the
other batch (`<method>_batch<b>`: does the batch decide the comparison?); 3 seeds (0, 1, 2) each, the
paper's budget (2,500 episodes x 50 steps), every script's default maze settings otherwise. Each run is
`runs/maze/<maze>/<method>/seed<k>/`; a finished run (done.json) is skipped, an interrupted one is resumed
from its checkpoint, and a failed one (its exit code and log tail in failed.json) is skipped until
`--retry-failed`. So the same command can be repeated after any interruption. `--seeds 0`,
`--part core|tree30|lambda|batch`, `--mazes square_a` or `--methods cic ...` launches a subset; the order
is seed by seed so that the first seed of every panel finishes first.

Every number comes from the sampled trajectories (exploration noise on) that each run writes, copied to
`results/maze/<maze>/<method>/seed<k>/trajectories.npz`:
coverage of all states and of final states (bins 0.5 and 0.1), 1-NN skill accuracy from final states
and from whole trajectories, a lower bound on I(final state; skill) in nats, and the MMD-Agg test of
independence between final states and skills. Means and standard errors over seeds, a uniform
random-policy row, the comparisons (HUSD against each method, random actions against each, each lambda
against lambda 0, each batch against the other: `verdicts.RULE` on the per-seed values), `tables.md` and
`summary.json`, and the figures, go to `results/maze/`.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import torch
from scipy.cluster.hierarchy import fcluster, linkage
from scipy.special import logsumexp

import maze_env
import mmd
from tools import verdicts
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


def expected_batch(method: str) -> int | None:
    """The batch size of the grid's runs named `method` (None: not a run of the grid)."""
    for run in study_runs([0], PARTS + EXTRA_PARTS):
        if run.method == method:
            flags = run.flags
            return int(flags[flags.index("--batch-size") + 1]) if "--batch-size" in flags else SCRIPT_BATCH
    return None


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
           "--run-dir", str(run_dir), "--threads", "1", "--no-progress", "--resume", "--checkpoint-every", "25000",
           *run.flags, *extra]
    log_path = run_dir.parent / f"seed{run.seed}.log"
    print(f"start {run.rel}: {' '.join(cmd[1:])}", flush=True)
    with log_path.open("a") as log:
        rc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT).returncode
    if rc != 0:
        tail = log_path.read_text().splitlines()[-15:]
        failed.write_text(json.dumps({"returncode": rc, "command": cmd, "log_tail": tail}, indent=2) + "\n")
        print(f"FAILED {run.rel} (exit {rc}); see {log_path}", flush=True)
        return "failed"
    collect(run, runs_dir, out_dir)
    print(f"done {run.rel}", flush=True)
    return "done"


def script_module(run: Run):
    import importlib

    return importlib.import_module(run.script.removesuffix(".py"))


def resolved_config(run: Run, extra: tuple[str, ...] = ()) -> dict:
    """The settings the study's command for `run` resolves to (the script's own defaults filled in)."""
    import tyro

    mod = script_module(run)
    args = tyro.cli(mod.Args, args=["--env-id", run.maze, "--seed", str(run.seed), *run.flags, *extra])
    args, _ = mod.resolve(args)
    return {k: v for k, v in vars(args).items() if k not in mod.RUN_CONTROL_FLAGS}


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


SCALARS = ("charts/r_entropy", "charts/r_mmd", "charts/r_entropy_std", "charts/lambda_r_mmd_std", "charts/r_becl",
           "charts/batch_reward", "charts/control_fraction", "losses/critic_loss", "losses/cpc_loss")
"""The training curves a claim may cite, kept beside each committed run as scalars.csv (the TensorBoard
events themselves stay in runs/)."""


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
    for name in ("trajectories.npz", "metrics.json", "skills.png", "config.json", "done.json", "adopted_from.json"):
        if (src / name).exists():
            replace_atomically(dst / name, lambda tmp, name=name: shutil.copy2(src / name, tmp))
    if any(src.glob("events.out.tfevents.*")):
        csv_text = training_scalars(src)
        replace_atomically(dst / "scalars.csv", lambda tmp: tmp.write_text(csv_text))


# ---------------------------------------------------------------------------------------------
# Metrics
# ---------------------------------------------------------------------------------------------
def split_masks(K: int, M: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Two complementary (K, M) masks over trajectory indices, the same indices for every skill."""
    perm = np.random.default_rng(seed).permutation(M)
    a = np.zeros((K, M), dtype=bool)
    a[:, perm[: M // 2]] = True
    return a, ~a


def kde_log_posterior(train: np.ndarray, test: np.ndarray, h: float, loo: bool = False) -> np.ndarray:
    """log q(k | x) for every test point x and skill k, q the Bayes posterior (uniform prior) of one
    Gaussian kernel density per skill fitted on train (K, m, d); test (n, d) -> (n, K). With `loo`, test
    is train flattened and each point leaves itself out of its own skill's density."""
    K, m, d = train.shape
    d2 = ((test[:, None, None, :] - train[None]) ** 2).sum(-1)  # (n, K, m)
    logk = -d2 / (2 * h * h)
    if loo:
        n_idx = np.arange(K * m)
        logk[n_idx, n_idx // m, n_idx % m] = -np.inf
    counts = m - 1 if loo else m
    log_dens = logsumexp(logk, axis=2) - math.log(counts) - d / 2 * math.log(2 * math.pi * h * h)
    return log_dens - logsumexp(log_dens, axis=1, keepdims=True)


def mutual_information_bound(final: np.ndarray, seed: int,
                             bandwidths: tuple[float, ...] = (0.02, 0.05, 0.1, 0.2, 0.4, 0.8, 1.6),
                             floor: float = 0.01) -> float:
    """Barber-Agakov lower bound on I(final state; skill) in nats: log K + E log q(z | s), evaluated on
    held-out trajectories, 2-fold over trajectory indices and averaged. q is the posterior of per-skill
    Gaussian kernel density estimates (bandwidth chosen by the leave-one-out posterior likelihood on the
    training half), mixed with the uniform posterior: q = (1 - floor) q_kde + floor / K. Any q gives a
    valid bound; the floor keeps one held-out point that lands off its skill's tight training cluster
    from costing hundreds of nats (seen on HUSD runs with a kernel 0.02 wide), and costs at most
    -log(1 - floor), 0.01 nats, when the skills are perfectly separated. At most log K; close to 0 when
    final states say nothing about the skill."""
    x = np.asarray(final, dtype=np.float64)
    K, M = x.shape[:2]
    if M < 4:
        raise ValueError(f"the information bound needs >= 4 trajectories per skill, got {M}")
    if not 0 < floor < 1:
        raise ValueError(f"floor must be in (0, 1), got {floor}")
    d = x.shape[-1]

    def mean_log_q(train: np.ndarray, points: np.ndarray, h: float, loo: bool = False) -> float:
        """E log q(own skill | x) over points (K, n, d), the skill being the first index."""
        labels = np.repeat(np.arange(K), points.shape[1])
        log_kde = kde_log_posterior(train, points.reshape(-1, d), h, loo)[np.arange(len(labels)), labels]
        return float(np.logaddexp(math.log1p(-floor) + log_kde, math.log(floor / K)).mean())

    values = []
    a, b = split_masks(K, M, seed)
    for train_mask, test_mask in ((a, b), (b, a)):
        tr, te = x[train_mask].reshape(K, -1, d), x[test_mask].reshape(K, -1, d)
        h = max(bandwidths, key=lambda h: mean_log_q(tr, tr, h, loo=True))
        values.append(math.log(K) + mean_log_q(tr, te, h))
    return float(np.mean(values))


def independence_test(final: np.ndarray, layout: str, seed: int) -> dict[str, float]:
    """MMD-Agg test of independence between final state and skill: the (state, one-hot skill) pairs of
    half of the trajectories against the pairs of the other half with their skills shuffled (a sample
    of the product of the marginals). States are scaled to [0, 1] by the maze bounds; the bandwidths are
    the HUSD reward's. Returns the largest of the per-bandwidth incomplete MMD^2 statistics, the smallest
    p-value and whether the aggregated test rejects independence at level 0.05."""
    x = np.asarray(final, dtype=np.float64)
    K, M = x.shape[:2]
    bounds = maze_env.get_layout(layout).bounds
    s = (x - bounds[:, 0]) / (bounds[:, 1] - bounds[:, 0])
    onehot = np.broadcast_to(np.eye(K)[:, None, :], (K, M, K))
    a, b = split_masks(K, M, seed)
    rng = np.random.default_rng(seed + 1)
    joint = np.concatenate([s[a], onehot[a]], 1)
    product = np.concatenate([s[b], onehot[b][rng.permutation(int(b.sum()))]], 1)
    order = rng.permutation(len(joint))  # the incomplete design pairs neighbours: do not pair by skill
    res = mmd.mmd_agg_test(torch.as_tensor(joint[order]), torch.as_tensor(product[order]),
                           torch.linspace(0.1, 1.0, 5, dtype=torch.float64), R=len(joint) - 1,
                           generator=torch.Generator().manual_seed(seed))
    return {"mmd_statistic": float(res.statistic.max()), "mmd_p_value": float(res.p_value.min()),
            "mmd_reject": bool(res.reject)}


MODE_LINK = 0.25  # half the coarse coverage bin: final states closer than this (in a chain) share a place


def final_state_modes(final: np.ndarray, link: float = MODE_LINK) -> dict[str, float]:
    """How many distinct places the K skills end in, and how reliably each skill ends in its own.

    Single-linkage clusters of all final states (K, M, 2): two states share a cluster when a chain of
    final states, each within `link` of the next, joins them (Euclidean, the walls are ignored). A skill's
    mode is the cluster holding most of its final states. `final_modes`: the number of distinct modes over
    the skills (K: every skill ends somewhere else; 1: all end in one place). `mode_purity`: the fraction
    of final states that lie in their own skill's mode (1: every rollout of a skill ends in the same place).
    `final_spread`: the mean distance of a skill's final states to their centroid.
    Accuracy alone cannot tell skills that are spread out from skills that are tight but share a place."""
    K, M, _ = final.shape
    labels = fcluster(linkage(final.reshape(K * M, 2), "single"), link, "distance").reshape(K, M)
    modes = np.array([np.bincount(row).argmax() for row in labels])
    spread = np.linalg.norm(final - final.mean(1, keepdims=True), axis=-1).mean()
    return {"final_modes": float(len(set(modes.tolist()))), "mode_purity": float(np.mean(labels == modes[:, None])),
            "final_spread": float(spread)}


CORNER_TOL = 0.02  # a step is at most action_range (0.2) long; walls stop the noise exactly at the wall


def corner_share(final: np.ndarray, layout: str, tol: float = CORNER_TOL) -> float:
    """Fraction of final states (..., 2) in a corner: within `tol` of a vertical and of a horizontal wall
    segment of the layout (exploration noise cannot spread a state that two walls hold)."""
    walls = maze_env.get_layout(layout).walls  # (W, 2, 2) axis-aligned unit segments
    p = final.reshape(-1, 1, 2)
    lo, hi = walls.min(1)[None], walls.max(1)[None]  # (1, W, 2)
    dist = np.linalg.norm(p - np.clip(p, lo, hi), axis=-1)  # (N, W): point to segment
    vertical = np.isclose(walls[:, 0, 0], walls[:, 1, 0])
    near = dist <= tol
    return float(np.mean(near[:, vertical].any(1) & near[:, ~vertical].any(1)))


def trajectory_metrics(positions: np.ndarray, layout: str, seed: int) -> dict[str, float]:
    """Every number of the study for one set of sampled trajectories (K, M, T+1, 2)."""
    final = positions[:, :, -1]
    disc = maze_env.skill_discriminability(positions, seed=seed)
    return {"coverage_all_0.5": maze_env.coverage(positions, layout, 0.5),
            "coverage_all_0.1": maze_env.coverage(positions, layout, 0.1),
            "coverage_final_0.5": maze_env.coverage(final, layout, 0.5),
            "coverage_final_0.1": maze_env.coverage(final, layout, 0.1),
            "final_state_accuracy": disc["final_state_accuracy"], "trajectory_accuracy": disc["trajectory_accuracy"],
            "mi_final_nats": mutual_information_bound(final, seed), **final_state_modes(final),
            "final_in_corner": corner_share(final, layout),
            **independence_test(final, layout, seed)}


PLACES_BATCH, PLACES_R = 32768, 31  # many independent samples, few pairs each: Monte Carlo sd ~3e-4


def mmd_of_places(places: int, spread: float, K: int = 10, sep: float = 3.0, seed: int = 0) -> float:
    """HUSD's batch-mean MMD reward (`mmd.skill_mmd_reward`; states = raw positions, one-hot skills, the
    script's default bandwidths) when the K skills end in `places` spots: skill z at spot z mod `places`
    (the spots `sep` apart on a circle, far beyond the widest kernel) with isotropic Gaussian `spread`.

    No training: it shows what the MMD term alone prefers, tight shared spots or many spread-out ones."""
    bandwidths = script_module(Run("square_a", "husd", 0)).Args.mmd_bandwidths  # the dataclass default
    n = PLACES_BATCH
    g = torch.Generator().manual_seed(seed)
    z, z_indep = torch.randint(0, K, (n,), generator=g), torch.randint(0, K, (n,), generator=g)
    angle = 2 * math.pi * (z % places).double() / places
    radius = sep / (2 * math.sin(math.pi / places)) if places > 1 else 0.0  # neighbouring spots `sep` apart
    states = radius * torch.stack([angle.cos(), angle.sin()], 1) + spread * torch.randn(n, 2, generator=g,
                                                                                      dtype=torch.float64)
    eye = torch.eye(K, dtype=torch.float64)
    return float(mmd.skill_mmd_reward(states, eye[z], eye[z_indep], bandwidths, PLACES_R).mean())


PLACES_GRID, SPREADS = (1, 2, 3, 4, 5, 10), (0.03, 0.27)  # spreads: those of lambda >= 1e3 and of the default


def places_table() -> list[str]:
    """The MMD term's preference, computed: its value for K = 10 skills in G places of a given spread."""
    head = "| spread of each spot | " + " | ".join(f"G = {G}" for G in PLACES_GRID) + " |"
    lines = ["### What the MMD term alone prefers (computed, no training)", "",
             "HUSD's batch-mean MMD reward (`mmd.skill_mmd_reward` on raw positions, one-hot skills, the default "
             f"bandwidths, batch {PLACES_BATCH}, R = {PLACES_R}) when the 10 skills end in G spots, 3 apart "
             "(skill z at spot z mod G), each spot a Gaussian of the given spread (compare the column 'final "
             "spread' above).", "",
             head, "|---|" + "---|" * len(PLACES_GRID)]
    for spread in SPREADS:
        lines.append(f"| {spread} | " + " | ".join(f"{mmd_of_places(G, spread):.4f}" for G in PLACES_GRID) + " |")
    return [*lines, ""]


COLUMNS = [("coverage_all_0.5", "cov. all 0.5"), ("coverage_all_0.1", "cov. all 0.1"),
           ("coverage_final_0.5", "cov. final 0.5"), ("coverage_final_0.1", "cov. final 0.1"),
           ("final_state_accuracy", "acc. final"), ("trajectory_accuracy", "acc. traj."),
           ("mi_final_nats", "I(final; z) nats"), ("final_modes", "final modes"), ("mode_purity", "mode purity"),
           ("final_spread", "final spread"), ("final_in_corner", "final in corner"),
           ("mmd_statistic", "MMD-Agg stat.")]


# ---------------------------------------------------------------------------------------------
# Reading runs and aggregating
# ---------------------------------------------------------------------------------------------
@functools.cache
def trained_before_core_fix(commit: str | None) -> bool:
    """Whether the commit that trained a run comes before CORE_FIX (a run naming no commit, or one this
    repository's history does not hold, counts as before: it cannot be shown to be current)."""
    if not commit:
        return True
    rc = subprocess.run(["git", "merge-base", "--is-ancestor", CORE_FIX, commit], cwd=ROOT, capture_output=True,
                        timeout=30).returncode
    return rc != 0


def read_runs(src: Path) -> dict[tuple[str, str], dict[int, dict]]:
    """{(maze, method): {seed: {"positions", "skills", "meta", "minutes", "commit"}}} for every
    src/<maze>/<method>/seed<k>/trajectories.npz (a run writes it when it finishes, atomically); "commit"
    is the git commit in the run's config.json (None without one)."""
    found: dict[tuple[str, str], dict[int, dict]] = {}
    for path in sorted(src.glob("*/*/seed*/trajectories.npz")):
        maze, method, seed_dir = path.parts[-4:-1]
        if maze not in maze_env.LAYOUTS:
            raise ValueError(f"{path}: {maze!r} is not a maze layout; allowed: {', '.join(maze_env.LAYOUTS)}")
        try:
            seed = int(seed_dir.removeprefix("seed"))
        except ValueError:
            raise ValueError(f"{path}: the folder must be named seed<k>, got {seed_dir!r}") from None
        data = maze_env.load_trajectories(path)
        done = path.parent / "done.json"
        try:
            time_s = json.loads(done.read_text()).get("time_s") if done.exists() else None
        except json.JSONDecodeError as e:
            raise ValueError(f"{done} is not valid JSON: {e}") from e
        data["minutes"] = math.nan if time_s is None else time_s / 60  # None: a resume lost the earlier share
        cfg = path.parent / "config.json"
        try:
            config = json.loads(cfg.read_text()) if cfg.exists() else {}
            data["commit"], data["batch_size"] = config.get("git_commit"), config.get("batch_size")
        except json.JSONDecodeError as e:
            raise ValueError(f"{cfg} is not valid JSON: {e}") from e
        if data["meta"].get("layout", maze) != maze:
            raise ValueError(f"{path} holds trajectories of {data['meta']['layout']!r}, not of {maze!r}")
        found.setdefault((maze, method), {})[seed] = data
    return found


def mean_se(values: list[float]) -> tuple[float, float]:
    v = np.asarray(values, dtype=np.float64)
    return float(v.mean()), float(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else float("nan")


def aggregate(per_seed: dict[int, dict]) -> dict:
    out = {"seeds": sorted(per_seed), "n": len(per_seed)}
    for key, _ in COLUMNS:
        out[key] = mean_se([m[key] for m in per_seed.values()])
    out["mmd_rejections"] = int(sum(m["mmd_reject"] for m in per_seed.values()))
    return out


def random_policy(maze: str, K: int, M: int, T: int, seeds: list[int]) -> dict[int, dict]:
    """The uniform-random-action row: K groups of M random walks of T steps from the start."""
    return {s: trajectory_metrics(maze_env.random_walk(maze, K * M, T, seed=s).reshape(K, M, T + 1, 2), maze, s)
            for s in seeds}


def fmt(ms: tuple[float, float]) -> str:
    m, se = ms
    return f"{m:.2f}" if math.isnan(se) else f"{m:.2f} ± {se:.2f}"


def table(title: str, rows: dict[str, dict]) -> list[str]:
    head = "| method | seeds | frames | " + " | ".join(c for _, c in COLUMNS) + " | MMD-Agg rejects | minutes |"
    lines = [f"### {title}", "", head, "|" + "---|" * (len(COLUMNS) + 5)]
    for name, r in rows.items():
        cells = " | ".join(fmt(r[k]) for k, _ in COLUMNS)
        minutes = "-" if "minutes" not in r or math.isnan(r["minutes"][0]) else f"{r['minutes'][0]:.0f}"
        lines.append(f"| {name} | {r['n']} | {r['frames']} | {cells} | {r['mmd_rejections']}/{r['n']} | {minutes} |")
    return [*lines, ""]


HEADLINE = (("coverage_all_0.5", "coverage"), ("final_state_accuracy", "final-state acc."),
            ("mi_final_nats", "I(final; z) nats"))


def headline(agg: dict) -> list[str]:
    """The study in one table: every method on both mazes, 10 skills, at the study's batch."""
    methods = [*SCRIPTS, "random"]
    if not any(f"{maze}/{m}" in agg for maze in MAZES for m in SCRIPTS):
        return []
    cols = [f"{maze}: {label}" if i == 0 else label for maze in MAZES for i, (_, label) in enumerate(HEADLINE)]
    lines = [f"### Headline: 10 skills, both mazes, batch {STUDY_BATCH}", "",
             "Coverage: all sampled states, bins 0.5; final-state accuracy: 1-NN, chance 0.10; I(final; z): at "
             "most ln 10 = 2.30 nats. Mean ± standard error over the seeds in the 'seeds' column (square_a, "
             "square_tree).", "",
             "| method | seeds | " + " | ".join(cols) + " |", "|---|---|" + "---|" * len(cols)]
    for m in methods:
        cells, seeds = [], []
        for maze in MAZES:
            a = agg.get(f"{maze}/{m}")
            seeds.append("-" if a is None else str(a["n"]))
            cells += ["-" if a is None else fmt(a[key]) for key, _ in HEADLINE]
        name = "uniform random actions" if m == "random" else NAMES[m]
        lines.append(f"| {name} | {', '.join(seeds)} | " + " | ".join(cells) + " |")
    return [*lines, ""]


# ---------------------------------------------------------------------------------------------
# Comparisons
# ---------------------------------------------------------------------------------------------
COMPARISON_REPS = 50_000
COMPARED = {"coverage_all_0.5": "coverage", "final_state_accuracy": "final-state accuracy",
            "mi_final_nats": "I(final; z)"}
"""the metrics the comparisons look at (higher is better for each), and their names in the table"""
RANDOM = "uniform random actions"


def comparison_specs() -> list[tuple[str, str, str, str, str, str]]:
    """(maze, metric, run group A, name of A, run group B, name of B) of every comparison the study draws:
    on each maze HUSD against every other method and random actions against every method; the 30-skill runs
    likewise; each lambda against lambda 0 (the entropy reward alone); each method at the other batch against
    the study's, and HUSD against every other method at the other batch."""
    specs = []
    for maze in MAZES:
        for metric in COMPARED:
            specs += [(maze, metric, "husd", "HUSD", m, NAMES[m]) for m in SCRIPTS if m != "husd"]
        specs += [(maze, "coverage_all_0.5", "random", RANDOM, m, NAMES[m]) for m in SCRIPTS]
    for metric in COMPARED:
        specs += [("square_tree", metric, "husd_30skills", "HUSD, 30 skills", f"{m}_30skills", f"{NAMES[m]}, 30 skills")
                  for m in SKILLS30 if m != "husd"]
    specs += [("square_tree", "coverage_all_0.5", "random_30skills", f"{RANDOM}, 30 skills", f"{m}_30skills",
               f"{NAMES[m]}, 30 skills") for m in SKILLS30]
    for lam in sorted({*LAMBDAS, DEFAULT_LAMBDA} - {0}):
        group = "husd" if lam == DEFAULT_LAMBDA else f"husd_lambda{lam}"
        specs += [("square_a", metric, group, f"lambda {lam:g}", "husd_lambda0", "lambda 0") for metric in COMPARED]
    two = ("coverage_all_0.5", "final_state_accuracy")
    for m in SCRIPTS:
        specs += [("square_a", metric, f"{m}_batch{OTHER_BATCH}", f"{NAMES[m]}, batch {OTHER_BATCH}", m,
                   f"{NAMES[m]}, batch {STUDY_BATCH}") for metric in two]
    specs += [("square_a", metric, f"husd_batch{OTHER_BATCH}", f"HUSD, batch {OTHER_BATCH}", f"{m}_batch{OTHER_BATCH}",
               f"{NAMES[m]}, batch {OTHER_BATCH}") for metric in two for m in SCRIPTS if m != "husd"]
    return specs


def comparisons(per_seed: dict[str, dict[int, dict]], reps: int, seed: int) -> list[dict]:
    """Every comparison of comparison_specs() whose two run groups are in `per_seed`, by `verdicts.RULE` on the
    per-seed values (the difference of the means over seeds; each comparison seeded on its own)."""
    out = []
    for maze, metric, a, name_a, b, name_b in comparison_specs():
        ka, kb = f"{maze}/{a}", f"{maze}/{b}"
        if ka not in per_seed or kb not in per_seed:
            continue
        x, y = ([[v[metric]] for _, v in sorted(per_seed[k].items())] for k in (ka, kb))
        out.append({"name": f"{maze} {COMPARED[metric]}: {name_a} vs {name_b}", "maze": maze, "metric": metric,
                    "a": a, "b": b, "seeds": [len(x), len(y)],
                    **verdicts.compare(np.array(x), np.array(y), reps, seed, statistic="mean")})
    return out


COMPARISON_COLUMNS = ("comparison", "seeds", "difference of the means [95% CI]", "P(A > B) [95% CI]", "verdict")


def comparison_cells(c: dict) -> dict[str, str]:
    """One comparison of summary.json as the cells of its row in tables.md, by column (the docs quote them)."""
    return dict(zip(COMPARISON_COLUMNS, (c["name"], f"{c['seeds'][0]} vs {c['seeds'][1]}",
                                         verdicts.interval(c["difference"], 2), verdicts.interval(c["improvement"],
                                                                                                  2, sign=False),
                                         c["verdict"]), strict=True))


def comparisons_table(comps: list[dict]) -> list[str]:
    if not comps:
        return []
    lines = ["### Comparisons", "", f"Verdict rule: {verdicts.RULE} Here each run is one sample: A - B is the "
             "difference of the means over seeds of the metric (higher is better for each); "
             f"{COMPARISON_REPS:,} bootstrap replications, seed 0.", "",
             "| " + " | ".join(COMPARISON_COLUMNS) + " |", "|" + "---|" * len(COMPARISON_COLUMNS)]
    return [*lines, *("| " + " | ".join(comparison_cells(c).values()) + " |" for c in comps), ""]


# ---------------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------------
CAPTION = ("Each colour is one skill: 20 trajectories of 50 steps sampled from it with exploration noise on. "
           "Black dot: the start; black lines: walls.")


def median_seed(metrics: dict[int, dict]) -> int:
    """The seed whose all-state coverage (bin 0.5) is the median of its group: the shown seed is chosen by a
    rule, not by eye (the lower middle one for an even count; equal coverages in seed order)."""
    order = sorted(metrics, key=lambda s: (metrics[s]["coverage_all_0.5"], s))
    return order[(len(order) - 1) // 2]


def figure(panels: list[tuple[str | None, str, dict | None]], ncols: int, path: Path, caption: str) -> None:
    """One panel per (title, maze, trajectory data or None for a run not done), the paper's style, with the
    caption under the panels."""
    import textwrap

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nrows = math.ceil(len(panels) / ncols)

    def aspect(maze: str) -> float:  # height / width of a maze's bounds; 1 for an empty place
        if not maze:
            return 1.0
        (x0, x1), (y0, y1) = maze_env.get_layout(maze).bounds
        return (y1 - y0) / (x1 - x0)

    # each row as tall as its tallest maze needs (a wide maze's row is lower), plus room for the titles
    heights = [max(aspect(maze) for _, maze, _ in panels[r * ncols:(r + 1) * ncols]) * 3.0 + 0.5 for r in range(nrows)]
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.0 * ncols, sum(heights)), squeeze=False, layout="constrained",
                             gridspec_kw={"height_ratios": heights})
    for ax, (title, maze, data) in zip(axes.flat, panels, strict=False):
        if data is None:  # a run not done; no title: an empty place in the grid
            ax.set_axis_off()
            ax.set_title(f"{title}\n(not run)" if title else "", fontsize=9)
            continue
        maze_env.plot_trajectories(data["positions"], data["skills"], maze, ax=ax)
        ax.set_title(title, fontsize=9)
    for ax in list(axes.flat)[len(panels):]:
        ax.set_axis_off()
    fig.text(0.01, 0, textwrap.fill(caption, width=int(32 * ncols)), fontsize=8, va="top", ha="left")
    replace_atomically(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png", bbox_inches="tight"))
    plt.close(fig)


def study_figures(runs: dict, metrics: dict[str, dict[int, dict]], out: Path) -> dict[str, dict]:
    """The paper's Figs. 2-4 and 8 at each group's median seed (figure_<name>.png) and with every seed
    (figure_<name>_seeds.png, one row per seed). Returns {figure: {"caption", "shown": {panel: seed}}}."""
    groups = {
        "methods": ([(f"{NAMES[m]}, {maze}", maze, m) for maze in MAZES for m in SCRIPTS], len(SCRIPTS),
                    "HUSD, CIC, MOSS, BeCL and APT on both mazes, 10 skills (the paper's Figs. 2-3; APT has no "
                    "skills: its colours are 10 groups of 20 rollouts of its one policy)."),
        "30skills": ([(f"{NAMES[m]}, 30 skills", "square_tree", f"{m}_30skills") for m in SKILLS30], len(SKILLS30),
                     "30 skills on square_tree (the paper's Fig. 4)."),
        "lambda": ([(f"lambda = {lam:g}" + (" (default)" if lam == DEFAULT_LAMBDA else ""), "square_a",
                     "husd" if lam == DEFAULT_LAMBDA else f"husd_lambda{lam}") for lam in sorted({*LAMBDAS,
                                                                                                 DEFAULT_LAMBDA})],
                   4, "HUSD's lambda on square_a (the paper's Fig. 8 and the default, 15)."),
    }
    if any(("square_a", method) in runs for method, _, _ in LARGE_LAMBDA):
        groups["large_lambda"] = ([(f"lambda = {lam:g}", "square_a", f"husd_lambda{lam}") for lam in (10000, 100000)]
                                  + [(label.replace(", ", "\n", 1), "square_a", method)
                                     for method, _, label in LARGE_LAMBDA], 4,
                                  "Large lambdas and the probes of why they collapse, on square_a.")
    shown_all = {}
    for name, (panels, ncols, what) in groups.items():
        shown, median_panels = {}, []
        for title, maze, method in panels:
            per_seed = runs.get((maze, method), {})
            if not per_seed:
                median_panels.append((title, maze, None))
                continue
            seed = median_seed(metrics[f"{maze}/{method}"])
            shown[f"{maze}/{method}"] = seed
            n = len(per_seed)
            note = f"seed {seed}" + (", the only seed" if n == 1 else f", median of {n}" if n % 2 else
                                     f", lower coverage of the middle 2 of {n}" if n > 2 else ", lower coverage of 2")
            median_panels.append((f"{title}\n{note}", maze, per_seed[seed]))
        caption = (f"{what} {CAPTION} Each panel shows the median seed of its runs by all-state coverage (bin 0.5), "
                   "named in its title (of an even number of seeds, the lower-coverage one of the middle two: with 2 "
                   f"seeds, the seed of lower coverage); figure_{name}_seeds.png shows every seed.")
        figure(median_panels, ncols, out / f"figure_{name}.png", caption)
        seeds = sorted({s for _, maze, method in panels for s in runs.get((maze, method), {})})
        seed_panels = []  # each row of the median figure becomes one row per seed
        for row in range(0, len(panels), ncols):
            for s in seeds:
                chunk = [(f"{title}\nseed {s}", maze, runs.get((maze, method), {}).get(s))
                         for title, maze, method in panels[row:row + ncols]]
                seed_panels += chunk + [(None, "", None)] * (ncols - len(chunk))
        if seeds:
            figure(seed_panels, ncols, out / f"figure_{name}_seeds.png",
                   f"{what} {CAPTION} One row per seed; 'not run': that seed of the run is not done.")
        shown_all[name] = {"caption": caption, "shown": shown}
    return shown_all


# ---------------------------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------------------------
SIGNIFICANT = 10
"""summary.json keeps this many significant digits: the metrics' last bits vary with the machine's
floating-point reduction order (threads), and a rerun must write the same file"""


def rounded(x):
    """x with every float (numpy's too) rounded to SIGNIFICANT significant digits, recursively."""
    if isinstance(x, dict):
        return {k: rounded(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [rounded(v) for v in x]
    if isinstance(x, float | np.floating):
        return float(f"{float(x):.{SIGNIFICANT}g}")
    return x


def report(src: Path, out: Path, allow_stale: bool = False) -> dict:
    """Figures, tables.md and summary.json under `out` from the trajectory files under `src`. Runs trained
    before CORE_FIX are refused, or with `allow_stale` reported under a warning that names them."""
    runs = read_runs(src)
    if not runs:
        raise FileNotFoundError(f"no finished runs under {src} (expected <maze>/<method>/seed<k>/trajectories.npz)")
    stale = sorted(f"{maze}/{method}/seed{s}" for (maze, method), seeds in runs.items() for s, d in seeds.items()
                   if trained_before_core_fix(d["commit"]))
    if stale and not allow_stale:
        raise ValueError(f"{len(stale)} run(s) under {src} were trained before the straight-through action clamp "
                         f"(commit {CORE_FIX[:7]}) or name no commit in config.json, e.g. {stale[0]}; retrain them "
                         "(python -m tools.maze_report --launch) or pass --allow-stale to report them, marked")
    wrong = []
    for (maze, method), seeds in sorted(runs.items()):
        grid = expected_batch(method)
        wrong += [f"{maze}/{method}/seed{s} (batch {d['batch_size']}, the grid's is {grid})"
                  for s, d in sorted(seeds.items())
                  if d["batch_size"] is not None and grid not in (None, d["batch_size"])]
    if wrong:
        raise ValueError(f"{len(wrong)} run(s) under {src} were trained at another batch than their place in the "
                         f"study's grid (STUDY_BATCH = {STUDY_BATCH}): {', '.join(wrong)}; move them out or retrain")
    out.mkdir(parents=True, exist_ok=True)
    if src.resolve() != out.resolve():
        for (maze, method), seeds in runs.items():
            for seed in seeds:
                collect(Run(maze, method, seed), src, out)
    summary: dict = {"per_seed": {}, "aggregate": {}, "stale_runs": stale}
    warning = [f"**Stale: {len(stale)} of {sum(map(len, runs.values()))} runs were trained before the straight-"
               f"through action clamp (commit {CORE_FIX[:7]}); their numbers are not what the current scripts "
               f"produce: {', '.join(stale)}.**", ""] if stale else []
    lines = ["# Maze study", "", *warning,
             "Generated by `python -m tools.maze_report` from the sampled trajectories (exploration noise on, 20 per "
             "skill) of each run; mean ± standard error over seeds. Coverage: fraction of free-space bins "
             "visited (bin side 0.5 or 0.1) by all states or by final states only. Accuracy: held-out 1-NN "
             "skill classification (chance 1/K). I(final; z): Barber-Agakov lower bound with a kernel-density "
             "posterior, held out (at most ln K = 2.30 nats for 10 skills, 3.40 for 30). Final modes: the number of "
             f"distinct places the skills end in (single-linkage clusters of the final states, link {MODE_LINK}; a "
             "skill's place is the cluster holding most of its final states; at most K); mode purity: the fraction "
             "of final states in their skill's place (1: each skill always ends in the same place); final spread: "
             "the mean distance of a skill's final states to their centroid; final in corner: the fraction of final "
             f"states within {CORNER_TOL} of a vertical and a horizontal wall. MMD-Agg: largest "
             "per-bandwidth MMD^2 between (final state, skill) pairs and pairs with shuffled skills; "
             "'rejects' counts the seeds where the test rejects independence at level 0.05. Minutes: mean wall-clock "
             "training time of a run, summed over its resumes; runs shared the 2 cores with at least one other run, "
             "one thread each.", ""]
    intro_end = len(lines)
    for (maze, method), seeds in sorted(runs.items()):
        metrics = {s: trajectory_metrics(d["positions"].astype(np.float64), maze, s) for s, d in seeds.items()}
        frames = sorted({d["meta"].get("frames") for d in seeds.values()}, key=str)
        agg = {**aggregate(metrics), "frames": ", ".join(map(str, frames)),
               "reduced_budget": frames != [PAPER_FRAMES],
               "minutes": mean_se([d["minutes"] for d in seeds.values()])}
        summary["per_seed"][f"{maze}/{method}"] = metrics
        summary["aggregate"][f"{maze}/{method}"] = agg
    for maze in MAZES:
        for K, suffix, methods in ((10, "", list(SCRIPTS)), (30, "_30skills", list(SKILLS30))):
            rows = {m + suffix: summary["aggregate"][f"{maze}/{m}{suffix}"] for m in methods
                    if f"{maze}/{m}{suffix}" in summary["aggregate"]}
            if not rows:
                continue
            shape = next(iter(runs[(maze, next(iter(rows)))].values()))["positions"].shape
            n_seeds = max(r["n"] for r in rows.values())
            rnd = random_policy(maze, K, shape[1], shape[2] - 1, list(range(max(n_seeds, 1))))
            rows["random policy"] = {**aggregate(rnd), "frames": "-"}
            summary["per_seed"][f"{maze}/random{suffix}"] = rnd
            summary["aggregate"][f"{maze}/random{suffix}"] = rows["random policy"]
            lines += table(f"{maze}, {K} skills", rows)
    lines[intro_end:intro_end] = headline(summary["aggregate"])
    lam_rows = {}
    for lam in sorted({*LAMBDAS, DEFAULT_LAMBDA}):
        key = "square_a/husd" if lam == DEFAULT_LAMBDA else f"square_a/husd_lambda{lam}"
        if key in summary["aggregate"]:
            lam_rows[f"lambda = {lam:g}" + (" (husd)" if lam == DEFAULT_LAMBDA else "")] = summary["aggregate"][key]
    for method, _, label in LARGE_LAMBDA:  # --part large_lambda
        if (key := f"square_a/{method}") in summary["aggregate"]:
            lam_rows[label] = summary["aggregate"][key]
    if lam_rows:
        lines += table("HUSD's lambda on square_a", lam_rows)
        lines += places_table()
    batch_rows = {f"{m}, batch {b}": summary["aggregate"][key] for m in SCRIPTS for b, key in
                  sorted([(STUDY_BATCH, f"square_a/{m}"), (OTHER_BATCH, f"square_a/{m}_batch{OTHER_BATCH}")])
                  if key in summary["aggregate"]}
    if any(f"batch {OTHER_BATCH}" in k for k in batch_rows):
        lines += table(f"Batch size on square_a (the study's batch is {STUDY_BATCH})", batch_rows)
    summary["rule"], summary["reps"], summary["comparison_seed"] = verdicts.RULE, COMPARISON_REPS, 0
    summary["comparisons"] = comparisons(summary["per_seed"], COMPARISON_REPS, 0)
    lines += comparisons_table(summary["comparisons"])
    reduced = sorted(k for k, a in summary["aggregate"].items() if a.get("reduced_budget"))
    if reduced:
        lines += [f"Reduced budget (not the paper's {PAPER_FRAMES:,} frames): {', '.join(reduced)}.", ""]
    summary["figures"] = study_figures(runs, summary["per_seed"], out)
    lines += ["### Figures", ""] + [f"- `figure_{name}.png`: {f['caption']}" for name, f in summary["figures"].items()]
    replace_atomically(out / "tables.md", lambda tmp: tmp.write_text("\n".join(lines) + "\n"))
    replace_atomically(out / "summary.json",
                       lambda tmp: tmp.write_text(json.dumps(rounded(summary), indent=2, default=float) + "\n"))
    print("\n".join(lines))
    return summary


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("--launch", action="store_true", help="train the missing runs first (skip done, resume the rest)")
    p.add_argument("--adopt", nargs=2, metavar=("SRC", "RUN"), default=None,
                   help="take the finished run folder SRC as the study's run RUN (<maze>/<method>/seed<k>) if its "
                        "config.json matches the study's settings exactly, then stop")
    p.add_argument("--status", action="store_true", help="list where each run of the grid stands, then stop")
    p.add_argument("--runs-from", type=Path, default=None,
                   help="read trajectories from DIR/<maze>/<method>/seed<k>/ (default: results/maze, the committed "
                        "copies; with --launch: runs/maze)")
    p.add_argument("--runs-dir", type=Path, default=RUNS, help="where --launch puts the run folders")
    p.add_argument("--out", type=Path, default=OUT, help="figures, tables and copied trajectories")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--part", choices=PARTS + EXTRA_PARTS, nargs="+", default=list(PARTS),
                   help=f"parts of the study (default: {' '.join(PARTS)}; {' '.join(EXTRA_PARTS)} only when named)")
    p.add_argument("--methods", nargs="+", default=None, metavar="METHOD",
                   help="launch only these methods (e.g. cic husd_lambda0; default: all of the study's)")
    p.add_argument("--mazes", choices=MAZES, nargs="+", default=list(MAZES),
                   help="launch (or list with --status) only the runs on these mazes (default: both)")
    p.add_argument("--workers", type=int, default=2, help="runs at a time (1 torch thread each)")
    p.add_argument("--retry-failed", action="store_true", help="rerun runs that failed before")
    p.add_argument("--allow-stale", action="store_true",
                   help=f"report runs trained before the core fix (commit {CORE_FIX[:7]}), marked as stale, instead "
                        "of refusing them")
    p.add_argument("--num-train-frames", type=int, default=None,
                   help="reduced budget for a quick check (the study uses the scripts' default, 125,000)")
    a = p.parse_args(argv)
    if a.workers < 1:
        p.error(f"--workers must be >= 1, got {a.workers}")
    if any(s < 0 for s in a.seeds):
        p.error(f"--seeds must be non-negative, got {a.seeds}")
    extra = () if a.num_train_frames is None else ("--num-train-frames", str(a.num_train_frames))
    if a.adopt:
        try:
            run = adopt(Path(a.adopt[0]), a.adopt[1], a.runs_dir, a.out, extra)
        except (FileNotFoundError, FileExistsError, ValueError) as e:
            sys.exit(f"error: {e}")
        print(f"adopted {a.adopt[0]} as {run.rel} (settings checked)")
        return
    if a.status:
        todo = [r for r in study_runs(a.seeds, tuple(a.part)) if r.maze in a.mazes]
        states = [run_state(r, a.runs_dir) for r in todo]
        width = max(len(str(r.rel)) for r in todo) + 1
        for r, st in zip(todo, states, strict=True):
            print(f"{str(r.rel):{width}s} {st}")
        n_done = sum(st == "done" for st in states)
        print(f"{n_done}/{len(todo)} runs done under {a.runs_dir}")
        return
    if a.launch:
        todo = [r for r in study_runs(a.seeds, tuple(a.part)) if r.maze in a.mazes]
        if a.methods is not None:
            known = sorted({r.method for r in study_runs([0], PARTS + EXTRA_PARTS)})
            unknown = sorted(set(a.methods) - set(known))
            if unknown:
                p.error(f"unknown --methods {unknown}; the study's methods are {known}")
            todo = [r for r in todo if r.method in a.methods]
        if not todo:
            p.error(f"no run of the study has --methods {a.methods}, --part {a.part} and --mazes {a.mazes}")
        with ThreadPoolExecutor(max_workers=a.workers) as pool:
            status = list(pool.map(lambda r: launch(r, a.runs_dir, a.out, a.retry_failed, extra), todo))
        failed = [str(r.rel) for r, s in zip(todo, status, strict=True) if s == "failed"]
        print(f"{len(todo)} runs: {status.count('done')} trained, {status.count('skipped')} already done, "
              f"{status.count('busy')} busy in another launcher, "
              f"{len(failed)} failed {failed if failed else ''}")
    src = a.runs_from or a.out
    try:
        report(src, a.out, allow_stale=a.allow_stale)
    except (FileNotFoundError, ValueError) as e:
        sys.exit(f"error: {e}")


if __name__ == "__main__":
    main()
