"""Exact engines for k <= 3: orthant probabilities and truncated moments.

* k = 1: closed form, log space, Laplace continued fraction in the tail.
* k = 2: probability by Genz's bivariate algorithm (Drezner-Wesolowsky with Gauss-
  Legendre rules) while it is far above its absolute error, else by a log-space 1-D
  quadrature; moments by Tallis' formulas above ``K2_TALLIS_MIN``, else by the same 1-D
  quadrature of closed-form conditional moments (no h**4 loss of accuracy in the tail).
* k = 3: probability by Plackett's identity, or 1-D log-space quadrature over a bivariate
  integrand in the tail; moments by Tallis' formulas (Eq. (3)-(4), matrix form of
  ``docs/algorithms.md`` Sec. 3).

All work on a standardised problem: z ~ N(0, R), R a correlation matrix, region {z >= h}
with every h_j finite.
"""

from __future__ import annotations

import math

import numpy as np

from .._special import inv_mills, log_npdf, log_q, ndtr, trunc1_moments
from ..compiled import jit, jit_copy
from ._quad import (BVN_MOMENTS, BVN_PROBABILITY, PLACKETT, TRIVARIATE, adapt, adapt_py, gk15_py,
                    log_integral_py, log_integral, log_npdf2)
from .._small_linalg import chol_solve, cholesky

__all__ = ["BVN_DIRECT_MIN", "K2_TALLIS_MIN", "TVN_DIRECT_MIN", "bvn_upper_genz", "log_bvn_upper",
           "log_orthant_k2", "log_orthant_small", "log_tvn_upper", "moments_k1", "moments_k2",
           "moments_k2_small", "moments_tallis", "tvn_upper_plackett"]

_TWO_PI = 2.0 * math.pi

# Gauss-Legendre rules of Genz's bivariate algorithm (6, 12, 20 points; the negative
# half of each symmetric rule, as the algorithm uses both signs).
def _gl_half(n: int) -> tuple[np.ndarray, np.ndarray]:
    x, w = np.polynomial.legendre.leggauss(n)
    keep = x < 0
    return np.ascontiguousarray(x[keep]), np.ascontiguousarray(w[keep])

_GL6_X, _GL6_W = _gl_half(6)

_GL12_X, _GL12_W = _gl_half(12)

_GL20_X, _GL20_W = _gl_half(20)

# Probability above which Genz's bivariate value (absolute error ~1e-16) is used as is.
BVN_DIRECT_MIN = 1e-6

# Probability above which the Plackett trivariate value is used as is.
TVN_DIRECT_MIN = 1e-5

# Probability above which the bivariate moments use Tallis' formulas.
K2_TALLIS_MIN = 1e-3


@jit
def bvn_upper_genz(h1, h2, r):
    """Pr(z1 >= h1, z2 >= h2), corr r: Genz's BVND (Drezner & Wesolowsky 1990).

    Absolute accuracy ~1e-16; relative accuracy is lost once the value is tiny.
    """
    if abs(r) < 0.3:
        xs, ws = _GL6_X, _GL6_W
    elif abs(r) < 0.75:
        xs, ws = _GL12_X, _GL12_W
    else:
        xs, ws = _GL20_X, _GL20_W
    h = h1
    k = h2
    hk = h * k
    bvn = 0.0
    if abs(r) < 0.925:
        hs = 0.5 * (h * h + k * k)
        asr = math.asin(r)
        for i in range(xs.shape[0]):
            sn = math.sin(asr * (1.0 + xs[i]) * 0.5)
            bvn += ws[i] * math.exp((sn * hk - hs) / (1.0 - sn * sn))
            sn = math.sin(asr * (1.0 - xs[i]) * 0.5)
            bvn += ws[i] * math.exp((sn * hk - hs) / (1.0 - sn * sn))
        return bvn * asr / (4.0 * math.pi) + ndtr(-h) * ndtr(-k)
    if r < 0.0:
        k = -k
        hk = -hk
    if abs(r) < 1.0:
        a_s = (1.0 - r) * (1.0 + r)
        a = math.sqrt(a_s)
        bs = (h - k) ** 2
        c = (4.0 - hk) / 8.0
        d = (12.0 - hk) / 16.0
        bvn = a * math.exp(-(bs / a_s + hk) / 2.0) * (
            1.0 - c * (bs - a_s) * (1.0 - d * bs / 5.0) / 3.0 + c * d * a_s * a_s / 5.0)
        if hk > -160.0:
            b = math.sqrt(bs)
            bvn -= (math.exp(-hk / 2.0) * math.sqrt(_TWO_PI) * ndtr(-b / a) * b
                    * (1.0 - c * bs * (1.0 - d * bs / 5.0) / 3.0))
        a = a / 2.0
        for i in range(xs.shape[0]):
            for sgn in (-1.0, 1.0):
                xs2 = (a * (sgn * xs[i] + 1.0)) ** 2
                rs = math.sqrt(1.0 - xs2)
                asr = -(bs / xs2 + hk) / 2.0
                if asr > -100.0:
                    bvn += a * ws[i] * math.exp(asr) * (
                        math.exp(-hk * (1.0 - rs) / (2.0 * (1.0 + rs))) / rs
                        - (1.0 + c * xs2 * (1.0 + d * xs2)))
        bvn = -bvn / _TWO_PI
    if r > 0.0:
        bvn += ndtr(-max(h, k))
    else:
        bvn = -bvn
        if k > h:
            if h < 0.0:
                bvn += ndtr(k) - ndtr(h)
            else:
                bvn += ndtr(-h) - ndtr(-k)
    return max(bvn, 0.0)

