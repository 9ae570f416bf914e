"""mmd.py against brute-force references (float64), statistical properties and error paths."""

import itertools
import math

import numpy as np
import pytest
import torch

import mmd

BW = [0.3, 0.7, 1.5]


def rand(*shape, seed=0, dtype=torch.float64):
    return torch.randn(*shape, generator=torch.Generator().manual_seed(seed), dtype=dtype)


def k_ref(a, b, sigma):
    return math.exp(-float(((a - b) ** 2).sum()) / (2 * sigma**2))


def h_ref(x, y, i, j, sigma):
    return k_ref(x[i], x[j], sigma) + k_ref(y[i], y[j], sigma) - k_ref(x[i], y[j], sigma) - k_ref(x[j], y[i], sigma)


def design_pairs(N, R, design):
    if design == "superdiagonal":
        return [(i, i + r) for r in range(1, R + 1) for i in range(N - r)]
    return [(i, (i + r) % N) for r in range(1, R + 1) for i in range(N)]


# ------------------------------------------------------------------------------------------------
# Distances and kernels
# ------------------------------------------------------------------------------------------------
def test_sq_dists_matches_double_loop_and_zero_diagonal():
    x, y = rand(7, 3, seed=1), rand(5, 3, seed=2)
    d = mmd.sq_dists(x, y)
    ref = torch.tensor([[float(((a - b) ** 2).sum()) for b in y] for a in x], dtype=torch.float64)
    assert d.shape == (7, 5)
    torch.testing.assert_close(d, ref, atol=1e-12, rtol=0)
    big = rand(50, 4, seed=3) * 1e4  # cancellation in |x|^2 + |y|^2 - 2xy would leave noise on the diagonal
    dxx = mmd.sq_dists(big, big)
    assert (torch.diagonal(dxx) == 0).all() and (dxx >= 0).all()
    torch.testing.assert_close(dxx, dxx.T)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_gaussian_kernel_shape_values_and_no_underflow_garbage(dtype):
    d = torch.tensor([[0.0, 1.0], [4.0, 1e6]], dtype=dtype)
    k = mmd.gaussian_kernel(d, [0.5, 2.0])
    assert k.shape == (2, 2, 2) and k.dtype == dtype
    ref = torch.tensor([[math.exp(-v / (2 * s * s)) for v in [0.0, 1.0, 4.0, 1e6]] for s in [0.5, 2.0]], dtype=dtype)
    torch.testing.assert_close(k.reshape(2, 4), ref, atol=1e-30, rtol=1e-6)
    assert (k >= 0).all() and k[0, 1, 1] < 1e-30  # far pairs: (clamped) ~0, never negative or NaN


# ------------------------------------------------------------------------------------------------
# Estimators against brute force
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("m,n", [(6, 6), (5, 8), (9, 2)])
def test_mmd2_unbiased_matches_lemma6(m, n):
    x, y = rand(m, 3, seed=4), rand(n, 3, seed=5) + 0.5
    got = mmd.mmd2_unbiased(x, y, BW)
    for l_, s in enumerate(BW):
        kxx = sum(k_ref(x[i], x[j], s) for i in range(m) for j in range(m) if i != j) / (m * (m - 1))
        kyy = sum(k_ref(y[i], y[j], s) for i in range(n) for j in range(n) if i != j) / (n * (n - 1))
        kxy = sum(k_ref(x[i], y[j], s) for i in range(m) for j in range(n)) / (m * n)
        assert abs(float(got[l_]) - (kxx + kyy - 2 * kxy)) < 1e-10


@pytest.mark.parametrize("design,N,R", [("superdiagonal", 9, 1), ("superdiagonal", 9, 4), ("superdiagonal", 9, 8),
                                        ("superdiagonal", 140, 100), ("cyclic", 9, 1), ("cyclic", 9, 4),
                                        ("cyclic", 11, 5), ("cyclic", 140, 69)])
