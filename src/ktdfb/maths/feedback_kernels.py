"""The agents' compiled feedback kernels: Alg. 2 after Alg. 1 in one pass over
(d, M)-sized data, for one posterior or the unknown-accuracy grid, and the moment-matched
label mixture they share with :func:`ktdfb.maths.feedback.feedback_y_posterior`.

The public, checked Alg. 2 is :mod:`ktdfb.maths.feedback`; this module trusts its inputs.
The mixture is the one that module's docstring describes: the orthant piece and the
complement piece with positive weights, light sides from bounds or the mixture identity.
"""

from __future__ import annotations

import math

import numpy as np

from ._special import ndtri_exp
from .compiled import jit, jit_inline
from .tmvn.items import combine, item_complement, item_moments
from ._small_linalg import chol_solve, cholesky, copy_matrix, copy_vector, symmetrize

__all__ = ["SUBTRACT_BELOW", "SUBTRACT_MIN_K", "TAIL_MAX_P", "TAIL_RTOL_MAX", "difference_gram_min_eig", "fused_feedback",
           "fused_feedback_grid", "mixture_item", "mixture_kernel", "tail_bounds", "tail_factors"]


# In the quasi-Monte Carlo regime (k >= 4) and below this orthant probability the
# complement's moments come from the orthant's by the mixture identity (its errors are
# multiplied by alpha / (1 - alpha) <= 1, and the result is checked positive definite);
# otherwise by the disjoint decomposition, which never subtracts but costs k more
# orthant problems (7 QMC runs for the octopus).  k <= 3 is closed form: always exact.
SUBTRACT_BELOW = 0.5
SUBTRACT_MIN_K = 4


# The tail rules below hold for a side of probability at most this (the bounds of
# tail_factors are increasing in it there), and never ask a QMC run for more than
# TAIL_RTOL_MAX: the across-shift standard error needs a few hundred points to mean much.
TAIL_MAX_P = 0.25
TAIL_RTOL_MAX = 0.05


@jit
def is_pd(C):
    """Cholesky succeeds (C symmetric k x k)."""
    return cholesky(C, np.empty(C.shape))


@jit
def complement_from_orthant(m, S, log_alpha, m_in, C_in, out_m, out_C):
    """Moments of N(m, S) off the orthant from those on it; returns log(1 - alpha).

    S = alpha C_in + (1 - alpha) C_out + alpha (1 - alpha) dd', d = m_in - m_out
    = (m_in - m) / (1 - alpha), so C_out = (S - alpha C_in) / (1 - alpha) - alpha dd'.
    The identity is symmetric in the two sides: given the complement's moments and
    log(1 - alpha) it returns the orthant's and log alpha.
    """
    alpha = math.exp(log_alpha)
    beta = 1.0 - alpha
    k = m.shape[0]
    for a in range(k):
        out_m[a] = (m[a] - alpha * m_in[a]) / beta
    for a in range(k):
        da = (m_in[a] - m[a]) / beta
        for b in range(k):
            db = (m_in[b] - m[b]) / beta
            out_C[a, b] = (S[a, b] - alpha * C_in[a, b]) / beta - alpha * da * db
    return math.log1p(-alpha)


@jit
def tail_bounds(m, S):
    """(p_out, p_in) for alpha = Pr(y >= 0), y ~ N(m, S): exact bounds 1 - alpha <= p_out =
    sum_i Pr(y_i < 0) (the union bound) and alpha <= p_in = min_i Pr(y_i >= 0)."""
    p_out = 0.0
    p_in = 1.0
    for i in range(m.shape[0]):
        z = m[i] / math.sqrt(S[i, i])
        p_out += 0.5 * math.erfc(z / math.sqrt(2.0))
        p_in = min(p_in, 0.5 * math.erfc(-z / math.sqrt(2.0)))
    return min(p_out, 1.0), p_in


