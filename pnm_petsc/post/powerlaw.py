"""Power-law fits of burst sizes: the method of Clauset, Shalizi and Newman (2009).

Burst sizes (pores invaded per Haines jump, :func:`~pnm_petsc.post.cluster.bursts`) are
integers, so the discrete forms are used (Clauset et al. 2009, SIAM Review 51, 661, sections
3-4 and appendix B):

- ``p(x) = x^-alpha / zeta(alpha, x_min)`` for ``x >= x_min``, ``zeta`` the Hurwitz zeta;
- ``alpha`` maximises the likelihood of the sizes at or above ``x_min``;
- ``x_min`` (the lower cut-off) minimises the Kolmogorov-Smirnov distance between the tail's
  empirical distribution and the fit, over the observed sizes that leave at least
  :data:`MIN_TAIL` sizes above them (at most :data:`MAX_CANDIDATES` of them, log-spaced);
- the uncertainty of ``alpha`` is the asymptotic one of the maximum-likelihood estimate,
  ``1 / sqrt(n I(alpha))`` with ``I = d^2 ln zeta / d alpha^2`` (the Fisher information of
  one size), at fixed ``x_min``;
- the upper cut-off ``x_c`` of a finite network is the scale of ``x^-alpha exp(-x / x_c)``
  fitted by maximum likelihood (``inf`` when the pure power law is as likely), with its own
  exponent ``alpha_c`` and lower cut-off ``xmin_c`` chosen by the KS distance (a pure power
  law fitted to a tail bent by a cut-off picks a large ``x_min``).

Pure numpy/scipy, no PETSc.
"""

import math

import numpy as np
from scipy import optimize, special

__all__ = ["MIN_TAIL", "PowerLawFit", "fit_alpha", "fit_power_law", "log_binned",
           "sample_discrete"]

#: Fewest sizes at or above a candidate ``x_min``: fewer make the KS distance meaningless.
MIN_TAIL = 10
#: Most candidate ``x_min`` tried (log-spaced among the distinct sizes beyond that).
MAX_CANDIDATES = 80
#: Candidate ``x_min`` of the cut-off model (each a two-parameter fit).
CUTOFF_CANDIDATES = 12
_ALPHA = (1.0 + 1e-6, 8.0)


def _log_likelihood(alpha, logs_sum, n, xmin):
    """Log-likelihood of ``n`` sizes with ``sum(ln x) = logs_sum`` (discrete power law)."""
    return -n * math.log(special.zeta(alpha, xmin)) - alpha * logs_sum


def fit_alpha(x, xmin):
    """Maximum-likelihood exponent of the sizes ``x >= xmin``: ``(alpha, sigma, n)``."""
    tail = np.asarray(x, dtype=float)
    tail = tail[tail >= xmin]
    n = tail.size
    if n < 2:
        return float("nan"), float("nan"), n
    s = float(np.log(tail).sum())
    res = optimize.minimize_scalar(lambda a: -_log_likelihood(a, s, n, xmin), bounds=_ALPHA,
                                   method="bounded", options=dict(xatol=1e-7))
    alpha = float(res.x)
    h = 1e-4  # d^2 ln zeta / d alpha^2 by central differences
    lz = [math.log(special.zeta(alpha + k * h, xmin)) for k in (-1, 0, 1)]
    info = (lz[0] - 2.0 * lz[1] + lz[2]) / h**2
    return alpha, (1.0 / math.sqrt(n * info) if info > 0 else float("nan")), n


def _ks(tail, alpha, xmin):
    """Largest distance between the tail's empirical CDF and the fitted one."""
    v, c = np.unique(tail, return_counts=True)
    emp = np.cumsum(c) / tail.size
    model = 1.0 - special.zeta(alpha, v + 1.0) / special.zeta(alpha, xmin)
    emp_before = np.concatenate([[0.0], emp[:-1]])
    model_before = 1.0 - special.zeta(alpha, v) / special.zeta(alpha, xmin)
    return float(max(np.abs(emp - model).max(), np.abs(emp_before - model_before).max()))


def _cutoff(tail, alpha0, xmin):
    """``x^-alpha exp(-x / x_c)`` on the tail by maximum likelihood: ``(x_c, alpha, ks)``;
    ``x_c = inf`` (and ``alpha0``) when the cut-off does not raise the likelihood."""
    # The normalisation: whole sizes up to 10^4, then a log-spaced trapezoid (the summand is
    # smooth there) to K, and the tail beyond K as the integral of x^-alpha, damped.
    top = tail.max()
    K = 1e3 * max(top, 10.0 * xmin)
    m = min(1e4, K)
    k = np.concatenate([np.arange(xmin, m, dtype=float), np.geomspace(m, K, 2000)])
    w = np.ones(k.size)
    g = k[k >= m]
    tw = np.zeros(g.size)
    tw[1:] += np.diff(g) / 2.0
    tw[:-1] += np.diff(g) / 2.0
    w[k >= m] = tw
    lk, n, s, sx = np.log(k), tail.size, float(np.log(tail).sum()), float(tail.sum())

    def norm(alpha, lam):
        z = (w * np.exp(-alpha * lk - lam * (k - xmin))).sum()
        return z + K ** (1.0 - alpha) / max(alpha - 1.0, 1e-9) * math.exp(-lam * (K - xmin))

    def nll(p):
        alpha, lam = p[0], math.exp(p[1])
        return n * math.log(norm(alpha, lam)) + alpha * s + lam * (sx - n * xmin)

    # alpha in the pure fit's range, the cut-off between x_min and 10^4 times the largest
    # size (beyond that it is no cut-off of these sizes)
    bounds = [_ALPHA, (math.log(1e-4 / top), math.log(1.0 / xmin))]
    best = None
    for lam0 in (1.0 / top, 10.0 / top):
        start = [min(max(alpha0, _ALPHA[0]), _ALPHA[1]),
                 min(max(math.log(lam0), bounds[1][0]), bounds[1][1])]
        r = optimize.minimize(nll, start, method="L-BFGS-B", bounds=bounds)
        if best is None or r.fun < best.fun:
            best = r
    alpha, lam = float(best.x[0]), math.exp(best.x[1])
    if best.fun >= -_log_likelihood(alpha0, s, n, xmin) - 1e-9 or lam * top < 1e-3:
        return float("inf"), alpha0, _ks(tail, alpha0, xmin)
    ints = np.arange(xmin, top + 1.0)
    cdf = np.cumsum(np.exp(-alpha * np.log(ints) - lam * (ints - xmin))) / norm(alpha, lam)
    v, c = np.unique(tail, return_counts=True)
    at = (v - xmin).astype(np.int64)
    emp = np.cumsum(c) / n
    ks = max(np.abs(emp - cdf[at]).max(),
             np.abs(np.concatenate([[0.0], emp[:-1]]) - np.concatenate([[0.0], cdf])[at]).max())
    return 1.0 / lam, alpha, float(ks)


