"""Independent reference computations for the truncated-MVN tests.

One-factor oracle: if z_i = lam_i u + s_i e_i (u, e_i iid N(0, 1), s_i^2 = 1 - lam_i^2),
then R_ij = lam_i lam_j and, given u, the coordinates are independent, so the
probability and the first two moments of z truncated to {z >= h} are 1-D integrals
over u of closed-form univariate truncated moments.  The integrals are evaluated
by composite Gauss-Legendre quadrature on a fine grid (smooth, bounded integrands).
This shares no code with ktdfb.maths.tmvn.
"""

from __future__ import annotations

import numpy as np
from scipy.special import log_ndtr

_X, _W = np.polynomial.legendre.leggauss(40)


def _grid(lo=-14.0, hi=14.0, pieces=280):
    edges = np.linspace(lo, hi, pieces + 1)
    a, b = edges[:-1, None], edges[1:, None]
    u = ((a + b) / 2 + (b - a) / 2 * _X).ravel()
    w = ((b - a) / 2 * _W).ravel()
    return u, w


def one_factor_corr(lam):
    lam = np.asarray(lam, float)
    R = np.outer(lam, lam)
    np.fill_diagonal(R, 1.0)
    return R


def one_factor_moments(lam, h):
    """(prob, mean, cov) of z ~ N(0, R(lam)) truncated to z >= h (finite h)."""
    lam = np.asarray(lam, float)
    h = np.asarray(h, float)
    k = lam.size
    s = np.sqrt(1 - lam**2)
    u, w = _grid()
    mu = lam[:, None] * u[None, :]                     # (k, n) conditional means
    c = (h[:, None] - mu) / s[:, None]
    logQ = log_ndtr(-c)                                 # log Pr(z_i >= h_i | u)
    pdfc = np.exp(-0.5 * c**2) / np.sqrt(2 * np.pi)
    Q = np.exp(logQ)
    A = mu * Q + s[:, None] * pdfc                      # E[z_i 1{z_i >= h_i} | u]
    B = mu**2 * Q + 2 * mu * s[:, None] * pdfc + s[:, None]**2 * (Q + c * pdfc)
    logpu = -0.5 * u**2 - 0.5 * np.log(2 * np.pi)
    tot = logQ.sum(0) + logpu
    ref = tot.max()
    base = np.exp(tot - ref) * w                        # phi(u) prod_i Q_i, scaled
    P = base.sum()
    with np.errstate(divide="ignore", invalid="ignore"):
        ratioA = np.where(Q > 0, A / Q, 0.0)
        ratioB = np.where(Q > 0, B / Q, 0.0)
    mean = (base * ratioA).sum(1) / P
    M2 = np.einsum("n,in,jn->ij", base, ratioA, ratioA) / P
    M2[np.diag_indices(k)] = (base * ratioB).sum(1) / P
    cov = M2 - np.outer(mean, mean)
    return np.exp(ref) * P, ref + np.log(P), mean, cov


def random_one_factor_problems(k, n, rng, prob_min=1e-6):
    """Yield n random one-factor problems (lam, h, prob, log_prob, mean, cov) with prob >= prob_min."""
    made = 0
    while made < n:
        lam = rng.uniform(-0.9, 0.9, size=k)
        h = rng.normal(size=k) + rng.uniform(0, 1.5)
        p, lp, mean, cov = one_factor_moments(lam, h)
        if p < prob_min:
            continue
        made += 1
        yield lam, h, p, lp, mean, cov