@jit
def tail_factors(p):
    """(G, H) for a side of y's Gaussian of probability beta <= p <= TAIL_MAX_P, in units
    of the standard deviations of y.

    With lambda(p) = phi(t) / p, Pr(z > t) = p (the largest |E[z_i | B]| of a standardised
    coordinate over events B of probability p) and b2(p) = 1 + t2 phi(t2) / (p / 2),
    Pr(|z| > t2) = p (the largest E[z_i^2 | B]):

    * G = p / (1 - p) (1 + 2 lambda / (1 - p)): the other side's moments, from this side's
      by the mixture identity (:func:`complement_from_orthant`), carry this side's
      errors times at most G;
    * H = p / (1 - p) max(lambda, 1 + b2 + lambda^2 / (1 - p)): the other side's moments
      differ from (m, S) by at most H.
    beta lambda(beta), beta lambda(beta)^2 and beta b2(beta) increase with beta on
    (0, TAIL_MAX_P], so p bounds them all.
    """
    t = -ndtri_exp(math.log(p))
    lam = math.exp(-0.5 * t * t) / math.sqrt(2.0 * math.pi) / p
    t2 = -ndtri_exp(math.log(0.5 * p))
    b2 = 1.0 + t2 * math.exp(-0.5 * t2 * t2) / math.sqrt(2.0 * math.pi) / (0.5 * p)
    r = p / (1.0 - p)
    return r * (1.0 + 2.0 * lam / (1.0 - p)), r * max(lam, 1.0 + b2 + lam * lam / (1.0 - p))


@jit_inline
def orthant_piece(m, S, p_out, sob_v, sob_s, rtol, nmax, out_m, out_C, scratch_m, scratch_C):
    """Moments of N(m, S) on the orthant to ``rtol`` (in units of y's standard deviations);
    returns (status, log alpha).

    When the complement is light (p_out small, k >= 4): if it moves the moments by less
    than rtol (H <= rtol), the orthant's moments are (m, S) and log alpha = log(1 - p_out
    / 2) (an error below p_out / 2 <= rtol); else they come from the complement's by the
    mixture identity, whose errors shrink by G, so the complement needs only rtol / G.
    """
    k = m.shape[0]
    if sob_v is not None and k >= SUBTRACT_MIN_K and p_out <= TAIL_MAX_P:
        G, H = tail_factors(p_out)
        if H <= rtol:
            copy_vector(out_m, m)
            copy_matrix(out_C, S)
            return 0, math.log1p(-0.5 * p_out)
        if G < 1.0:
            st, lc, _ = item_complement(m, S, np.zeros(k), sob_v, sob_s, min(rtol / G, TAIL_RTOL_MAX),
                                              nmax, scratch_m, scratch_C)
            if st == 0:
                la = complement_from_orthant(m, S, lc, scratch_m, scratch_C, out_m, out_C)
                if is_pd(out_C):
                    return 0, la
    st, la, _ = item_moments(m, S, np.zeros(k), sob_v, sob_s, rtol, nmax, True, out_m, out_C)
    return st, la


@jit_inline
def complement_piece(m, S, p_in, p_out, w_in, w_out, sob_v, sob_s, rtol, nmax, in_m, in_C, out_m, out_C):
    """Moments of N(m, S) on the orthant (in_m, in_C) and off it (out_m, out_C), to rtol in
    the mixture w_in alpha N_in + w_out (1 - alpha) N_out with w_in < w_out; returns
    (log alpha, log(1 - alpha)).  Where k >= 4:

    * a light orthant (p_in small): if it moves the moments by less than rtol (H <= rtol),
      the complement's moments are (m, S) and the orthant piece is left out (log alpha =
      -inf; its weight is below w_in p_in); else the orthant is computed to rtol / G (its
      own weight in the mixture is below G too) and the complement follows by the mixture
      identity;
    * a light complement (p_out small): with w_in = 0 the orthant has no weight and the
      complement is computed alone, to rtol; else the complement's weight is below
      f = max(1, w_out / w_in) times p_out / (1 - p_out) of the orthant's, so if H f <=
      rtol both pieces are (m, S) (the complement left out), and otherwise the complement
      is computed to rtol / (G f) and the orthant follows by the mixture identity.

    Otherwise: the orthant to rtol, the identity when alpha <= 1/2 and k >= 4, the disjoint
    decomposition when that is not positive definite.
    """
    k = m.shape[0]
    zero = np.zeros(k)
    rt = rtol
    if sob_v is None:
        pass
    elif k >= SUBTRACT_MIN_K and p_in <= TAIL_MAX_P:
        G, H = tail_factors(p_in)
        if H <= rtol:
            copy_vector(out_m, m)
            copy_matrix(out_C, S)
            copy_vector(in_m, m)      # finite, for the zero-weight piece of the mixture
            copy_matrix(in_C, S)
            return -math.inf, math.log1p(-0.5 * p_in)
        if G < 1.0:
            rt = min(rtol / G, TAIL_RTOL_MAX)
    elif k >= SUBTRACT_MIN_K and p_out <= TAIL_MAX_P:
        if w_in == 0.0:
            st, lc, _ = item_complement(m, S, zero, sob_v, sob_s, rtol, nmax, out_m, out_C)
            copy_vector(in_m, m)      # finite, for the zero-weight piece of the mixture
            copy_matrix(in_C, S)
            return math.log1p(-math.exp(lc)), lc
        G, H = tail_factors(p_out)
        f = max(1.0, w_out / w_in)
        if H * f <= rtol:
            copy_vector(in_m, m)
            copy_matrix(in_C, S)
            copy_vector(out_m, m)
            copy_matrix(out_C, S)
            return math.log1p(-0.5 * p_out), -math.inf
        if G * f < 1.0:
            st, lc, _ = item_complement(m, S, zero, sob_v, sob_s, min(rtol / (G * f), TAIL_RTOL_MAX),
                                              nmax, out_m, out_C)
            if st == 0:
                la = complement_from_orthant(m, S, lc, out_m, out_C, in_m, in_C)
                if is_pd(in_C):
                    return la, lc
    st, la, _ = item_moments(m, S, zero, sob_v, sob_s, rt, nmax, True, in_m, in_C)
    lc = math.nan
    if sob_v is not None and k >= SUBTRACT_MIN_K and la <= math.log(SUBTRACT_BELOW):
        lc = complement_from_orthant(m, S, la, in_m, in_C, out_m, out_C)
        if not is_pd(out_C):
            lc = math.nan
    if math.isnan(lc):
        st, lc, _ = item_complement(m, S, zero, sob_v, sob_s, rtol, nmax, out_m, out_C)
    return la, lc


