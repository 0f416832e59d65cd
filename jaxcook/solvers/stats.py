"""Pure statistics for repeated-measures comparisons, no game or study knowledge (numpy and scipy only):

* :func:`friedman`: the non-parametric repeated-measures test (tie-corrected chi-square, Kendall's W) on a
  complete subjects x conditions matrix;
* :func:`jzs_bf10` / :func:`jzs_bf10_paired`: the JZS Bayesian (paired) t-test BF10 (Rouder et al. 2009, Cauchy
  prior of scale r on the standardised effect, by numerical integration);
* :func:`signed_rank_bf10`: the Bayesian Wilcoxon signed-rank BF10 (van Doorn et al. 2020's latent-normal model
  of the signed ranks, by data augmentation and Gibbs sampling, seeded);
* :func:`holm`: Holm's step-down adjustment of p-values.

:mod:`jaxcook.study.analysis` applies them to a study's tables (and keeps the CSV and the formatting).
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Sequence

import numpy as np
from scipy import integrate, special, stats

#: the "medium" Cauchy prior scale of the JZS and signed-rank Bayes factors
R_MEDIUM = math.sqrt(2) / 2


class StatsError(ValueError):
    """Data a statistic cannot be computed on (the message says what is missing)."""

# ---------------------------------------------------------------------------------------------------------------
# the repeated-measures test


@dataclasses.dataclass(frozen=True)
class FriedmanResult:
    n: int
    k: int
    statistic: float  # chi-square, tie-corrected
    df: int
    pvalue: float
    kendall_w: float


def _friedman_chi2(x: np.ndarray) -> float:
    """The tie-corrected Friedman statistic (as scipy's, which needs k >= 3)."""
    n, k = x.shape
    ranks = np.apply_along_axis(stats.rankdata, 1, x)
    ties = 0.0
    for row in x:
        _, counts = np.unique(row, return_counts=True)
        ties += float(np.sum(counts ** 3 - counts))
    c = 1.0 - ties / (n * k * (k * k - 1))
    if c <= 0:
        return math.nan
    ssbn = float(np.sum(ranks.sum(axis=0) ** 2))
    return (12.0 / (n * k * (k + 1)) * ssbn - 3.0 * n * (k + 1)) / c


def friedman(matrix) -> FriedmanResult:
    """Friedman's test on complete cases ``matrix[participant, agent]`` (scipy for 3+ agents; the same
    statistic for 2). Kendall's W = chi2 / (n (k - 1))."""
    x = np.asarray(matrix, dtype=np.float64)
    if x.ndim != 2 or np.isnan(x).any():
        raise StatsError("friedman needs a complete participants x agents matrix (use complete_cases)")
    n, k = x.shape
    if k < 2 or n < 2:
        return FriedmanResult(n, k, math.nan, max(k - 1, 0), math.nan, math.nan)
    if k >= 3:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            res = stats.friedmanchisquare(*x.T)
        chi2, p = float(res.statistic), float(res.pvalue)
    else:
        chi2 = _friedman_chi2(x)
        p = float(stats.chi2.sf(chi2, k - 1)) if math.isfinite(chi2) else math.nan
    w = chi2 / (n * (k - 1)) if math.isfinite(chi2) else math.nan
    return FriedmanResult(n, k, chi2, k - 1, p, w)


# ---------------------------------------------------------------------------------------------------------------
# Bayes factors


def jzs_log_bf10(t: float, n: int, r: float = R_MEDIUM) -> float:
    """log BF10 of the JZS one-sample (or paired, on differences) t-test (Rouder et al. 2009, eq. 1): a Cauchy
    prior of scale ``r`` on the standardised effect against the point null, from the t statistic and the number
    of observations ``n``, by integrating over g (the Cauchy as a normal scale mixture) in log g with scipy's
    quad; stable for any t (the integrand is scaled by its maximum)."""
    if n < 2 or not r > 0:
        return math.nan
    if math.isnan(t):
        return math.nan
    if math.isinf(t):
        return math.inf
    nu, t2 = n - 1.0, float(t) ** 2
    base = math.log1p(t2 / nu)

    def log_h(u):  # log of the integrand over u = log g (g^-3/2 dg = g^-1/2 du)
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            a = 1.0 + n * r * r * np.exp(u)
            out = (-0.5 * np.log(a) - 0.5 * (nu + 1.0) * (np.log1p(t2 / (a * nu)) - base)
                   - 0.5 * math.log(2.0 * math.pi) - 0.5 * u - 0.5 * np.exp(-u))
        return np.where(np.isnan(out), -np.inf, out)

    grid = np.linspace(-20.0, 30.0, 2001)
    lh = log_h(grid)
    top = int(np.argmax(lh))
    mode, peak = float(grid[top]), float(lh[top])
    f = lambda u: math.exp(min(float(log_h(u)) - peak, 700.0))
    left = integrate.quad(f, -np.inf, mode, epsabs=0.0, epsrel=1e-10, limit=200)[0]
    right = integrate.quad(f, mode, np.inf, epsabs=0.0, epsrel=1e-10, limit=200)[0]
    return peak + math.log(left + right)


def jzs_bf10(t: float, n: int, r: float = R_MEDIUM) -> float:
    """BF10 of the JZS t-test (see :func:`jzs_log_bf10`); ``inf`` past float range."""
    lb = jzs_log_bf10(t, n, r)
    return math.nan if math.isnan(lb) else (math.exp(lb) if lb < 709 else math.inf)


def paired_t(x, y=None) -> tuple[float, int]:
    """(t, n) of the one-sample t-test on ``x - y`` (``y`` omitted: on ``x``); ``inf`` for a constant nonzero
    difference, ``nan`` for all-zero differences."""
    d = np.asarray(x, dtype=np.float64) - (0.0 if y is None else np.asarray(y, dtype=np.float64))
    n = int(d.size)
    if n < 2:
        return math.nan, n
    sd = float(np.std(d, ddof=1))
    mean = float(np.mean(d))
    if sd == 0:
        return (math.nan if mean == 0 else math.copysign(math.inf, mean)), n
    return mean / (sd / math.sqrt(n)), n


def jzs_bf10_paired(x, y, r: float = R_MEDIUM) -> float:
    """BF10 of the JZS paired-samples t-test on ``x`` and ``y``."""
    t, n = paired_t(x, y)
    return jzs_bf10(t, n, r)


@dataclasses.dataclass(frozen=True)
class SignedRankBF:
    """The Bayesian Wilcoxon signed-rank test's result (van Doorn et al. 2020)."""

    bf10: float
    error_pct: float  # Monte Carlo standard error of BF10, in percent (batch means)
    rhat: float  # Gelman-Rubin's potential scale reduction of delta over the chains
    delta_median: float  # the posterior median of the latent standardised effect
    delta_low: float  # its 95% credible interval
    delta_high: float
    n: int
    samples: int  # draws kept, all chains together


def _truncnorm(mean, lo, hi, u):
    """Inverse-CDF draws of N(mean, 1) truncated to [lo, hi] from uniforms ``u``, computed on the side of the
    mean where the normal CDF keeps its precision."""
    a, b = lo - mean, hi - mean
    flip = a > 0
    a, b = np.where(flip, -b, a), np.where(flip, -a, b)
    pa, pb = special.ndtr(a), special.ndtr(b)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        x = special.ndtri(pa + u * (pb - pa))
    x = np.where((pb > pa) & np.isfinite(x), x, b)  # no mass in float: the bound nearest the mean
    x = np.clip(x, a, b)
    return np.where(flip, -x, x) + mean


def _signed_rank_batch(diffs: np.ndarray, r: float, chains: int, samples: int, burn: int,
                       seed: int) -> list[SignedRankBF]:
    """The signed-rank sampler for each row of ``diffs`` (rows x n differences), vectorised over rows and
    chains. Each row draws from its own generator seeded with ``seed``, so a row's result does not depend on
    the other rows. One function of ~100 lines on purpose: the Gibbs sweep is van Doorn et al.'s algorithm step by
    step (latent normals, then delta, then the log BF), and its draws must stay in this order for seeded results."""
    d = np.asarray(diffs, dtype=np.float64)
    rows, n = d.shape
    if n < 2:
        nan = math.nan
        return [SignedRankBF(nan, nan, nan, nan, nan, nan, n, 0) for _ in range(rows)]
    mag = np.round(np.abs(d), 10)
    gid = np.stack([np.unique(m, return_inverse=True)[1].ravel() for m in mag])  # rank groups (ties share one)
    by_rank = np.argsort(gid, axis=1, kind="stable")  # work in rank order: each group is one contiguous run
    gid = np.take_along_axis(gid, by_rank, 1)
    sign = np.take_along_axis(np.sign(d), by_rank, 1)
    zero = sign == 0
    parity = gid % 2
    # the groups of every (row, chain) as runs of one flat array, for their max and min |z| by reduceat
    first = np.concatenate([np.ones((rows, 1), bool), gid[:, 1:] != gid[:, :-1]], axis=1)
    first = np.broadcast_to(first[:, None, :], (rows, chains, n))
    starts = np.flatnonzero(first)
    run = np.cumsum(first.ravel()).reshape(rows, chains, n) - 1  # each value's run
    has_prev = (gid > 0)[:, None, :]
    has_next = (gid < gid.max(axis=1, keepdims=True))[:, None, :]
    below, above = np.maximum(run - 1, 0), np.minimum(run + 1, starts.size - 1)

    def bounds(a):
        """(max |z| of the group below, min |z| of the group above) for every value: its truncation."""
        flat = a.ravel()
        top, bottom = np.maximum.reduceat(flat, starts), np.minimum.reduceat(flat, starts)
        return np.where(has_prev, top[below], 0.0), np.where(has_next, bottom[above], np.inf)
    gens = [np.random.default_rng(seed) for _ in range(rows)]
    # dispersed starts: per chain, sorted |N(0, 1)| values in the order of the groups
    z = np.empty((rows, chains, n))
    for b in range(rows):
        groups = int(gid[b].max()) + 1
        start = np.sort(np.abs(gens[b].normal(size=(chains, groups)) * 2.0), axis=1)
        z[b] = start[:, gid[b]] * np.where(zero[b], 1.0, sign[b])  # zeros (group 0): inside (-u, u)
    mu = np.zeros((rows, chains))
    g = np.ones((rows, chains))
    total = burn + samples
    dens = np.empty((rows, chains, samples))
    deltas = np.empty((rows, chains, samples))
    s3, zero3 = sign[:, None, :], zero[:, None, :]
    chunk = 256
    shift = 1.0 / math.sqrt(n)  # the shift proposal's SD: about the posterior SD of delta
    for c0 in range(0, total, chunk):
        m = min(chunk, total - c0)
        u_all = np.stack([gen.random((m, chains, n)) for gen in gens], axis=1)  # (m, rows, chains, n)
        e_all = np.stack([gen.normal(size=(m, chains)) for gen in gens], axis=1)
        x_all = np.stack([gen.exponential(size=(m, chains)) for gen in gens], axis=1)
        g_all = np.stack([gen.gamma(0.5 * (n + 1), size=(m, chains)) for gen in gens], axis=1)
        e2_all = np.stack([gen.normal(size=(m, chains)) for gen in gens], axis=1)
        v_all = np.stack([gen.random((m, chains)) for gen in gens], axis=1)
        for it in range(m):
            u = u_all[it]
            for p in (0, 1):
                lower, upper = bounds(np.abs(z))
                mean = np.where(zero3, mu[..., None], s3 * mu[..., None])
                lo = np.where(zero3, -upper, lower)
                draw = _truncnorm(mean, lo, upper, u)
                new = np.where(zero3, draw, s3 * draw)
                z = np.where((parity == p)[:, None, :], new, z)
            # a joint rescaling of (z, mu), which keeps every sign and rank: exact, s^2 ~ Gamma((n+1)/2, C/2)
            scale = np.sqrt(g_all[it] / (0.5 * (((z - mu[..., None]) ** 2).sum(-1) + mu ** 2 / g)))
            z, mu = z * scale[..., None], mu * scale
            # a joint shift of (z, mu) (Metropolis: the prior on mu, and the signs and ranks kept)
            c = shift * e2_all[it]
            zs, ms = z + c[..., None], mu + c
            a = np.abs(zs)
            lower, upper = bounds(a)
            ok = ((lower <= a) & (a <= upper) & (zero3 | (np.sign(zs) == s3))).all(-1)
            ok &= np.log(v_all[it]) < 0.5 * (mu ** 2 - ms ** 2) / g
            z, mu = np.where(ok[..., None], zs, z), np.where(ok, ms, mu)
            prec = n + 1.0 / g
            mean_mu, var_mu = z.sum(-1) / prec, 1.0 / prec
            k = c0 + it
            if k >= burn:
                dens[:, :, k - burn] = np.exp(-0.5 * mean_mu ** 2 / var_mu) / np.sqrt(2 * math.pi * var_mu)
            mu = mean_mu + np.sqrt(var_mu) * e_all[it]
            g = 0.5 * (mu ** 2 + r * r) / x_all[it]
            if k >= burn:
                deltas[:, :, k - burn] = mu
    prior0 = 1.0 / (math.pi * r)
    out = []
    batches = 10 if samples >= 20 else 1
    for b in range(rows):
        post0 = float(dens[b].mean())
        bm = dens[b][:, : samples - samples % batches].reshape(chains, batches, -1).mean(-1).ravel()
        err = 100.0 * float(np.std(bm, ddof=1)) / math.sqrt(bm.size) / post0 if bm.size > 1 and post0 > 0 \
            else math.nan
        dl = deltas[b]
        if chains > 1 and samples > 1:
            w = float(np.mean(np.var(dl, axis=1, ddof=1)))
            bvar = samples * float(np.var(dl.mean(axis=1), ddof=1))
            rhat = math.sqrt(((samples - 1) / samples * w + bvar / samples) / w) if w > 0 else math.nan
        else:
            rhat = math.nan
        q = np.quantile(dl, [0.5, 0.025, 0.975])
        bf = prior0 / post0 if post0 > 0 else math.inf
        out.append(SignedRankBF(bf, err, rhat, float(q[0]), float(q[1]), float(q[2]), n, chains * samples))
    return out


def signed_rank_bf10(x, y=None, r: float = R_MEDIUM, chains: int = 4, samples: int = 5000, burn: int = 200,
                     seed: int = 0) -> SignedRankBF:
    """The Bayesian Wilcoxon signed-rank test (van Doorn, Ly, Marsman & Wagenmakers 2020, J. Appl. Stat.) on
    the differences ``x - y`` (or on ``x``): latent z_i ~ N(delta, 1) that reproduce the observed signs and the
    ranks of |x - y| (ties: any order within a tie; zero differences: |z| below every other, either sign), a
    Cauchy(0, r) prior on delta, and BF10 by the Savage-Dickey density ratio at delta = 0. Sampled by data
    augmentation: Gibbs over the latent values (rank groups of one parity at a time, inverse-CDF truncated
    normals), delta and the Cauchy's mixing variance g; the posterior density at 0 is Rao-Blackwellised (the
    mean of its exact conditional densities), not a kernel estimate. Seeded: the same data and seed give the
    same numbers.

    Beyond van Doorn et al.'s sampler, two moves that keep every sign and rank follow each sweep: a joint
    rescaling of the latent values and delta (drawn exactly: s^2 ~ Gamma((n + 1) / 2, .)) and a joint shift
    (Metropolis); without them the chain crawls when delta is far from 0. ``error_pct`` is the Monte Carlo
    error (large BF10s, whose posterior puts little mass near 0, have the largest; raise ``samples``)."""
    d = np.asarray(x, dtype=np.float64) - (0.0 if y is None else np.asarray(y, dtype=np.float64))
    if d.ndim != 1 or np.isnan(d).any():
        raise StatsError("signed_rank_bf10 needs paired values without missing entries")
    if chains < 1 or samples < 1 or burn < 0:
        raise StatsError("chains and samples must be >= 1 and burn >= 0")
    return _signed_rank_batch(d[None], r, chains, samples, burn, seed)[0]



def _wilcoxon(d: np.ndarray) -> tuple[float, float, float]:
    nz = d[d != 0]
    if nz.size == 0:
        return math.nan, 1.0, 0.0
    ranks = stats.rankdata(np.abs(nz))
    wp, wm = float(ranks[nz > 0].sum()), float(ranks[nz < 0].sum())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = stats.wilcoxon(d, zero_method="wilcox")
    return float(res.statistic), float(res.pvalue), (wp - wm) / (wp + wm)


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjustment (``nan`` entries stay ``nan`` and do not count)."""
    p = np.asarray(pvalues, dtype=np.float64)
    out = np.full(p.shape, np.nan)
    idx = np.flatnonzero(~np.isnan(p))
    order = idx[np.argsort(p[idx], kind="stable")]
    m, running = len(order), 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        out[i] = running
    return out.tolist()
