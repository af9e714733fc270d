"""Log-space 1-D integration of log-concave functions, and the bivariate integrands.

The integrals are of exp(f) with f'' <= -1 (a standard normal density times a
log-concave factor, Prekopa); that bound gives a guaranteed truncation of the range and a
one-step bracket of the mode.  Adaptive Gauss-Kronrod 7/15 (QUADPACK's qag) over break
points placed at the mode and about 1 and 4 peak widths on each side.

An integrand is chosen by a code (:data:`BVN_PROBABILITY`, :data:`BVN_MOMENTS`,
:data:`PLACKETT`) so that one compiled integrator serves all three; the trivariate
engine builds a second copy around its own integrand (``_exact``).
"""

from __future__ import annotations

import math

import numpy as np

from .._special import inv_mills, log_ndtr, log_npdf, log_q, trunc1_moments
from .._small_linalg import copy_vector
from ..compiled import jit

__all__ = ["BVN_MOMENTS", "BVN_PROBABILITY", "PLACKETT", "TRIVARIATE", "adapt", "adapt_py", "gk15_py", "integrand",
           "log_integral", "log_integral_py", "log_npdf2"]

_LOG_2PI = math.log(2.0 * math.pi)

# integrand codes of integrand
BVN_PROBABILITY = 0   # Pr(z2 >= h2 | z1 = x): the bivariate probability
BVN_MOMENTS = 1       # the same with the conditional moments of (z1, z2)
PLACKETT = 2          # d/dt of the trivariate probability along Plackett's path
TRIVARIATE = 3        # the outer trivariate integrand (``_exact``'s copy of the integrator)

# Gauss-Kronrod 7/15 rule on [-1, 1] (QUADPACK's qk15 constants; checked by
# tests/test_special_orthant.py: exact for polynomials of degree 22 and 13).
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

# Log-integrand drop at which a 1-D integral is truncated (e**-75 ~ 3e-33 of the peak).
_LOG_DROP = 75.0

# |K15 - G7| target: K15's own error is orders of magnitude below it
_QUAD_RTOL = 1e-11

_QUAD_MAX_INTERVALS = 64


@jit
def log_npdf2(x, y, r):
    """log of the standard bivariate normal density with correlation r."""
    om = (1.0 - r) * (1.0 + r)
    return -_LOG_2PI - 0.5 * math.log(om) - (x * x - 2.0 * r * x * y + y * y) / (2.0 * om)


def gk15_py(kind, prm, a, b, nv, vals, resk, errv):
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
            f, _ = integrand(kind, prm, x, vals)
            e = math.exp(f - fm)
            for j in range(nv):
                val = e * vals[j]
                resk[j] += _WGK[i] * val
                if i % 2 == 1:  # odd Kronrod indices are the 7 Gauss nodes
                    errv[j] += _WG7[i // 2] * val
    for j in range(nv):
        resk[j] *= half
        errv[j] = abs(resk[j] - errv[j] * half)

def adapt_py(kind, prm, pts, nb, nv, vals, out):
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
        gk15(kind, prm, pts[i], pts[i + 1], nv, vals, resk, errv)
        ia[n] = pts[i]
        ib[n] = pts[i + 1]
        copy_vector(ires[n], resk)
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
        gk15(kind, prm, a, mid, nv, vals, resk, errv)
        ib[worst] = mid
        copy_vector(ires[worst], resk)
        ierr[worst] = errv.max()
        etot += ierr[worst]
        gk15(kind, prm, mid, b, nv, vals, resk, errv)
        ia[n] = mid
        ib[n] = b
        copy_vector(ires[n], resk)
        ierr[n] = errv.max()
        etot += ierr[n]
        n += 1
    for j in range(nv):
        out[j] = 0.0
        for i in range(n):
            out[j] += ires[i, j]

def log_integral_py(kind, prm, h, nv, out):
    """log-scale and value of I = int_h^inf exp(f(x)) v(x) dx for log-concave exp(f).

    prm[0] and prm[1] are written here: the log scale fm and the mode, so that the
    integrand may centre its values on the mode.

    ``integrand(kind, prm, x, vals) -> (f, f')`` fills ``vals[:nv]`` with v(x).  Returns fm and
    writes out[:nv] = I * exp(-fm), fm being (close to) the maximum of f on [h, inf).
    """
    vals = np.empty(nv)
    f_h, g_h = integrand(kind, prm, h, vals)
    if g_h <= 0.0:
        m, fm, gm = h, f_h, g_h
        # curvature at the boundary, for the first break point
        eps = 1e-4 / (1.0 - g_h)
        _, g2 = integrand(kind, prm, h + eps, vals)
        kappa = max(1.0, (g_h - g2) / eps)
    else:
        # f'' <= -1 puts the mode in (h, h + f'(h)]
        lo, glo = h, g_h
        hi = h + g_h
        _, ghi = integrand(kind, prm, hi, vals)
        side = 0
        x, fx, gx = hi, 0.0, ghi
        for _ in range(100):
            if hi - lo <= 1e-10 * (1.0 + abs(lo)) or ghi == glo:
                break
            x = (lo * ghi - hi * glo) / (ghi - glo)
            if not (lo < x < hi):
                x = 0.5 * (lo + hi)
            fx, gx = integrand(kind, prm, x, vals)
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
        fm, _ = integrand(kind, prm, x, vals)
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
    adapt(kind, prm, pts, nb, nv, vals, out)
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
        tot += r12 * math.exp(log_npdf2(b1, b2, t * r12) + log_ndtr(c))
    if r13 != 0.0:
        bb[0], bb[1], bb[2] = b1, b3, b2
        c = _cond_bound(bb, t * r13, t * r12, r23, 0.0)
        tot += r13 * math.exp(log_npdf2(b1, b3, t * r13) + log_ndtr(c))
    vals[0] = 1.0 if tot >= 0.0 else -1.0
    return (math.log(abs(tot)) if tot != 0.0 else -math.inf), 0.0

@jit
def integrand(kind, prm, x, vals):
    """The integrand of code ``kind``: BVN_PROBABILITY, BVN_MOMENTS or PLACKETT."""
    if kind == BVN_PROBABILITY:
        return _inner_bvn(prm, x, vals)
    if kind == BVN_MOMENTS:
        return _inner_bvn_moments(prm, x, vals)
    return _inner_plackett(prm, x, vals)

gk15 = jit(gk15_py)

adapt = jit(adapt_py)

log_integral = jit(log_integral_py)