@jit_inline
def mixture_item(m, S, w_in, w_out, sob_v, sob_s, rtol, nmax, Ey, Cy, pm, pc, logw):
    """One item's two positive-weight pieces, moment-matched into (Ey, Cy); returns
    log Z, or NaN when the label has zero probability.  pm (2, k), pc (2, k, k), logw (2,)
    are scratch.  ``rtol``: the accuracy of (Ey, Cy), in units of y's standard deviations
    (the pieces' own tolerances follow from their weights: :func:`orthant_piece`,
    :func:`complement_piece`)."""
    # the tail bounds serve only the k >= 4 routes; 1 turns them off below
    p_out, p_in = 1.0, 1.0
    if sob_v is not None and m.shape[0] >= SUBTRACT_MIN_K:
        p_out, p_in = tail_bounds(m, S)
    if w_in >= w_out:
        # N(m, S) with weight w_out;  the orthant part with weight (w_in - w_out) alpha
        st, la = orthant_piece(m, S, p_out, sob_v, sob_s, rtol, nmax, pm[1], pc[1], pm[0], pc[0])
        copy_vector(pm[0], m)
        copy_matrix(pc[0], S)
        logw[0] = math.log(w_out) if w_out > 0.0 else -math.inf
        dw = w_in - w_out
        logw[1] = math.log(dw) + la if dw > 0.0 else -math.inf
    else:
        # the orthant part with weight w_in alpha;  the complement with w_out (1 - alpha)
        la, lc = complement_piece(m, S, p_in, p_out, w_in, w_out, sob_v, sob_s, rtol, nmax, pm[1], pc[1], pm[0],
                                   pc[0])
        logw[1] = math.log(w_in) + la if w_in > 0.0 else -math.inf
        logw[0] = math.log(w_out) + lc
    if logw.max() == -math.inf:
        return math.nan
    return combine(logw, pm, pc, Ey, Cy)


@jit
def mixture_kernel(ms, Ss, w_in, w_out, sob_v, sob_s, rtol, nmax, Ey, Cy, logZ):
    """Per item: the two positive-weight pieces, moment-matched (compiled; no checks).

    Returns -1, or the index of an item whose label has zero probability.
    """
    n, k = ms.shape
    pm = np.empty((2, k))
    pc = np.empty((2, k, k))
    logw = np.empty(2)
    for i in range(n):
        logZ[i] = mixture_item(ms[i], Ss[i], w_in[i], w_out[i], sob_v, sob_s, rtol, nmax, Ey[i], Cy[i],
                                pm, pc, logw)
        if math.isnan(logZ[i]):
            return i
    return -1


@jit
def other_actions(M, action):
    """The actions b != action in increasing order (the rows of D_a)."""
    bs = np.empty(M - 1, np.int64)
    j = 0
    for b in range(M):
        if b != action:
            bs[j] = b
            j += 1
    return bs


