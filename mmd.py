"""Kernel two-sample statistics and particle entropy, shared by every algorithm script.

Gaussian kernels `k(x, y) = exp(-||x - y||^2 / (2 sigma^2))`, evaluated for L bandwidths at once
(results carry a leading L axis). Estimators of MMD^2(P, Q):

- `mmd2_unbiased`: the complete U-statistic (Gretton et al. 2012, Lemma 6), O(N^2).
- `mmd2_incomplete`: the paired h-statistic over an incomplete design of R diagonals
  (Schrab et al. 2022), O(N R).
- `mmd_agg_test`: the aggregated wild-bootstrap test MMDAggInc (Schrab et al. 2022).
- `skill_mmd_reward`: HUSD's per-sample disentanglement reward, an incomplete estimate of
  MMD^2(p(s, z), p(s) p(z)) split exactly over the samples of a batch (the paper's).
- `skill_hsic_reward`: the same quantity estimated with the batch's own product of marginals (the
  complete unbiased HSIC U-statistic), split exactly over the samples; no independent skill draw.
- `particle_entropy_reward` and `RunningMeanStd`: the kNN entropy reward of APT and CIC.

Everything is plain torch (CPU or CUDA, float32 or float64) and keeps no global state. Inputs are
validated; a wrong shape, an empty batch, a bad bandwidth or a NaN raises `ValueError`.
The formulas and their tests: docs/mmd.md; the costs: docs/benchmarks.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor, nn

Design = Literal["superdiagonal", "cyclic"]
DESIGNS = ("superdiagonal", "cyclic")
# Rows per block of the banded product in `_band_sq_dists` (a speed knob, not a statistical one).
_BAND_BLOCK = 128


# ---------------------------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------------------------
def _check_matrix(name: str, x: Tensor, min_rows: int = 1) -> None:
    if not isinstance(x, Tensor):
        raise ValueError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if x.dim() != 2:
        raise ValueError(f"{name} must be a 2-D (samples, features) tensor, got shape {tuple(x.shape)}")
    if x.shape[0] < min_rows or x.shape[1] == 0:
        raise ValueError(f"{name} needs at least {min_rows} sample(s) and 1 feature, got shape {tuple(x.shape)}")
    if not x.is_floating_point():
        raise ValueError(f"{name} must be a floating-point tensor, got {x.dtype}")
    if not torch.isfinite(x).all():
        raise ValueError(f"{name} contains NaN or inf")


def _check_same_features(name_x: str, x: Tensor, name_y: str, y: Tensor) -> None:
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"{name_x} and {name_y} must have the same number of features, got "
                         f"{x.shape[1]} and {y.shape[1]}")
    if x.dtype != y.dtype or x.device != y.device:
        raise ValueError(f"{name_x} and {name_y} must share dtype and device, got {x.dtype}/{x.device} "
                         f"and {y.dtype}/{y.device}")


def _as_bandwidths(bandwidths: Tensor | Sequence[float], like: Tensor) -> Tensor:
    """Validated (L,) tensor of bandwidths with the dtype and device of `like`."""
    bw = torch.as_tensor(bandwidths, dtype=like.dtype, device=like.device)
    if bw.dim() != 1 or bw.numel() == 0:
        raise ValueError(f"bandwidths must be a non-empty 1-D sequence, got shape {tuple(bw.shape)}")
    if not (torch.isfinite(bw).all() and (bw > 0).all()):
        raise ValueError(f"bandwidths must be positive and finite, got {bw.tolist()}")
    return bw


def _check_R(R: int, N: int, design: str) -> None:
    if design not in DESIGNS:
        raise ValueError(f"unknown design {design!r}; allowed: {', '.join(DESIGNS)}")
    if isinstance(R, bool) or not isinstance(R, int):
        raise ValueError(f"R must be an int, got {type(R).__name__}")
    if design == "superdiagonal" and not 1 <= R <= N - 1:
        raise ValueError(f"R must be in [1, N-1] = [1, {N - 1}] for the superdiagonal design, got {R}")
    if design == "cyclic" and not (1 <= R and 2 * R < N):
        raise ValueError(f"R must satisfy 1 <= R < N/2 = {N / 2} for the cyclic design, got {R}")


# ---------------------------------------------------------------------------------------------
# Distances and kernels
# ---------------------------------------------------------------------------------------------
def sq_dists(x: Tensor, y: Tensor) -> Tensor:
    """(N, M) squared Euclidean distances; clamped at 0, with an exact zero diagonal when `y is x`."""
    _check_matrix("x", x)
    if y is not x:
        _check_matrix("y", y)
        _check_same_features("x", x, "y", y)
    d = (x * x).sum(1, keepdim=True) + (y * y).sum(1) - 2.0 * (x @ y.T)
    d = d.clamp_min_(0.0)
    if y is x:
        d.fill_diagonal_(0.0)
    return d


def _exp_floor(dtype: torch.dtype) -> float:
    """Smallest exponent passed to `exp`: 0.9 * log(tiny), i.e. -78.6 in float32 and -637 in float64.

    `exp` near and below the denormal range runs ~10-50x slower on CPU; clamping the exponent there
    changes a kernel value by less than 1e-34 (float32) or 1e-276 (float64)."""
    return 0.9 * math.log(torch.finfo(dtype).tiny)


def gaussian_kernel(sq_dists: Tensor, bandwidths: Tensor | Sequence[float]) -> Tensor:
    """(L, *sq_dists.shape) Gaussian kernel values exp(-d / (2 sigma_l^2)) for each bandwidth."""
    if not isinstance(sq_dists, Tensor) or not sq_dists.is_floating_point():
        raise ValueError("sq_dists must be a floating-point torch.Tensor")
    if sq_dists.numel() == 0:
        raise ValueError(f"sq_dists is empty, shape {tuple(sq_dists.shape)}")
    if not torch.isfinite(sq_dists).all() or (sq_dists < 0).any():
        raise ValueError("sq_dists must be finite and non-negative")
    bw = _as_bandwidths(bandwidths, sq_dists)
    neg_scale = (-0.5 / bw**2).reshape(-1, *([1] * sq_dists.dim()))  # (L, 1, ...)
    # in place on the fresh product: allocating another (L, N, M) temporary costs more than the exp
    return (neg_scale * sq_dists).clamp_(min=_exp_floor(sq_dists.dtype)).exp_()


# ---------------------------------------------------------------------------------------------
# Banded pairs: the incomplete designs {(i, i + r) : 1 <= r <= R}
# ---------------------------------------------------------------------------------------------
def _band_sq_dists(pairs: Sequence[tuple[Tensor, Tensor]], R: int) -> Tensor:
    """(P, N, R) with entry [p, i, r-1] = ||x_i - y_{(i+r) mod N}||^2 for each pair (x, y) of (N, d) sets.

    A batched matrix product over row blocks: block k of `b` rows needs only the `b + R - 1`
    columns after it, so the cost is O(N (b + R) d) instead of the full O(N^2 d) Gram matrix.
    Squared norms ride along as two extra features: [x, |x|^2, 1] . [-2y, 1, |y|^2] = ||x - y||^2.
    The column windows are overlapping strided views of one (rows, d + 2) array, which `bmm` reads
    in place (a 4-D batch over pairs would force a copy, hence the loop over the few pairs).
    """
    N, d = pairs[0][0].shape
    like = pairs[0][0]
    b = min(_BAND_BLOCK, N)
    nb = -(-N // b)
    width = b + R - 1
    idx = torch.arange(1, nb * b + R, device=like.device) % N  # columns i + r, wrapped
    one = like.new_ones(N, 1)
    out = like.new_empty(len(pairs), N, R)
    for p, (x, y) in enumerate(pairs):
        xa = torch.cat([x, (x * x).sum(1, keepdim=True), one], 1)  # (N, d + 2)
        if nb * b > N:  # pad the rows to whole blocks; padded rows are dropped below
            xa = torch.cat([xa, xa.new_zeros(nb * b - N, d + 2)], 0)
        ya = torch.cat([-2.0 * y, one, (y * y).sum(1, keepdim=True)], 1)[idx]  # (nb * b + R - 1, d + 2)
        windows = ya.unfold(0, width, b)  # (nb, d + 2, width): block k sees columns kb+1 .. kb+b+R-1
        g = torch.bmm(xa.view(nb, b, d + 2), windows)  # (nb, b, width)
        band = g.as_strided((nb, b, R), (b * width, width + 1, 1))  # [k, t, r-1] = g[k, t, t + r - 1]
        torch.clamp_min(band.reshape(nb * b, R)[:N], 0.0, out=out[p])
    return out


def _band_mask(N: int, R: int, design: str, like: Tensor) -> Tensor | None:
    """(N, R) boolean mask of the pairs (i, i + r) that belong to the design (None: all of them)."""
    if design == "cyclic":
        return None
    i = torch.arange(N, device=like.device).unsqueeze(1)
    r = torch.arange(1, R + 1, device=like.device)
    return (i + r) < N


def _band_h(x: Tensor, y: Tensor, bandwidths: Tensor, R: int, average: bool = False) -> Tensor:
    """(L, N, R) paired h-function h_ij = k(x_i,x_j) + k(y_i,y_j) - k(x_i,y_j) - k(x_j,y_i), j = i + r;
    (N, R) averaged over the bandwidths (uniform weights) when `average`.

    One bandwidth at a time into a reused buffer: the (L, 4, N, R) kernel tensor at once costs more
    in memory traffic and page faults than its arithmetic."""
    d = _band_sq_dists([(x, x), (y, y), (x, y), (y, x)], R)  # (4, N, R)
    neg_scale = -0.5 / bandwidths**2  # (L,)
    L = neg_scale.numel()
    h = d.new_zeros(d.shape[1:]) if average else d.new_empty(L, *d.shape[1:])
    buf = torch.empty_like(d)
    floor = _exp_floor(d.dtype)
    for l_ in range(L):
        k = torch.mul(d, neg_scale[l_], out=buf).clamp_(min=floor).exp_()  # (4, N, R)
        if average:
            h.add_(k[0]).add_(k[1]).sub_(k[2]).sub_(k[3])
        else:
            torch.add(k[0], k[1], out=h[l_]).sub_(k[2]).sub_(k[3])
    return h.div_(L) if average else h


# ---------------------------------------------------------------------------------------------
# Estimators
# ---------------------------------------------------------------------------------------------
def mmd2_unbiased(x: Tensor, y: Tensor, bandwidths: Tensor | Sequence[float]) -> Tensor:
    """(L,) complete unbiased estimate of MMD^2 (Gretton et al. 2012, Lemma 6); m != n allowed."""
    _check_matrix("x", x, min_rows=2)
    _check_matrix("y", y, min_rows=2)
    _check_same_features("x", x, "y", y)
    bw = _as_bandwidths(bandwidths, x)
    m, n = x.shape[0], y.shape[0]
    kxx = gaussian_kernel(sq_dists(x, x), bw).sum((1, 2)) - m  # the diagonal is exactly 1
    kyy = gaussian_kernel(sq_dists(y, y), bw).sum((1, 2)) - n
    kxy = gaussian_kernel(sq_dists(x, y), bw).sum((1, 2))
    return kxx / (m * (m - 1)) + kyy / (n * (n - 1)) - 2.0 * kxy / (m * n)


def mmd2_incomplete(x: Tensor, y: Tensor, bandwidths: Tensor | Sequence[float], R: int,
                    design: Design = "superdiagonal") -> Tensor:
    """(L,) incomplete U-statistic (1/|D|) sum_{(i,j) in D} h_ij over R diagonals of paired samples.

    design="superdiagonal": D = {(i, i+r) : 1 <= r <= R, i + r < N}, R in [1, N-1]; R = N-1 is the
    complete paired statistic. design="cyclic": D = {(i, (i+r) mod N) : 1 <= r <= R}, R < N/2.
    """
    _check_matrix("x", x, min_rows=2)
    _check_matrix("y", y, min_rows=2)
    _check_same_features("x", x, "y", y)
    if x.shape[0] != y.shape[0]:
        raise ValueError(f"the paired statistic needs as many x as y samples, got {x.shape[0]} and {y.shape[0]}")
    N = x.shape[0]
    _check_R(R, N, design)
    bw = _as_bandwidths(bandwidths, x)
    h = _band_h(x, y, bw, R)  # (L, N, R)
    mask = _band_mask(N, R, design, x)
    if mask is None:
        return h.mean((1, 2))
    return h.view(h.shape[0], -1) @ mask.reshape(-1).to(h.dtype) / (R * N - R * (R + 1) // 2)


@dataclass
class MMDTestResult:
    """Outcome of `mmd_agg_test`, one entry per bandwidth where shaped (L,)."""

    statistic: Tensor
    """(L,) incomplete MMD^2 estimates."""
    p_value: Tensor
    """(L,) wild-bootstrap p-values from the first B1 bootstrap samples and the observed statistic."""
    threshold: Tensor
    """(L,) corrected levels u * w_l: bandwidth l rejects when p_value[l] <= threshold[l] (in exact arithmetic;
    the decision compares the statistic with the quantile q_l(u w_l), free of the rounding of u * w_l)."""
    reject: bool
    """True when any bandwidth rejects H0: P = Q."""


def mmd_agg_test(x: Tensor, y: Tensor, bandwidths: Tensor | Sequence[float], R: int, alpha: float = 0.05,
                 num_bootstrap: int = 500, generator: torch.Generator | None = None,
                 bisection_steps: int = 50) -> MMDTestResult:
    """MMDAggInc (Schrab et al. 2022): aggregated wild-bootstrap two-sample test of P = Q at level alpha.

    Superdiagonal design with R diagonals, uniform weights w_l = 1/L, B1 = B2 = num_bootstrap.
    The level correction u is the largest value, found by bisection on the second set of bootstrap
    samples, for which P(max_l (U^eps_l - q_l(u w_l)) > 0) <= alpha; q_l(a) is the (1 - a)-quantile of
    the first set plus the observed statistic.
    """
    _check_matrix("x", x, min_rows=2)
    _check_matrix("y", y, min_rows=2)
    _check_same_features("x", x, "y", y)
    if x.shape[0] != y.shape[0]:
        raise ValueError(f"the paired test needs as many x as y samples, got {x.shape[0]} and {y.shape[0]}")
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    if isinstance(num_bootstrap, bool) or not isinstance(num_bootstrap, int) or num_bootstrap < 1:
        raise ValueError(f"num_bootstrap must be a positive int, got {num_bootstrap!r}")
    N = x.shape[0]
    _check_R(R, N, "superdiagonal")
    bw = _as_bandwidths(bandwidths, x)
    L, B = bw.numel(), num_bootstrap

    h = _band_h(x, y, bw, R) * _band_mask(N, R, "superdiagonal", x)  # (L, N, R), outside D zeroed
    size = R * N - R * (R + 1) // 2
    statistic = h.sum((1, 2)) / size  # (L,)

    # Wild bootstrap: U^eps_l = (1/|D|) sum_D eps_i eps_j h_ij = eps^T H_l eps / |D|, with H_l the
    # upper band matrix. Signs are shared by all bandwidths.
    eps = torch.randint(0, 2, (N, 2 * B), generator=generator, dtype=torch.int64).to(x) * 2 - 1
    i = torch.arange(N, device=x.device).unsqueeze(1).expand(N, R)
    j = (i + torch.arange(1, R + 1, device=x.device)) % N  # masked pairs carry h = 0
    boot = torch.empty(L, 2 * B, dtype=x.dtype, device=x.device)
    for l_ in range(L):  # L is small (5): a dense band matrix per bandwidth keeps memory at N^2
        H = x.new_zeros(N, N).index_put_((i.reshape(-1), j.reshape(-1)), h[l_].reshape(-1), accumulate=True)
        boot[l_] = ((H @ eps) * eps).sum(0) / size
    # a sign pattern of all +1 or all -1 gives the statistic itself: make that tie exact (the product above
    # sums in another order, and a rounding below the statistic would count as a bootstrap value under it)
    boot[:, (eps == eps[:1]).all(0)] = statistic.unsqueeze(1)
    first, second = boot[:, :B], boot[:, B:]

    p_value = (1.0 + (first >= statistic.unsqueeze(1)).sum(1).to(x.dtype)) / (B + 1)
    sorted_first = torch.sort(torch.cat([first, statistic.unsqueeze(1)], 1), dim=1).values  # (L, B + 1)
    weights = torch.full((L,), 1.0 / L, dtype=x.dtype, device=x.device)

    def quantile(u: float) -> Tensor:
        # q_l(u w_l), (L, 1): the ceil((B + 1)(1 - u w_l))-th smallest of the B + 1 values
        k = torch.ceil((B + 1) * (1.0 - u * weights)).long().clamp(1, B + 1) - 1
        return sorted_first.gather(1, k.unsqueeze(1))

    def level(u: float) -> float:
        return (second > quantile(u)).any(0).to(x.dtype).mean().item()

    lo, hi = 0.0, float(1.0 / weights.max())
    for _ in range(bisection_steps):
        mid = 0.5 * (lo + hi)
        if level(mid) <= alpha:
            lo = mid
        else:
            hi = mid
    threshold = lo * weights
    # statistic > q_l(u w_l) is p_value <= u w_l in exact arithmetic; compared as the level was checked, since
    # lo * weights may round onto the p-value that sits on the step just past the last accepted u
    return MMDTestResult(statistic=statistic, p_value=p_value, threshold=threshold,
                         reject=bool((statistic > quantile(lo).squeeze(1)).any()))


def skill_mmd_reward(state_feat: Tensor, skill_feat: Tensor, indep_skill_feat: Tensor,
                     bandwidths: Tensor | Sequence[float], R: int) -> Tensor:
    """(B,) HUSD's per-sample disentanglement reward; its mean is an unbiased estimate of
    MMD^2(p(s, z), p(s) p(z)) = HSIC(S; Z) for Gaussian kernels.

    Joint samples (s_i, z_i) against "marginal" samples (s_i, z'_i), z' drawn independently. Product
    kernel with one bandwidth per term (= a Gaussian on the concatenation [s, z]):
        h_ij = k(s_i, s_j) (k(z_i, z_j) + k(z'_i, z'_j) - k(z_i, z'_j) - k(z'_i, z_j)),
    cyclic design j = i + r mod B, r = 1..R (R < B/2), so that every sample sits in 2R pairs and
        r_i = (1 / 2R) sum_r (h_{i, i+r} + h_{i-r, i}),   averaged over bandwidths with weights 1/L.
    mean(r) equals `mmd2_incomplete(cat[s, z], cat[s, z'], bandwidths, R, "cyclic").mean()`.
    The design assumes the batch is in random order (a uniformly sampled replay batch is); shuffle a
    batch whose neighbours are correlated. Single rewards can be negative (unbiased estimate).
    """
    _check_matrix("state_feat", state_feat, min_rows=3)
    _check_matrix("skill_feat", skill_feat, min_rows=3)
    _check_matrix("indep_skill_feat", indep_skill_feat, min_rows=3)
    _check_same_features("skill_feat", skill_feat, "indep_skill_feat", indep_skill_feat)
    if state_feat.dtype != skill_feat.dtype or state_feat.device != skill_feat.device:
        raise ValueError("state_feat and skill_feat must share dtype and device")
    N = state_feat.shape[0]
    if skill_feat.shape[0] != N or indep_skill_feat.shape[0] != N:
        raise ValueError(f"state_feat, skill_feat and indep_skill_feat need the same batch size, got "
                         f"{N}, {skill_feat.shape[0]} and {indep_skill_feat.shape[0]}")
    _check_R(R, N, "cyclic")
    bw = _as_bandwidths(bandwidths, state_feat)
    # What the vectorised code below computes, as plain loops (tests/test_mmd.py checks one against the other):
    #     k(a, b) = exp(-||a - b||^2 / (2 sigma^2))
    #     h(i, j) = k(s_i, s_j) * (k(z_i, z_j) + k(z'_i, z'_j) - k(z_i, z'_j) - k(z'_i, z_j))
    #     for i in range(N):
    #         r[i] = mean over sigma of sum(h(i, (i + q) % N) + h((i - q) % N, i) for q in 1..R) / (2 R)
    # Each sample's 2R pairs: the R after it and the R before it on the cycle.
    with torch.no_grad():
        # (N, R), averaged over bandwidths: the product kernel is the Gaussian kernel of [s, z]
        h = _band_h(torch.cat([state_feat, skill_feat], 1), torch.cat([state_feat, indep_skill_feat], 1),
                    bw, R, average=True)
        # The pair (i - r, i) sits at h[(i - r) mod N, r - 1]. Pad R rows cyclically and reverse the
        # columns: then those R entries for sample i lie on the strided diagonal hq[i + c, c].
        hq = torch.cat([h[N - R:], h]).flip(1)  # (N + R, R)
        earlier = hq.as_strided((N, R), (R, R + 1)).sum(1)
        return (h.sum(1) + earlier) / (2 * R)


def skill_hsic_reward(state_feat: Tensor, skill_feat: Tensor, bandwidths: Tensor | Sequence[float]) -> Tensor:
    """(B,) per-sample reward whose mean is the complete unbiased estimate of
    MMD^2(p(s, z), p(s) p(z)) = HSIC(S; Z) for the same kernel as `skill_mmd_reward`.

    The product of the marginals is taken exactly over the batch: every state against every skill,
    instead of each state against one independent skill z'. With K, L the (B, B) state and skill
    Gaussian kernels (zero diagonals) and L^ the U-centred L (Szekely & Rizzo 2014),
        L^_ij = L_ij - L_i. / (B - 2) - L_.j / (B - 2) + L_.. / ((B - 1)(B - 2)),   L^_ii = 0,
        r_i = (1 / (B - 3)) sum_{j != i} K_ij L^_ij,   averaged over bandwidths with weights 1/L,
    so that mean(r) = (1 / (B (B - 3))) <K, L^> is the unbiased HSIC of Song et al. (2012), the
    U-statistic over distinct 4-tuples of E[k l] + E[k] E[l] - 2 E[k l'] (tests/test_mmd.py checks it
    against that 4-tuple loop). Every r_i has expectation 0 when states and skills are independent,
    and is a deterministic function of the batch. O(B^2 L); the batch needs at least 4 samples.
    """
    _check_matrix("state_feat", state_feat, min_rows=4)
    _check_matrix("skill_feat", skill_feat, min_rows=4)
    if state_feat.dtype != skill_feat.dtype or state_feat.device != skill_feat.device:
        raise ValueError("state_feat and skill_feat must share dtype and device")
    N = state_feat.shape[0]
    if skill_feat.shape[0] != N:
        raise ValueError(f"state_feat and skill_feat need the same batch size, got {N} and {skill_feat.shape[0]}")
    bw = _as_bandwidths(bandwidths, state_feat)
    # What the code below computes, as plain loops (tests/test_mmd.py checks one against the other):
    #     K[i, j] = k(s_i, s_j), L[i, j] = k(z_i, z_j) for i != j, 0 on the diagonal
    #     Lc[i, j] = L[i, j] - sum(L[i, :]) / (N - 2) - sum(L[:, j]) / (N - 2) + sum(L) / ((N - 1)(N - 2)), Lc[i, i] = 0
    #     r[i] = mean over sigma of sum(K[i, j] * Lc[i, j] for j != i) / (N - 3)
    # Expanding Lc, the sum over j needs only row sums and one matrix-vector product per bandwidth:
    #     sum_j K_ij Lc_ij = (K o L)_i. - L_i. K_i. / (N - 2) - (K L_.)_i / (N - 2) + L_.. K_i. / ((N - 1)(N - 2)),
    # with K and L zero on the diagonal; the kernels are exp(0) = 1 there, so the diagonal is subtracted.
    with torch.no_grad():
        ds, dz = sq_dists(state_feat, state_feat), sq_dists(skill_feat, skill_feat)  # exact zero diagonals
        K, Lz = torch.empty_like(ds), torch.empty_like(dz)
        floor = _exp_floor(ds.dtype)
        r = ds.new_zeros(N)
        for c in (-0.5 / bw**2).tolist():  # one bandwidth at a time into reused buffers
            torch.mul(ds, c, out=K).clamp_(min=floor).exp_()
            torch.mul(dz, c, out=Lz).clamp_(min=floor).exp_()
            k_row, l_row = K.sum(1) - 1.0, Lz.sum(1) - 1.0
            kl_row = torch.einsum("ij,ij->i", K, Lz) - 1.0
            k_l = K @ l_row - l_row
            r += kl_row - (l_row * k_row + k_l) / (N - 2) + l_row.sum() * k_row / ((N - 1) * (N - 2))
        return r / (bw.numel() * (N - 3))


# ---------------------------------------------------------------------------------------------
# Particle entropy (APT / CIC)
# ---------------------------------------------------------------------------------------------
class RunningMeanStd(nn.Module):
    """Running mean and (population) variance of a stream of batches, merged with the parallel
    formula of Chan et al.; `count` starts at `epsilon` with mean 0 and variance 1, as URLB's RMS.
    A module so that `state_dict()` and `.to(device)` carry it into snapshots."""

    mean: Tensor
    var: Tensor
    count: Tensor

    def __init__(self, shape: tuple[int, ...] = (), epsilon: float = 1e-4):
        super().__init__()
        if epsilon < 0:
            raise ValueError(f"epsilon must be >= 0, got {epsilon}")
        self.register_buffer("mean", torch.zeros(shape, dtype=torch.float64))
        self.register_buffer("var", torch.ones(shape, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(float(epsilon), dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: Tensor) -> None:
        """Merge a batch x of shape (n, *shape)."""
        if x.dim() != self.mean.dim() + 1 or tuple(x.shape[1:]) != tuple(self.mean.shape) or x.shape[0] == 0:
            raise ValueError(f"expected a non-empty batch of shape (n, {', '.join(map(str, self.mean.shape))}), "
                             f"got {tuple(x.shape)}")
        if not torch.isfinite(x).all():
            raise ValueError("RunningMeanStd.update got NaN or inf")
        x = x.to(torch.float64)
        n = x.shape[0]
        b_mean, b_var = x.mean(0), x.var(0, unbiased=False)
        total = self.count + n
        delta = b_mean - self.mean
        self.mean += delta * n / total
        self.var.copy_((self.var * self.count + b_var * n + delta**2 * self.count * n / total) / total)
        self.count.copy_(total)


def particle_entropy_reward(source: Tensor, target: Tensor, k: int, normaliser: RunningMeanStd | None = None,
                            clip: float = 0.0, minus_mean: bool = False) -> Tensor:
    """(B_target,) kNN particle-entropy reward of APT / CIC / MOSS for each row of `target`.

    Takes the k smallest Euclidean distances from each target row to the source rows (a row counts
    itself when `target is source`); with a `normaliser`, merges these k * B distances into it and
    divides them by its running *variance* (CIC's choice; URLB's APT uses no normaliser), after
    subtracting its running mean when `minus_mean` (MOSS); subtracts `clip` and floors at 0; averages
    over the k neighbours; returns log(1 + mean).
    """
    _check_matrix("source", source)
    if target is not source:
        _check_matrix("target", target)
        _check_same_features("source", source, "target", target)
    if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k < source.shape[0]:
        raise ValueError(f"k must be an int in [1, {source.shape[0] - 1}] (below the source batch size), got {k!r}")
    if not math.isfinite(clip) or clip < 0:
        raise ValueError(f"clip must be finite and >= 0, got {clip}")
    with torch.no_grad():
        d = sq_dists(target, source) if target is not source else sq_dists(source, source)
        knn = torch.topk(d, k, dim=1, largest=False).values.sqrt()  # (B, k)
        if normaliser is not None:
            normaliser.update(knn.reshape(-1, *normaliser.mean.shape))
            if minus_mean:
                knn = knn - normaliser.mean.to(knn.dtype)
            knn = knn / normaliser.var.to(knn.dtype)
        knn = (knn - clip).clamp_min(0.0)
        return torch.log1p(knn.mean(1))
