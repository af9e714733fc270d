"""Orthant-probability and truncated-moment engines (private, compiled, unchecked).

All routines here work on a *standardised* problem in the upper-orthant convention of
the paper (footnote 3): z ~ N(0, R) with R a correlation matrix, region {z >= h} with
every h_j finite (free coordinates are removed by conditioning in :mod:`ktdfb.tmvn`).

Engines (``algorithms.md`` Sec. 3-4):

* k = 1: closed form, log space, Laplace continued fraction in the tail.
* k = 2: probability by Genz's bivariate algorithm (Drezner-Wesolowsky with Gauss-
  Legendre rules) while it is far above its absolute error, else by a log-space 1-D
  quadrature; *moments* always by the same 1-D quadrature of closed-form conditional
  moments (no Tallis subtraction, so no h**4 loss of accuracy in the tail).
* k = 3: probability by 1-D log-space quadrature over a bivariate integrand; moments by
  Tallis' formulas (Eq. (3)-(4), matrix form of ``algorithms.md`` Sec. 3).
* k >= 4: randomised quasi-Monte Carlo over Genz's separation of variables with
  Gibson-Glasbey-Elston reordering, used as an importance sampler for *all* moments at
  once (one lattice for everything), the last coordinate integrated in closed form
  (Rao-Blackwellised), stopped on a relative standard-error target.

The 1-D integrals are of log-concave functions exp(f) with f'' <= -1 (a standard normal
density times a log-concave factor, Prekopa); that bound gives a guaranteed
truncation of the range and a one-step bracket of the mode.
"""

from __future__ import annotations

import math

import numpy as np

from ._special import (
    inv_mills,
    jit,
    jit_copy,
    log_npdf,
    log_q,
    ndtr,
    ndtri_exp,
    ndtri_fast,
    log_ndtr,
    trunc1_moments,
)

__all__: list[str] = []  # private module

_TWO_PI = 2.0 * math.pi
_LOG_2PI = math.log(2.0 * math.pi)

# Gauss-Legendre rules of Genz's bivariate algorithm (6, 12, 20 points; the negative
# half of each symmetric rule, as the algorithm uses both signs).
def _gl_half(n: int) -> tuple[np.ndarray, np.ndarray]:
    x, w = np.polynomial.legendre.leggauss(n)
    keep = x < 0
    return np.ascontiguousarray(x[keep]), np.ascontiguousarray(w[keep])


_GL6_X, _GL6_W = _gl_half(6)
_GL12_X, _GL12_W = _gl_half(12)
_GL20_X, _GL20_W = _gl_half(20)

# Gauss-Kronrod 7/15 rule on [-1, 1] (QUADPACK's qk15 constants; checked by
# tests/test_orthant.py: exact for polynomials of degree 22 and 13).
_XGK = np.array([
    0.991455371120812639206854697526329, 0.949107912342758524526189684047851,
    0.864864423359769072789712788640926, 0.741531185599394439863864773280788,
    0.586087235467691130294144845693013, 0.405845151377397166906606412076961,
    0.207784955007898467600689403773245, 0.000000000000000000000000000000000])
_WGK = np.array([
    0.022935322010529224963732008058970, 0.063092092629978553290700663189204,
    0.104790010322250183839876322541518, 0.140653259715525918745189590510238,
    0.169004726639267902826583426598550, 0.190350578064785409913256402421014,
    0.204432940075298892414161999234649, 0.209482141084727828012999174891714])
_WG7 = np.array([
    0.129484966168869693270611432679082, 0.279705391489276667901467771423780,
    0.381830050505118944950369775488975, 0.417959183673469387755102040816327])

# Probability above which Genz's bivariate value (absolute error ~1e-16) is used as is.
BVN_DIRECT_MIN = 1e-6
# Probability above which the Plackett trivariate value is used as is.
TVN_DIRECT_MIN = 1e-5
# Probability above which the bivariate moments use Tallis' formulas.
K2_TALLIS_MIN = 1e-3
# Log-integrand drop at which a 1-D integral is truncated (e**-75 ~ 3e-33 of the peak).
_LOG_DROP = 75.0
# |K15 - G7| target: K15's own error is orders of magnitude below it
_QUAD_RTOL = 1e-11
_QUAD_MAX_INTERVALS = 64


