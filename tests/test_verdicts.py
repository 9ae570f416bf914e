"""tools/verdicts.py: the vectorised bootstrap against rliable itself, the probability of improvement against
rliable's, the rule on cases whose answer is known."""

import math
import warnings

import numpy as np
import pytest
from rliable import library as rly
from rliable import metrics

from tools import verdicts


def rliable_intervals(a, b, reps, seed):
    """rliable's own 95% intervals of the IQM difference and of the probability of improvement."""
    funcs = {"difference": lambda x, y: np.array([metrics.aggregate_iqm(x) - metrics.aggregate_iqm(y)]),
             "improvement": lambda x, y: np.array([metrics.probability_of_improvement(x, y)])}
    out = {}
    with warnings.catch_warnings():  # arch deprecates the RandomState rliable hands it
        warnings.simplefilter("ignore", FutureWarning)
        for name, f in funcs.items():
            np.random.seed(seed)  # noqa: NPY002 (rliable draws from the global generator)
            point, ci = rly.get_interval_estimates({"p": [a, b]}, f, reps=reps)
            out[name] = [float(point["p"][0]), *map(float, ci["p"][:, 0])]
    return out


def test_intervals_are_rliables_to_the_last_digit():
    """The same number of runs on both sides: rliable's own draws."""
    rng = np.random.default_rng(3)
    a, b = rng.uniform(0, 1, (3, 3)), rng.uniform(0, 1, (3, 3))
    b[0, 1] = a[2, 1]  # a tie
    got = verdicts.compare(a, b, reps=100, seed=7)
    want = rliable_intervals(a, b, reps=100, seed=7)
    for name in ("difference", "improvement"):
        assert got[name] == pytest.approx(want[name], abs=1e-12), name


