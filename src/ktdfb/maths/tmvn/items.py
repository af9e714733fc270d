"""The compiled per-problem layer: one truncated-moment problem (free coordinates
conditioned out, the engine chosen by dimension), its complement as a disjoint union,
batches with validation, and the moment-matched mixture of pieces."""

from __future__ import annotations

import math

import numpy as np

from ..compiled import jit, jit_copy, jit_inline
from . import _exact, _qmc
from .._small_linalg import chol_solve, cholesky, copy_matrix, copy_vector, symmetrize

__all__ = ["QMC_MIN_POINTS", "SYM_RTOL", "batch", "batch_complement", "batch_prob_small", "combine", "item_complement", "item_moments",
           "validate"]

#: lattice points per random shift in the first batch
QMC_MIN_POINTS = 256

# relative asymmetry of cov accepted as rounding
SYM_RTOL = 1e-10

# eigenvalue floor (relative to the largest) of the PSD repair of an output covariance
PSD_FLOOR = 1e-15

@jit
def psd_repair(C):
    """Symmetrise; if Cholesky fails, clip eigenvalues at a relative floor."""
    k = C.shape[0]
    symmetrize(C)
    L = np.empty((k, k))
    if cholesky(C, L):
        return
    w, V = np.linalg.eigh(C)
    top = max(w.max(), 0.0)
    floor = PSD_FLOOR * top
    for i in range(k):
        if w[i] < floor:
            w[i] = floor
    copy_matrix(C, (V * w) @ V.T)
    symmetrize(C)

@jit_inline
def core_moments(h, R, ez, cz, sob_v, sob_s, rtol, nmax, prob_only=False):
    """Standardised truncated moments, engine chosen by dimension; (log alpha, rel se).
    ``prob_only``: the QMC engine runs for alpha alone (ez, cz unset for k >= 4)."""
    k = h.shape[0]
    if k == 1:
        return _exact.moments_k1(h, ez, cz), 0.0
    if sob_v is None:   # a caller that never exceeds k = 2 (SMALL_K): nothing below is compiled
        if k == 2:
            return _exact.moments_k2_small(h, R, ez, cz), 0.0
        return math.nan, 0.0
    if k == 2:
        return _exact.moments_k2(h, R, ez, cz), 0.0
    if k == 3:
        return _exact.moments_tallis(h, R, ez, cz), 0.0
    return _qmc.moments_qmc(h, R, ez, cz, sob_v, sob_s, rtol, QMC_MIN_POINTS, nmax, prob_only)

@jit
def _split_free(lower, con, free):
    """The constrained (lower > -inf) and free coordinates, in order, into con and free;
    returns (n_con, n_free)."""
    n_con = 0
    n_free = 0
    for j in range(lower.shape[0]):
        if lower[j] > -math.inf:
            con[n_con] = j
            n_con += 1
        else:
            free[n_free] = j
            n_free += 1
    return n_con, n_free


@jit
def _standardise(mean, cov, lower, con, scale, h, R):
    """The constrained coordinates' standardised problem: their standard deviations
    (scale), bounds h and correlation R."""
    n_con = con.shape[0]
    for a in range(n_con):
        scale[a] = math.sqrt(cov[con[a], con[a]])
        h[a] = (lower[con[a]] - mean[con[a]]) / scale[a]
    for a in range(n_con):
        for b in range(n_con):
            R[a, b] = cov[con[a], con[b]] / (scale[a] * scale[b])
        R[a, a] = 1.0


@jit
def _condition_free(mean, cov, con, free, Ec, Cc, out_mean, out_cov):
    """The free coordinates given the constrained ones' truncated moments (Ec, Cc): free |
    constrained is Gaussian, so with X = S_cc^-1 S_cf, E_f = m_f + X'(E_c - m_c),
    Cov_ff = S_ff + X'(C_c - S_cc) X, Cov_fc = X' C_c."""
    n_con, n_free = con.shape[0], free.shape[0]
    Scc = np.empty((n_con, n_con))
    for a in range(n_con):
        for b in range(n_con):
            Scc[a, b] = cov[con[a], con[b]]
    Lc = np.empty((n_con, n_con))
    cholesky(Scc, Lc)
    X = np.empty((n_con, n_free))
    for a in range(n_con):
        for b in range(n_free):
            X[a, b] = cov[con[a], free[b]]
    chol_solve(Lc, X)
    dE = np.empty(n_con)
    for a in range(n_con):
        dE[a] = Ec[a] - mean[con[a]]
    D = Cc - Scc
    XtD = X.T @ D
    Cff = XtD @ X
    XtC = X.T @ Cc
    for a in range(n_free):
        s = mean[free[a]]
        for t in range(n_con):
            s += X[t, a] * dE[t]
        out_mean[free[a]] = s
        for b in range(n_free):
            out_cov[free[a], free[b]] = cov[free[a], free[b]] + 0.5 * (Cff[a, b] + Cff[b, a])
        for t in range(n_con):
            out_cov[free[a], con[t]] = XtC[a, t]
            out_cov[con[t], free[a]] = XtC[a, t]


