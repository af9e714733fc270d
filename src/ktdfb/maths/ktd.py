"""Kalman temporal difference learning, KTD-SARSA (Alg. 1 of Hong et al. 2016).

Notation (``docs/algorithms.md`` Sec. 1, settled once for the package):

=========  ==========================================  ===========
symbol     meaning                                     shape
=========  ==========================================  ===========
w          Q-function weights, Q(s, a) = phi(s, a)' w  (d,)
mu, Sigma  Gaussian posterior moments of w             (d,), (d, d)
Sigma_w    process (evolution) noise                   see below
sigma_r    reward noise *standard deviation*           scalar
h          phi(s, a) - gamma phi(s', a')               (d,)
gain       Kalman gain (the paper's K in Alg. 1)       (d,)
Phi_s      features of all M actions in state s        (M, d)
=========  ==========================================  ===========

Process noise is not given by the paper; three options (``ProcessNoise``):
none (Sigma_w = 0, the default: KTD is then exact Bayesian linear regression),
``q * I`` (isotropic drift), and forgetting ``Sigma_w = eta * Sigma``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["ProcessNoise", "ktd_terms", "ktd_update", "td_vector"]


@dataclass(frozen=True, slots=True)
class ProcessNoise:
    """Sigma_w of the prediction step.

    kind: ``"none"`` (Sigma_w = 0), ``"isotropic"`` (Sigma_w = value * I) or
    ``"forgetting"`` (Sigma_w = value * Sigma, i.e. Sigma_bar = (1 + value) Sigma).
    """

    kind: str = "none"
    value: float = 0.0

    def __post_init__(self):
        if self.kind not in ("none", "isotropic", "forgetting"):
            raise ValueError(f"ProcessNoise kind must be 'none', 'isotropic' or 'forgetting', got {self.kind!r}")
        if not (math.isfinite(self.value) and self.value >= 0):
            raise ValueError(f"ProcessNoise value must be finite and >= 0, got {self.value}")
        if self.kind == "none" and self.value != 0:
            raise ValueError("ProcessNoise value must be 0 for kind 'none'")

    @classmethod
    def coerce(cls, Sigma_w) -> ProcessNoise:
        """None -> none; a float q -> q * I; a ProcessNoise as is."""
        if Sigma_w is None:
            return cls()
        if isinstance(Sigma_w, ProcessNoise):
            return Sigma_w
        if isinstance(Sigma_w, (int, float, np.integer, np.floating)) and not isinstance(Sigma_w, (bool, np.bool_)):
            if not (math.isfinite(Sigma_w) and Sigma_w >= 0):
                raise ValueError(f"Sigma_w must be finite and >= 0 (q of q * I), got {Sigma_w!r}")
            return cls("isotropic", float(Sigma_w)) if Sigma_w > 0 else cls()
        raise ValueError(f"Sigma_w must be None, a float q (q * I) or a ProcessNoise, got {type(Sigma_w).__name__}")

    @property
    def factors(self) -> tuple[float, float]:
        """(beta, q) with Sigma_bar = beta Sigma + q I: (1, 0) for none, (1, value) for
        isotropic, (1 + value, 0) for forgetting.  The one place the kinds are told apart."""
        if self.kind == "forgetting":
            return 1.0 + self.value, 0.0
        return 1.0, (self.value if self.kind == "isotropic" else 0.0)

    def predict(self, Sigma: np.ndarray) -> np.ndarray:
        """Sigma_bar = Sigma + Sigma_w (a new array)."""
        beta, q = self.factors
        out = beta * Sigma if beta != 1.0 else Sigma.copy()
        if q:
            out[np.diag_indices_from(out)] += q
        return out


def td_vector(phi_sa: np.ndarray, phi_next: np.ndarray | None, gamma: float, terminal: bool) -> np.ndarray:
    """h = phi(s, a) - gamma phi(s', a'); h = phi(s, a) on a terminal transition (no bootstrap)."""
    if terminal or phi_next is None:
        return np.array(phi_sa, dtype=float)
    return np.asarray(phi_sa, float) - gamma * np.asarray(phi_next, float)


def check_moments(mu, Sigma, *, definite=False):
    """mu, Sigma as float arrays, checked in O(d^2) (no factorisation): shapes, finite,
    Sigma symmetric with a diagonal >= 0 (> 0 if ``definite``) and every 2 x 2 principal
    minor >= 0 (|Sigma_ij| <= sqrt(Sigma_ii Sigma_jj)).  These catch a negated, NaN or
    corrupted covariance; an indefinite Sigma that passes them all is possible (it needs
    a 3 x 3 or larger minor), and is not looked for: that takes a Cholesky, O(d^3)."""
    mu = np.asarray(mu, dtype=float)
    Sigma = np.asarray(Sigma, dtype=float)
    if mu.ndim != 1 or mu.size == 0:
        raise ValueError(f"mu must have shape (d,), got {mu.shape}")
    d = mu.size
    if Sigma.shape != (d, d):
        raise ValueError(f"Sigma must have shape ({d}, {d}) to match mu, got {Sigma.shape}")
    if not np.isfinite(mu).all():
        raise ValueError("mu must be finite")
    if not np.isfinite(Sigma).all():
        raise ValueError("Sigma must be finite")
    diag = np.diag(Sigma)
    if (diag <= 0).any() if definite else (diag < 0).any():
        i = int(np.argmin(diag))
        raise ValueError(f"Sigma must be positive {'definite' if definite else 'semi-definite'}: "
                         f"Sigma[{i}, {i}] = {diag[i]!r}")
    scale = float(diag.max())
    if np.abs(Sigma - Sigma.T).max() > 1e-9 * scale:
        raise ValueError("Sigma must be symmetric")
    root = np.sqrt(diag)
    if (np.abs(Sigma) > np.outer(root, root) * (1 + 1e-9) + 1e-12 * scale).any():
        i, j = np.unravel_index(np.argmax(np.abs(Sigma) - np.outer(root, root)), Sigma.shape)
        raise ValueError(f"Sigma must be positive semi-definite: |Sigma[{i}, {j}]| > "
                         f"sqrt(Sigma[{i}, {i}] Sigma[{j}, {j}])")
    return mu, Sigma


def ktd_terms(mu, Sh, noise: ProcessNoise, h, r, sigma_r):
    """Alg. 1's algebra from Sigma h = ``Sh``, without reading Sigma: (beta, q, mu1, Ph, s)
    with Sigma_bar = beta Sigma + q I (:attr:`ProcessNoise.factors`), Ph = Sigma_bar h,
    s = sigma_r^2 + h' Ph and mu1 = mu + Ph (r - h' mu) / s; the new covariance is then
    Sigma_bar - Ph Ph' / s, formed by the caller in its own storage.

    One posterior (mu, Sh (d,)) or a grid of them (mu, Sh (n, d); mu1, Ph (n, d), s (n,)).
    The one implementation of the step: :func:`ktd_update` (full matrices) and the agents
    (a stored triangle, and a grid of posteriors) both call it.  Inputs are trusted."""
    beta, q = noise.factors
    # P = Sigma_bar h;  s = sigma_r^2 + h' P;  gain = P / s
    Ph = beta * Sh + q * h
    s = sigma_r**2 + Ph @ h
    innov = (r - mu @ h) / s
    mu1 = mu + Ph * (innov[:, None] if np.ndim(innov) else innov)
    return beta, q, mu1, Ph, s


def ktd_update(mu, Sigma, h, r, sigma_r, Sigma_w=None):
    """One KTD step (Alg. 1): the posterior of w after observing r = h' w + noise.

    predict:  Sigma_bar = Sigma + Sigma_w
    innovation s = sigma_r^2 + h' Sigma_bar h
    gain = Sigma_bar h / s
    mu    <- mu + gain (r - h' mu)
    Sigma <- Sigma_bar - gain (Sigma_bar h)'   (symmetrised)

    The algebra is :func:`ktd_terms`, the routine the agents' fast path calls on its stored
    triangle; here Sigma is a full matrix.

    Parameters
    ----------
    mu : (d,);  Sigma : (d, d) symmetric PSD (checked cheaply: ``check_moments``);
    h : (d,) (see :func:`td_vector`)
    r : float reward;  sigma_r : float > 0 reward noise standard deviation
    Sigma_w : None, float q >= 0 (q * I) or :class:`ProcessNoise`

    Returns
    -------
    (mu, Sigma): new arrays; the inputs are not modified.
    """
    mu, Sigma = check_moments(mu, Sigma)
    h = np.asarray(h, dtype=float)
    if h.shape != mu.shape:
        raise ValueError(f"h must have shape {mu.shape} to match mu, got {h.shape}")
    if not np.isfinite(h).all():
        raise ValueError("h must be finite")
    if not np.isfinite(r):
        raise ValueError(f"r must be finite, got {r}")
    if not (np.isfinite(sigma_r) and sigma_r > 0):
        raise ValueError(f"sigma_r must be finite and > 0, got {sigma_r}")
    noise = ProcessNoise.coerce(Sigma_w)
    with np.errstate(over="ignore", invalid="ignore"):   # an overflow is reported below
        _, _, mu_new, Ph, s = ktd_terms(mu, Sigma @ h, noise, h, r, sigma_r)
        # Sigma = Sigma_bar - Ph Ph' / s  (symmetric rank-1 downdate)
        Sigma_new = noise.predict(Sigma) - np.outer(Ph, Ph / s)
        Sigma_new = 0.5 * (Sigma_new + Sigma_new.T)
    if not (np.isfinite(mu_new).all() and np.isfinite(Sigma_new).all()):
        # a Sigma near the largest double overflows in h' Sigma h or the outer product
        raise FloatingPointError("the KTD update overflowed (Sigma or h too large for double precision): "
                                 f"max |Sigma| = {np.abs(Sigma).max():.3g}")
    return mu_new, Sigma_new
