"""verdicts.py: the vectorised bootstrap against rliable itself, the probability of improvement against
rliable's, the rule on cases whose answer is known."""

import math
import warnings

import numpy as np
import pytest
from rliable import library as rly
from rliable import metrics

import verdicts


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