@jit
def item_moments(mean, cov, lower, sob_v, sob_s, rtol, nmax, want_moments, out_mean, out_cov):
    """One problem: moments of N(mean, cov) on {y >= lower}.

    Returns (status, log_prob, rel_se); status 1: cov not positive definite.
    Free coordinates (lower = -inf) are handled by Gaussian conditioning.
    """
    k = mean.shape[0]
    Lfull = np.empty((k, k))
    if not cholesky(cov, Lfull):
        return 1, math.nan, 0.0
    con = np.empty(k, dtype=np.int64)
    free = np.empty(k, dtype=np.int64)
    n_con, n_free = _split_free(lower, con, free)
    copy_vector(out_mean, mean)
    copy_matrix(out_cov, cov)
    if n_con == 0:
        return 0, 0.0, 0.0
    con = con[:n_con]
    free = free[:n_free]
    scale = np.empty(n_con)
    h = np.empty(n_con)
    R = np.empty((n_con, n_con))
    _standardise(mean, cov, lower, con, scale, h, R)
    if not want_moments and n_con <= 3:
        if sob_v is None:   # k <= SMALL_K: the same numbers without the trivariate engine
            return 0, _exact.log_orthant_k2(h, R), 0.0
        return 0, _exact.log_orthant_small(h, R), 0.0
    ez = np.empty(n_con)
    cz = np.empty((n_con, n_con))
    la, rse = core_moments(h, R, ez, cz, sob_v, sob_s, rtol, nmax, not want_moments)
    if not want_moments:
        return 0, la, rse
    Ec = np.empty(n_con)
    Cc = np.empty((n_con, n_con))
    for a in range(n_con):
        Ec[a] = mean[con[a]] + scale[a] * ez[a]
        for b in range(n_con):
            Cc[a, b] = scale[a] * scale[b] * cz[a, b]
    psd_repair(Cc)
    for a in range(n_con):
        out_mean[con[a]] = Ec[a]
        for b in range(n_con):
            out_cov[con[a], con[b]] = Cc[a, b]
    if n_free > 0:
        _condition_free(mean, cov, con, free, Ec, Cc, out_mean, out_cov)
        psd_repair(out_cov)
    return 0, la, rse


# status codes of the validation kernel (the public layer turns them into messages)
OK, BAD_MEAN, BAD_COV, NAN_LOWER, INF_LOWER, ASYM, NOT_PD = 0, 1, 2, 3, 4, 5, 6

@jit
def validate(means, covs, lowers):
    """(code, item, value) of the first invalid input, or (OK, -1, 0)."""
    n, k = means.shape
    big = 0.0
    for i in range(n):
        for a in range(k):
            if not math.isfinite(means[i, a]):
                return BAD_MEAN, i, 0.0
            for b in range(k):
                v = covs[i, a, b]
                if not math.isfinite(v):
                    return BAD_COV, i, 0.0
                big = max(big, abs(v))
    for i in range(lowers.shape[0]):
        for a in range(k):
            if lowers[i, a] != lowers[i, a]:
                return NAN_LOWER, i, 0.0
            if lowers[i, a] == math.inf:
                return INF_LOWER, i, 0.0
    tol = SYM_RTOL * max(big, 1e-300)
    for i in range(n):
        for a in range(k):
            for b in range(a):
                d = abs(covs[i, a, b] - covs[i, b, a])
                if d > tol:
                    return ASYM, i, d
    return OK, -1, 0.0

@jit
def batch(means, covs, lowers, sob_v, sob_s, rtol, nmax, want_moments, out_m, out_c, out_lp,
           out_se):
    """Validate, then compute every item; returns (status, item, value)."""
    st, item, val = validate(means, covs, lowers)
    if st != OK:
        return st, item, val
    n = means.shape[0]
    shared = lowers.shape[0] == 1
    for i in range(n):
        st, lp, se = item_moments(means[i], covs[i], lowers[0 if shared else i], sob_v, sob_s,
                                   rtol, nmax, want_moments, out_m[i], out_c[i])
        if st != 0:
            return NOT_PD, i, 0.0
        out_lp[i] = lp
        out_se[i] = se
    return OK, -1, 0.0

