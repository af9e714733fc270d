"""Truncated multivariate normal moments (Sec. 2.2 of Hong et al. 2016).

The feedback update of KTD+FB (Alg. 2) needs, once per time step, the first two
moments of y ~ N(mean, cov) restricted to the orthant {y >= lower} in k = M - 1
dimensions, and of its complement.  This module computes them to near machine
precision for k <= 2, to ~1e-9 for k = 3 and to a relative standard-error target by
randomised quasi-Monte Carlo for k >= 4 (``docs/tmvn.md`` has the measured table).

Notation (``docs/algorithms.md`` Sec. 1): ``upper_orthant_prob`` is Pr(y >= lower), the
paper's Phi(a) of footnote 3 (never called a CDF); ``lower`` is the bold a of the
paper; coordinates with ``lower = -inf`` are free.

Shapes: a single problem is ``mean (k,)``, ``cov (k, k)``, ``lower (k,)``; a batch
prepends one axis to ``mean`` and ``cov`` (``(n, k)``, ``(n, k, k)``), and ``lower`` is
``(k,)`` (shared) or ``(n, k)``.  Results have the same leading axis.

Accuracy below what an engine can resolve: all engines work in log space, so
``log_prob`` stays finite (and the moments accurate) far below the smallest double
(``prob`` itself is then 0.0).  For k >= 4 the quasi-Monte Carlo estimate carries a
relative standard error; if ``qmc_max_points`` is reached before ``qmc_rtol`` a
:class:`TmvnAccuracyWarning` says so and gives the error reached.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .. import linalg
from .items import (ASYM, BAD_COV, BAD_MEAN, INF_LOWER, NAN_LOWER, NOT_PD, OK, QMC_MIN_POINTS, SYM_RTOL,
                     batch, batch_complement, batch_prob_small)
from ._qmc import N_SHIFTS
from ._sobol import SOBOL_LOG2_MAX, scrambled_sobol

__all__ = [
    "Moments",
    "TmvnAccuracyWarning",
    "upper_orthant_prob",
    "log_upper_orthant_prob",
    "truncated_moments",
    "complement_moments",
    "plane_truncated_moments",
]

#: default seed of the quasi-Monte Carlo shifts when ``rng`` is None (reproducible)
DEFAULT_QMC_SEED = 20160709
#: default relative standard-error target of the k >= 4 engine
DEFAULT_QMC_RTOL = 3e-4
DEFAULT_QMC_MAX_POINTS = 1 << 14


class TmvnAccuracyWarning(UserWarning):
    """The quasi-Monte Carlo engine stopped at its point cap above its error target."""


@dataclass(frozen=True, slots=True)
class Moments:
    """Probability and first two moments of a (truncated) normal.

    Attributes
    ----------
    prob : float or ndarray (n,)
        Probability of the region under the untruncated normal (0.0 on underflow).
    log_prob : float or ndarray (n,)
        Its natural logarithm, finite far below the smallest double.
    mean : ndarray (k,) or (n, k)
    cov : ndarray (k, k) or (n, k, k)
        Symmetric positive semi-definite.
    """

    prob: float | np.ndarray
    log_prob: float | np.ndarray
    mean: np.ndarray
    cov: np.ndarray


# ----------------------------------------------------------------------------- kernels


# ------------------------------------------------------------------------ public layer
def _as_generator(rng) -> np.random.Generator:
    if rng is None:
        return np.random.default_rng(DEFAULT_QMC_SEED)
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, (int, np.integer)):
        return np.random.default_rng(int(rng))
    raise ValueError(f"rng must be None, an int seed or a numpy.random.Generator, got {type(rng).__name__}")


def _check(mean, cov, lower, *, rng, qmc_rtol, qmc_max_points):
    """Coerce and check shapes at the public boundary (values are checked by
    :func:`ktdfb.maths.tmvn.items.validate`, compiled, before anything is computed)."""
    mean = np.asarray(mean, dtype=np.float64)
    cov = np.asarray(cov, dtype=np.float64)
    lower = np.asarray(lower, dtype=np.float64)
    if mean.ndim not in (1, 2) or mean.shape[-1] == 0:
        raise ValueError(f"mean must have shape (k,) or (n, k) with k >= 1, got {mean.shape}")
    batched = mean.ndim == 2
    k = mean.shape[-1]
    want_cov = mean.shape + (k,)
    if cov.shape != want_cov:
        raise ValueError(f"cov must have shape {want_cov} to match mean {mean.shape}, got {cov.shape}")
    if lower.shape != (k,) and not (batched and lower.shape == mean.shape):
        allowed = f"({k},)" + (f" or {mean.shape}" if batched else "")
        raise ValueError(f"lower must have shape {allowed}, got {lower.shape}")
    if not (qmc_rtol > 0):
        raise ValueError(f"qmc_rtol must be > 0, got {qmc_rtol}")
    if not QMC_MIN_POINTS <= int(qmc_max_points) <= 1 << SOBOL_LOG2_MAX:
        raise ValueError(f"qmc_max_points must be in [{QMC_MIN_POINTS}, 2**{SOBOL_LOG2_MAX}], "
                         f"got {qmc_max_points}")
    means = np.ascontiguousarray(mean.reshape(-1, k))
    covs = np.ascontiguousarray(cov.reshape(-1, k, k))
    lowers = np.ascontiguousarray(lower.reshape(-1, k))
    if k < 4 and rng is not None:
        _as_generator(rng)  # still reject a bad rng argument
    return batched, means, covs, lowers, qmc_points(k, rng)


# A kernel call whose problems have at most SMALL_K constraints gets sob_v = sob_s = None:
# numba then compiles the closed forms only, pruning every branch under ``sob_v is not
# None`` (the QMC engine, the trivariate engine and the k >= 4 tail routes of the feedback
# mixture), most of a first run's compile time; the arithmetic is the same either way.
SMALL_K = 2


def qmc_points(k: int, rng):
    """The scrambled Sobol' replicates a k-dimensional kernel call uses: none for k <=
    SMALL_K, dummy ones for k = 3, drawn from ``rng`` for k >= 4 (only then)."""
    if k >= 4:
        return scrambled_sobol(k - 1, N_SHIFTS, _as_generator(rng))
    if k <= SMALL_K:
        return None, None
    return _NO_SOBOL


_NO_SOBOL = (np.zeros((N_SHIFTS, 1, SOBOL_LOG2_MAX), dtype=np.uint64),
             np.zeros((N_SHIFTS, 1), dtype=np.uint64))
_MESSAGES = {
    BAD_MEAN: "mean must be finite (found NaN or inf{where})",
    BAD_COV: "cov must be finite (found NaN or inf{where})",
    NAN_LOWER: "lower must not contain NaN{where}",
    INF_LOWER: "lower must not contain +inf (the region would be empty{where})",
    ASYM: "cov must be symmetric (max |cov - cov.T| = {value:.3g}{where})",
    NOT_PD: "cov must be positive definite{where}: its Cholesky factorisation failed",
}


def _raise(status: int, item: int, value: float, batched: bool, n_lower: int) -> None:
    where = ""
    if batched and (status != NAN_LOWER and status != INF_LOWER or n_lower > 1):
        where = f" in item {item} of the batch"
    msg = _MESSAGES[status].format(value=value, where=where)
    if status == NOT_PD and where:
        msg = msg.replace(f" in item {item} of the batch:", f" (item {item} of the batch):")
    raise ValueError(msg)


def _warn_se(se: np.ndarray, rtol: float) -> None:
    worst = float(np.max(se)) if se.size else 0.0
    if worst > rtol:
        warnings.warn(
            f"truncated-MVN quasi-Monte Carlo stopped at qmc_max_points with relative "
            f"standard error {worst:.2g} > qmc_rtol = {rtol:.2g}; raise qmc_max_points",
            TmvnAccuracyWarning, stacklevel=3)


def _run(kernel, mean, cov, lower, rng, qmc_rtol, qmc_max_points, *, want_moments=True):
    batched, means, covs, lowers, (sob_v, sob_s) = _check(
        mean, cov, lower, rng=rng, qmc_rtol=qmc_rtol, qmc_max_points=qmc_max_points)
    n, k = means.shape
    out_m = np.empty((n, k))
    out_c = np.empty((n, k, k))
    out_lp = np.empty(n)
    out_se = np.zeros(n)
    if not want_moments and k <= SMALL_K:
        kernel = batch_prob_small
    st, item, val = kernel(means, covs, lowers, sob_v, sob_s, float(qmc_rtol), int(qmc_max_points),
                           want_moments, out_m, out_c, out_lp, out_se)
    if st != OK:
        _raise(st, item, val, batched, lowers.shape[0])
    if k >= 4:
        _warn_se(out_se, qmc_rtol)
    return batched, out_lp, out_m, out_c


def _pack(batched, lp, m, c) -> Moments:
    prob = np.exp(lp)
    for a in (lp, prob, m, c):
        a.setflags(write=False)
    if batched:
        return Moments(prob=prob, log_prob=lp, mean=m, cov=c)
    return Moments(prob=float(prob[0]), log_prob=float(lp[0]), mean=m[0], cov=c[0])


def log_upper_orthant_prob(mean, cov, lower, *, rng=None, qmc_rtol=DEFAULT_QMC_RTOL,
                           qmc_max_points=DEFAULT_QMC_MAX_POINTS):
    """log Pr(y >= lower) for y ~ N(mean, cov) (the paper's log Phi(a), footnote 3).

    Parameters
    ----------
    mean : array (k,) or (n, k)
    cov : array (k, k) or (n, k, k), symmetric positive definite
    lower : array (k,) or (n, k); -inf marks a free coordinate, +inf is refused
    rng : None, int or numpy.random.Generator
        Randomises the quasi-Monte Carlo shifts (k >= 4 constrained coordinates only);
        None uses a fixed seed, so results are deterministic by default.
    qmc_rtol, qmc_max_points : k >= 4 only: relative standard-error target and the cap
        on lattice points per shift (8 shifts).

    Returns
    -------
    float, or ndarray (n,) for a batch.
    """
    batched, lp, _, _ = _run(batch, mean, cov, lower, rng, qmc_rtol, qmc_max_points,
                             want_moments=False)
    return lp.copy() if batched else float(lp[0])


def upper_orthant_prob(mean, cov, lower, *, rng=None, qmc_rtol=DEFAULT_QMC_RTOL,
                       qmc_max_points=DEFAULT_QMC_MAX_POINTS):
    """Pr(y >= lower) for y ~ N(mean, cov); see :func:`log_upper_orthant_prob`."""
    lp = log_upper_orthant_prob(mean, cov, lower, rng=rng, qmc_rtol=qmc_rtol,
                                qmc_max_points=qmc_max_points)
    return np.exp(lp) if isinstance(lp, np.ndarray) else math.exp(lp)


def truncated_moments(mean, cov, lower, *, rng=None, qmc_rtol=DEFAULT_QMC_RTOL,
                      qmc_max_points=DEFAULT_QMC_MAX_POINTS) -> Moments:
    """Moments of N(mean, cov) restricted to {y >= lower} (Eq. (3)-(6)).

    Shapes and arguments as :func:`log_upper_orthant_prob`.  Returns a
    :class:`Moments` whose ``prob`` is Pr(y >= lower) and whose ``mean`` / ``cov`` are
    those of the truncated distribution.
    """
    return _pack(*_run(batch, mean, cov, lower, rng, qmc_rtol, qmc_max_points))


def complement_moments(mean, cov, lower, *, rng=None, qmc_rtol=DEFAULT_QMC_RTOL,
                       qmc_max_points=DEFAULT_QMC_MAX_POINTS) -> Moments:
    """Moments of N(mean, cov) restricted to {not all y >= lower}.

    Computed as the disjoint union of the M - 1 orthant pieces
    {y_1 >= l_1, ..., y_(j-1) >= l_(j-1), y_j < l_j} (``docs/algorithms.md`` Sec. 4), every
    term positive, so it stays accurate and PSD when 1 - prob is tiny (never by
    subtracting from the untruncated moments).  If every lower bound of an item is -inf
    its region is empty and has no moments: ValueError.
    """
    free = np.all(np.isneginf(np.asarray(lower, dtype=np.float64)), axis=-1)
    if np.any(free):
        where = "" if np.ndim(free) == 0 else f" (item {int(np.flatnonzero(free)[0])})"
        raise ValueError(f"lower: every bound is -inf{where}, so the complement {{not all y >= lower}} is "
                         "empty and has no moments")
    return _pack(*_run(batch_complement, mean, cov, lower, rng, qmc_rtol, qmc_max_points))


def plane_truncated_moments(mean, cov, A, lower, *, rng=None, qmc_rtol=DEFAULT_QMC_RTOL,
                            qmc_max_points=DEFAULT_QMC_MAX_POINTS) -> Moments:
    """Moments of x ~ N(mean, cov) in d dimensions restricted to {A x >= lower}.

    Exact replacement of the paper's Eq. (7)-(9) (``docs/algorithms.md`` Sec. 3): with
    y = A x, P = cov A', S = A P and G = P S^-1,

        E[x]   = mean + G (E[y] - A mean)
        Cov[x] = cov + G (Cov[y] - S) G'

    O(d^2 k); no d x d inverse and no matrix B.

    Parameters
    ----------
    mean : (d,) or (n, d);  cov : (d, d) or (n, d, d) symmetric positive definite
    A : (k, d) or (n, k, d), full row rank k <= d
    lower : (k,) or (n, k)

    Returns
    -------
    Moments of x (``prob`` = Pr(A x >= lower)).
    """
    mean = np.asarray(mean, dtype=np.float64)
    cov = np.asarray(cov, dtype=np.float64)
    A = np.asarray(A, dtype=np.float64)
    if mean.ndim not in (1, 2) or mean.shape[-1] == 0:
        raise ValueError(f"mean must have shape (d,) or (n, d), got {mean.shape}")
    batched = mean.ndim == 2
    d = mean.shape[-1]
    if cov.shape != mean.shape + (d,):
        raise ValueError(f"cov must have shape {mean.shape + (d,)} to match mean, got {cov.shape}")
    if A.ndim not in (2, 3) or A.shape[-1] != d or (A.ndim == 3 and (not batched or A.shape[0] != mean.shape[0])):
        raise ValueError(f"A must have shape (k, {d})" + (f" or ({mean.shape[0]}, k, {d})" if batched else "")
                         + f", got {A.shape}")
    k = A.shape[-2]
    if not 1 <= k <= d:
        raise ValueError(f"A must have 1 <= k <= d rows, got k = {k}, d = {d}")
    if not np.isfinite(A).all():
        raise ValueError("A must be finite (found NaN or inf)")
    if not np.isfinite(mean).all():
        raise ValueError("mean must be finite (found NaN or inf)")
    means = mean.reshape(-1, d)
    covs = np.ascontiguousarray(cov.reshape(-1, d, d))
    for i in range(covs.shape[0]):
        finite, asym = linalg.is_symmetric_finite(covs[i], SYM_RTOL)
        where = f" in item {i} of the batch" if batched else ""
        if not finite:
            raise ValueError(f"cov must be finite (found NaN or inf{where})")
        if asym:
            raise ValueError(f"cov must be symmetric (max |cov - cov.T| = {asym:.3g}{where})")
    As = np.broadcast_to(A, (means.shape[0], k, d))
    n = means.shape[0]
    lp = np.empty(n)
    m_all = np.empty((n, d))
    c_all = np.empty((n, d, d))  # written in place: no second d x d copy per item
    for i in range(n):
        mu, Sig, Ai = means[i], covs[i], As[i]
        # P = Sigma A';  S = A P
        P = Sig @ Ai.T
        S = Ai @ P
        S = 0.5 * (S + S.T)
        try:
            cS = scipy.linalg.cho_factor(S, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            raise ValueError("A must have full row rank and cov be positive definite "
                             f"(A cov A' is singular{f' for item {i}' if batched else ''})") from None
        if np.any(np.diag(cS[0]) <= np.sqrt(np.finfo(float).eps) * np.sqrt(np.abs(np.diag(S)).max())):
            raise ValueError("A must have full row rank (A cov A' is numerically singular"
                             f"{f' for item {i}' if batched else ''})")
        my = Ai @ mu
        lw = lower if np.ndim(lower) == 1 else np.asarray(lower)[i]
        ym = truncated_moments(my, S, lw, rng=rng, qmc_rtol=qmc_rtol, qmc_max_points=qmc_max_points)
        # G = P S^-1 (Cholesky solve of S G' = P')
        G = np.ascontiguousarray(scipy.linalg.cho_solve(cS, P.T, check_finite=False).T)
        # E[x] = mu + G (E[y] - A mu);  Cov[x] = Sigma + G (Cov[y] - S) G'  (one tiled pass)
        m_all[i] = mu + G @ (ym.mean - my)
        linalg.sym_update(Sig, G @ (ym.cov - S), G, c_all[i])
        lp[i] = ym.log_prob
    return _pack(batched, lp, m_all, c_all)
