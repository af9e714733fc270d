"""Measured accuracy of ktdfb.maths.tmvn against the test references, per dimension.

Run:  .venv/bin/python benchmarks/tmvn_accuracy.py

k = 1..3: against tests/data/tmvn_reference.json (mpmath at 40 digits).
k = 4..7: against the one-factor quadrature oracle (tests/oracles.py) on 20 random
problems per k with prob >= 1e-6, and the time per call.
Errors: |d log prob| (= relative error of prob), mean and cov relative to the
untruncated covariance scale (sd_i, sd_i sd_j).
"""

from __future__ import annotations

import json
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from oracles import one_factor_corr, random_one_factor_problems  # noqa: E402

from ktdfb.maths import tmvn  # noqa: E402


def errors(m, log_prob, mean, cov, sd):
    return (abs(m.log_prob - log_prob), np.abs(m.mean - mean).max() / sd.max() if sd.size else 0,
            (np.abs(m.cov - cov) / np.outer(sd, sd)).max())


def main() -> None:
    ref = json.loads((ROOT / "tests" / "data" / "tmvn_reference.json").read_text())
    print(f"{'k':>2} {'cases':>5} {'smallest prob':>14} {'prob rel err':>13} {'mean err':>10} {'cov err':>10} {'ms/call':>8}")
    for k in (1, 2, 3):
        rows = [c for c in ref if len(c["mean"]) == k]
        worst = np.zeros(3)
        for c in rows:
            sd = np.sqrt(np.diag(np.array(c["cov"])))
            m = tmvn.truncated_moments(c["mean"], c["cov"], c["lower"])
            e = errors(m, float(c["log_prob"]), np.array(c["t_mean"], float), np.array(c["t_cov"], float), sd)
            worst = np.maximum(worst, e)
        pmin = min(float(c["log_prob"]) for c in rows) / np.log(10)
        print(f"{k:>2} {len(rows):>5} {f'1e{pmin:.1f}':>14} {worst[0]:13.1e} {worst[1]:10.1e} {worst[2]:10.1e} {'':>8}")
    rng = np.random.default_rng(2024)
    for k in (4, 5, 6, 7):
        worst = np.zeros(3)
        ts = []
        pmin = 1.0
        n = 0
        for lam, h, p, lp, mean, cov in random_one_factor_problems(k, 20, rng):
            t = time.perf_counter()
            m = tmvn.truncated_moments(np.zeros(k), one_factor_corr(lam), h, rng=n)
            ts.append(time.perf_counter() - t)
            worst = np.maximum(worst, errors(m, lp, mean, cov, np.ones(k)))
            pmin = min(pmin, p)
            n += 1
        print(f"{k:>2} {n:>5} {pmin:14.1e} {worst[0]:13.1e} {worst[1]:10.1e} {worst[2]:10.1e} {np.median(ts) * 1e3:8.1f}")


if __name__ == "__main__":
    main()