@jit
def log_bvn_upper(h1, h2, r):
    """log Pr(z1 >= h1, z2 >= h2) with corr r, relative accuracy in any tail."""
    if h1 == math.inf or h2 == math.inf:
        return -math.inf
    if h1 == -math.inf:
        return log_q(h2)
    if h2 == -math.inf:
        return log_q(h1)
    if r == 0.0:
        return log_q(h1) + log_q(h2)
    p = bvn_upper_genz(h1, h2, r)
    if p > BVN_DIRECT_MIN:
        return math.log(p)
    if h2 > h1:  # integrate over the more restrictive coordinate
        h1, h2 = h2, h1
    prm = np.array([0.0, 0.0, h2, r, math.sqrt((1.0 - r) * (1.0 + r))])
    out = np.empty(1)
    fm = log_integral(BVN_PROBABILITY, prm, h1, 1, out)
    return fm + math.log(out[0])

@jit
def _inner_tvn(kind, prm, x, vals):
    """z1 = x outer; (z2, z3) | z1 bivariate: prm = [fm, mode, h2, h3, r12, r13, s2, s3, rho, q]
    (``kind`` is TRIVARIATE, the only integrand of this copy of the integrator)."""
    h2, h3, r12, r13 = prm[2], prm[3], prm[4], prm[5]
    s2, s3, rho, q = prm[6], prm[7], prm[8], prm[9]
    c2 = (h2 - r12 * x) / s2
    c3 = (h3 - r13 * x) / s3
    lb = log_bvn_upper(c2, c3, rho)
    # d/dx log Pr(z2 >= c2(x), z3 >= c3(x)) from the bivariate partial derivatives
    g = -x
    g += (r12 / s2) * math.exp(log_npdf(c2) + log_q((c3 - rho * c2) / q) - lb)
    g += (r13 / s3) * math.exp(log_npdf(c3) + log_q((c2 - rho * c3) / q) - lb)
    vals[0] = 1.0
    return log_npdf(x) + lb, g

# The trivariate outer integral is a second compiled copy of the integrator whose
# integrand is _inner_tvn (which itself calls the bivariate integrator).
_gk15_outer = jit_copy(gk15_py, "_gk15_outer", integrand=_inner_tvn)

_adapt_outer = jit_copy(adapt_py, "_adapt_outer", gk15=_gk15_outer)

log_integral_outer = jit_copy(log_integral_py, "log_integral_outer",
                              integrand=_inner_tvn, adapt=_adapt_outer)

