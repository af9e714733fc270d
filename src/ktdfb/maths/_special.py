"""Scalar special functions of the standard normal, compiled with numba.

Private to :mod:`ktdfb.maths` (the truncated-MVN engine and the feedback kernels): no
input checks, scalars only.  Everything that can underflow is computed in log space
(``docs/algorithms.md`` Sec. 4: never ``1 - ndtr(h)``).

Notation: ``npdf`` is the standard normal density (never called ``phi``, which is
reserved for features), ``ndtr(x) = Pr(z <= x)``, ``Q(x) = Pr(z >= x) = ndtr(-x)``,
``inv_mills(c) = npdf(c) / Q(c)`` (the hazard of the standard normal).
"""

from __future__ import annotations

import math
from .compiled import jit

__all__: list[str] = []  # private module

_SQRT1_2 = 0.7071067811865476
_LOG_SQRT_2PI = 0.9189385332046728  # log(sqrt(2 pi))
_SQRT_2PI = 2.5066282746310002
# Below this argument log(ndtr) uses the asymptotic series (erfc would still be
# representable, but the series is exact to double precision there and cheaper).
_LOG_NDTR_ASYMPTOTIC = -20.0
# Above this argument the truncated-normal variance uses Laplace's continued
# fraction, which has no cancellation (1 + c lam - lam^2 loses ~c**4 ulps: 1e-12 at 5).
_CF_SWITCH = 5.0
# Above this argument the hazard npdf / Q also uses it (npdf and Q underflow near 38).
_CF_HAZARD = 30.0

@jit
def log_npdf(x):
    """log N(x; 0, 1)."""
    return -0.5 * x * x - _LOG_SQRT_2PI


@jit
def ndtr(x):
    """Pr(z <= x), relative accuracy to double precision in the lower tail."""
    return 0.5 * math.erfc(-x * _SQRT1_2)


@jit
def log_ndtr(x):
    """log Pr(z <= x) for any x, in log space (finite down to x = -1e154)."""
    if x != x:
        return x
    if x > -1.0:
        # ndtr(x) is near 1: log1p of the small upper tail keeps relative accuracy
        return math.log1p(-0.5 * math.erfc(x * _SQRT1_2))
    if x > _LOG_NDTR_ASYMPTOTIC:
        return math.log(0.5 * math.erfc(-x * _SQRT1_2))
    if x == -math.inf:
        return -math.inf
    # log ndtr(x) = -x^2/2 - log(-x) - log sqrt(2 pi) + log(1 - 1/x^2 + 3/x^4 - ...)
    t2 = 1.0 / (x * x)
    s = 1.0
    term = 1.0
    for n in range(1, 14):
        term *= -(2.0 * n - 1.0) * t2
        s += term
    return -0.5 * x * x - math.log(-x) - _LOG_SQRT_2PI + math.log(s)


@jit
def log_q(x):
    """log Pr(z >= x)."""
    return log_ndtr(-x)


@jit
def _cf_tail(c):
    """Laplace's continued fraction for c >= _CF_SWITCH.

    Q(c) / npdf(c) = 1 / (c + T),  T = 1 / (c + U),  U = 2 / (c + 3 / (c + ...)).
    Returns (T, U); then inv_mills = c + T and Var[z | z >= c] = T (U - T),
    both free of cancellation.
    """
    # depth for double precision shrinks fast with c (measured: 60 terms at c = 5)
    n = 60 if c < 15.0 else 30
    tail = 0.0
    for j in range(n, 2, -1):
        tail = j / (c + tail)
    u = 2.0 / (c + tail)
    t = 1.0 / (c + u)
    return t, u


@jit
def inv_mills(c):
    """npdf(c) / Q(c): E[z | z >= c] for z ~ N(0, 1)."""
    if c >= _CF_HAZARD:
        t, _ = _cf_tail(c)
        return c + t
    if c > -8.0:
        return math.exp(-0.5 * c * c) / _SQRT_2PI / (0.5 * math.erfc(c * _SQRT1_2))
    # Q(c) ~ 1: the hazard is the density itself
    return math.exp(log_npdf(c) - log_q(c))


@jit
def trunc1_moments(c):
    """(E, Var) of z ~ N(0, 1) truncated to z >= c, stable for any finite c."""
    if c >= _CF_SWITCH:
        t, u = _cf_tail(c)
        return c + t, t * (u - t)
    lam = inv_mills(c)
    v = 1.0 + c * lam - lam * lam
    if v < 0.0:
        v = 0.0
    return lam, v


# Abramowitz & Stegun 26.2.23 (|error| < 4.5e-4): the initial guess for Newton.
_AS_C0, _AS_C1, _AS_C2 = 2.515517, 0.802853, 0.010328
_AS_D1, _AS_D2, _AS_D3 = 1.432788, 0.189269, 0.001308


@jit
def _ndtri_lower(lq):
    """x with log ndtr(x) = lq, for lq <= log(1/2)."""
    t = math.sqrt(-2.0 * lq)
    x = -(t - (_AS_C0 + _AS_C1 * t + _AS_C2 * t * t)
          / (1.0 + _AS_D1 * t + _AS_D2 * t * t + _AS_D3 * t * t * t))
    # Newton on the concave, increasing log ndtr: converges monotonically
    for _ in range(3):
        lx = log_ndtr(x)
        x -= (lx - lq) / math.exp(log_npdf(x) - lx)
    return x


@jit
def ndtri_exp(lp):
    """Inverse of log_ndtr: x with log Pr(z <= x) = lp (lp <= 0)."""
    if lp == -math.inf:
        return -math.inf
    if lp >= 0.0:
        return math.inf
    if lp <= -0.6931471805599453:
        return _ndtri_lower(lp)
    return -_ndtri_lower(math.log(-math.expm1(lp)))


# Acklam's rational approximation of the inverse normal CDF (relative error < 1.15e-9)
_AK_A = (-3.969683028665376e+01, 2.209460984245205e+02, -2.759285104469687e+02,
         1.383577518672690e+02, -3.066479806614716e+01, 2.506628277459239e+00)
_AK_B = (-5.447609879822406e+01, 1.615858368580409e+02, -1.556989798598866e+02,
         6.680131188771972e+01, -1.328068155288572e+01)
_AK_C = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e+00,
         -2.549732539343734e+00, 4.374664141464968e+00, 2.938163982698783e+00)
_AK_D = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e+00,
         3.754408661907416e+00)
_AK_PLOW = 0.02425


@jit
def _acklam_tail(q):
    c, d = _AK_C, _AK_D
    return (((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) / \
        ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1.0)


@jit
def ndtri_fast(p):
    """x with ndtr(x) = p for 0 < p < 1, to 1.15e-9 relative (Acklam's approximation).

    No refinement step: in the quasi-Monte Carlo inverse transform its bias is six
    orders below the sampling error, and the central region needs no log, sqrt, erfc
    or exp (about 5x cheaper than one Newton-refined inverse).
    """
    if p < _AK_PLOW:
        return _acklam_tail(math.sqrt(-2.0 * math.log(p)))
    if p > 1.0 - _AK_PLOW:
        return -_acklam_tail(math.sqrt(-2.0 * math.log1p(-p)))
    a, b = _AK_A, _AK_B
    q = p - 0.5
    r = q * q
    return (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q / \
        (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1.0)
