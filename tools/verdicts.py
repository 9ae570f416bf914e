"""The one verdict rule of the study reports (`tools/urlb_report.py`, `tools/maze_report.py`): A against B from
their runs.

    comparison = compare(a, b, reps=50_000, seed=0)      # a, b: (runs, tasks) scores, higher is better

The difference of an aggregate (the IQM over runs x tasks, or the mean) with rliable's stratified-bootstrap
95% interval, and rliable's probability of improvement P(A > B) with its interval: each method's runs are
resampled with replacement within each task, independently of the other method's (rliable's
`StratifiedIndependentBootstrap`, percentile intervals). The rule (RULE) turns the two intervals into
"ahead", "behind" or "cannot tell".

rliable runs one Python call per replication; here the replications are drawn at once and the statistics
computed on all of them together. When the two methods have the same number of runs, the draws are
rliable's own (numpy's legacy global generator seeded with `seed`, the indices in the order rliable takes
them), so the intervals are rliable's to the last digit; otherwise the resampling is the same but the
draws are not rliable's (one draw for each method), and the intervals agree with rliable's to Monte Carlo
error. tests/test_verdicts.py checks both against rliable itself.

    comparison = compare(a, b, reps, seed, tails=True)               # with the verdict's tail probability
    comparison = cluster_compare(a, b, blocks_a, blocks_b, reps, seed)   # pretraining seeds resampled

`tail`: how near a verdict is to the rule's cutoff. The rule's "interval above 0" is "fewer than CUTOFF (2.5%)
of the replications at or below 0"; the share of them on that wrong side is the verdict's tail probability, a
Monte Carlo estimate with the binomial error sqrt(p (1 - p) / reps), and a verdict whose deciding tail lies
within BORDERLINE_ERRORS such errors of the cutoff is borderline: another bootstrap seed may give the other word.

`cluster_compare`: the stratified bootstrap resamples each task's runs on their own, but a pretrained method's
runs of one seed on a domain's tasks all start from the same snapshot, so they are not independent. The cluster
bootstrap resamples whole seeds instead: within each block of tasks (the tasks whose runs share a seed's
snapshot) one draw of seeds picks the rows of every task of the block; blocks and the two methods are drawn
independently. With n seeds a block has only C(2n - 1, n) distinct resamples (10 for 3 seeds): its intervals
are wide and coarse.
"""

from __future__ import annotations

import contextlib
import math
from typing import Literal

import numpy as np
from scipy.stats import trim_mean

RULE = ("A is ahead of B when the 95% interval of the difference A - B lies above 0 and the 95% interval of "
        "the probability of improvement P(A > B) lies above 0.5; behind when both lie below (below 0, below "
        "0.5); otherwise cannot tell. Both intervals are stratified-bootstrap (rliable) intervals over runs.")
VERDICTS = ("ahead", "behind", "cannot tell")
MIN_RUNS = 2
"""a side with fewer runs than this gets "cannot tell" whatever its intervals: one run has no spread to resample,
so its bootstrap intervals shrink to the point estimate"""
Statistic = Literal["iqm", "mean"]
CUTOFF = 0.025
"""the rule's tail: a 95% percentile interval lies above 0 (0.5) when fewer than this share of the replications
lie at or below it"""
BORDERLINE_ERRORS = 2.0
"""a verdict is borderline when CUTOFF lies within this many Monte Carlo errors of its deciding tail probability"""


@contextlib.contextmanager
def legacy_global_seed(seed: int):
    """numpy's legacy global generator seeded with `seed` inside the block, the caller's state put back after it
    (rliable's bootstraps draw from the global generator, whatever random_state they are given)."""
    saved = np.random.get_state()  # noqa: NPY002
    try:
        np.random.seed(seed)  # noqa: NPY002
        yield
    finally:
        np.random.set_state(saved)  # noqa: NPY002