def test_mmd2_incomplete_matches_double_loop(design, N, R):
    # N = 140 spans two row blocks of 128 of the banded product, the last one partial; R = 69 is the
    # largest cyclic band.
    x, y = rand(N, 3, seed=6), rand(N, 3, seed=7) * 1.3
    got = mmd.mmd2_incomplete(x, y, BW, R, design)
    pairs = design_pairs(N, R, design)
    for l_, s in enumerate(BW):
        ref = sum(h_ref(x, y, i, j, s) for i, j in pairs) / len(pairs)
        assert abs(float(got[l_]) - ref) < 1e-10


def test_superdiagonal_full_equals_complete_paired_statistic():
    N = 12
    x, y = rand(N, 2, seed=8), rand(N, 2, seed=9) + 0.2
    got = mmd.mmd2_incomplete(x, y, BW, N - 1, "superdiagonal")
    for l_, s in enumerate(BW):
        ref = sum(h_ref(x, y, i, j, s) for i in range(N) for j in range(N) if i != j) / (N * (N - 1))
        assert abs(float(got[l_]) - ref) < 1e-10


@pytest.mark.parametrize("N,R", [(9, 4), (300, 120)])
def test_skill_reward_mean_is_cyclic_statistic_and_matches_per_sample_reference(N, R):
    s, z, zp = rand(N, 3, seed=10), rand(N, 2, seed=11), rand(N, 2, seed=12)
    r = mmd.skill_mmd_reward(s, z, zp, BW, R)
    x, y = torch.cat([s, z], 1), torch.cat([s, zp], 1)
    assert r.shape == (N,)
    torch.testing.assert_close(r.mean(), mmd.mmd2_incomplete(x, y, BW, R, "cyclic").mean(), atol=1e-12, rtol=0)
    if N < 20:  # per-sample formula, product kernel written out
        def h(i, j, sg):
            ks = k_ref(s[i], s[j], sg)
            kz = k_ref(z[i], z[j], sg) + k_ref(zp[i], zp[j], sg) - k_ref(z[i], zp[j], sg) - k_ref(zp[i], z[j], sg)
            return ks * kz
        for i in range(N):
            ref = np.mean([sum(h(i, (i + q) % N, sg) + h((i - q) % N, i, sg) for q in range(1, R + 1)) / (2 * R)
                           for sg in BW])
            assert abs(float(r[i]) - ref) < 1e-10


def hsic_tuple_ref(s, z, sigma):
    """The unbiased HSIC as its definition: the U-statistic over ordered distinct 4-tuples of
    k_ij l_ij + k_ij l_qr - 2 k_ij l_iq (Song et al. 2012), written as plain loops."""
    N = s.shape[0]
    k = [[k_ref(s[i], s[j], sigma) for j in range(N)] for i in range(N)]
    lz = [[k_ref(z[i], z[j], sigma) for j in range(N)] for i in range(N)]
    tot, count = 0.0, 0
    for i, j, q, r in itertools.permutations(range(N), 4):
        tot += k[i][j] * lz[i][j] + k[i][j] * lz[q][r] - 2 * k[i][j] * lz[i][q]
        count += 1
    return tot / count


@pytest.mark.parametrize("N", [5, 8])
def test_hsic_reward_mean_is_the_four_tuple_u_statistic_and_matches_per_sample_loops(N):
    s, z = rand(N, 3, seed=30), rand(N, 2, seed=31) + 0.5 * rand(N, 3, seed=30)[:, :2]
    r = mmd.skill_hsic_reward(s, z, BW)
    assert r.shape == (N,)
    ref = np.mean([hsic_tuple_ref(s, z, sg) for sg in BW])
    assert abs(float(r.mean()) - ref) < 1e-12
    for i in range(N):  # the per-sample split: U-centred skill kernel, written out
        per_sigma = []
        for sg in BW:
            lz = [[k_ref(z[a], z[b], sg) if a != b else 0.0 for b in range(N)] for a in range(N)]
            total = sum(map(sum, lz))
            lc = [[lz[a][b] - sum(lz[a]) / (N - 2) - sum(lz[c][b] for c in range(N)) / (N - 2)
                   + total / ((N - 1) * (N - 2)) for b in range(N)] for a in range(N)]
            per_sigma.append(sum(k_ref(s[i], s[j], sg) * lc[i][j] for j in range(N) if j != i) / (N - 3))
        assert abs(float(r[i]) - np.mean(per_sigma)) < 1e-12


