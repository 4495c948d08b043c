"""Sampling statistics of ensembles: how well a handful of members pins a mean and a spread.

An ensemble of n members estimates the coefficient of variation cv = sd / mean. For normally
distributed members, (n - 1) s^2 / sigma^2 follows a chi-square law with n - 1 degrees of freedom,
so the two-sided interval of level 1 - a for sigma is

    s sqrt((n - 1) / chi2_{1 - a/2}(n - 1))  ...  s sqrt((n - 1) / chi2_{a/2}(n - 1)),

and dividing by |mean| gives the cv's (the mean's own error, s / sqrt(n), is left out: it is a
few per cent of the mean where the cv is). With eight members the 90 % interval of the cv runs
from about 0.7 to 1.8 times its estimate, so a cv a few tenths of a per cent on either side of a
bar does not tell on which side the ensemble's true spread lies.
"""
import functools
import math

import numpy as np


def _lower_gamma_regularized(s, x):
    """P(s, x) = gamma(s, x) / Gamma(s): the series for x < s + 1, the continued fraction above."""
    if x <= 0.0:
        return 0.0
    if x < s + 1.0:
        term = total = 1.0 / s
        k = s
        for _ in range(10000):
            k += 1.0
            term *= x / k
            total += term
            if abs(term) < abs(total) * 1e-16:
                break
        return total * math.exp(-x + s * math.log(x) - math.lgamma(s))
    # Q(s, x) by Lentz's continued fraction, P = 1 - Q
    tiny = 1e-300
    b = x + 1.0 - s
    c = 1.0 / tiny
    d = 1.0 / b
    h = d
    for i in range(1, 10000):
        an = -i * (i - s)
        b += 2.0
        d = an * d + b
        d = tiny if abs(d) < tiny else d
        c = b + an / c
        c = tiny if abs(c) < tiny else c
        d = 1.0 / d
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < 1e-16:
            break
    return 1.0 - h * math.exp(-x + s * math.log(x) - math.lgamma(s))


def chi2_cdf(x, k):
    """The chi-square law's distribution function with k degrees of freedom."""
    return _lower_gamma_regularized(0.5 * k, 0.5 * x)


@functools.lru_cache(maxsize=256)
def chi2_quantile(p, k):
    """The x with chi2_cdf(x, k) = p, 0 < p < 1, by bisection (to 1e-12 relative)."""
    if not 0.0 < p < 1.0 or k < 1:
        raise ValueError(f"chi-square quantile: p = {p} must lie in (0, 1) and k = {k} be at least 1")
    lo, hi = 0.0, max(1.0, 2.0 * k)
    while chi2_cdf(hi, k) < p:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if chi2_cdf(mid, k) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-12 * hi:
            break
    return 0.5 * (lo + hi)


def cv_interval(sd, mean, n, level=0.9):
    """(low, high): the two-sided interval of the given level for the coefficient of variation of n
    normally distributed members with sample standard deviation sd and mean ``mean``; (nan, nan)
    below two members."""
    if n < 2 or not math.isfinite(sd) or not math.isfinite(mean) or mean == 0.0:
        return math.nan, math.nan
    a = 1.0 - level
    k = n - 1
    lo = sd * math.sqrt(k / chi2_quantile(1.0 - 0.5 * a, k)) / abs(mean)
    hi = sd * math.sqrt(k / chi2_quantile(0.5 * a, k)) / abs(mean)
    return lo, hi


def sample_stats(values):
    """(mean, sd, cv, n) over the finite values of ``values``: the sample standard deviation
    (n - 1 in the denominator) and cv = sd / |mean|. The sd and cv are NaN below two values, since a
    lone member has no spread to tell, and everything is NaN (n = 0) without a finite value."""
    v = np.asarray(values, dtype=float).ravel()
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return math.nan, math.nan, math.nan, 0
    m = float(v.mean())
    sd = float(v.std(ddof=1)) if len(v) > 1 else math.nan
    return m, sd, (sd / abs(m) if m and math.isfinite(sd) else math.nan), len(v)


def dash_format(v, fmt, unit=""):
    """``v`` formatted with ``fmt`` and ``unit``, or a dash where it is not finite: a statistic that
    does not exist (the spread of a lone member) shows as missing, not as a false zero."""
    return format(v, fmt) + unit if math.isfinite(v) else "–"