@jit
def difference_gram_min_eig(Phi, action):
    """(smallest eigenvalue, trace) of A A' for A = D_a Phi (the rank check of the
    agents: A has full row rank iff the smallest eigenvalue is positive), without
    forming D_a or A."""
    M, d = Phi.shape
    k = M - 1
    bs = other_actions(M, action)
    G = np.zeros((k, k))
    for i in range(d):
        pa = Phi[action, i]
        for ii in range(k):
            ai = pa - Phi[bs[ii], i]
            if ai != 0.0:
                for jj in range(ii + 1):
                    G[ii, jj] += ai * (pa - Phi[bs[jj], i])
    tr = 0.0
    for ii in range(k):
        tr += G[ii, ii]
        for jj in range(ii):
            G[jj, ii] = G[ii, jj]
    return np.linalg.eigvalsh(G)[0], tr


@jit
def fused_feedback(Cs, Phi, action, h, Ph, s, mu1, beta, diag_add, L_sigma, w_in, w_out, sob_v, sob_s,
                    rtol, nmax, jitter, W, U, Z, mu2):
    """Alg. 2 after Alg. 1 in one compiled pass over (d, M)-sized data (the agents' hot path).

    Inputs: Cs = Sigma Phi_s' (d, M) (Sigma before the step), Phi = Phi_s (M, d), h, and
    Alg. 1's Ph = Sigma_bar h, s = sigma_r^2 + h' Ph, mu1; Sigma_bar = beta Sigma +
    diag_add I; L_sigma (the triangle-stored Sigma, read for its diagonal only when S
    needs jitter).  With A = D_a Phi_s: Sigma_bar A' from Cs, P1 = Sigma_1 A' =
    Sigma_bar A' - Ph (h' Sigma_bar A') / s, m = A mu1, S = A P1 (+ jitter I if rounding
    made it indefinite: level jitter |A|^2 max diag Sigma times 1, 100, 1e4, 1e6), the
    mixture moments (Ey, Cy), G = P1 S^-1, mu2 = mu1 + G (Ey - m).  Writes mu2 and the
    factors of Sigma_2 = Sigma_bar + (U W' + W U') / 2 with W = [Ph, G],
    U = [-Ph / s, G (Cy - S)] (exactly ``feedback_update`` after ``ktd_update``).  When
    Cy - S is negative semidefinite (the label's truncation shrank y's covariance, the
    common case) it also writes Z = [Ph / sqrt(s), G V |lambda|^(1/2)] (Cy - S =
    V diag(lambda) V'), so that the same update is Sigma_bar - Z Z' (one ``dsyrk``, half
    the flops of ``dsyr2k``); the two blocks are factored apart, so a tiny Cy - S beside
    a large 1 / s keeps its own relative accuracy.
    Returns (0, log Z, has_Z), (1, nan, False) if S stays indefinite, (2, nan, False) for a
    label of zero probability.
    """
    d, M = Cs.shape
    k = M - 1
    bs = other_actions(M, action)
    P1, S, m, anorm2 = _y_problem(Cs, Phi, action, bs, h, Ph, s, mu1, beta, diag_add)
    Lc = np.empty((k, k))
    ok, S = _jittered_cholesky(S, Lc, L_sigma, jitter * anorm2)
    if not ok:
        return 1, math.nan, False
    Ey = np.empty(k)
    Cy = np.empty((k, k))
    logZ = mixture_item(m, S, w_in, w_out, sob_v, sob_s, rtol, nmax, Ey, Cy, np.empty((2, k)),
                        np.empty((2, k, k)), np.empty(2))
    if math.isnan(logZ):
        return 2, math.nan, False
    has_z = _write_factors(P1, Lc, S, Ey, Cy, m, Ph, s, mu1, W, U, Z, mu2)
    return 0, logZ, has_z


