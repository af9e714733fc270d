"""The feedback update of KTD+FB (Alg. 2, Sec. 3-4 of Hong et al. 2016).

A trainer says *good* or *bad* about the action a taken in state s.  With
y = D_a Phi_s w (the M - 1 differences Q(s, a) - Q(s, b), b != a), "a is optimal" is
the orthant {y >= 0} and alpha = Pr(y >= 0) under the current posterior.  The
trainer's accuracy is (rho_tp, rho_tn): Pr(good | a optimal) = rho_tp,
Pr(bad | a not optimal) = rho_tn (the paper prints rho_TF for rho_TP: a typo).

The likelihood of the label is w_in on the orthant and w_out off it, with
(w_in, w_out) = (rho_tp, 1 - rho_tn) for good and (1 - rho_tp, rho_tn) for bad.  The
posterior of y is then a two-piece mixture, moment-matched to one Gaussian
(``docs/algorithms.md`` Sec. 3 "signed mixture", written here with positive weights only):

* w_in >= w_out: N(m, S) with weight w_out plus the orthant-truncated part with
  weight (w_in - w_out) alpha;
* w_in < w_out: the orthant part with weight w_in alpha plus the complement part
  with weight w_out (1 - alpha): by the disjoint decomposition (``complement_moments``,
  never a subtraction), except for M - 1 >= 4 with alpha <= 1/2, where it comes from the
  orthant moments by the mixture identity (errors times alpha / (1 - alpha) <= 1,
  checked positive definite; k times cheaper).

Z = w_out + (w_in - w_out) alpha is the evidence (the eta of Sec. 4, used by the
unknown-accuracy filter).  The moments of y go back to w exactly through
y = A w, A = D_a Phi_s (``tmvn.plane_truncated_moments``' formulas):
E[w] = mu + G (E[y] - A mu), Cov[w] = Sigma + G (Cov[y] - S) G', G = Sigma A' S^-1.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from . import tmvn
from .feedback_kernels import fused_feedback, mixture_kernel
from .ktd import check_moments

__all__ = ["difference_matrix", "label_weights", "feedback_update", "feedback_y_posterior"]


def difference_matrix(n_actions: int, action: int) -> np.ndarray:
    """D_a, (M - 1, M): row b is e_a - e_b for each b != a (``docs/algorithms.md`` Sec. 1)."""
    if n_actions < 2:
        raise ValueError(f"n_actions must be >= 2, got {n_actions}")
    if not 0 <= action < n_actions:
        raise ValueError(f"action must be in [0, {n_actions}), got {action}")
    D = -np.eye(n_actions)[[b for b in range(n_actions) if b != action]]
    D[:, action] = 1.0
    return D


def check_rho(rho_tp, rho_tn):
    for name, v in (("rho_tp", rho_tp), ("rho_tn", rho_tn)):
        if isinstance(v, (bool, np.bool_)) or not (isinstance(v, (int, float, np.integer, np.floating))
                                                   and 0.0 <= v <= 1.0):
            raise ValueError(f"{name} must be a number in [0, 1], got {v!r}"[:200])
    return float(rho_tp), float(rho_tn)


def label_weights(good: bool, rho_tp: float, rho_tn: float) -> tuple[float, float]:
    """(w_in, w_out): likelihood of the label on / off the orthant {a optimal}."""
    if good:
        return rho_tp, 1.0 - rho_tn
    return 1.0 - rho_tp, rho_tn


def feedback_y_posterior(m, S, good, rho_tp, rho_tn, *, rng=None):
    """Moment-matched posterior of y ~ N(m, S) given the label: (E[y], Cov[y], log Z).

    m (k,), S (k, k) symmetric positive definite, or batches m (n, k), S (n, k, k) with
    per-item rho arrays (the unknown-accuracy grid).  Returns arrays of the input's
    batch shape.  Internal inputs are trusted (``feedback_update`` checks its own).
    """
    m = np.asarray(m, float)
    S = np.asarray(S, float)
    batched = m.ndim == 2
    k = m.shape[-1]
    mb = np.ascontiguousarray(m.reshape(-1, k))
    Sb = np.ascontiguousarray(S.reshape(-1, k, k))
    n = mb.shape[0]
    rtp = np.broadcast_to(np.asarray(rho_tp, float), (n,))
    rtn = np.broadcast_to(np.asarray(rho_tn, float), (n,))
    w_in = np.ascontiguousarray(np.where(good, rtp, 1.0 - rtp))
    w_out = np.ascontiguousarray(np.where(good, 1.0 - rtn, rtn))
    sob_v, sob_s = tmvn.qmc_points(k, rng)
    Ey = np.empty((n, k))
    Cy = np.empty((n, k, k))
    logZ = np.empty(n)
    bad = mixture_kernel(mb, Sb, w_in, w_out, sob_v, sob_s, tmvn.DEFAULT_QMC_RTOL,
                         tmvn.DEFAULT_QMC_MAX_POINTS, Ey, Cy, logZ)
    if bad >= 0:
        raise ValueError("the label has zero probability under rho_tp, rho_tn "
                         f"(good={bool(good)}, rho_tp={rtp[bad]}, rho_tn={rtn[bad]})")
    if batched:
        return Ey, Cy, logZ
    return Ey[0], Cy[0], float(logZ[0])


def feedback_update(mu, Sigma, Phi_s, action, good, rho_tp, rho_tn, *, rng=None):
    """Alg. 2: the posterior of w after the label ``good`` about ``action`` in state s.

    Parameters
    ----------
    mu : (d,);  Sigma : (d, d) symmetric positive definite
    Phi_s : (M, d) features of every action in s (M >= 2)
    action : int in [0, M);  good : bool
    rho_tp, rho_tn : trainer accuracy in [0, 1] (rho < 0.5: an adversarial trainer)
    rng : randomises the quasi-Monte Carlo engine when M - 1 >= 4 (None: fixed seed)

    The algebra is the agents' compiled step (:func:`ktdfb.maths.feedback_kernels.fused_feedback`)
    with no reward part: one implementation for both, here on a full matrix.

    Returns
    -------
    (mu, Sigma, log_evidence): new arrays and log Z (``docs/algorithms.md`` Sec. 3).
    With w_in = w_out (e.g. rho_tp = rho_tn = 0.5) the label carries no information
    and (mu, Sigma) are returned unchanged (copies), log Z = log w_out.
    """
    mu, Sigma = check_moments(mu, Sigma, definite=True)
    Phi_s = np.asarray(Phi_s, dtype=float)
    if Phi_s.ndim != 2 or Phi_s.shape[1] != mu.size or Phi_s.shape[0] < 2:
        raise ValueError(f"Phi_s must have shape (M, {mu.size}) with M >= 2, got {Phi_s.shape}")
    if not np.isfinite(Phi_s).all():
        raise ValueError("Phi_s must be finite")
    M = Phi_s.shape[0]
    if isinstance(action, bool) or not isinstance(action, (int, np.integer)) or not 0 <= action < M:
        raise ValueError(f"action must be an int in [0, {M}), got {action!r}")
    if not isinstance(good, (bool, np.bool_)):
        raise ValueError(f"good must be a bool, got {good!r}")
    rho_tp, rho_tn = check_rho(rho_tp, rho_tn)
    w_in, w_out = label_weights(bool(good), rho_tp, rho_tn)
    if w_in == w_out:
        if w_in == 0.0:
            raise ValueError("the label has zero probability under rho_tp, rho_tn")
        return mu.copy(), Sigma.copy(), math.log(w_out)
    # Cs = Sigma Phi_s', the one product with Sigma, serves the check and the kernel below.
    # S = D_a Phi_s Sigma Phi_s' D_a' must be positive definite (checked here, so that the
    # kernel never needs the agents' jitter)
    Sigma = np.ascontiguousarray(Sigma)
    Cs = np.asfortranarray(Sigma @ Phi_s.T)
    D = difference_matrix(M, int(action))
    S = D @ (Phi_s @ Cs) @ D.T
    try:
        scipy.linalg.cho_factor(0.5 * (S + S.T), lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        if np.linalg.matrix_rank(D @ Phi_s) < M - 1:
            raise ValueError("D_a Phi_s Sigma Phi_s' D_a' is singular: the features of the actions "
                             "must be linearly independent (Phi_s of full row rank)") from None
        raise ValueError("Sigma must be positive definite: D_a Phi_s Sigma Phi_s' D_a' is not (Sigma is "
                         "indefinite or singular along the action differences)") from None
    # the agents' compiled step with no reward part (Ph = 0, s = 1, Sigma_bar = Sigma): the
    # mixture moments of y, G = Sigma A' S^-1, mu + G (E[y] - m) and the factors W = [0, G],
    # U = [0, G (Cov[y] - S)] of Sigma + (U W' + W U') / 2
    d, k = mu.size, M - 1
    W, U, Z = (np.empty((d, k + 1), order="F") for _ in range(3))
    mu2, zero = np.empty(d), np.zeros(d)
    sob_v, sob_s = tmvn.qmc_points(k, rng)
    st, logZ, _ = fused_feedback(Cs, np.ascontiguousarray(Phi_s), int(action), zero,
                                 zero, 1.0, mu, 1.0, 0.0, Sigma, w_in, w_out, sob_v, sob_s, tmvn.DEFAULT_QMC_RTOL,
                                 tmvn.DEFAULT_QMC_MAX_POINTS, 0.0, W, U, Z, mu2)
    if st == 1:
        raise ValueError("Sigma must be positive definite: D_a Phi_s Sigma Phi_s' D_a' is not")
    if st == 2:
        raise ValueError("the label has zero probability under rho_tp, rho_tn")
    Sigma_new = Sigma + 0.5 * (U @ W.T + W @ U.T)
    return mu2, 0.5 * (Sigma_new + Sigma_new.T), float(logZ)
