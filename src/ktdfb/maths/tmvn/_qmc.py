"""The k >= 4 engine: randomised quasi-Monte Carlo over Genz's separation of variables.

Gibson-Glasbey-Elston reordering with pivoted Cholesky, then an importance sampler for
*all* moments at once (one lattice for everything), the last coordinate integrated in
closed form (Rao-Blackwellised), stopped on a standard-error target across
``N_SHIFTS`` independently scrambled, shifted Sobol' sequences.
"""

from __future__ import annotations

import math

import numpy as np

from .._special import inv_mills, log_q, ndtri_exp, ndtri_fast, trunc1_moments
from ..compiled import jit
from ._sobol import SOBOL_BITS

__all__ = ["N_SHIFTS", "moments_qmc"]

# below this bound Q(c) is computed in linear space (erfc), above it in log space
_QMC_LINEAR_MAX = 30.0

_SQRT1_2 = 0.7071067811865476

_SQRT_2PI = math.sqrt(2.0 * math.pi)

N_SHIFTS = 8


@jit
def _gge_order(h, R, perm, L, hh):
    """Gibson-Glasbey-Elston reordering with pivoted Cholesky (upper-orthant form)."""
    k = h.shape[0]
    A = R.copy()
    for j in range(k):
        perm[j] = j
        hh[j] = h[j]
    for i in range(k):
        for j in range(k):
            L[i, j] = 0.0
    y = np.zeros(k)
    for i in range(k):
        best = i
        bestv = math.inf
        for j in range(i, k):
            var = A[j, j]
            mu = 0.0
            for l in range(i):
                var -= L[j, l] * L[j, l]
                mu += L[j, l] * y[l]
            c = (hh[j] - mu) / math.sqrt(max(var, 1e-300))
            v = log_q(c)
            if v < bestv:
                bestv = v
                best = j
        if best != i:
            perm[i], perm[best] = perm[best], perm[i]
            hh[i], hh[best] = hh[best], hh[i]
            for t in range(k):
                A[i, t], A[best, t] = A[best, t], A[i, t]
            for t in range(k):
                A[t, i], A[t, best] = A[t, best], A[t, i]
            for t in range(i):
                L[i, t], L[best, t] = L[best, t], L[i, t]
        var = A[i, i]
        for l in range(i):
            var -= L[i, l] * L[i, l]
        L[i, i] = math.sqrt(max(var, 1e-300))
        for j in range(i + 1, k):
            s = A[j, i]
            for l in range(i):
                s -= L[j, l] * L[i, l]
            L[j, i] = s / L[i, i]
        mu = 0.0
        for l in range(i):
            mu += L[i, l] * y[l]
        y[i] = inv_mills((hh[i] - mu) / L[i, i])

@jit
def _gray_step(xs, directions, n, k):
    """Advance every replicate's Gray-code state to point n > 0: xor the direction
    number of the lowest set bit of n."""
    c = 0
    while (n >> c) & 1 == 0:
        c += 1
    for s in range(xs.shape[0]):
        for i in range(k - 1):
            xs[s, i] ^= directions[s, i, c]


@jit
def _draw(L, iL, hh, q0, xs, shifts, w, zhat, lin_weight, log_weight, last_var):
    """One point of every replicate, sampled coordinate by coordinate (Genz's separation
    of variables): w_1..w_{k-1} sequentially truncated, w_k's truncated mean and variance in
    closed form.  Each point's weight prod_i Q(c_i) is kept as lin_weight * exp(log_weight);
    zhat gets the partial sums (L w)_i without their diagonal term.

    The coordinates go across all replicates before the next, so that the long erfc /
    inverse-normal chains of different replicates overlap in the CPU (the same operations
    per replicate as one at a time)."""
    k = hh.shape[0]
    ns = xs.shape[0]
    inv = 1.0 / float(1 << SOBOL_BITS)
    for s in range(ns):
        lin_weight[s] = 1.0
        log_weight[s] = 0.0
    for i in range(k):
        for s in range(ns):
            t = 0.0
            for l in range(i):
                t += L[i, l] * w[s, l]
            zhat[s, i] = t  # completed to (L w)_i by _accumulate
            c = (hh[i] - t) * iL[i]
            if i == 0 and c < _QMC_LINEAR_MAX:
                qc = q0  # the first bound is the same for every point
                lin_weight[s] *= qc
                lq = 0.0
            elif c < _QMC_LINEAR_MAX:
                qc = 0.5 * math.erfc(c * _SQRT1_2)
                lin_weight[s] *= qc
                if lin_weight[s] < 1e-250:
                    log_weight[s] += math.log(lin_weight[s])
                    lin_weight[s] = 1.0
                lq = 0.0
            else:
                qc = 0.0
                lq = log_q(c)
                log_weight[s] += lq
            if i < k - 1:
                u = (float(xs[s, i] ^ shifts[s, i]) + 0.5) * inv
                pu = u * qc
                if pu > 1e-280:
                    w[s, i] = -ndtri_fast(pu)
                else:
                    if qc > 0.0:
                        lq = math.log(qc)
                    w[s, i] = -ndtri_exp(math.log(u) + lq)
            elif qc > 1e-280:
                # last coordinate in closed form (Rao-Blackwellised); the direct formulas
                # lose < 1e-12 for c < 30, far below QMC noise
                lam = math.exp(-0.5 * c * c) / _SQRT_2PI / qc
                last_var[s] = max(1.0 + c * lam - lam * lam, 0.0)
                w[s, i] = lam
            else:
                e, last_var[s] = trunc1_moments(c)
                w[s, i] = e


