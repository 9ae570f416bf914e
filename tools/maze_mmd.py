"""Does HUSD's MMD rank the maze's skill sets as mutual information does? An analysis of the committed runs.

    python -m tools.maze_mmd                          # every run under results/maze -> results/maze/mmd_vs_mi.*
    python -m tools.maze_mmd --runs DIR --out DIR     # the runs under DIR/<maze>/<method>/seed<k>/ instead

No training. For every run's sampled trajectories (`trajectories.npz`, K skills x M trajectories of T steps):

- **HUSD's dependence statistic**: MMD^2(p(s, z), p(s) p(z)), the quantity HUSD's reward estimates
  (`mmd.skill_mmd_reward`), with its kernels: Gaussian product kernel on [s, z], the bandwidths of
  `husd_ddpg.py` (uniform weights), z the one-hot skill (HUSD's raw skill space, scale 1), s the raw
  position (HUSD's `--mmd-space raw`: the runs' learned embeddings are not stored). Joint samples
  (s_i, z_i) against (s_i, z'_i) with z' drawn independently and uniformly (HUSD's second replay
  draw), through `mmd.mmd2_incomplete` with HUSD's cyclic design. Two versions: on the final states
  s_T, and on the states of whole trajectories (every s_1 .. s_T, the states HUSD's reward sees).
- **MMD-Agg** (`mmd.mmd_agg_test`, MMDAggInc) of independence between final state and skill on the
  same pairs: its decision at level 0.05 and its smallest per-bandwidth p-value.
- beside them the run's **I(final state; skill)** (`maze_metrics.mutual_information_bound`) and its
  **final-state accuracy** (`maze_env.skill_discriminability`), computed as the study computes them.

The skills of a run are balanced (M trajectories each), not drawn at random, so a naive design that
pairs random rows is biased (a pair of one skill turns up with probability (M-1)/(KM-1), not 1/K). The
rows are therefore laid out skill-interleaved (row p has skill p mod K) and the cyclic design takes
HUSD's R on the maze (63 at batch 128) rounded down to a multiple of K, below M K: then exactly 1/K of
the pairs share a skill, no pair joins a trajectory to itself, and the estimate is unbiased for the
uniform-skill population. A trajectory's states are spread over T layers (one state of every
trajectory per layer, at a random time), so two states of one trajectory are never paired.

Then Spearman's rank correlation between each statistic and I over runs, with a percentile bootstrap
interval (runs resampled), overall, for each number of skills and within each method; the verdict
("agree": the 95% interval is above 0; "disagree": below 0; else "cannot tell"); and the most
discordant pair of runs (10 skills), whose trajectories the figure shows. Writes `OUT/mmd_vs_mi.json`,
`OUT/mmd_vs_mi.md` and `OUT/figure_mmd_vs_mi.png`. Deterministic: fixed seeds, one torch thread.
"""

from __future__ import annotations

import itertools
import json
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import tyro
from scipy.stats import rankdata

import husd_ddpg
import maze_env
import mmd
from tools import maze_metrics, maze_study