def test_hsic_reward_is_deterministic_float32_agrees_and_has_no_gradient():
    s, z = rand(64, 5, seed=32).requires_grad_(), rand(64, 4, seed=33)
    r = mmd.skill_hsic_reward(s, z, BW)
    assert not r.requires_grad and r.grad_fn is None
    torch.testing.assert_close(mmd.skill_hsic_reward(s.detach(), z, BW), r, atol=0, rtol=0)
    torch.testing.assert_close(mmd.skill_hsic_reward(s.detach().float(), z.float(), BW).double(), r,
                               atol=1e-5, rtol=0)


def test_hsic_reward_is_zero_in_expectation_under_independence_per_sample_and_in_the_mean():
    # Each r_i, not only the batch mean, has expectation 0 when states and skills are independent.
    g = torch.Generator().manual_seed(7)
    means, firsts = [], []
    for _ in range(400):
        s = torch.randn(32, 2, generator=g, dtype=torch.float64)
        z = torch.eye(4, dtype=torch.float64)[torch.randint(0, 4, (32,), generator=g)]
        r = mmd.skill_hsic_reward(s, z, [0.5, 1.0])
        means.append(float(r.mean()))
        firsts.append(float(r[0]))
    for v in (np.array(means), np.array(firsts)):
        assert abs(v.mean()) < 3 * v.std(ddof=1) / math.sqrt(len(v))


def test_hsic_and_the_papers_estimator_estimate_the_same_mmd_on_dependent_data():
    # States depend on 8 one-hot skills; z' for the paper's estimator is an independent draw of the marginal.
    g = torch.Generator().manual_seed(8)
    centres = torch.randn(8, 2, generator=g, dtype=torch.float64)
    hsic, paper = [], []
    for _ in range(300):
        idx = torch.randint(0, 8, (64,), generator=g)
        z = torch.eye(8, dtype=torch.float64)[idx]
        s = centres[idx] + 0.7 * torch.randn(64, 2, generator=g, dtype=torch.float64)
        zp = torch.eye(8, dtype=torch.float64)[torch.randint(0, 8, (64,), generator=g)]
        hsic.append(float(mmd.skill_hsic_reward(s, z, BW).mean()))
        paper.append(float(mmd.skill_mmd_reward(s, z, zp, BW, 31).mean()))
    hsic, paper = np.array(hsic), np.array(paper)
    se_h, se_p = hsic.std(ddof=1) / math.sqrt(300), paper.std(ddof=1) / math.sqrt(300)
    assert hsic.mean() > 10 * se_h  # clearly dependent
    assert abs(hsic.mean() - paper.mean()) < 3 * math.hypot(se_h, se_p)
    assert se_h < se_p  # without the z' draw the batch statistic varies less


def test_float32_agrees_with_float64():
    x, y = rand(200, 8, seed=13), rand(200, 8, seed=14)
    for f in (lambda a, b: mmd.mmd2_incomplete(a, b, BW, 50), lambda a, b: mmd.mmd2_unbiased(a, b, BW)):
        torch.testing.assert_close(f(x.float(), y.float()).double(), f(x, y), atol=1e-5, rtol=0)


def test_reward_has_no_gradient_path():
    s = rand(20, 3, seed=15).requires_grad_()
    z = rand(20, 2, seed=16).requires_grad_()
    r = mmd.skill_mmd_reward(s, z, rand(20, 2, seed=17), BW, 5)
    assert not r.requires_grad and r.grad_fn is None