@jit_inline
def _y_problem(Cs, Phi, action, bs, h, Ph, s, mu1, beta, diag_add):
    """The label's y-space problem after Alg. 1: P1 = Sigma_1 A' (d, k), S = A P1 (k, k),
    m = A mu1 and |A|^2, with A = D_a Phi_s (rows: the actions bs) formed on the fly."""
    d, M = Cs.shape
    k = M - 1
    P1 = np.empty((d, k))
    hBA = np.zeros(k)
    for jj in range(k):
        b = bs[jj]
        acc = 0.0
        for i in range(d):
            v = beta * (Cs[i, action] - Cs[i, b]) + diag_add * (Phi[action, i] - Phi[b, i])
            P1[i, jj] = v
            acc += h[i] * v
        hBA[jj] = acc / s
    for jj in range(k):
        c = hBA[jj]
        for i in range(d):
            P1[i, jj] -= Ph[i] * c
    S = np.zeros((k, k))
    m = np.zeros(k)
    anorm2 = 0.0
    for ii in range(k):
        b = bs[ii]
        for i in range(d):
            a_i = Phi[action, i] - Phi[b, i]
            if a_i != 0.0:
                m[ii] += a_i * mu1[i]
                anorm2 += a_i * a_i
                for jj in range(k):
                    S[ii, jj] += a_i * P1[i, jj]
    symmetrize(S)
    return P1, S, m, anorm2


@jit_inline
def _jittered_cholesky(S, Lc, L_sigma, relative_jitter):
    """Cholesky of S into Lc; if rounding made S indefinite (a collapsed posterior), of
    S + level 100^j I for j = 0..3, level = relative_jitter * max diag Sigma (read off the
    triangle L_sigma).  The project's one jitter ladder.  Returns (ok, the S factored)."""
    if cholesky(S, Lc):
        return True, S
    k = S.shape[0]
    dmax = 0.0
    for i in range(L_sigma.shape[0]):
        dmax = max(dmax, abs(L_sigma[i, i]))
    level = relative_jitter * dmax
    for attempt in range(4):
        Sj = S + level * 100.0**attempt * np.eye(k)
        if cholesky(Sj, Lc):
            return True, Sj
    return False, S


@jit_inline
def _write_factors(P1, Lc, S, Ey, Cy, m, Ph, s, mu1, W, U, Z, mu2):
    """mu2 and the factors W, U (and Z when Cov[y] - S is negative semidefinite) of
    Sigma_2 (:func:`fused_feedback`); returns whether Z was written."""
    d, k = P1.shape
    rs = 1.0 / math.sqrt(s)
    D = Cy - S
    Dsym = D.copy()
    symmetrize(Dsym)
    lam, V = np.linalg.eigh(Dsym)
    has_z = lam[k - 1] <= 1e-14 * abs(lam[0])
    if has_z:
        for a in range(k):
            f = math.sqrt(max(-lam[a], 0.0))
            for b in range(k):
                V[b, a] *= f
    dm = Ey - m
    Gt = P1.T.copy()             # G' = S^-1 P1', (k, d)
    chol_solve(Lc, Gt)
    for i in range(d):
        g = Gt[:, i]
        acc = 0.0
        W[i, 0] = Ph[i]
        U[i, 0] = -Ph[i] / s
        for a in range(k):
            W[i, a + 1] = g[a]
            acc += g[a] * dm[a]
            v = 0.0
            for b in range(k):
                v += g[b] * D[b, a]
            U[i, a + 1] = v
        mu2[i] = mu1[i] + acc
        if has_z:
            Z[i, 0] = Ph[i] * rs
            for a in range(k):
                v = 0.0
                for b in range(k):
                    v += g[b] * V[b, a]
                Z[i, a + 1] = v
    return has_z


@jit
def fused_feedback_grid(CT, Phi, action, h, Ph, s, mu1, beta, diag_add, Ls, w_in, w_out, sob_v, sob_s,
                         rtol, nmax, jitter, WT, UT, ZT, mu2, logZ, has_z):
    """:func:`fused_feedback` for n posteriors in one call (the unknown-accuracy agent's grid).

    Grid point i: CT[i] = (Sigma_i Phi_s')' (M, d), Ph[i], s[i], mu1[i], Ls[i] (its
    triangle), w_in[i], w_out[i]; writes WT[i], UT[i], ZT[i] (the transposed factors,
    (M, d)), mu2[i], logZ[i], has_z[i].  Returns (0, -1), or (status, i) for the first grid
    point that failed (status as :func:`fused_feedback`'s; outputs of later points unset).
    """
    for i in range(CT.shape[0]):
        st, lz, hz = fused_feedback(CT[i].T, Phi, action, h, Ph[i], s[i], mu1[i], beta, diag_add, Ls[i],
                                     w_in[i], w_out[i], sob_v, sob_s, rtol, nmax, jitter, WT[i].T, UT[i].T,
                                     ZT[i].T, mu2[i])
        if st != 0:
            return st, i
        logZ[i] = lz
        has_z[i] = hz
    return 0, -1
