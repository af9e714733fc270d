"""Action selection from the Gaussian posterior of the Q-values (Sec. 5, ``docs/algorithms.md`` Sec. 7).

In state s the posterior of q = Phi_s w is N(q_mean, q_cov) with q_mean = Phi_s mu and
q_cov = Phi_s Sigma Phi_s'.  All rules break ties uniformly at random with ``rng``.

* UCB (the paper's rule): argmax_a q_mean_a + ucb_c sqrt(q_cov_aa), ucb_c = 2.
* Thompson sampling: draw q from N(q_mean, q_cov) and act greedily.
* Myopic VPI (Dearden et al. 1998) with Gaussian marginals: argmax_a q_mean_a + VPI_a.
"""

from __future__ import annotations

import numpy as np
from scipy.special import ndtr

__all__ = ["EXPLORATION_RULES", "argmax_random", "ucb", "thompson", "vpi"]


def argmax_random(values: np.ndarray, rng: np.random.Generator) -> int:
    """Index of the maximum, ties broken uniformly at random."""
    best = np.flatnonzero(values == values.max())
    return int(best[0]) if best.size == 1 else int(rng.choice(best))


def ucb(q_mean, q_cov, rng, ucb_c: float = 2.0) -> int:
    """argmax_a q_mean_a + ucb_c * sqrt(q_cov_aa)."""
    sd = np.sqrt(np.maximum(np.diag(q_cov), 0.0))
    return argmax_random(q_mean + ucb_c * sd, rng)


def thompson(q_mean, q_cov, rng, ucb_c: float = 2.0) -> int:
    """Greedy action of one draw q ~ N(q_mean, q_cov) (ucb_c unused)."""
    M = q_mean.size
    scale = max(np.abs(np.diag(q_cov)).max(), 1e-300)
    L = np.linalg.cholesky(q_cov + 1e-12 * scale * np.eye(M))
    return argmax_random(q_mean + L @ rng.standard_normal(M), rng)


def vpi(q_mean, q_cov, rng, ucb_c: float = 2.0) -> int:
    """Myopic value of perfect information with Gaussian marginals (ucb_c unused).

    For the best action a1 (second best a2), VPI_a1 = E[(mu_a2 - q_a1)^+]; for every
    other a, VPI_a = E[(q_a - mu_a1)^+]; E[(X - c)^+] = sd (pdf(z) - z Q(z)),
    z = (c - mean) / sd for X ~ N(mean, sd^2).
    """
    sd = np.sqrt(np.maximum(np.diag(q_cov), 1e-300))
    order = np.argsort(-q_mean, kind="stable")
    a1, a2 = order[0], order[1]

    def gain(mean, s, c, upper):
        z = (c - mean) / s if upper else (mean - c) / s
        return s * (np.exp(-0.5 * z * z) / np.sqrt(2 * np.pi) - z * ndtr(-z))

    v = gain(q_mean, sd, q_mean[a1], True)
    v[a1] = gain(q_mean[a1], sd[a1], q_mean[a2], False)
    return argmax_random(q_mean + v, rng)


EXPLORATION_RULES = {"ucb": ucb, "thompson": thompson, "vpi": vpi}
