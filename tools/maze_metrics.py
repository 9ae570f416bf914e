"""Every number of the maze study: the metrics of one run's sampled trajectories, reading the runs of a results
tree, the means and standard errors over seeds, and the comparisons by the verdict rule (`tools/verdicts.py`).

tools/maze_report.py turns them into tables.md and summary.json; tools/maze_mmd.py reuses the metrics.
"""

from __future__ import annotations

import functools
import json
import math
import subprocess
from pathlib import Path

import numpy as np
import torch
from scipy.cluster.hierarchy import fcluster, linkage
from scipy.special import logsumexp

import maze_env
import mmd
from tools import verdicts
from tools.maze_study import (
    CORE_FIX,
    DEFAULT_LAMBDA,
    LAMBDAS,
    MAZES,
    NAMES,
    OTHER_BATCH,
    ROOT,
    SCRIPTS,
    SKILLS30,
    STUDY_BATCH,
    Run,
    script_module,
)

MODE_LINK = 0.25  # half the coarse coverage bin: final states closer than this (in a chain) share a place
CORNER_TOL = 0.02  # a step is at most action_range (0.2) long; walls stop the noise exactly at the wall
PLACES_BATCH, PLACES_R = 32768, 31  # many independent samples, few pairs each: Monte Carlo sd ~3e-4
COLUMNS = [("coverage_all_0.5", "cov. all 0.5"), ("coverage_all_0.1", "cov. all 0.1"),
           ("coverage_final_0.5", "cov. final 0.5"), ("coverage_final_0.1", "cov. final 0.1"),
           ("final_state_accuracy", "acc. final"), ("trajectory_accuracy", "acc. traj."),
           ("mi_final_nats", "I(final; z) nats"), ("final_modes", "final modes"), ("mode_purity", "mode purity"),
           ("final_spread", "final spread"), ("final_in_corner", "final in corner"),
           ("mmd_statistic", "MMD-Agg stat.")]
"""the per-seed metrics that are averaged over seeds, with their column headers in tables.md"""
COMPARISON_REPS = 50_000
COMPARED = {"coverage_all_0.5": "coverage", "final_state_accuracy": "final-state accuracy",
            "mi_final_nats": "I(final; z)"}
"""the metrics the comparisons look at (higher is better for each), and their names in the table"""
RANDOM = "uniform random actions"


# ---------------------------------------------------------------------------------------------
# Metrics of one run's trajectories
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


# ---------------------------------------------------------------------------------------------
# What the MMD term alone prefers
# ---------------------------------------------------------------------------------------------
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


# ---------------------------------------------------------------------------------------------
# Reading runs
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


# ---------------------------------------------------------------------------------------------
# Aggregating over seeds
# ---------------------------------------------------------------------------------------------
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


# ---------------------------------------------------------------------------------------------
# Comparisons
# ---------------------------------------------------------------------------------------------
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