@jit
def _relative_weight(s, lin_weight, log_weight, ref, eref, ieref, W, Wv, M2):
    """Replicate s's point weight relative to its reference exp(ref[s]), rescaling the
    running sums when the weight exceeds the reference; -1 for a zero weight (skipped).
    The common case (no log part, representable reference) needs neither log nor exp."""
    k = M2.shape[1]
    pls = lin_weight[s]
    lps = log_weight[s]
    if lps == 0.0 and pls > 0.0 and ref[s] > -700.0 and pls <= eref[s]:
        return pls * ieref[s]
    lps += math.log(pls) if pls > 0.0 else -math.inf
    if lps == -math.inf:
        return -1.0
    if lps > ref[s]:
        sc = math.exp(ref[s] - lps)
        W[s] *= sc
        Wv[s] *= sc
        for a in range(k):
            for b in range(k):
                M2[s, a, b] *= sc
        ref[s] = lps
        eref[s] = math.exp(lps)
        ieref[s] = math.exp(-lps)
    return math.exp(lps - ref[s])


@jit
def _accumulate(s, wt, L, w, zhat, mu, M2, W, Wv, last_var, dz, dz2):
    """West's weighted incremental mean and scatter of replicate s with the point
    z = L w (the conditional mean given w_1..w_{k-1}); the scatter's lower triangle only."""
    k = L.shape[0]
    zs = zhat[s]
    for a in range(k):
        zs[a] += L[a, a] * w[s, a]
    Wn = W[s] + wt
    f = wt / Wn
    mus = mu[s]
    M2s = M2[s]
    for a in range(k):
        dz[a] = zs[a] - mus[a]
        mus[a] += dz[a] * f
    for a in range(k):
        dz2[a] = zs[a] - mus[a]
    for a in range(k):
        wa = wt * dz[a]
        for b in range(a + 1):
            M2s[a, b] += wa * dz2[b]
    W[s] = Wn
    Wv[s] += wt * last_var[s]


@jit
def _spread(ref, W, Wv, mu, M2, L, n_done, prob_only):
    """The largest across-replicate standard error of alpha (relative) and, unless
    ``prob_only``, of the mean and covariance (in units of the untruncated scale, 1 here)."""
    ns, k = mu.shape
    lmax = ref.max()
    alph = np.empty(ns)
    for s in range(ns):
        alph[s] = W[s] * math.exp(ref[s] - lmax) / n_done
    am = alph.mean()
    worst = math.sqrt(((alph - am) ** 2).sum() / (ns * (ns - 1))) / am
    for a in range(0 if prob_only else k):
        m_bar = 0.0
        for s in range(ns):
            m_bar += mu[s, a]
        m_bar /= ns
        se = 0.0
        for s in range(ns):
            se += (mu[s, a] - m_bar) ** 2
        worst = max(worst, math.sqrt(se / (ns * (ns - 1))))
        for b in range(a + 1):
            c_bar = 0.0
            cs = np.empty(ns)
            for s in range(ns):
                cs[s] = (M2[s, a, b] + Wv[s] * L[a, k - 1] * L[b, k - 1]) / W[s]
                c_bar += cs[s]
            c_bar /= ns
            se = 0.0
            for s in range(ns):
                se += (cs[s] - c_bar) ** 2
            worst = max(worst, math.sqrt(se / (ns * (ns - 1))))
    return worst