# --------------------------------------------------------------------------- bivariate
@jit
def _log_npdf2(x, y, r):
    """log of the standard bivariate normal density with correlation r."""
    om = (1.0 - r) * (1.0 + r)
    return -_LOG_2PI - 0.5 * math.log(om) - (x * x - 2.0 * r * x * y + y * y) / (2.0 * om)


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


# ------------------------------------------------------- log-concave 1-D integration
def _gk15_py(kind, prm, a, b, nv, vals, resk, errv):
    """Gauss-Kronrod 7/15 of exp(f(x) - fm) * v(x) over [a, b]; prm[0] holds fm."""
    centre = 0.5 * (a + b)
    half = 0.5 * (b - a)
    for j in range(nv):
        resk[j] = 0.0
        errv[j] = 0.0
    fm = prm[0]
    for i in range(8):
        npts = 1 if i == 7 else 2
        for s in range(npts):
            x = centre + (half * _XGK[i] if s == 0 else -half * _XGK[i])
            f, _ = _inner(kind, prm, x, vals)
            e = math.exp(f - fm)
            for j in range(nv):
                val = e * vals[j]
                resk[j] += _WGK[i] * val
                if i % 2 == 1:  # odd Kronrod indices are the 7 Gauss nodes
                    errv[j] += _WG7[i // 2] * val
    for j in range(nv):
        resk[j] *= half
        errv[j] = abs(resk[j] - errv[j] * half)


def _adapt_py(kind, prm, pts, nb, nv, vals, out):
    """Adaptive Gauss-Kronrod over the break points pts[:nb] (QUADPACK qag style):
    bisect the interval with the largest |K15 - G7| until the sum is below
    _QUAD_RTOL times the integral of |v| (running totals kept incrementally)."""
    cap = _QUAD_MAX_INTERVALS
    ia = np.empty(cap)
    ib = np.empty(cap)
    ires = np.empty((cap, nv))
    ierr = np.empty(cap)
    resk = np.empty(nv)
    errv = np.empty(nv)
    n = 0
    etot = 0.0
    for i in range(nb - 1):
        _gk15(kind, prm, pts[i], pts[i + 1], nv, vals, resk, errv)
        ia[n] = pts[i]
        ib[n] = pts[i + 1]
        ires[n, :] = resk
        ierr[n] = errv.max()
        etot += ierr[n]
        n += 1
    while n < cap:
        scale = 0.0
        for j in range(nv):
            t = 0.0
            for i in range(n):
                t += abs(ires[i, j])
            scale = max(scale, t)
        if etot <= _QUAD_RTOL * scale:
            break
        worst = 0
        for i in range(1, n):
            if ierr[i] > ierr[worst]:
                worst = i
        a, b = ia[worst], ib[worst]
        mid = 0.5 * (a + b)
        if not (a < mid < b):
            break
        etot -= ierr[worst]
        _gk15(kind, prm, a, mid, nv, vals, resk, errv)
        ib[worst] = mid
        ires[worst, :] = resk
        ierr[worst] = errv.max()
        etot += ierr[worst]
        _gk15(kind, prm, mid, b, nv, vals, resk, errv)
        ia[n] = mid
        ib[n] = b
        ires[n, :] = resk
        ierr[n] = errv.max()
        etot += ierr[n]
        n += 1
    for j in range(nv):
        out[j] = 0.0
        for i in range(n):
            out[j] += ires[i, j]


def _log_integral_py(kind, prm, h, nv, out):
    """log-scale and value of I = int_h^inf exp(f(x)) v(x) dx for log-concave exp(f).

    prm[0] and prm[1] are written here: the log scale fm and the mode, so that the
    integrand may centre its values on the mode.

    ``_inner(kind, prm, x, vals) -> (f, f')`` fills ``vals[:nv]`` with v(x).  Returns fm and
    writes out[:nv] = I * exp(-fm), fm being (close to) the maximum of f on [h, inf).
    """
    vals = np.empty(nv)
    f_h, g_h = _inner(kind, prm, h, vals)
    if g_h <= 0.0:
        m, fm, gm = h, f_h, g_h
        # curvature at the boundary, for the first break point
        eps = 1e-4 / (1.0 - g_h)
        _, g2 = _inner(kind, prm, h + eps, vals)
        kappa = max(1.0, (g_h - g2) / eps)
    else:
        # f'' <= -1 puts the mode in (h, h + f'(h)]
        lo, glo = h, g_h
        hi = h + g_h
        _, ghi = _inner(kind, prm, hi, vals)
        side = 0
        x, fx, gx = hi, 0.0, ghi
        for _ in range(100):
            if hi - lo <= 1e-10 * (1.0 + abs(lo)) or ghi == glo:
                break
            x = (lo * ghi - hi * glo) / (ghi - glo)
            if not (lo < x < hi):
                x = 0.5 * (lo + hi)
            fx, gx = _inner(kind, prm, x, vals)
            if gx > 0.0:
                lo, glo = x, gx
                if side == 1:
                    ghi *= 0.5  # Illinois step
                side = 1
            else:
                hi, ghi = x, gx
                if side == -1:
                    glo *= 0.5
                side = -1
            if abs(gx) < 1e-12:
                break
        fm, _ = _inner(kind, prm, x, vals)
        m, gm = x, 0.0
        kappa = max(1.0, (glo - ghi) / (hi - lo)) if hi > lo else 1.0
    prm[0] = fm
    prm[1] = m
    # break points: the mode, then about 1 and 4 peak widths on each side
    gg = -gm if gm < 0.0 else 0.0
    width = 1.0 / (gg + math.sqrt(kappa))
    t_right = 2.0 * _LOG_DROP / (math.sqrt(gg * gg + 2.0 * _LOG_DROP) + gg)
    nb = 0
    pts = np.empty(8)
    left = max(h, m - math.sqrt(2.0 * _LOG_DROP))
    if left < m:
        pts[nb] = left
        nb += 1
        if m - 4.0 * width > left:
            pts[nb] = m - 4.0 * width
            nb += 1
        if m - width > left:
            pts[nb] = m - width
            nb += 1
    pts[nb] = m
    nb += 1
    for mult in (1.0, 4.0):
        if mult * width < t_right:
            pts[nb] = m + mult * width
            nb += 1
    pts[nb] = m + t_right
    nb += 1
    _adapt(kind, prm, pts, nb, nv, vals, out)
    return fm


@jit
def _inner_bvn(prm, x, vals):
    """z1 = x outer, z2 >= h2 inner: prm = [fm, mode, h2, r, s]."""
    h2, r, s = prm[2], prm[3], prm[4]
    c = (h2 - r * x) / s
    vals[0] = 1.0
    return log_npdf(x) + log_q(c), -x + (r / s) * inv_mills(c)


@jit
def _inner_bvn_moments(prm, x, vals):
    """As _inner_bvn, with the conditional moments centred at the mode m1 and at
    m2 = E[z2 | z1 = m1, z2 >= h2] (so the covariance suffers no cancellation)."""
    h2, r, s, m1 = prm[2], prm[3], prm[4], prm[1]
    c = (h2 - r * x) / s
    e1, v1 = trunc1_moments(c)
    m2 = r * m1 + s * inv_mills((h2 - r * m1) / s)
    mu2 = r * x + s * e1 - m2
    d1 = x - m1
    vals[0] = 1.0
    vals[1] = d1
    vals[2] = d1 * d1
    vals[3] = mu2
    vals[4] = d1 * mu2
    vals[5] = mu2 * mu2 + s * s * v1
    return log_npdf(x) + log_q(c), -x + (r / s) * e1


@jit
def _cond_bound(b, rab, rla, rlb, ra_b_sq):
    """Standardised bound of z_l given z_a = b[0], z_b = b[1] (lower-CDF form)."""
    det = 1.0 - rab * rab
    ca = (rla - rab * rlb) / det
    cb = (rlb - rab * rla) / det
    mu = ca * b[0] + cb * b[1]
    var = 1.0 - (ca * rla + cb * rlb)
    return (b[2] - mu) / math.sqrt(max(var, 1e-300))


@jit
def _inner_plackett(prm, t, vals):
    """d/dt Pr(z <= b; R(t)) with r12(t) = t r12, r13(t) = t r13 (Plackett 1954):
    returns log|value| and its sign in vals[0].  prm = [fm, mode, b1, b2, b3, r12, r13, r23]."""
    b1, b2, b3, r12, r13, r23 = prm[2], prm[3], prm[4], prm[5], prm[6], prm[7]
    tot = 0.0
    bb = np.empty(3)
    if r12 != 0.0:
        bb[0], bb[1], bb[2] = b1, b2, b3
        c = _cond_bound(bb, t * r12, t * r13, r23, 0.0)
        tot += r12 * math.exp(_log_npdf2(b1, b2, t * r12) + log_ndtr(c))
    if r13 != 0.0:
        bb[0], bb[1], bb[2] = b1, b3, b2
        c = _cond_bound(bb, t * r13, t * r12, r23, 0.0)
        tot += r13 * math.exp(_log_npdf2(b1, b3, t * r13) + log_ndtr(c))
    vals[0] = 1.0 if tot >= 0.0 else -1.0
    return (math.log(abs(tot)) if tot != 0.0 else -math.inf), 0.0


@jit
def _inner(kind, prm, x, vals):
    """Integrands of the bivariate engines: 0 probability, 1 moments, 2 Plackett."""
    if kind == 0:
        return _inner_bvn(prm, x, vals)
    if kind == 1:
        return _inner_bvn_moments(prm, x, vals)
    return _inner_plackett(prm, x, vals)


_gk15 = jit(_gk15_py)
_adapt = jit(_adapt_py)
log_integral = jit(_log_integral_py)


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
    fm = log_integral(0, prm, h1, 1, out)
    return fm + math.log(out[0])


# -------------------------------------------------------------------------- trivariate
@jit
def _inner_tvn(kind, prm, x, vals):
    """z1 = x outer; (z2, z3) | z1 bivariate: prm = [fm, mode, h2, h3, r12, r13, s2, s3, rho, q]."""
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
_gk15_outer = jit_copy(_gk15_py, "_gk15_outer", _inner=_inner_tvn)
_adapt_outer = jit_copy(_adapt_py, "_adapt_outer", _gk15=_gk15_outer)
log_integral_outer = jit_copy(_log_integral_py, "log_integral_outer",
                              _inner=_inner_tvn, _adapt=_adapt_outer)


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
    _adapt(2, prm, pts, 3, 1, vals, out)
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
    fm = log_integral_outer(2, prm, h[o], 1, out)
    return fm + math.log(out[0])


# ------------------------------------------------------------------ small linear algebra
@jit
def symmetrize(C):
    """C <- (C + C') / 2 in place (small dense C)."""
    k = C.shape[0]
    for a in range(k):
        for b in range(a):
            v = 0.5 * (C[a, b] + C[b, a])
            C[a, b] = v
            C[b, a] = v


@jit
def cholesky(A, L):
    """L L' = A for a small dense SPD A; returns False if A is not positive definite."""
    n = A.shape[0]
    for i in range(n):
        for j in range(i + 1):
            s = A[i, j]
            for l in range(j):
                s -= L[i, l] * L[j, l]
            if i == j:
                if not (s > 0.0):
                    return False
                L[i, i] = math.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
        for j in range(i + 1, n):
            L[i, j] = 0.0
    return True


@jit
def chol_solve(L, B):
    """Solve (L L') X = B in place (B is (n, m))."""
    n = L.shape[0]
    for c in range(B.shape[1]):
        for i in range(n):
            s = B[i, c]
            for l in range(i):
                s -= L[i, l] * B[l, c]
            B[i, c] = s / L[i, i]
        for i in range(n - 1, -1, -1):
            s = B[i, c]
            for l in range(i + 1, n):
                s -= L[l, i] * B[l, c]
            B[i, c] = s / L[i, i]


# --------------------------------------------------------------- orthant probabilities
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
    sd = np.empty(n)
    for a in range(n):
        mu = 0.0
        var = 1.0
        for t in range(g):
            mu += R[rest[a], given[t]] * X[t, 0]
            var -= R[rest[a], given[t]] * X[t, a + 1]
        sd[a] = math.sqrt(max(var, 1e-300))
        hc[a] = (h[rest[a]] - mu) / sd[a]
    for a in range(n):
        for b in range(n):
            c = R[rest[a], rest[b]]
            for t in range(g):
                c -= R[rest[a], given[t]] * X[t, b + 1]
            Rc[a, b] = c / (sd[a] * sd[b])
        Rc[a, a] = 1.0


# ------------------------------------------------------------------ moments: k = 1, 2, 3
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
    fm = log_integral(1, prm, h[o], 6, out)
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
    """Tallis (1961) moments, ``algorithms.md`` Sec. 3 matrix form; k <= 3 here."""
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
            v = math.exp(_log_npdf2(h[j], h[q], R[j, q])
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


# ----------------------------------------------------------- moments: k >= 4 (RQMC SOV)
SOBOL_BITS = 30
# points per replicate are at most 2**SOBOL_LOG2_MAX (direction numbers beyond unused)
SOBOL_LOG2_MAX = 20


def sobol_directions(dim: int) -> np.ndarray:
    """Sobol' direction numbers V[j, b] (dim, SOBOL_LOG2_MAX) as SOBOL_BITS-bit integers.

    Read off scipy's unscrambled generator: in its Gray-code order point n is
    x_n = x_(n-1) xor V[ctz(n)], so V[b] = x_(2^b) xor x_(2^b - 1).
    (tests/test_special_orthant.py regenerates scipy's points from them.)
    """
    from scipy.stats import qmc

    V = np.zeros((dim, SOBOL_LOG2_MAX), dtype=np.uint64)
    scale = float(1 << SOBOL_BITS)
    for b in range(SOBOL_LOG2_MAX):
        eng = qmc.Sobol(dim, scramble=False, bits=SOBOL_BITS)
        if b == 0:
            x = eng.random(2)
            V[:, 0] = (x[1] * scale).astype(np.uint64)
        else:
            eng.fast_forward((1 << b) - 1)
            x = eng.random(2)
            V[:, b] = (x[0] * scale).astype(np.uint64) ^ (x[1] * scale).astype(np.uint64)
    return V


@jit
def _parity(x):
    x ^= x >> np.uint64(32)
    x ^= x >> np.uint64(16)
    x ^= x >> np.uint64(8)
    x ^= x >> np.uint64(4)
    x ^= x >> np.uint64(2)
    x ^= x >> np.uint64(1)
    return x & np.uint64(1)


@jit
def sobol_scramble(V, masks, out):
    """Linear matrix scrambling of direction numbers: out[s, j, b] = L_sj V[j, b].

    masks[s, j, i] is row i of the random lower-triangular binary matrix L_sj (digit
    i of a number is its bit SOBOL_BITS - 1 - i), unit diagonal included.
    """
    ns, d, nb = out.shape
    for s in range(ns):
        for j in range(d):
            for b in range(nb):
                v = V[j, b]
                r = np.uint64(0)
                for i in range(SOBOL_BITS):
                    if _parity(masks[s, j, i] & v):
                        r |= np.uint64(1) << np.uint64(SOBOL_BITS - 1 - i)
                out[s, j, b] = r


def scrambled_sobol(dim: int, n_rep: int, rng: np.random.Generator):
    """(direction numbers (n_rep, dim, bits), digital shifts (n_rep, dim)) of n_rep
    independent linear-matrix-scrambled, digitally shifted Sobol' sequences."""
    V = _sobol_cache(dim)
    full = (1 << SOBOL_BITS) - 1
    masks = rng.integers(0, 1 << SOBOL_BITS, size=(n_rep, dim, SOBOL_BITS), dtype=np.uint64)
    for i in range(SOBOL_BITS):
        diag = 1 << (SOBOL_BITS - 1 - i)
        above = full ^ ((1 << (SOBOL_BITS - i)) - 1)  # digits j < i
        masks[:, :, i] = (masks[:, :, i] & np.uint64(above)) | np.uint64(diag)
    out = np.empty((n_rep, dim, SOBOL_LOG2_MAX), dtype=np.uint64)
    sobol_scramble(V, masks, out)
    shifts = rng.integers(0, 1 << SOBOL_BITS, size=(n_rep, dim), dtype=np.uint64)
    return out, shifts


_SOBOL_V: dict[int, np.ndarray] = {}


def _sobol_cache(dim: int) -> np.ndarray:
    for have, V in _SOBOL_V.items():
        if have >= dim:
            return np.ascontiguousarray(V[:dim])
    V = sobol_directions(max(dim, 16))
    _SOBOL_V.clear()
    _SOBOL_V[V.shape[0]] = V
    return np.ascontiguousarray(V[:dim])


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
def moments_qmc(h, R, mean, cov, sv, sd, rel_tol, n_min, n_max, prob_only=False):
    """Randomised-QMC importance sampling of all truncated moments (k >= 2).

    sv, sd: (n_rep, >= k - 1, bits) scrambled Sobol' direction numbers and (n_rep,
    >= k - 1) digital shifts (:func:`scrambled_sobol`), one independent replicate each.  The
    sampler draws w_1..w_{k-1} sequentially truncated (Genz's separation of variables),
    integrates w_k in closed form, and weights each point by prod_i Q(c_i).  Stops when
    the across-shift standard error of alpha (relative), of the mean and of the
    covariance (in units of the untruncated scale, 1 here) are all <= rel_tol, or when
    n_max points per shift are used.  ``prob_only``: alpha alone (the moments are neither
    accumulated nor waited for; mean and cov are left unset).  Returns (log alpha,
    relative s.e. of alpha).
    """
    k = h.shape[0]
    ns = sv.shape[0]
    xs = np.zeros((ns, k), dtype=np.uint64)  # Gray-code state of each replicate
    inv = 1.0 / float(1 << SOBOL_BITS)
    perm = np.empty(k, dtype=np.int64)
    L = np.empty((k, k))
    hh = np.empty(k)
    _gge_order(h, R, perm, L, hh)
    iL = np.empty(k)
    for i in range(k):
        iL[i] = 1.0 / L[i, i]
    q0 = 0.5 * math.erfc(hh[0] * iL[0] * _SQRT1_2)
    ref = np.full(ns, -math.inf)  # per-shift log reference of the weights
    eref = np.zeros(ns)  # exp(ref) and exp(-ref) where representable
    ieref = np.zeros(ns)
    W = np.zeros(ns)
    Wv = np.zeros(ns)
    mu = np.zeros((ns, k))
    M2 = np.zeros((ns, k, k))
    w = np.zeros((ns, k))
    zhat = np.zeros((ns, k))
    pl = np.empty(ns)
    logp = np.empty(ns)
    vs = np.zeros(ns)
    dz = np.zeros(k)
    dz2 = np.zeros(k)
    n_done = 0
    n_target = n_min
    rel_se = math.inf
    while True:
        for n in range(n_done, n_target):
            if n > 0:
                c = 0
                while (n >> c) & 1 == 0:
                    c += 1
                for s in range(ns):
                    for i in range(k - 1):
                        xs[s, i] ^= sv[s, i, c]
            # the shifts' points are independent: computed coordinate by coordinate
            # across all shifts, so the long erfc / inverse-normal chains of different
            # shifts overlap in the CPU (the same operations per shift as one at a time)
            for s in range(ns):
                pl[s] = 1.0  # weight prod_i Q(c_i) kept as (linear part) * exp(log part)
                logp[s] = 0.0
            for i in range(k):
                for s in range(ns):
                    t = 0.0
                    for l in range(i):
                        t += L[i, l] * w[s, l]
                    zhat[s, i] = t  # completed to (L w)_i below
                    c = (hh[i] - t) * iL[i]
                    if i == 0 and c < _QMC_LINEAR_MAX:
                        qc = q0  # the first bound is the same for every point
                        pl[s] *= qc
                        lq = 0.0
                    elif c < _QMC_LINEAR_MAX:
                        qc = 0.5 * math.erfc(c * _SQRT1_2)
                        pl[s] *= qc
                        if pl[s] < 1e-250:
                            logp[s] += math.log(pl[s])
                            pl[s] = 1.0
                        lq = 0.0
                    else:
                        qc = 0.0
                        lq = log_q(c)
                        logp[s] += lq
                    if i < k - 1:
                        u = (float(xs[s, i] ^ sd[s, i]) + 0.5) * inv
                        pu = u * qc
                        if pu > 1e-280:
                            w[s, i] = -ndtri_fast(pu)
                        else:
                            if qc > 0.0:
                                lq = math.log(qc)
                            w[s, i] = -ndtri_exp(math.log(u) + lq)
                    elif qc > 1e-280:
                        # last coordinate in closed form (Rao-Blackwellised); the
                        # direct formulas lose < 1e-12 for c < 30, far below QMC noise
                        lam = math.exp(-0.5 * c * c) / _SQRT_2PI / qc
                        vs[s] = max(1.0 + c * lam - lam * lam, 0.0)
                        w[s, i] = lam
                    else:
                        e, vs[s] = trunc1_moments(c)
                        w[s, i] = e
            for s in range(ns):
                # weight relative to the shift's reference exp(ref[s]); the common case
                # (no log part, representable reference) needs neither log nor exp
                pls = pl[s]
                lps = logp[s]
                if lps == 0.0 and pls > 0.0 and ref[s] > -700.0 and pls <= eref[s]:
                    wt = pls * ieref[s]
                else:
                    lps += math.log(pls) if pls > 0.0 else -math.inf
                    if lps == -math.inf:
                        continue
                    # rescale the running sums when a weight exceeds the reference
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
                    wt = math.exp(lps - ref[s])
                if prob_only:
                    W[s] += wt
                    continue
                # zhat = L w (conditional mean given w_1..w_{k-1})
                zs = zhat[s]
                for a in range(k):
                    zs[a] += L[a, a] * w[s, a]
                # West's weighted incremental mean / scatter
                Wn = W[s] + wt
                f = wt / Wn
                mus = mu[s]
                M2s = M2[s]
                for a in range(k):
                    dz[a] = zs[a] - mus[a]
                    mus[a] += dz[a] * f
                for a in range(k):
                    dz2[a] = zs[a] - mus[a]
                for a in range(k):  # lower triangle only; mirrored once per batch
                    wa = wt * dz[a]
                    for b in range(a + 1):
                        M2s[a, b] += wa * dz2[b]
                W[s] = Wn
                Wv[s] += wt * vs[s]
        n_done = n_target
        for s in range(ns):
            for a in range(k):
                for b in range(a):
                    M2[s, b, a] = M2[s, a, b]
        # per-shift estimates and their spread
        lmax = ref.max()
        if lmax == -math.inf:
            break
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
        rel_se = worst
        if worst <= rel_tol or n_target >= n_max:
            break
        n_target = min(2 * n_target, n_max)
    # pool the shifts (Chan et al.'s merge of weighted means and scatters)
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
        return -math.inf, math.inf
    for a in range(k):
        mean[perm[a]] = mt[a]
    for a in range(k):
        for b in range(k):
            cov[perm[a], perm[b]] = (St[a, b] + Wvt * L[a, k - 1] * L[b, k - 1]) / Wt
    return lmax + math.log(Wt / (ns * n_done)), rel_se
