"""Per-call cost of ktdfb.maths.tmvn, measured side by side in one run.

Run:  .venv/bin/python benchmarks/tmvn.py   (about a minute; numba compiles on first use)

Prints the median wall time of one `truncated_moments` call for k = 1..7 against the
targets of issue 2, the speed-up of one batched call over a loop of single calls
(36 problems: the unknown-accuracy agent's grid), scipy's `multivariate_normal.cdf`
(probability only) beside ours, and the d = 2656, k = 7 plane truncation with its pieces.
"""

from __future__ import annotations

import warnings

import numpy as np
from _timing import median_time
from scipy.stats import multivariate_normal

from ktdfb.maths import linalg, tmvn

TARGET_US = {2: 50.0, 3: 300.0, 7: 20_000.0}


def problem(k: int, seed: int = 0):
    """A typical feedback problem: correlated differences of Q-values, alpha ~ 0.05-0.3."""
    rng = np.random.default_rng(seed)
    G = rng.normal(size=(k, k + 2))
    cov = G @ G.T / (k + 2) + 0.2 * np.eye(k)
    mean = rng.normal(size=k) * 0.3
    lower = np.zeros(k)
    return mean, cov, lower


def main() -> None:
    warnings.simplefilter("ignore", tmvn.TmvnAccuracyWarning)
    print("truncated_moments, median per call (this machine)")
    print(f"{'k':>2} {'ours':>12} {'target':>10} {'prob':>9}  {'scipy cdf (prob only)':>22}")
    for k in range(1, 8):
        mean, cov, lower = problem(k)
        reps = 200 if k <= 3 else 15
        t = median_time(lambda: tmvn.truncated_moments(mean, cov, lower), reps)
        p = tmvn.upper_orthant_prob(mean, cov, lower)
        # scipy: Pr(y >= lower) = Pr(-y <= -lower), with a fixed rng as docs/algorithms.md advises
        mvn = multivariate_normal(mean=-mean, cov=cov)
        ts = median_time(lambda: mvn.cdf(-lower, rng=np.random.default_rng(0)), 5 if k >= 3 else 50)
        target = TARGET_US.get(k)
        tgt = f"{target:8.0f}us" if target else "        -"
        print(f"{k:>2} {t * 1e6:10.1f}us {tgt} {p:9.2e}  {ts * 1e6:18.1f}us ({ts / t:5.1f}x ours)")

    print("\nbatched: 36 problems of k = 2 in one call vs 36 single calls")
    rng = np.random.default_rng(1)
    means = rng.normal(size=(36, 2)) * 0.3
    base = problem(2)[1]
    covs = np.stack([base * s for s in rng.uniform(0.5, 2.0, size=36)])
    tb = median_time(lambda: tmvn.truncated_moments(means, covs, np.zeros(2)), 100)
    tl = median_time(lambda: [tmvn.truncated_moments(means[i], covs[i], np.zeros(2)) for i in range(36)], 30)
    print(f"  batched {tb * 1e6:.0f}us, loop {tl * 1e6:.0f}us, speed-up {tl / tb:.1f}x")

    print("\nplane truncation, d = 2656, k = 7 (the octopus arm)")
    d, k = 2656, 7
    G = rng.normal(size=(d, 64))
    Sigma = G @ G.T / 64 + np.eye(d)
    mu = rng.normal(size=d)
    A = rng.normal(size=(k, d)) / np.sqrt(d)
    lower = A @ mu - 0.2
    t = median_time(lambda: tmvn.plane_truncated_moments(mu, Sigma, A, lower), 5)
    print(f"  {t:.3f}s per call (target < 0.2s)")
    # its pieces, each timed alone (the call also allocates its d x d output)
    P = Sigma @ A.T
    S = A @ P
    S = 0.5 * (S + S.T)
    G = np.linalg.solve(S, P.T).T.copy()
    out = np.empty_like(Sigma)
    pieces = {
        "Sigma A'": lambda: Sigma @ A.T,
        "symmetry/finite check": lambda: linalg.is_symmetric_finite(Sigma, 1e-10),
        "7-D moments of A x": lambda: tmvn.truncated_moments(A @ mu, S, lower),
        "dsyr2k + mirror": lambda: linalg.sym_update(Sigma, G @ (0.1 * S), G, out),
        "one np.copyto of Sigma": lambda: np.copyto(out, Sigma),
    }
    print("  " + ", ".join(f"{name} {median_time(f, 5) * 1e3:.0f} ms" for name, f in pieces.items()))


if __name__ == "__main__":
    main()