@jit
def _pool(ref, W, Wv, mu, M2, L, perm, n_done, dz, mean, cov):
    """Pool the replicates (Chan et al.'s merge of weighted means and scatters) into
    mean and cov, in the original coordinate order; returns log alpha."""
    ns, k = mu.shape
    lmax = ref.max()
    Wt = 0.0
    Wvt = 0.0
    mt = np.zeros(k)
    St = np.zeros((k, k))
    for s in range(ns):
        if W[s] == 0.0:
            continue
        sc = math.exp(ref[s] - lmax)
        ws = W[s] * sc
        Wn = Wt + ws
        for a in range(k):
            dz[a] = mu[s, a] - mt[a]
        for a in range(k):
            for b in range(k):
                St[a, b] += M2[s, a, b] * sc + dz[a] * dz[b] * Wt * ws / Wn
        for a in range(k):
            mt[a] += dz[a] * ws / Wn
        Wt = Wn
        Wvt += Wv[s] * sc
    if Wt == 0.0:
        for a in range(k):
            mean[a] = math.nan
        return -math.inf
    for a in range(k):
        mean[perm[a]] = mt[a]
    for a in range(k):
        for b in range(k):
            cov[perm[a], perm[b]] = (St[a, b] + Wvt * L[a, k - 1] * L[b, k - 1]) / Wt
    return lmax + math.log(Wt / (ns * n_done))


@jit
def moments_qmc(h, R, mean, cov, directions, shifts, rel_tol, n_min, n_max, prob_only=False):
    """Randomised-QMC importance sampling of all truncated moments (k >= 2).

    directions, shifts: (n_rep, >= k - 1, bits) scrambled Sobol' direction numbers and
    (n_rep, >= k - 1) digital shifts (:func:`ktdfb.maths.tmvn._sobol.scrambled_sobol`), one
    independent replicate each.  Each point is drawn by :func:`_draw`, weighted by
    prod_i Q(c_i) (:func:`_relative_weight`) and accumulated (:func:`_accumulate`); the
    points double from n_min per replicate until the across-replicate standard error
    (:func:`_spread`) is <= rel_tol or n_max points per replicate are used, and the
    replicates are then pooled (:func:`_pool`).  ``prob_only``: alpha alone (the moments
    are neither accumulated nor waited for; mean and cov are left unset).  Returns
    (log alpha, relative s.e. of alpha).
    """
    k = h.shape[0]
    ns = directions.shape[0]
    xs = np.zeros((ns, k), dtype=np.uint64)  # Gray-code state of each replicate
    perm = np.empty(k, dtype=np.int64)
    L = np.empty((k, k))
    hh = np.empty(k)
    _gge_order(h, R, perm, L, hh)
    iL = np.empty(k)
    for i in range(k):
        iL[i] = 1.0 / L[i, i]
    q0 = 0.5 * math.erfc(hh[0] * iL[0] * _SQRT1_2)
    ref = np.full(ns, -math.inf)  # per-replicate log reference of the weights
    eref = np.zeros(ns)  # exp(ref) and exp(-ref) where representable
    ieref = np.zeros(ns)
    W = np.zeros(ns)
    Wv = np.zeros(ns)
    mu = np.zeros((ns, k))
    M2 = np.zeros((ns, k, k))
    w = np.zeros((ns, k))
    zhat = np.zeros((ns, k))
    lin_weight = np.empty(ns)
    log_weight = np.empty(ns)
    last_var = np.zeros(ns)
    dz = np.zeros(k)
    dz2 = np.zeros(k)
    n_done = 0
    n_target = n_min
    rel_se = math.inf
    while True:
        for n in range(n_done, n_target):
            if n > 0:
                _gray_step(xs, directions, n, k)
            _draw(L, iL, hh, q0, xs, shifts, w, zhat, lin_weight, log_weight, last_var)
            for s in range(ns):
                wt = _relative_weight(s, lin_weight, log_weight, ref, eref, ieref, W, Wv, M2)
                if wt < 0.0:
                    continue
                if prob_only:
                    W[s] += wt
                    continue
                _accumulate(s, wt, L, w, zhat, mu, M2, W, Wv, last_var, dz, dz2)
        n_done = n_target
        for s in range(ns):  # mirror the scatters' lower triangles once per batch
            for a in range(k):
                for b in range(a):
                    M2[s, b, a] = M2[s, a, b]
        if ref.max() == -math.inf:
            break
        rel_se = _spread(ref, W, Wv, mu, M2, L, n_done, prob_only)
        if rel_se <= rel_tol or n_target >= n_max:
            break
        n_target = min(2 * n_target, n_max)
    log_alpha = _pool(ref, W, Wv, mu, M2, L, perm, n_done, dz, mean, cov)
    return log_alpha, (math.inf if log_alpha == -math.inf else rel_se)