def bootstrap_indices(shape_a: tuple[int, ...], shape_b: tuple[int, ...], reps: int, seed: int
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The run indices (reps, *shape) of a stratified independent bootstrap of two score matrices, from
    numpy's global generator seeded with `seed` (put back afterwards). With equal shapes they are rliable's:
    it takes `choice(runs, shape)` for A, then for B, replication by replication, and one call of all of
    them gives the same stream (a bounded 32-bit draw keeps no state between calls). With different shapes,
    A's indices for every replication, then B's."""
    with legacy_global_seed(seed):
        if shape_a == shape_b:
            both = np.random.choice(shape_a[0], (reps, 2, *shape_a))  # noqa: NPY002
            return both[:, 0], both[:, 1]
        return (np.random.choice(shape_a[0], (reps, *shape_a)),  # noqa: NPY002
                np.random.choice(shape_b[0], (reps, *shape_b)))  # noqa: NPY002


def aggregate_metrics(x: np.ndarray, gamma: float = 1.0) -> np.ndarray:
    """rliable's four aggregates of each (runs, tasks) matrix of x (..., runs, tasks), stacked last: the IQM of all
    runs x tasks, the mean and the median of the per-task means, the optimality gap at `gamma`
    (`metrics.aggregate_iqm`, `aggregate_mean`, `aggregate_median`, `aggregate_optimality_gap`)."""
    task_means = x.mean(-2)
    flat = x.reshape(*x.shape[:-2], -1)
    return np.stack([aggregate(x, "iqm"), task_means.mean(-1), np.median(task_means, axis=-1),
                     gamma - np.minimum(flat, gamma).mean(-1)], axis=-1)


def aggregate_intervals(x: np.ndarray, reps: int, seed: int, gamma: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The point estimates (4,) of `aggregate_metrics` on one (runs, tasks) matrix and their 95% percentile
    intervals (2, 4) over a stratified bootstrap of its runs: rliable's `get_interval_estimates` with its
    `StratifiedBootstrap`, with rliable's own draws (numpy's global generator seeded with `seed`, put back
    afterwards), so the intervals are rliable's to the last digit; all replications at once."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"aggregate_intervals needs one (runs, tasks) matrix, got shape {x.shape}")
    with legacy_global_seed(seed):
        idx = np.random.choice(x.shape[0], (reps, *x.shape))  # noqa: NPY002
    estimates = aggregate_metrics(resample(x, idx), gamma)
    alpha = (1.0 - 0.95) / 2  # arch's percentile interval, computed as arch computes it
    low, high = np.percentile(estimates, [100 * alpha, 100 * (1.0 - alpha)], axis=0)
    return aggregate_metrics(x, gamma), np.stack([low, high])


def resample(x: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """x (runs, tasks) resampled within each task: (reps, runs, tasks)."""
    return x[idx, np.arange(x.shape[1])]


def aggregate(x: np.ndarray, statistic: Statistic) -> np.ndarray:
    """The aggregate of each (runs, tasks) matrix of x (..., runs, tasks): rliable's IQM (the 25%-trimmed mean
    of all runs x tasks) or the mean."""
    flat = x.reshape(*x.shape[:-2], -1)
    return trim_mean(flat, 0.25, axis=-1) if statistic == "iqm" else flat.mean(-1)


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """rliable's P(X > Y) of each pair of matrices x (..., n, tasks), y (..., m, tasks): per task the share of
    run pairs with x above y, ties counting one half (Mann-Whitney's U / nm), averaged over tasks."""
    gt = (x[..., :, None, :] > y[..., None, :, :]).mean((-3, -2))
    eq = (x[..., :, None, :] == y[..., None, :, :]).mean((-3, -2))
    return (gt + 0.5 * eq).mean(-1)


def verdict(difference: list[float], improvement: list[float]) -> str:
    """RULE on [point, low, high] of the difference and of the probability of improvement."""
    if difference[1] > 0 and improvement[1] > 0.5:
        return "ahead"
    if difference[2] < 0 and improvement[2] < 0.5:
        return "behind"
    return "cannot tell"


def compare(a: np.ndarray, b: np.ndarray, reps: int, seed: int, statistic: Statistic = "iqm",
            tails: bool = False) -> dict:
    """A against B, from their (runs, tasks) score matrices (the same tasks, in the same order):
    {"difference": [point, low, high], "improvement": [point, low, high], "verdict"}, 95% percentile intervals;
    with `tails`, "tail" too (`tail`)."""
    a, b = check_pair(a, b)
    ia, ib = bootstrap_indices(a.shape, b.shape, reps, seed)
    return summarise(a, b, resample(a, ia), resample(b, ib), statistic, tails)


def check_pair(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1]:
        raise ValueError(f"compare needs two (runs, tasks) matrices with the same tasks, got {a.shape} and {b.shape}")
    return a, b


def summarise(a: np.ndarray, b: np.ndarray, ra: np.ndarray, rb: np.ndarray, statistic: Statistic,
              tails: bool = False) -> dict:
    """The comparison of `compare` from the resampled matrices ra, rb (reps, runs, tasks) of a and b."""
    diff = aggregate(ra, statistic) - aggregate(rb, statistic)
    poi = probability_of_improvement(ra, rb)
    out = {"difference": [float(aggregate(a, statistic) - aggregate(b, statistic)), *map(float, np.percentile(
        diff, [2.5, 97.5]))], "improvement": [float(probability_of_improvement(a, b)), *map(float, np.percentile(
            poi, [2.5, 97.5]))]}
    few = min(len(a), len(b)) < MIN_RUNS
    out["verdict"] = "cannot tell" if few else verdict(out["difference"], out["improvement"])
    if tails:
        out["tail"] = tail(diff, poi, out["verdict"], out["difference"][0], out["improvement"][0], few)
    return out


def mc_error(p: float, n: int) -> float:
    """The Monte Carlo (binomial) standard error of a share p estimated from n independent replications."""
    return math.sqrt(p * (1.0 - p) / n)


def tail(diff: np.ndarray, poi: np.ndarray, word: str, point_diff: float, point_poi: float, few: bool = False
         ) -> dict:
    """The tail probabilities of a verdict from the replications of the difference and of P(A > B): on the side of
    the verdict ("ahead": the shares of replications with a difference <= 0 and with P(A > B) <= 0.5; "behind":
    >= 0 and >= 0.5; "cannot tell": the side of the point difference, of P(A > B) where the difference is 0),
    each [p, Monte Carlo error], the share exactly at the cutoff, the deciding one (the larger: the verdict of its
    side holds while both are below CUTOFF), whether the verdict is borderline (CUTOFF within BORDERLINE_ERRORS
    errors of the deciding tail) and whether it hangs on the replications exactly at the cutoff ("on_ties": not
    of that side, but with them counted on the right side it would be). Neither flag with a side below MIN_RUNS
    runs, whose verdict is "cannot tell" whatever its tails."""
    side = word if word != "cannot tell" else (
        "ahead" if point_diff > 0 or (point_diff == 0 and point_poi >= 0.5) else "behind")
    n = diff.shape[0]
    out: dict = {"side": side}
    for name, x, cut in (("difference", diff, 0.0), ("improvement", poi, 0.5)):
        p = float(np.mean(x <= cut) if side == "ahead" else np.mean(x >= cut))
        out[name] = [p, mc_error(p, n)]
        out[f"{name}_at_cutoff"] = float(np.mean(x == cut))
    out["decisive"] = "improvement" if out["improvement"][0] > out["difference"][0] else "difference"
    p, se = out[out["decisive"]]
    out["borderline"] = bool(not few and abs(p - CUTOFF) <= BORDERLINE_ERRORS * se)
    strict = max(out[k][0] - out[f"{k}_at_cutoff"] for k in ("difference", "improvement"))
    out["on_ties"] = bool(not few and strict < CUTOFF <= p)
    return out


def check_blocks(blocks: list[list[int]], tasks: int) -> list[list[int]]:
    """blocks as lists of column indices; they must partition range(tasks)."""
    blocks = [[int(i) for i in blk] for blk in blocks]
    if sorted(i for blk in blocks for i in blk) != list(range(tasks)) or any(not blk for blk in blocks):
        raise ValueError(f"the blocks {blocks} are not a partition of the {tasks} task columns")
    return blocks


def cluster_indices(runs: int, tasks: int, blocks: list[list[int]], reps: int, rng: np.random.Generator
                    ) -> np.ndarray:
    """(reps, runs, tasks) row indices of a cluster bootstrap: for each block of task columns (in order), one draw
    of `runs` rows with replacement per replication, the same rows for every task of the block."""
    idx = np.empty((reps, runs, tasks), dtype=np.int64)
    for blk in check_blocks(blocks, tasks):
        idx[:, :, blk] = rng.integers(0, runs, (reps, runs))[:, :, None]
    return idx


def cluster_compare(a: np.ndarray, b: np.ndarray, blocks_a: list[list[int]], blocks_b: list[list[int]], reps: int,
                    seed: int, statistic: Statistic = "iqm") -> dict:
    """`compare` (with its tail) by the cluster bootstrap: each method's rows (seeds) resampled whole within each
    of its blocks of task columns (the tasks whose runs start from one snapshot of a seed), the blocks and the
    two methods independently; numpy's default_rng(seed) draws A's blocks, then B's."""
    a, b = check_pair(a, b)
    rng = np.random.default_rng(seed)
    ia = cluster_indices(a.shape[0], a.shape[1], blocks_a, reps, rng)
    ib = cluster_indices(b.shape[0], b.shape[1], blocks_b, reps, rng)
    return summarise(a, b, resample(a, ia), resample(b, ib), statistic, tails=True)


def mean_difference(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """The difference of two means over runs and its standard error (the runs' standard errors in quadrature;
    nan with fewer than 2 runs on a side)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if len(a) < 2 or len(b) < 2:
        return float(a.mean() - b.mean()), math.nan
    return float(a.mean() - b.mean()), float(math.sqrt(a.var(ddof=1) / len(a) + b.var(ddof=1) / len(b)))


def interval(v: list[float], digits: int = 3, sign: bool = True) -> str:
    """[point, low, high] as `+0.106 [+0.033, +0.171]`."""
    f = f"{{:+.{digits}f}}" if sign else f"{{:.{digits}f}}"
    return f"{f.format(v[0])} [{f.format(v[1])}, {f.format(v[2])}]"
