"""`make demo`: the truncated-MVN moments engine on embedded defaults.

Shows, for the feedback problem of a 3-action domain (k = 2) and of the octopus arm
(k = 7), the probability that the chosen action is optimal and the moments of the
posterior restricted to "this action is optimal", checked against Monte Carlo.
(The experiment runner replaces this with the quick Table 2 reproduction.)
"""

from __future__ import annotations

import time

import numpy as np

from . import tmvn


def _show(name: str, mean, cov, lower, n_mc: int, seed: int) -> None:
    t = time.perf_counter()
    m = tmvn.truncated_moments(mean, cov, lower)
    dt = time.perf_counter() - t
    x = np.random.default_rng(seed).multivariate_normal(mean, cov, size=n_mc)
    keep = (x >= lower).all(axis=1)
    print(f"\n{name}: k = {len(mean)}, one call {dt * 1e3:.2f} ms")
    print(f"  Pr(y >= 0)   ours {m.prob:.6f}   Monte Carlo {keep.mean():.6f} (n = {n_mc})")
    print(f"  E[y | y>=0]  ours {np.array2string(m.mean, precision=4)}")
    print(f"               MC   {np.array2string(x[keep].mean(axis=0), precision=4)}")
    c = tmvn.complement_moments(mean, cov, lower)
    print(f"  complement   prob {c.prob:.6f} (sum with the orthant: {m.prob + c.prob:.15f})")


def main() -> None:
    print("ktdfb demo: truncated multivariate normal moments (ktdfb.tmvn)")
    rng = np.random.default_rng(0)
    # y = D_a Phi_s w: differences Q(s, a) - Q(s, b) for the two other actions
    _show("pendulum-like feedback (M = 3)", np.array([0.4, -0.1]),
          np.array([[1.0, 0.5], [0.5, 0.8]]), np.zeros(2), 400_000, 1)
    G = rng.normal(size=(7, 9))
    _show("octopus-like feedback (M = 8)", rng.normal(size=7) * 0.3,
          G @ G.T / 9 + 0.2 * np.eye(7), np.zeros(7), 400_000, 2)
    m = tmvn.truncated_moments([0.0, 0.0], [[1.0, -0.5], [-0.5, 1.0]], [12.0, 12.0])
    print(f"\ndeep tail (a trainer contradicting a confident posterior): "
          f"log Pr = {m.log_prob:.6f}, E = {np.array2string(m.mean, precision=6)}")


if __name__ == "__main__":
    main()