@jit
def tvn_upper_plackett(h, R):
    """Pr(z >= h) in 3-D by Plackett's identity along R(t) (absolute accuracy).

    With the first variable chosen least correlated, R(0) makes it independent of
    the other two: Pr = Phi(b1) Phi2(b2, b3; r23) + int_0^1 dPr/dt dt, b = -h.
    """
    f = 0
    best = math.inf
    for j in range(3):
        v = abs(R[j, (j + 1) % 3]) + abs(R[j, (j + 2) % 3])
        if v < best:
            best = v
            f = j
    a = (f + 1) % 3
    b = (f + 2) % 3
    base = math.exp(log_q(h[f]) + log_bvn_upper(h[a], h[b], R[a, b]))
    prm = np.array([0.0, 0.0, -h[f], -h[a], -h[b], R[f, a], R[f, b], R[a, b]])
    pts = np.array([0.0, 0.5, 1.0])
    vals = np.empty(1)
    out = np.empty(1)
    adapt(PLACKETT, prm, pts, 3, 1, vals, out)
    return base + out[0]

@jit
def log_tvn_upper(h, R):
    """log Pr(z >= h), z ~ N(0, R) in 3-D, all h finite, relative accuracy in tails."""
    p = tvn_upper_plackett(h, R)
    if p > TVN_DIRECT_MIN:
        return math.log(p)
    return _log_tvn_upper_quad(h, R)

@jit
def _log_tvn_upper_quad(h, R):
    """log Pr(z >= h) by log-space quadrature over the most restrictive coordinate."""
    o = 0
    for j in range(1, 3):
        if h[j] > h[o]:
            o = j
    a = (o + 1) % 3
    b = (o + 2) % 3
    r12, r13, r23 = R[o, a], R[o, b], R[a, b]
    s2 = math.sqrt((1.0 - r12) * (1.0 + r12))
    s3 = math.sqrt((1.0 - r13) * (1.0 + r13))
    rho = (r23 - r12 * r13) / (s2 * s3)
    rho = min(max(rho, -1.0 + 1e-15), 1.0 - 1e-15)
    q = math.sqrt((1.0 - rho) * (1.0 + rho))
    prm = np.array([0.0, 0.0, h[a], h[b], r12, r13, s2, s3, rho, q])
    out = np.empty(1)
    fm = log_integral_outer(TRIVARIATE, prm, h[o], 1, out)
    return fm + math.log(out[0])

@jit
def log_orthant_small(h, R):
    """log Pr(z >= h) for k = len(h) <= 3 (deterministic engines)."""
    k = h.shape[0]
    if k == 0:
        return 0.0
    if k == 1:
        return log_q(h[0])
    if k == 2:
        return log_bvn_upper(h[0], h[1], R[0, 1])
    return log_tvn_upper(h, R)

@jit
def _conditional(h, R, given, hc, Rc):
    """Standardised conditional orthant problem of z_rest | z_given = h_given.

    Writes the bounds and correlation of the remaining coordinates into hc, Rc
    (sized len(h) - len(given)).
    """
    k = h.shape[0]
    g = given.shape[0]
    rest = np.empty(k - g, dtype=np.int64)
    n = 0
    for j in range(k):
        isg = False
        for t in range(g):
            if given[t] == j:
                isg = True
        if not isg:
            rest[n] = j
            n += 1
    Rg = np.empty((g, g))
    for a in range(g):
        for b in range(g):
            Rg[a, b] = R[given[a], given[b]]
    Lg = np.empty((g, g))
    cholesky(Rg, Lg)
    # X = Rg^-1 [h_given | R_given,rest]
    X = np.empty((g, n + 1))
    for a in range(g):
        X[a, 0] = h[given[a]]
        for b in range(n):
            X[a, b + 1] = R[given[a], rest[b]]
    chol_solve(Lg, X)
    cond_sd = np.empty(n)
    for a in range(n):
        mu = 0.0
        var = 1.0
        for t in range(g):
            mu += R[rest[a], given[t]] * X[t, 0]
            var -= R[rest[a], given[t]] * X[t, a + 1]
        cond_sd[a] = math.sqrt(max(var, 1e-300))
        hc[a] = (h[rest[a]] - mu) / cond_sd[a]
    for a in range(n):
        for b in range(n):
            c = R[rest[a], rest[b]]
            for t in range(g):
                c -= R[rest[a], given[t]] * X[t, b + 1]
            Rc[a, b] = c / (cond_sd[a] * cond_sd[b])
        Rc[a, a] = 1.0

@jit
def moments_k1(h, mean, cov):
    e, v = trunc1_moments(h[0])
    mean[0] = e
    cov[0, 0] = v
    return log_q(h[0])