def test_intervals_with_different_numbers_of_runs_agree_with_rliables():
    """Different numbers of runs (6 against 9, 4 tasks): the same resampling as rliable's, other draws. Both
    ends of both intervals, the IQM difference and P(A > B), from compare with 100,000 replications against
    rliable's StratifiedIndependentBootstrap and percentile intervals with 20,000 (inside rliable's bootstrap,
    for speed, the IQM by a sort and verdicts' P(A > B), which the test below ties to rliable's), within 0.008; the
    points exactly, from rliable's metrics. An end's Monte Carlo error (the two estimates' difference) has
    standard deviation 0.0014 to 0.0024 here (P(A > B) moves in steps of 1/216), so 0.008 is at least 3.3 of
    them, and an end off by 0.014 or more fails with probability > 0.99: a 90% interval for the 95% one moves
    the ends by 0.014 to 0.028, resampling B from A's number of runs three of them by 0.014 to 0.028 (each
    tried: each fails)."""
    rng = np.random.default_rng(2)
    a, b = rng.uniform(0, 1, (6, 4)), rng.uniform(0.3, 1.3, (9, 4))
    got = verdicts.compare(a, b, reps=100_000, seed=1)

    def iqm(x):  # rliable's IQM (scipy's 25%-trimmed mean of all runs x tasks) without scipy's per-call cost
        s = np.sort(x, axis=None)
        return s[len(s) // 4:len(s) - len(s) // 4].mean()

    assert iqm(a) == pytest.approx(metrics.aggregate_iqm(a), abs=1e-15)
    assert iqm(b) == pytest.approx(metrics.aggregate_iqm(b), abs=1e-15)

    def both(x, y):
        return np.array([iqm(x) - iqm(y), verdicts.probability_of_improvement(x, y)])

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        np.random.seed(1)  # noqa: NPY002
        _, ci = rly.get_interval_estimates({"p": [a, b]}, both, reps=20_000)
    for i, name in enumerate(("difference", "improvement")):
        assert got[name][1:] == pytest.approx(list(ci["p"][:, i]), abs=0.008), name
    assert got["difference"][0] == pytest.approx(metrics.aggregate_iqm(a) - metrics.aggregate_iqm(b), abs=1e-12)
    assert got["improvement"][0] == pytest.approx(metrics.probability_of_improvement(a, b), abs=1e-12)


@pytest.mark.parametrize("shape", [(3, 4), (3, 7), (5, 2), (1, 3)])
def test_aggregate_intervals_are_rliables_to_the_last_digit(shape):
    """IQM, mean, median and OG with their intervals: rliable's get_interval_estimates, bit for bit."""
    x = np.random.default_rng(sum(shape)).uniform(0, 1.3, shape)  # some scores above gamma = 1

    def f(s):
        return np.array([metrics.aggregate_iqm(s), metrics.aggregate_mean(s), metrics.aggregate_median(s),
                         metrics.aggregate_optimality_gap(s, 1.0)])

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        np.random.seed(5)  # noqa: NPY002
        point, ci = rly.get_interval_estimates({"m": x}, f, reps=200)
    state = np.random.get_state()[1].copy()  # noqa: NPY002
    got_point, got_ci = verdicts.aggregate_intervals(x, reps=200, seed=5)
    assert np.array_equal(got_point, point["m"]) and np.array_equal(got_ci, ci["m"])
    assert np.array_equal(np.random.get_state()[1], state)  # noqa: NPY002 (the global generator is put back)
    with pytest.raises(ValueError, match="one \\(runs, tasks\\) matrix"):
        verdicts.aggregate_intervals(x[None], reps=10, seed=0)


def test_probability_of_improvement_is_rliables():
    rng = np.random.default_rng(0)
    for n, m in ((3, 3), (4, 2), (5, 7)):
        x, y = rng.integers(0, 4, (n, 3)).astype(float), rng.integers(0, 4, (m, 3)).astype(float)  # many ties
        assert verdicts.probability_of_improvement(x, y) == pytest.approx(metrics.probability_of_improvement(x, y))
    same = rng.uniform(size=(3, 2))
    assert verdicts.probability_of_improvement(same, same) == 0.5


def test_aggregates():
    x = np.array([[0.1, 0.9], [0.2, 0.3], [0.5, 0.4], [0.6, 0.8]])
    assert verdicts.aggregate(x, "mean") == pytest.approx(0.475)
    assert verdicts.aggregate(x, "iqm") == pytest.approx(np.mean([0.3, 0.4, 0.5, 0.6]))  # the middle 4 of 8
    assert verdicts.aggregate(np.stack([x, 2 * x]), "mean") == pytest.approx([0.475, 0.95])


def test_rule():
    high, low = np.array([[0.9, 0.8], [0.95, 0.85], [0.92, 0.82]]), np.array([[0.1, 0.2], [0.15, 0.25], [0.12, 0.2]])
    assert verdicts.compare(high, low, 2000, 0)["verdict"] == "ahead"
    assert verdicts.compare(low, high, 2000, 0)["verdict"] == "behind"
    assert verdicts.compare(high, high, 2000, 0)["verdict"] == "cannot tell"
    mixed = np.array([[0.0, 0.8], [0.99, 0.85], [0.05, 0.82]])  # overlaps `high`
    assert verdicts.compare(high, mixed, 2000, 0)["verdict"] == "cannot tell"
    # the two intervals must agree: a difference clear of 0 with an improvement interval holding 0.5 is not enough
    assert verdicts.verdict([0.1, 0.03, 0.17], [0.74, 0.48, 0.96]) == "cannot tell"
    assert verdicts.verdict([0.1, 0.03, 0.17], [0.74, 0.52, 0.96]) == "ahead"
    assert verdicts.verdict([-0.1, -0.17, -0.03], [0.2, 0.04, 0.49]) == "behind"
    assert verdicts.verdict([-0.1, -0.17, 0.01], [0.2, 0.04, 0.49]) == "cannot tell"
    with pytest.raises(ValueError, match="same tasks"):
        verdicts.compare(high, low[:, :1], 10, 0)


def test_one_run_a_side_cannot_tell():
    """One run has no spread to resample: its intervals are the point itself, which would call any difference
    "ahead"; the rule says "cannot tell" until each side has verdicts.MIN_RUNS runs."""
    high, low = np.array([[0.9, 0.8], [0.95, 0.85]]), np.array([[0.1, 0.2], [0.15, 0.25]])
    one = verdicts.compare(high[:1], low, 2000, 0)
    assert one["difference"][1] > 0 and one["improvement"][1] > 0.5  # the intervals alone would say ahead
    assert one["verdict"] == "cannot tell"
    assert verdicts.compare(low, high[:1], 2000, 0)["verdict"] == "cannot tell"
    assert verdicts.compare(high, low, 2000, 0)["verdict"] == "ahead"  # two runs a side: the rule applies


def test_global_generator_is_left_as_it_was():
    np.random.seed(123)  # noqa: NPY002
    want = np.random.random()  # noqa: NPY002
    np.random.seed(123)  # noqa: NPY002
    verdicts.compare(np.eye(3), np.ones((2, 3)), 50, 0)
    assert np.random.random() == want  # noqa: NPY002


def test_mean_difference():
    d, se = verdicts.mean_difference([1.0, 2.0, 3.0], [0.0, 0.0, 1.0, 1.0])
    assert d == pytest.approx(1.5) and se == pytest.approx(math.sqrt(1 / 3 + (1 / 3) / 4))
    assert math.isnan(verdicts.mean_difference([1.0], [0.0, 1.0])[1])
    assert verdicts.interval([0.1, -0.02, 0.25]) == "+0.100 [-0.020, +0.250]"
    assert verdicts.interval([0.7, 0.5, 0.9], 2, sign=False) == "0.70 [0.50, 0.90]"


# ---- the cluster bootstrap (seeds resampled whole) and the verdict's tail probability ----

def loop_cluster_compare(a, b, blocks_a, blocks_b, reps, seed):
    """A plain-loop cluster bootstrap: the same draws as verdicts.cluster_compare (default_rng(seed), one (reps, runs)
    draw per block, A's blocks then B's), each replication built cell by cell and scored by scipy's trimmed mean and
    rliable's probability of improvement: the replications of the IQM difference and of P(A > B)."""
    from scipy.stats import trim_mean
    rng = np.random.default_rng(seed)
    draws_a = [rng.integers(0, len(a), (reps, len(a))) for _ in blocks_a]
    draws_b = [rng.integers(0, len(b), (reps, len(b))) for _ in blocks_b]
    diffs, pois = [], []
    for r in range(reps):
        ra, rb = np.empty_like(a), np.empty_like(b)
        for x, rx, blocks, draws in ((a, ra, blocks_a, draws_a), (b, rb, blocks_b, draws_b)):
            for blk, d in zip(blocks, draws, strict=True):
                for i in range(len(x)):
                    for t in blk:
                        rx[i, t] = x[d[r, i], t]
        diffs.append(trim_mean(ra.ravel(), 0.25) - trim_mean(rb.ravel(), 0.25))
        pois.append(metrics.probability_of_improvement(ra, rb))
    return np.array(diffs), np.array(pois)


def test_cluster_bootstrap_is_the_plain_loop():
    rng = np.random.default_rng(4)
    for a, b in ((rng.uniform(0, 1, (3, 5)), rng.uniform(0, 1, (4, 5))),
                 (rng.uniform(0, 0.6, (3, 5)), rng.uniform(0.3, 1, (4, 5)))):
        blocks_a, blocks_b = [[0, 1, 2], [3], [4]], [[0, 1, 2, 3, 4]]
        got = verdicts.cluster_compare(a, b, blocks_a, blocks_b, reps=300, seed=9)
        diffs, pois = loop_cluster_compare(a, b, blocks_a, blocks_b, 300, 9)
        assert got["difference"][1:] == pytest.approx(np.percentile(diffs, [2.5, 97.5]), abs=1e-12)
        assert got["improvement"][1:] == pytest.approx(np.percentile(pois, [2.5, 97.5]), abs=1e-12)
        assert got["difference"][0] == pytest.approx(verdicts.compare(a, b, 10, 0)["difference"][0])
        side = got["tail"]["side"]
        assert side == ("ahead" if got["difference"][0] > 0 else "behind")
        wrong = (diffs <= 0, pois <= 0.5) if side == "ahead" else (diffs >= 0, pois >= 0.5)
        assert [got["tail"]["difference"][0], got["tail"]["improvement"][0]] == [float(np.mean(w)) for w in wrong]


def test_cluster_resamples_are_whole_seeds_with_the_exact_frequencies():
    """Brute force: on 2 runs x 3 tasks with blocks {0, 1} and {2}, a replication is one of 2^2 x 2^2 = 16 equally
    likely matrices (each block's two rows drawn with replacement); every replication is one of them (a seed's
    tasks in a block never come from different seeds) and each comes up 1/16 of the time, to Monte Carlo error."""
    import itertools
    x = np.array([[1.0, 2.0, 3.0], [10.0, 20.0, 30.0]])
    blocks = [[0, 1], [2]]
    want = {}
    for p, q in itertools.product(itertools.product(range(2), repeat=2), repeat=2):
        m = np.empty_like(x)
        m[:, [0, 1]], m[:, 2] = x[list(p)][:, [0, 1]], x[list(q), 2]
        want[m.tobytes()] = 0
    assert len(want) == 16
    reps = 16_000
    idx = verdicts.cluster_indices(2, 3, blocks, reps, np.random.default_rng(0))
    for m in verdicts.resample(x, idx):
        assert m.tobytes() in want
        want[m.tobytes()] += 1
    freq = np.array(list(want.values())) / reps
    assert np.all(np.abs(freq - 1 / 16) < 4 * math.sqrt(1 / 16 * 15 / 16 / reps))
    assert np.array_equal(idx[:, :, 0], idx[:, :, 1]) and not np.array_equal(idx[:, :, 0], idx[:, :, 2])
    with pytest.raises(ValueError, match="not a partition"):
        verdicts.cluster_indices(2, 3, [[0, 1]], 5, np.random.default_rng(0))


def test_cluster_bootstrap_keeps_a_seeds_tasks_together():
    """A's seed 0 is low on every task (0.4), its seeds 1 and 2 high (0.9), B level at 0.5; 16 tasks. Resampled
    task by task, a replication mixes seed 0 into few cells of each task and the IQM difference never reaches 0:
    "ahead". Resampled by seed, a replication with seed 0 twice or three times (7 of 27) has the IQM of A at
    (20 x 0.4 + 4 x 0.9) / 24 = 0.483 or 0.4, below B: "cannot tell", with 7/27 of the replications at or below 0.
    With each task a block of its own, the cluster bootstrap is the stratified one again."""
    tasks, reps = 16, 20_000
    noise = np.random.default_rng(0).normal(0, 0.001, (2, 3, tasks))
    a = np.array([0.4, 0.9, 0.9])[:, None] + noise[0]
    b = 0.5 + noise[1]
    stratified = verdicts.compare(a, b, reps, 0, tails=True)
    whole = [list(range(tasks))]
    cluster = verdicts.cluster_compare(a, b, whole, whole, reps, 0)
    assert stratified["verdict"] == "ahead" and stratified["tail"]["difference"][0] == 0.0
    assert cluster["verdict"] == "cannot tell" and cluster["difference"][1] < 0 < stratified["difference"][1]
    p, se = cluster["tail"]["difference"]
    assert abs(p - 7 / 27) < 4 * se
    width = {k: v["difference"][2] - v["difference"][1] for k, v in (("s", stratified), ("c", cluster))}
    assert width["c"] > 2 * width["s"]
    single = [[t] for t in range(tasks)]
    alone = verdicts.cluster_compare(a, b, single, single, reps, 0)
    assert alone["verdict"] == "ahead"
    # (other draws; one seed-0 cell more or less among the 48 moves A's IQM by about 0.02 near the 2.5% point)
    assert alone["difference"][1:] == pytest.approx(stratified["difference"][1:], abs=0.03)


def test_monte_carlo_error_is_the_binomial_one():
    """sqrt(p (1 - p) / n), the error compare reports with its tail, and the spread of the tail over 40 bootstrap
    seeds matches it (within a factor of 1.5: the standard deviation of 40 draws is off by about 11%)."""
    assert verdicts.mc_error(0.025, 50_000) == pytest.approx(math.sqrt(0.025 * 0.975 / 50_000))
    assert verdicts.mc_error(0.0, 100) == 0.0 and verdicts.mc_error(0.5, 4) == pytest.approx(0.25)
    rng = np.random.default_rng(1)
    a, b = rng.uniform(0, 1, (3, 4)), rng.uniform(0, 1, (3, 4))
    reps = 1000
    ps = []
    for seed in range(40):
        t = verdicts.compare(a, b, reps, seed, tails=True)["tail"]
        p, se = t["difference"]
        assert se == pytest.approx(verdicts.mc_error(p, reps)) and t["side"] == "ahead"
        ps.append(p)
    p = float(np.mean(ps))
    assert 0.01 < p < 0.5  # a tail with some spread
    assert verdicts.mc_error(p, reps) / 1.5 < np.std(ps, ddof=1) < 1.5 * verdicts.mc_error(p, reps)


def test_borderline_on_the_cutoff():
    """A verdict is borderline when the 2.5% cutoff lies within two Monte Carlo errors of its deciding tail: 240 of
    10,000 replications at or below 0 (2.4% ± 0.15%) is; 100 (1.0% ± 0.10%) is not; nor is a difference on the edge
    whose P(A > B) tail is far above the cutoff (the improvement decides: cannot tell whatever the difference)."""
    n = 10_000

    def reps_with(k, at=0.0, below=-1.0, above=1.0):
        x = np.full(n, above)
        x[:k] = below
        return x

    poi_clear = reps_with(0, below=0.2, above=0.9)
    edge = verdicts.tail(reps_with(240), poi_clear, "ahead", 0.1, 0.9)
    assert edge["side"] == "ahead" and edge["decisive"] == "difference" and edge["borderline"]
    assert edge["difference"] == [0.024, pytest.approx(math.sqrt(0.024 * 0.976 / n))]
    assert not verdicts.tail(reps_with(100), poi_clear, "ahead", 0.1, 0.9)["borderline"]
    assert not verdicts.tail(reps_with(320), poi_clear, "cannot tell", 0.1, 0.9)["borderline"]  # 3.2% ± 0.18%
    assert verdicts.tail(reps_with(280), poi_clear, "cannot tell", 0.1, 0.9)["borderline"]  # 2.8% ± 0.16%
    far = verdicts.tail(reps_with(240), reps_with(3000, below=0.3, above=0.9), "cannot tell", 0.1, 0.8)
    assert far["decisive"] == "improvement" and far["improvement"][0] == 0.3 and not far["borderline"]
    # behind: the shares at or above the cutoffs
    behind = verdicts.tail(-reps_with(250), 1 - poi_clear, "behind", -0.1, 0.1)
    assert behind["side"] == "behind" and behind["difference"][0] == 0.025 and behind["borderline"]
    # a side with one run: "cannot tell" whatever the tails, so never borderline
    assert not verdicts.tail(reps_with(250), poi_clear, "cannot tell", 0.1, 0.9, few=True)["borderline"]
    # ties at the cutoff: 2% below 0.5 and 1% exactly at it; counted on the right side the verdict would be ahead
    ties = verdicts.tail(reps_with(0), np.r_[np.full(200, 0.3), np.full(100, 0.5), np.full(n - 300, 0.9)],
                         "cannot tell", 0.1, 0.8)
    assert ties["improvement"][0] == 0.03 and ties["improvement_at_cutoff"] == 0.01 and ties["on_ties"]


def test_tail_agrees_with_the_verdict():
    """Away from the cutoff (not borderline), a verdict is "ahead" or "behind" exactly when both tail shares on its
    side are below 2.5%: the tail is the rule's own quantity."""
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(30):
        a = rng.uniform(0, 1, (3, 4)) + rng.uniform(-0.4, 0.4)
        b = rng.uniform(0, 1, (3, 4))
        c = verdicts.compare(a, b, 2000, 0, tails=True)
        t = c["tail"]
        if t["borderline"]:
            continue
        checked += 1
        clear = max(t["difference"][0], t["improvement"][0]) < verdicts.CUTOFF
        assert (c["verdict"] != "cannot tell") == clear and (c["verdict"] in ("cannot tell", t["side"]))
    assert checked >= 25
    assert "tail" not in verdicts.compare(np.eye(3), np.ones((2, 3)), 50, 0)  # the maze's comparisons keep their keys