ROOT = Path(__file__).resolve().parent.parent  # the repository root (this file is in tools/)
RUNS = ROOT / "results" / "maze"
BANDWIDTHS = tuple(husd_ddpg.Args.mmd_bandwidths)  # the script's defaults: paper Table 3, 5 in [0.1, 1]
HUSD_R = min(husd_ddpg.Args.mmd_r, maze_study.STUDY_BATCH // 2 - 1)
"""the diagonals of HUSD's reward on the maze: its R (paper: 250) capped at batch / 2 - 1 as husd_ddpg.py caps it"""
SKILL_SCALE = 1.0  # husd_ddpg.raw_skill_scale for one-hot skills
DRAWS = 50  # independent-skill draws: the final states are repeated over this many draws (T = 50 layers otherwise)
TEST_BOOTSTRAP = 500  # MMD-Agg's wild-bootstrap samples (paper Table 3)
ALPHA = 0.05
BOOTSTRAP = 10_000  # resamples of the runs for Spearman's interval
SEED = 0
METHODS = tuple(maze_study.SCRIPTS)  # colours and the within-method rows: husd, cic, moss, becl, apt
COLOURS = {"husd": "tab:red", "cic": "tab:blue", "moss": "tab:green", "becl": "tab:purple", "apt": "tab:gray"}
STATISTICS = {"final": "mmd2_final", "trajectory": "mmd2_trajectory"}
OUT_NAMES = ("mmd_vs_mi.json", "mmd_vs_mi.md", "figure_mmd_vs_mi.png")


@dataclass
class Args:
    runs: Path = RUNS.relative_to(ROOT)
    """folder of the runs: <runs>/<maze>/<method>/seed<k>/trajectories.npz (a relative path is under the
    repository root)"""
    out: Path = RUNS.relative_to(ROOT)
    """where mmd_vs_mi.json, mmd_vs_mi.md and figure_mmd_vs_mi.png go (a relative path is under the repository
    root)"""


@contextmanager
def one_thread():
    """One torch thread while inside: sums in the same order on every machine (bit-identical outputs)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


# ---------------------------------------------------------------------------------------------
# HUSD's statistic and the MMD-Agg test
# ---------------------------------------------------------------------------------------------
def design_r(K: int, N: int) -> int:
    """Diagonals of the cyclic design for N = M K rows of K balanced skills: HUSD's R on the maze, at most N - 1
    (no pair of a trajectory with itself), rounded down to a multiple of K (exactly 1/K of the pairs share a skill)."""
    R = K * (min(HUSD_R, N - 1) // K)
    if R < K:
        raise ValueError(f"{N} rows of {K} skills leave no design: need at least 2 trajectories per skill")
    return R


def layered_states(states: np.ndarray, copies: int, rng: np.random.Generator) -> np.ndarray:
    """(copies * n * M * K, d) rows from states (K, M, n, d): `copies` passes over n layers, layer l holding
    one state of every trajectory (its times in a random order, each time once per pass), each layer in
    skill-interleaved order (row m K + k: trajectory m of skill k), so row p has skill p mod K."""
    K, M, n, d = states.shape
    blocks = []
    for _ in range(copies):
        order = rng.permuted(np.tile(np.arange(n), (K, M, 1)), axis=2)  # (K, M, n)
        layered = np.take_along_axis(states, order[..., None], axis=2)
        blocks.append(layered.transpose(2, 1, 0, 3).reshape(n * M * K, d))
    return np.concatenate(blocks)


def husd_pairs(states: np.ndarray, seed: int, draws: int = DRAWS) -> tuple[torch.Tensor, torch.Tensor, int]:
    """HUSD's joint samples x = [s, z] and "marginal" samples y = [s, z'] (float64) for states (K, M, n, d),
    z one-hot (times SKILL_SCALE), z' drawn uniformly and independently for every row; and the design's R.
    Each state appears in ceil(draws / n) rows (once for whole trajectories of n >= draws states)."""
    K, M, n, _ = states.shape
    if K < 2 or M < 2:
        raise ValueError(f"need at least 2 skills of 2 trajectories, got states of shape {states.shape}")
    rng = np.random.default_rng(seed)
    s = layered_states(np.asarray(states, dtype=np.float64), -(-draws // n), rng)
    z = np.arange(len(s)) % K
    z_indep = rng.integers(0, K, size=len(s))
    eye = SKILL_SCALE * np.eye(K)
    x = torch.as_tensor(np.concatenate([s, eye[z]], 1))
    y = torch.as_tensor(np.concatenate([s, eye[z_indep]], 1))
    return x, y, design_r(K, M * K)


def dependence_statistic(states: np.ndarray, seed: int, draws: int = DRAWS) -> float:
    """HUSD's MMD^2(p(s, z), p(s) p(z)) for states (K, M, n, d): `mmd.mmd2_incomplete` over the cyclic design
    of `husd_pairs`, averaged over HUSD's bandwidths (uniform weights, as the reward). n = 1: final states."""
    x, y, R = husd_pairs(states, seed, draws)
    with one_thread():
        return float(mmd.mmd2_incomplete(x, y, BANDWIDTHS, R, "cyclic").mean())