class PowerLawFit(dict):
    """A fit's numbers as a dict: ``alpha``, ``sigma``, ``xmin``, ``n_tail``, ``n``,
    ``ks``, ``x_max`` (largest size); ``x_c`` (upper cut-off), ``alpha_c`` and ``xmin_c``
    (the exponent and lower cut-off of the model with that cut-off)."""

    __getattr__ = dict.__getitem__


def fit_power_law(x, xmin=None, min_tail=MIN_TAIL):
    """Fit a discrete power law to sizes ``x`` (positive integers).

    Parameters
    ----------
    x : array_like
        Burst sizes; zeros and negative values are left out (a jump that invaded nothing).
    xmin : int, optional
        The lower cut-off; by default the one minimising the KS distance.
    min_tail : int, optional
        Fewest sizes at or above a candidate ``xmin``.

    Returns
    -------
    PowerLawFit
        ``nan`` exponents when fewer than ``min_tail`` positive sizes are given.
    """
    x = np.asarray(x, dtype=float)
    x = np.sort(x[x >= 1])
    nan = float("nan")
    out = PowerLawFit(alpha=nan, sigma=nan, xmin=nan, n_tail=0, n=int(x.size), ks=nan,
                      x_max=float(x.max()) if x.size else nan, x_c=nan, alpha_c=nan,
                      xmin_c=nan)
    if x.size < min_tail:
        return out
    if xmin is None:
        cands = np.unique(x)
        cands = cands[x.size - np.searchsorted(x, cands) >= min_tail]
        if cands.size > MAX_CANDIDATES:  # log-spaced among the distinct sizes
            pick = np.unique(np.geomspace(1, cands.size, MAX_CANDIDATES).astype(int) - 1)
            cands = cands[pick]
    else:
        cands = np.array([float(xmin)])
    best = None
    for xm in cands:  # one fit per distinct size: after the runs, not per step
        alpha, sigma, n = fit_alpha(x, xm)
        if not math.isfinite(alpha):
            continue
        d = _ks(x[x >= xm], alpha, xm)
        if best is None or d < best[0]:
            best = (d, xm, alpha, sigma, n)
    if best is None:
        return out
    d, xm, alpha, sigma, n = best
    out.update(alpha=alpha, sigma=sigma, xmin=float(xm), n_tail=int(n), ks=d)
    # The cut-off model has its own lower cut-off (a pure power law fitted to a bent tail
    # picks a large x_min): the KS distance over up to CUTOFF_CANDIDATES of the candidates.
    pick = np.unique(np.geomspace(1, cands.size, min(CUTOFF_CANDIDATES, cands.size))
                     .astype(int) - 1)
    fits = [(*_cutoff(x[x >= xc], alpha, xc), xc) for xc in cands[pick]]
    x_c, alpha_c, _, xmin_c = min(fits, key=lambda f: f[2])
    out.update(x_c=x_c, alpha_c=alpha_c, xmin_c=float(xmin_c))
    return out


def log_binned(x, per_decade=5):
    """Log-binned probability density of sizes ``x >= 1``: ``(centres, density, counts)``.

    Bins ``[e_i, e_{i+1})`` of whole sizes with edges ``e`` about ``per_decade`` a decade
    (log-spaced, rounded down, repeats dropped); the density of a bin is its count over its
    number of integers and the number of sizes; empty bins are left out.
    """
    x = np.asarray(x, dtype=float)
    x = x[x >= 1]
    if x.size == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0, dtype=int)
    top = math.log10(x.max() + 1.0)
    e = np.unique(np.floor(np.logspace(0.0, top, max(math.ceil(top * per_decade), 1) + 1)))
    if e[-1] <= x.max():
        e = np.append(e, x.max() + 1.0)
    counts, _ = np.histogram(x, bins=e - 0.5)
    width = np.diff(e)
    centres = np.sqrt(e[:-1] * (e[1:] - 1.0))
    keep = counts > 0
    return centres[keep], (counts / width / x.size)[keep], counts[keep]


def sample_discrete(alpha, xmin, n, rng, x_max=10**6):
    """``n`` sizes from the discrete power law ``x^-alpha``, ``xmin <= x <= x_max`` (exact
    inversion of its distribution; for tests and examples)."""
    k = np.arange(xmin, x_max + 1, dtype=float)
    cdf = np.cumsum(k**-alpha)
    cdf /= cdf[-1]
    return k[np.searchsorted(cdf, rng.random(n), side="left")].astype(np.int64)