@jit
def combine(logw, means, covs, out_m, out_c):
    """Mixture of pieces with log weights: positive-sum mean and covariance."""
    npc = logw.shape[0]
    k = means.shape[1]
    lmax = logw.max()
    if lmax == -math.inf:
        out_m[:] = np.nan
        out_c[:, :] = np.nan
        return -math.inf
    w = np.exp(logw - lmax)
    tot = w.sum()
    w /= tot
    for a in range(k):
        s = 0.0
        for p in range(npc):
            s += w[p] * means[p, a]
        out_m[a] = s
    for a in range(k):
        for b in range(k):
            s = 0.0
            for p in range(npc):
                s += w[p] * (covs[p, a, b] + (means[p, a] - out_m[a]) * (means[p, b] - out_m[b]))
            out_c[a, b] = s
    psd_repair(out_c)
    return lmax + math.log(tot)

@jit
def item_complement(mean, cov, lower, sob_v, sob_s, rtol, nmax, out_mean, out_cov):
    """{not all y >= lower} as the disjoint union of pieces
    {y_c1 >= l_c1, ..., y_c(j-1) >= l_c(j-1), y_cj < l_cj}, each an orthant after
    flipping the sign of y_cj (``docs/algorithms.md`` Sec. 4)."""
    k = mean.shape[0]
    con = np.empty(k, dtype=np.int64)
    n_con = 0
    for j in range(k):
        if lower[j] > -math.inf:
            con[n_con] = j
            n_con += 1
    if n_con == 0:
        out_mean[:] = np.nan
        out_cov[:, :] = np.nan
        return 0, -math.inf, 0.0
    logw = np.empty(n_con)
    pm = np.empty((n_con, k))
    pc = np.empty((n_con, k, k))
    worst_se = 0.0
    for p in range(n_con):
        j = con[p]
        m2 = mean.copy()
        c2 = cov.copy()
        l2 = np.full(k, -math.inf)
        for t in range(p):
            l2[con[t]] = lower[con[t]]
        m2[j] = -m2[j]
        l2[j] = -lower[j]
        for t in range(k):
            c2[j, t] = -c2[j, t]
            c2[t, j] = -c2[t, j]
        st, lp, se = item_moments(m2, c2, l2, sob_v, sob_s, rtol, nmax, True, pm[p], pc[p])
        if st != 0:
            return st, math.nan, 0.0
        worst_se = max(worst_se, se)
        logw[p] = lp
        pm[p, j] = -pm[p, j]
        for t in range(k):
            pc[p, j, t] = -pc[p, j, t]
            pc[p, t, j] = -pc[p, t, j]
    return 0, combine(logw, pm, pc, out_mean, out_cov), worst_se

@jit
def _no_moments(h, R, ez, cz, sob_v, sob_s, rtol, nmax, prob_only=False):
    """Stands in for core_moments where no call reaches it."""
    return math.nan, 0.0


@jit
def _no_repair(C):
    """Stands in for psd_repair where no call reaches it."""


@jit
def _no_conditioning(mean, cov, con, free, Ec, Cc, out_mean, out_cov):
    """Stands in for _condition_free where no call reaches it."""


# Probabilities alone of at most SMALL_K constraints return log_orthant_k2 before anything
# that computes moments: copies of item_moments and batch without the moments engines, the
# PSD repair (an eigendecomposition) and the conditioning of free coordinates (matrix
# products) compute the same numbers as ``batch`` in a fraction of its compile time
_item_prob_small = jit_copy(item_moments.py_func, "_item_prob_small", core_moments=_no_moments,
                            psd_repair=_no_repair, _condition_free=_no_conditioning)
batch_prob_small = jit_copy(batch.py_func, "batch_prob_small", item_moments=_item_prob_small)


@jit
def batch_complement(means, covs, lowers, sob_v, sob_s, rtol, nmax, want_moments, out_m, out_c,
                      out_lp, out_se):
    st, item, val = validate(means, covs, lowers)
    if st != OK:
        return st, item, val
    n = means.shape[0]
    shared = lowers.shape[0] == 1
    for i in range(n):
        st, lp, se = item_complement(means[i], covs[i], lowers[0 if shared else i], sob_v, sob_s,
                                      rtol, nmax, out_m[i], out_c[i])
        if st != 0:
            return NOT_PD, i, 0.0
        out_lp[i] = lp
        out_se[i] = se
    return OK, -1, 0.0