# ------------------------------------------------------------------------------------------------
# Statistical behaviour
# ------------------------------------------------------------------------------------------------
def test_incomplete_statistic_is_unbiased_under_independence_and_positive_under_dependence():
    g = torch.Generator().manual_seed(0)
    null, alt = [], []
    for _ in range(300):
        s = torch.randn(64, 2, generator=g, dtype=torch.float64)
        z = torch.randn(64, 2, generator=g, dtype=torch.float64)  # independent of s
        zp = torch.randn(64, 2, generator=g, dtype=torch.float64)
        null.append(float(mmd.skill_mmd_reward(s, z, zp, [1.0], 20).mean()))
        zd = s + 0.1 * torch.randn(64, 2, generator=g, dtype=torch.float64)  # z depends on s
        alt.append(float(mmd.skill_mmd_reward(s, zd, zd[torch.randperm(64, generator=g)], [1.0], 20).mean()))
    null, alt = np.array(null), np.array(alt)
    se = null.std(ddof=1) / math.sqrt(len(null))
    assert abs(null.mean()) < 3 * se
    assert alt.mean() > 10 * alt.std(ddof=1) / math.sqrt(len(alt)) and alt.mean() > 0


@pytest.fixture
def one_thread():
    """One torch thread: many small tests cost several times more in thread hand-offs than in sums."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def decided_by_the_p_values(res, B):
    """The documented rule: bandwidth l rejects when p_value[l] <= threshold[l]. The p-values lie on the grid
    j / (B + 1) and the threshold just under a grid point (the supremum of a step function), so half a grid
    step below it parts the p-values that reject from those that do not, whatever the rounding."""
    return bool((res.p_value <= res.threshold - 0.5 / (B + 1)).any())


def test_agg_test_level_and_power(one_thread):
    """Level, aggregation and power of MMDAggInc, L = 5 bandwidths, alpha = 0.05.

    Null: 1000 draws of 60 N(0, I) pairs against 60 more, B = 200. The rejection rate must lie in
    [0.015, 0.065]: this test's rate is about 0.04 (its standard error over 1000 draws is 0.006), so a decision
    at twice the level (rate 0.08 to 0.10) fails with probability 0.96 to > 0.999 and a test that hardly ever
    rejects fails too. The per-bandwidth thresholds u w_l must average between alpha / L (Bonferroni, exactly
    0.01) and alpha (no correction): the mean of 1000 draws is about 0.022 with standard error 0.0004, and the
    band (1.25 alpha / L, 0.8 alpha) is more than 20 standard errors from it, so Bonferroni, no correction or
    the level 0.10 (mean 0.046) fail with probability > 0.999 (Bonferroni set after the bisection, at 0.01,
    off the p-values' grid, fails the per-draw check below first). Every draw must decide as its p-values and
    thresholds say: a quantile index one too high (the `- 1` dropped) leaves the threshold a grid step above
    the decision (or indexes past the B + 1 values), which fails on the first draw with a p-value on that step.
    Identical samples (every h_ij = 0, statistic and bootstrap exactly 0) must have p-value 1: counting
    `>` instead of `>=` gives 1 / (B + 1). Power: 20 draws shifted by 1 in each coordinate must all reject; a
    test with power 0.8 there fails with probability 0.99.
    """
    g = torch.Generator().manual_seed(1)
    alpha, L, B, draws = 0.05, 5, 200, 1000
    bw = torch.linspace(0.1, 1.0, L, dtype=torch.float64) * 3
    rejections, thresholds = 0, []
    for _ in range(draws):
        x = torch.randn(60, 2, generator=g, dtype=torch.float64)
        y = torch.randn(60, 2, generator=g, dtype=torch.float64)
        res = mmd.mmd_agg_test(x, y, bw, R=20, alpha=alpha, num_bootstrap=B, generator=g)
        assert res.reject == decided_by_the_p_values(res, B)
        rejections += res.reject
        thresholds.append(res.threshold)
    assert 0.015 <= rejections / draws <= 0.065
    mean_threshold = torch.stack(thresholds).mean().item()
    assert 1.25 * alpha / L < mean_threshold < 0.8 * alpha

    x = torch.randn(60, 2, generator=g, dtype=torch.float64)
    res = mmd.mmd_agg_test(x, x.clone(), bw, R=20, alpha=alpha, num_bootstrap=B, generator=g)
    assert (res.statistic == 0).all() and (res.p_value == 1).all() and not res.reject

    for _ in range(20):
        x = torch.randn(60, 2, generator=g, dtype=torch.float64)
        y = torch.randn(60, 2, generator=g, dtype=torch.float64) + 1.0
        res = mmd.mmd_agg_test(x, y, bw, R=20, generator=g)
        assert res.reject and (res.statistic > 0).all() and res.reject == decided_by_the_p_values(res, 500)
    assert res.p_value.shape == res.threshold.shape == (L,) and (res.threshold > 0).all()
    assert (res.threshold <= 1).all() and (res.p_value > 0).all() and (res.p_value <= 1).all()


@pytest.mark.parametrize("N, R", [(2, 1), (3, 1), (3, 2), (4, 3)])
def test_agg_test_cannot_reject_with_too_few_sign_patterns(N, R, one_thread):
    """With N <= 4 pairs the wild bootstrap has at most 2^(N-1) = 8 sign patterns, so the exact p-value of the
    statistic is at least 1/8 and no test at level 0.05 may reject, however far apart the samples. 100 draws
    per case with the samples 5 apart. Before the fix N = 2 rejected 8 of 200 such draws (the threshold
    lo * w rounded onto the p-value on the step) and N = 4 116 of 200 (the all-ones sign pattern, summed in
    another order, fell a rounding below the statistic: p-value 1 / (B + 1)), so either bug fails its case
    with probability > 0.98. A quantile index one too high or `>` for `>=` breaks the decision's agreement
    with its p-values on every draw."""
    g = torch.Generator().manual_seed(7 + N + R)
    bw = torch.linspace(0.1, 1.0, 5, dtype=torch.float64) * 3
    for _ in range(100):
        x = torch.randn(N, 2, generator=g, dtype=torch.float64)
        y = 0.1 * torch.randn(N, 2, generator=g, dtype=torch.float64) + 5.0
        res = mmd.mmd_agg_test(x, y, bw, R=R, num_bootstrap=200, generator=g)
        assert not res.reject and not decided_by_the_p_values(res, 200)
        assert (res.p_value > 0.05).all()


def test_agg_test_is_reproducible_with_a_generator():
    x, y = rand(40, 2, seed=20), rand(40, 2, seed=21) + 0.3
    a = mmd.mmd_agg_test(x, y, BW, 10, generator=torch.Generator().manual_seed(5))
    b = mmd.mmd_agg_test(x, y, BW, 10, generator=torch.Generator().manual_seed(5))
    torch.testing.assert_close(a.p_value, b.p_value)
    torch.testing.assert_close(a.threshold, b.threshold)


def test_skill_reward_higher_when_states_depend_on_skills():
    g = torch.Generator().manual_seed(3)
    z = torch.eye(8, dtype=torch.float64)[torch.randint(0, 8, (256,), generator=g)]
    zp = z[torch.randperm(256, generator=g)]
    s_dep = z @ torch.randn(8, 2, generator=g, dtype=torch.float64) + 0.05 * torch.randn(256, 2, generator=g,
                                                                                         dtype=torch.float64)
    s_ind = torch.randn(256, 2, generator=g, dtype=torch.float64)
    dependent = mmd.skill_mmd_reward(s_dep, z, zp, BW, 100).mean()
    assert dependent > mmd.skill_mmd_reward(s_ind, z, zp, BW, 100).mean() + 0.01


# ------------------------------------------------------------------------------------------------
# Particle entropy and the running statistic
# ------------------------------------------------------------------------------------------------
def entropy_ref(source, target, k, var=None, clip=0.0, mean=0.0):
    out = []
    for t in target:
        d = sorted(float(((t - s) ** 2).sum().sqrt()) for s in source)[:k]
        d = [max(((v - mean) / var if var is not None else v) - clip, 0.0) for v in d]
        out.append(math.log(1 + np.mean(d)))
    return torch.tensor(out, dtype=torch.float64)


def test_particle_entropy_matches_brute_force_knn():
    src, tgt = rand(15, 3, seed=30), rand(6, 3, seed=31)
    torch.testing.assert_close(mmd.particle_entropy_reward(src, tgt, 4), entropy_ref(src, tgt, 4), atol=1e-10, rtol=0)
    # same tensor: each row is its own nearest neighbour (distance 0 counts as one of the k)
    torch.testing.assert_close(mmd.particle_entropy_reward(src, src, 3, clip=0.1),
                               entropy_ref(src, src, 3, clip=0.1), atol=1e-10, rtol=0)


def test_particle_entropy_with_running_variance_matches_cic():
    src = rand(20, 3, seed=32)
    rms = mmd.RunningMeanStd(epsilon=0.0)
    r = mmd.particle_entropy_reward(src, src, 5, normaliser=rms, clip=5e-4)
    knn = torch.cdist(src, src).topk(5, largest=False).values.reshape(-1).numpy()
    assert float(rms.count) == knn.size and abs(float(rms.var) - knn.var()) < 1e-12
    torch.testing.assert_close(r, entropy_ref(src, src, 5, var=knn.var(), clip=5e-4), atol=1e-10, rtol=0)


def test_particle_entropy_minus_mean_matches_moss():
    """MOSS: the distances from each obs embedding to the next-obs embeddings, minus the running mean, over
    the running variance, clipped, averaged, log1p."""
    obs, nxt = rand(20, 3, seed=33), rand(20, 3, seed=34) * 0.5
    rms = mmd.RunningMeanStd(epsilon=0.0)
    r = mmd.particle_entropy_reward(nxt, obs, 5, normaliser=rms, clip=5e-4, minus_mean=True)
    knn = torch.cdist(obs, nxt).topk(5, largest=False).values.reshape(-1).numpy()
    assert abs(float(rms.mean) - knn.mean()) < 1e-12 and abs(float(rms.var) - knn.var()) < 1e-12
    ref = entropy_ref(nxt, obs, 5, var=knn.var(), clip=5e-4, mean=knn.mean())
    torch.testing.assert_close(r, ref, atol=1e-10, rtol=0)
    assert (ref == 0).any() and (ref > 0).any()  # below-mean distances are floored: the subtraction matters


@pytest.mark.parametrize("epsilon,tol", [(0.0, 1e-12), (1e-4, 1e-5)])
def test_running_mean_std_matches_numpy(epsilon, tol):
    rng = np.random.default_rng(0)
    batches = [rng.normal(3.0, 2.0, size=(n, 2)) for n in (1, 7, 50, 3)]
    rms = mmd.RunningMeanStd(shape=(2,), epsilon=epsilon)
    for b in batches:
        rms.update(torch.from_numpy(b))
    allx = np.concatenate(batches)
    np.testing.assert_allclose(rms.mean.numpy(), allx.mean(0), atol=tol, rtol=tol)
    np.testing.assert_allclose(rms.var.numpy(), allx.var(0), atol=tol, rtol=tol)
    clone = mmd.RunningMeanStd(shape=(2,))
    clone.load_state_dict(rms.state_dict())
    assert torch.equal(clone.var, rms.var) and torch.equal(clone.count, rms.count)


# ------------------------------------------------------------------------------------------------
# Error paths
# ------------------------------------------------------------------------------------------------
X, Y = rand(10, 3, seed=40), rand(10, 3, seed=41)
NAN = X.clone()
NAN[2, 1] = float("nan")


@pytest.mark.parametrize("call,match", [
    (lambda: mmd.sq_dists(X, rand(10, 4)), "same number of features"),
    (lambda: mmd.sq_dists(X[0], X), "2-D"),
    (lambda: mmd.sq_dists(X[:0], X), "at least"),
    (lambda: mmd.sq_dists(NAN, X), "NaN"),
    (lambda: mmd.gaussian_kernel(torch.ones(3, 3), [1.0, -1.0]), "positive"),
    (lambda: mmd.gaussian_kernel(torch.ones(3, 3), [float("inf")]), "positive and finite"),
    (lambda: mmd.gaussian_kernel(torch.ones(3, 3), []), "non-empty"),
    (lambda: mmd.gaussian_kernel(-torch.ones(3, 3), [1.0]), "non-negative"),
    (lambda: mmd.mmd2_unbiased(X, Y[:, :2], BW), "same number of features"),
    (lambda: mmd.mmd2_unbiased(X[:1], Y, BW), "at least 2"),
    (lambda: mmd.mmd2_unbiased(X, Y.float(), BW), "dtype"),
    (lambda: mmd.mmd2_unbiased(X, NAN, BW), "NaN"),
    (lambda: mmd.mmd2_incomplete(X, Y[:8], BW, 3), "as many x as y"),
    (lambda: mmd.mmd2_incomplete(X, Y, BW, 10), r"\[1, N-1\]"),
    (lambda: mmd.mmd2_incomplete(X, Y, BW, 0), r"\[1, N-1\]"),
    (lambda: mmd.mmd2_incomplete(X, Y, BW, 5, "cyclic"), "R < N/2"),
    (lambda: mmd.mmd2_incomplete(X, Y, BW, 2.0), "must be an int"),
    (lambda: mmd.mmd2_incomplete(X, Y, BW, 2, "diagonal"), "unknown design"),
    (lambda: mmd.mmd2_incomplete(X, Y, [0.0], 2), "positive"),
    (lambda: mmd.mmd_agg_test(X, Y, BW, 3, alpha=1.5), "alpha"),
    (lambda: mmd.mmd_agg_test(X, Y, BW, 3, num_bootstrap=0), "num_bootstrap"),
    (lambda: mmd.mmd_agg_test(X, Y, BW, 12), r"\[1, N-1\]"),
    (lambda: mmd.skill_mmd_reward(X, Y, Y, BW, 5), "R < N/2"),
    (lambda: mmd.skill_mmd_reward(X, Y[:9], Y, BW, 2), "same batch size"),
    (lambda: mmd.skill_mmd_reward(X, Y, Y[:, :2], BW, 2), "same number of features"),
    (lambda: mmd.skill_mmd_reward(X, NAN, Y, BW, 2), "NaN"),
    (lambda: mmd.skill_hsic_reward(X[:3], Y[:3], BW), "at least 4"),
    (lambda: mmd.skill_hsic_reward(X, Y[:9], BW), "same batch size"),
    (lambda: mmd.skill_hsic_reward(X, NAN, BW), "NaN"),
    (lambda: mmd.particle_entropy_reward(X, X, 10), "k must be"),
    (lambda: mmd.particle_entropy_reward(X, X, 0), "k must be"),
    (lambda: mmd.particle_entropy_reward(X, X, 3, clip=-1.0), "clip"),
    (lambda: mmd.particle_entropy_reward(X, NAN, 3), "NaN"),
    (lambda: mmd.RunningMeanStd(shape=(2,)).update(torch.ones(4, 3)), "batch of shape"),
    (lambda: mmd.RunningMeanStd().update(torch.tensor([1.0, float("inf")])), "NaN or inf"),
])
def test_errors_are_clear(call, match):
    with pytest.raises(ValueError, match=match):
        call()


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu():
    x, y = rand(300, 8, seed=50), rand(300, 8, seed=51)
    for f in (lambda a, b: mmd.mmd2_incomplete(a, b, BW, 60), lambda a, b: mmd.skill_mmd_reward(a, a, b, BW, 60)):
        torch.testing.assert_close(f(x.cuda(), y.cuda()).cpu(), f(x, y))