def independence_test(final: np.ndarray, seed: int) -> dict:
    """MMD-Agg (`mmd.mmd_agg_test`) of independence between final state and skill, final (K, M, d): HUSD's
    pairs, each final state once, the superdiagonal design with `design_r`'s R, HUSD's bandwidths."""
    x, y, R = husd_pairs(final[:, :, None], seed, draws=1)
    with one_thread():
        res = mmd.mmd_agg_test(x, y, BANDWIDTHS, R, alpha=ALPHA, num_bootstrap=TEST_BOOTSTRAP,
                               generator=torch.Generator().manual_seed(seed))
    best = int(torch.argmin(res.p_value))
    return {"agg_reject": res.reject, "agg_p_value": float(res.p_value[best]),
            "agg_threshold": float(res.threshold[best])}


def kernel_means(final: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(L,) mean state kernel between two final states of one skill (distinct trajectories) and (L,) between
    final states of two different skills, for final (K, M, d) and HUSD's bandwidths.

    For balanced one-hot skills the statistic's expectation is exactly
    mean_l (1 - c_l) (K - 1) / K^2 (within_l - between_l), c_l = exp(-SKILL_SCALE^2 / sigma_l^2) the kernel
    of two different skills: it grows with how alike one skill's final states are, not only with how
    unlike two skills' are."""
    K, M, d = final.shape
    s = torch.as_tensor(np.asarray(final, dtype=np.float64).reshape(K * M, d))
    k = mmd.gaussian_kernel(mmd.sq_dists(s, s), BANDWIDTHS).view(-1, K, M, K, M)  # (L, K, M, K, M)
    same = torch.eye(K, dtype=torch.bool)[:, None, :, None] & ~torch.eye(M, dtype=torch.bool)[None, :, None, :]
    other = ~torch.eye(K, dtype=torch.bool)[:, None, :, None].expand(K, M, K, M)
    return (k[:, same].mean(1).numpy(), k[:, other].mean(1).numpy())


def expected_statistic(final: np.ndarray) -> float:
    """The expectation of `dependence_statistic` on final states (K, M, d), from `kernel_means`."""
    K = final.shape[0]
    within, between = kernel_means(final)
    c = np.exp(-SKILL_SCALE**2 / np.asarray(BANDWIDTHS) ** 2)
    return float(np.mean((1 - c) * (K - 1) / K**2 * (within - between)))


# ---------------------------------------------------------------------------------------------
# Per run
# ---------------------------------------------------------------------------------------------
def sig(v: float, digits: int = 6) -> float:
    """v rounded to `digits` significant digits (the JSON's numbers: stable across float noise)."""
    return float(f"{v:.{digits}g}")


def run_row(maze: str, method: str, seed: int, positions: np.ndarray) -> dict:
    """Every number of the analysis for one run's sampled trajectories (K, M, T+1, 2)."""
    pos = positions.astype(np.float64)
    K, M = pos.shape[:2]
    final = pos[:, :, -1]
    within, between = kernel_means(final)
    modes = maze_metrics.final_state_modes(final)
    row = {"run": f"{maze}/{method}/seed{seed}", "maze": maze, "method": method, "family": method.split("_")[0],
           "seed": seed, "skills": K,
           "mi_final_nats": maze_metrics.mutual_information_bound(final, seed),
           "final_state_accuracy": maze_env.skill_discriminability(pos, seed=seed)["final_state_accuracy"],
           "mmd2_final": dependence_statistic(final[:, :, None], seed),
           "mmd2_trajectory": dependence_statistic(pos[:, :, 1:], seed),
           **independence_test(final, seed),
           "kernel_within": float(within.mean()), "kernel_between": float(between.mean()),
           "final_spread": modes["final_spread"], "final_modes": modes["final_modes"]}
    return {k: sig(v) if isinstance(v, float) else v for k, v in row.items()}


def run_rows(src: Path) -> list[dict]:
    """`run_row` for every <src>/<maze>/<method>/seed<k>/trajectories.npz, in path order."""
    runs = maze_metrics.read_runs(src)
    if not runs:
        raise FileNotFoundError(f"no runs under {src} (expected <maze>/<method>/seed<k>/trajectories.npz)")
    return [run_row(maze, method, seed, d["positions"]) for (maze, method), seeds in sorted(runs.items())
            for seed, d in sorted(seeds.items())]


# ---------------------------------------------------------------------------------------------
# Rank correlation and the verdict
# ---------------------------------------------------------------------------------------------
def verdict(lo: float, hi: float) -> str:
    """The reports' rule on a 95% interval of a correlation."""
    return "agree" if lo > 0 else "disagree" if hi < 0 else "cannot tell"


def spearman(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Spearman's rho of each row of x against the same row of y ((B, n) -> (B,); average ranks for ties;
    NaN where a row is constant)."""
    rx, ry = rankdata(x, axis=-1), rankdata(y, axis=-1)
    rx, ry = rx - rx.mean(-1, keepdims=True), ry - ry.mean(-1, keepdims=True)
    den = np.sqrt((rx * rx).sum(-1) * (ry * ry).sum(-1))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, (rx * ry).sum(-1) / np.where(den > 0, den, 1.0), np.nan)


def spearman_interval(x, y, n_boot: int = BOOTSTRAP, seed: int = SEED) -> dict:
    """Spearman's rho of x and y with a 95% percentile bootstrap interval over the pairs, and its verdict.
    Resamples in which either side is constant have no rho and are left out (`dropped`)."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    n = len(x)
    if n < 3:
        raise ValueError(f"a rank correlation needs at least 3 runs, got {n}")
    idx = np.random.default_rng(seed).integers(0, n, size=(n_boot, n))
    boot = spearman(x[idx], y[idx])
    kept = boot[np.isfinite(boot)]
    lo, hi = np.percentile(kept, [2.5, 97.5])
    rho = float(spearman(x[None], y[None])[0])
    return {"n": n, "rho": sig(rho, 4), "lo": sig(float(lo), 4), "hi": sig(float(hi), 4),
            "verdict": verdict(float(lo), float(hi)), "dropped": int(n_boot - len(kept))}


def groups(rows: list[dict]) -> dict[str, list[dict]]:
    """The sets of runs a correlation is computed over: all; those of each number of skills (MMD^2's scale
    depends on it, (K - 1) / K^2, I's ceiling too, ln K); each method's runs, and its 10-skill runs where it
    has others. Sets of fewer than 3 runs are left out."""
    out = {"all runs": rows}
    for K in sorted({r["skills"] for r in rows}):
        out[f"{K}-skill runs"] = [r for r in rows if r["skills"] == K]
    for m in METHODS:
        mine = [r for r in rows if r["family"] == m]
        out[maze_study.NAMES[m]] = mine
        if any(r["skills"] != 10 for r in mine):
            out[f"{maze_study.NAMES[m]}, 10 skills"] = [r for r in mine if r["skills"] == 10]
    return {k: v for k, v in out.items() if len(v) >= 3}


def discordant_pair(rows: list[dict]) -> dict | None:
    """Among the 10-skill runs, the pair (a, b) that I ranks a above b and MMD^2 (final) the reverse, the
    farthest apart in both rankings: the largest min(rank gap in I, rank gap in MMD^2), then the largest sum,
    then the first in run order. None when the two rankings agree everywhere."""
    pool = [r for r in rows if r["skills"] == 10]
    rank_i = dict(zip((r["run"] for r in pool), rankdata([r["mi_final_nats"] for r in pool]), strict=True))
    rank_m = dict(zip((r["run"] for r in pool), rankdata([r["mmd2_final"] for r in pool]), strict=True))
    best, key = None, None
    for a, b in itertools.permutations(pool, 2):
        gi, gm = rank_i[a["run"]] - rank_i[b["run"]], rank_m[b["run"]] - rank_m[a["run"]]
        if gi > 0 and gm > 0 and (key is None or (min(gi, gm), gi + gm) > key):
            best, key = (a, b), (min(gi, gm), gi + gm)
    if best is None:
        return None
    a, b = best
    return {"higher_I": a["run"], "higher_mmd2": b["run"], "n_runs": len(pool),
            "rank_I": [float(rank_i[a["run"]]), float(rank_i[b["run"]])],
            "rank_mmd2": [float(rank_m[a["run"]]), float(rank_m[b["run"]])]}


def analyse(rows: list[dict]) -> dict:
    """Correlations, verdicts and the discordant pair from the per-run rows."""
    spear = {name: {g: spearman_interval([r[key] for r in rs], [r["mi_final_nats"] for r in rs])
                    for g, rs in groups(rows).items()} for name, key in STATISTICS.items()}
    return {"spearman": spear, "verdict": spear["final"]["all runs"]["verdict"],
            "verdict_trajectory": spear["trajectory"]["all runs"]["verdict"],
            "discordant_pair": discordant_pair(rows)}


# ---------------------------------------------------------------------------------------------
# Outputs
# ---------------------------------------------------------------------------------------------
def command(src: Path) -> str:
    """The command that makes the outputs from `src` (where they go does not change them)."""
    try:
        same = src.resolve() == RUNS.resolve()
    except OSError:
        same = False
    return "python -m tools.maze_mmd" if same else f"python -m tools.maze_mmd --runs {src}"


def settings() -> dict:
    return {"bandwidths": list(BANDWIDTHS), "husd_R": HUSD_R, "skill_scale": SKILL_SCALE, "draws": DRAWS,
            "test_bootstrap": TEST_BOOTSTRAP, "alpha": ALPHA, "bootstrap": BOOTSTRAP, "seed": SEED,
            "state": "raw position (x, y)", "skill": "one-hot", "design": "cyclic, R a multiple of K",
            "test": "mmd.mmd_agg_test (MMDAggInc, superdiagonal design, uniform weights), final states"}


def pair_text(result: dict, rows: list[dict]) -> list[str]:
    """The discordant pair and why, with its numbers."""
    pair = result["discordant_pair"]
    if pair is None:
        return ["Among the 10-skill runs, MMD^2 (final) and I rank every pair of runs alike.", ""]
    by_run = {r["run"]: r for r in rows}
    a, b = by_run[pair["higher_I"]], by_run[pair["higher_mmd2"]]

    def desc(r):
        return (f"I = {r['mi_final_nats']:.2f} nats, MMD^2 = {r['mmd2_final']:.4f}, final-state accuracy "
                f"{r['final_state_accuracy']:.2f}, {r['final_modes']:.0f} final places, final spread "
                f"{r['final_spread']:.2f}, mean state kernel within a skill {r['kernel_within']:.3f} and between "
                f"skills {r['kernel_between']:.3f}")

    def gap(r):
        return r["kernel_within"] - r["kernel_between"]

    def more(diff):
        return "more" if diff > 0 else "less"

    d_within, d_between = b["kernel_within"] - a["kernel_within"], b["kernel_between"] - a["kernel_between"]
    n = pair["n_runs"]
    return [f"**The most discordant pair** of the {n} 10-skill runs (ranks 1 = lowest .. {n}): "
            f"`{a['run']}` ranks {pair['rank_I'][0]:g} in I and {pair['rank_mmd2'][0]:g} in MMD^2; "
            f"`{b['run']}` ranks {pair['rank_I'][1]:g} in I and {pair['rank_mmd2'][1]:g} in MMD^2.", "",
            f"- `{a['run']}`: {desc(a)};", f"- `{b['run']}`: {desc(b)}.", "",
            "For balanced one-hot skills the statistic's expectation is mean_l (1 - c_l) (K - 1) / K^2 "
            "(within_l - between_l) (`maze_mmd.kernel_means`): the gap between how alike two final states of one "
            f"skill are and how alike two of different skills are, under kernels at most {max(BANDWIDTHS):g} wide. "
            "I counts only how well a final state names its skill. Here the gap (bandwidth-averaged) is "
            f"{gap(b):.3f} for `{b['run']}` against {gap(a):.3f} for `{a['run']}`: its final states are "
            f"{more(d_within)} alike within a skill (by {abs(d_within):.3f}) and {more(d_between)} alike between "
            f"skills (by {abs(d_between):.3f}); the first difference is the "
            f"{'larger' if abs(d_within) > abs(d_between) else 'smaller'}.",
            ""]


def correlation_cells(spearman: dict, group: str) -> list[str]:
    """A group's row of the correlation table after its name: n, rho [CI] and verdict on final states, then on
    whole trajectories."""
    f, t = spearman["final"][group], spearman["trajectory"][group]
    return [str(f["n"]), f"{f['rho']:.2f} [{f['lo']:.2f}, {f['hi']:.2f}]", f["verdict"],
            f"{t['rho']:.2f} [{t['lo']:.2f}, {t['hi']:.2f}]", t["verdict"]]


def markdown(rows: list[dict], result: dict, src: Path) -> str:
    lines = ["# HUSD's MMD against mutual information on the maze runs", "",
             f"Generated by `{command(src)}` from each run's sampled trajectories (20 per skill, exploration noise "
             f"on). MMD^2: HUSD's dependence statistic MMD^2(p(s, z), p(s) p(z)), `mmd.mmd2_incomplete` on "
             f"(s, one-hot z) against (s, independent z'), Gaussian kernels with HUSD's bandwidths "
             f"{', '.join(f'{b:g}' for b in BANDWIDTHS)} (uniform weights), s the raw position; 'final' on the final "
             f"states, 'trajectory' on every state s_1 .. s_T. MMD-Agg: `mmd.mmd_agg_test` of independence between "
             f"final state and skill at level {ALPHA} ({TEST_BOOTSTRAP} wild-bootstrap samples), its decision and "
             f"smallest per-bandwidth p-value (at least 1 / {TEST_BOOTSTRAP + 1}). I: I(final; z) in nats, "
             "the study's bound; accuracy: final-state 1-NN. Kernel within / between: the mean state kernel "
             "(over the bandwidths) of two final states of one skill / of two skills.", "",
             "## Spearman's rank correlation with I(final; z)", "",
             f"Over runs, with a 95% percentile bootstrap interval ({BOOTSTRAP:,} resamples of the runs, seed "
             f"{SEED}). Verdict: 'agree' when the interval lies above 0, 'disagree' when below, else 'cannot tell'.",
             "", "| runs | n | MMD^2 final: rho [95% CI] | verdict | MMD^2 trajectory: rho [95% CI] | verdict |",
             "|---|---|---|---|---|---|"]
    sp = result["spearman"]
    for g in sp["final"]:
        lines.append("| " + " | ".join([g, *correlation_cells(sp, g)]) + " |")
    lines += ["", f"**Verdict (all runs, final states): {result['verdict']}**; on whole trajectories: "
              f"{result['verdict_trajectory']}.", "", *pair_text(result, rows),
              "![MMD^2 against I per run, and the discordant pair](figure_mmd_vs_mi.png)", "",
              "## Per run", "",
              "| run | K | I(final; z) nats | acc. final | MMD^2 final | MMD^2 trajectory | MMD-Agg rejects | "
              "min p | kernel within | kernel between |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['run']} | {r['skills']} | {r['mi_final_nats']:.2f} | {r['final_state_accuracy']:.2f} | "
                     f"{r['mmd2_final']:.4f} | {r['mmd2_trajectory']:.4f} | {'yes' if r['agg_reject'] else 'no'} | "
                     f"{r['agg_p_value']:.3f} | {r['kernel_within']:.3f} | {r['kernel_between']:.3f} |")
    return "\n".join(lines) + "\n"


def figure(rows: list[dict], result: dict, src: Path, path: Path) -> None:
    """MMD^2 (final; trajectory) against I per run, coloured by method (triangles: 30 skills), and the
    discordant pair's trajectories."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pair = result["discordant_pair"]
    fig, axes = plt.subplots(2, 2, figsize=(10, 9.5), layout="constrained")
    for ax, (name, key) in zip(axes[0], STATISTICS.items(), strict=True):
        for m in METHODS:
            for K, marker in ((10, "o"), (30, "^")):
                pts = [(r["mi_final_nats"], r[key]) for r in rows if r["family"] == m and r["skills"] == K]
                if pts:
                    ax.scatter(*zip(*pts, strict=True), c=COLOURS[m], marker=marker, s=28, alpha=0.8,
                               label=f"{maze_study.NAMES[m]}" + (", 30 skills" if K == 30 else ""))
        if pair is not None and name == "final":
            for run, txt in ((pair["higher_I"], "a"), (pair["higher_mmd2"], "b")):
                r = next(r for r in rows if r["run"] == run)
                ax.annotate(txt, (r["mi_final_nats"], r[key]), xytext=(6, 4), textcoords="offset points",
                            fontsize=11, weight="bold")
        s = result["spearman"][name]["all runs"]
        ax.set_title(f"{name} states: Spearman {s['rho']:.2f} [{s['lo']:.2f}, {s['hi']:.2f}], {s['verdict']}",
                     fontsize=10)
        ax.set_xlabel("I(final state; skill), nats")
        ax.set_ylabel(f"HUSD's MMD^2, {name} states")
        ax.axhline(0, color="black", linewidth=0.5)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8, loc="upper left")
    if pair is None:
        for ax in axes[1]:
            ax.set_axis_off()
    else:
        for ax, (run, txt) in zip(axes[1], ((pair["higher_I"], "a"), (pair["higher_mmd2"], "b")), strict=True):
            d = maze_env.load_trajectories(src / run / "trajectories.npz")
            maze_env.plot_trajectories(d["positions"], d["skills"], run.split("/")[0], ax=ax)
            r = next(r for r in rows if r["run"] == run)
            ax.set_title(f"({txt}) {run}\nI = {r['mi_final_nats']:.2f} nats, MMD^2 = {r['mmd2_final']:.4f}",
                         fontsize=10)
    replace = maze_study.replace_atomically
    replace(path, lambda tmp: fig.savefig(tmp, dpi=100, format="png", metadata={"Software": None}))
    plt.close(fig)


def write(rows: list[dict], result: dict, src: Path, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    doc = {"command": command(src), "settings": settings(), **result, "runs": rows}
    maze_study.replace_atomically(out / "mmd_vs_mi.json", lambda tmp: tmp.write_text(json.dumps(doc, indent=2) + "\n"))
    maze_study.replace_atomically(out / "mmd_vs_mi.md", lambda tmp: tmp.write_text(markdown(rows, result, src)))
    figure(rows, result, src, out / "figure_mmd_vs_mi.png")


def main(args: Args) -> dict:
    args.runs, args.out = ROOT / args.runs, ROOT / args.out  # an absolute path stays as it is
    rows = run_rows(args.runs)
    result = analyse(rows)
    write(rows, result, args.runs, args.out)
    s = result["spearman"]["final"]["all runs"]
    print(f"{len(rows)} runs; Spearman(MMD^2 final, I) = {s['rho']:.2f} [{s['lo']:.2f}, {s['hi']:.2f}]: "
          f"{result['verdict']}; outputs in {args.out}")
    return result


if __name__ == "__main__":
    main(tyro.cli(Args, prog="python -m tools.maze_mmd"))