@jit
def moments_k2(h, R, mean, cov):
    """Bivariate truncated moments.

    Tallis' closed form while alpha > K2_TALLIS_MIN (its h**4 error amplification is
    harmless there); in the tail one 1-D quadrature of closed-form inner moments,
    centred at the mode, which has no cancellation at all.
    """
    if bvn_upper_genz(h[0], h[1], R[0, 1]) > K2_TALLIS_MIN:
        return moments_tallis(h, R, mean, cov)
    o = 0 if h[0] >= h[1] else 1
    i2 = 1 - o
    r = R[0, 1]
    s = math.sqrt((1.0 - r) * (1.0 + r))
    prm = np.array([0.0, 0.0, h[i2], r, s])
    out = np.empty(6)
    fm = log_integral(BVN_MOMENTS, prm, h[o], 6, out)
    m1 = prm[1]
    m2 = r * m1 + s * inv_mills((h[i2] - r * m1) / s)
    z0 = out[0]
    d1 = out[1] / z0
    d2 = out[3] / z0
    mean[o] = m1 + d1
    mean[i2] = m2 + d2
    cov[o, o] = max(out[2] / z0 - d1 * d1, 0.0)
    cov[i2, i2] = max(out[5] / z0 - d2 * d2, 0.0)
    cov[o, i2] = out[4] / z0 - d1 * d2
    cov[i2, o] = cov[o, i2]
    return fm + math.log(z0)

@jit
def moments_tallis(h, R, mean, cov):
    """Tallis (1961) moments, ``docs/algorithms.md`` Sec. 3 matrix form; k <= 3 here."""
    k = h.shape[0]
    la = log_orthant_small(h, R)
    f = np.zeros(k)
    F2 = np.zeros((k, k))
    hc = np.empty(k)
    Rc = np.empty((k, k))
    one = np.empty(1, dtype=np.int64)
    two = np.empty(2, dtype=np.int64)
    for j in range(k):
        one[0] = j
        _conditional(h, R, one, hc[: k - 1], Rc[: k - 1, : k - 1])
        # F_j / alpha
        f[j] = math.exp(log_npdf(h[j])
                        + log_orthant_small(hc[: k - 1], Rc[: k - 1, : k - 1].copy()) - la)
    for j in range(k):
        for q in range(j + 1, k):
            two[0] = j
            two[1] = q
            _conditional(h, R, two, hc[: k - 2], Rc[: k - 2, : k - 2])
            v = math.exp(log_npdf2(h[j], h[q], R[j, q])
                         + log_orthant_small(hc[: k - 2], Rc[: k - 2, : k - 2].copy()) - la)
            F2[j, q] = v
            F2[q, j] = v
    # H / alpha = F2 / alpha + diag((h_j F_j - sum_q R_jq F_jq) / alpha)
    Hs = F2.copy()
    for j in range(k):
        d = h[j] * f[j]
        for q in range(k):
            if q != j:
                d -= R[j, q] * F2[j, q]
        Hs[j, j] = d
    # E[z] = R f / alpha;  Cov[z] = R + R (H / alpha - f f' / alpha^2) R
    for a in range(k):
        s = 0.0
        for b in range(k):
            s += R[a, b] * f[b]
        mean[a] = s
    M = Hs.copy()
    for a in range(k):
        for b in range(k):
            M[a, b] -= f[a] * f[b]
    RM = R @ M
    C = R + RM @ R
    for a in range(k):
        for b in range(k):
            cov[a, b] = 0.5 * (C[a, b] + C[b, a])
    return la


@jit
def _no_tvn(h, R):
    """Stands in for the trivariate probability where k <= 2 is certain."""
    return math.nan


# log_orthant_small and moments_k2 for calls of k <= 2 alone (sob_v None, tmvn.SMALL_K):
# copies over a log_orthant_small without the trivariate engine (moments_k2's Tallis branch
# is moments_tallis at k = 2, whose subproblems have k <= 1), the same numbers compiled
# without the trivariate engine and its quadrature
log_orthant_k2 = jit_copy(log_orthant_small.py_func, "log_orthant_k2", log_tvn_upper=_no_tvn)
moments_k2_small = jit_copy(moments_k2.py_func, "moments_k2_small",
                            moments_tallis=jit_copy(moments_tallis.py_func, "_moments_tallis_k2",
                                                    log_orthant_small=log_orthant_k2))
