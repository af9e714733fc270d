"""Agent step cost against the floor, one pass over Sigma, measured side by side.

Run:  .venv/bin/python benchmarks/agents.py [--quick]

A step is act(s') + observe(s, a, r, s', a', terminal=False, feedback).  Prints the
median step time of each agent divided by the median time of one np.copyto of Sigma
(d x d), at d = 768 (acrobot: 3 actions x 256 features, k = 2) and d = 2656 (octopus:
8 actions x 332 features, k = 7), with the issue's targets beside.  BLAS runs on one
thread, as in every trial (`ktdfb.experiments.runner`).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from threadpoolctl import threadpool_limits

from ktdfb import agents as ag


class RandomBlockFeatures:
    """Action-blocked features with dense positive state features (RBF-like)."""

    def __init__(self, n_actions, n_features, seed=0):
        self.n_actions, self.n_features = n_actions, n_features
        self.dim = n_actions * n_features
        self.rng = np.random.default_rng(seed)
        self.centres = self.rng.normal(size=(n_features, 4))

    def __call__(self, s):
        psi = np.exp(-0.5 * ((self.centres - s) ** 2).sum(axis=1))
        Phi = np.zeros((self.n_actions, self.dim))
        for a in range(self.n_actions):
            Phi[a, a * self.n_features:(a + 1) * self.n_features] = psi
        return Phi


def median(ts):
    return float(np.median(ts))


def time_copyto(d, reps=20):
    S = np.random.default_rng(0).normal(size=(d, d))
    out = np.empty_like(S)
    np.copyto(out, S)
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        np.copyto(out, S)
        ts.append(time.perf_counter() - t)
    return median(ts)


def time_agent(name, feats, steps, feedback_every=1, **kw):
    agent = ag.make_agent(name, feats, seed=0, rho_tp=0.9, rho_tn=0.9, **kw)
    rng = np.random.default_rng(1)
    states = rng.normal(size=(steps + 1, 4))
    s = states[0]
    a = agent.act(s)
    ts = []
    for t in range(steps):
        s2 = states[t + 1]
        fb = bool(rng.random() < 0.5) if (t % feedback_every == 0) else None
        t0 = time.perf_counter()
        a2 = agent.act(s2)
        agent.observe(s, a, float(rng.normal()), s2, a2, False, fb)
        ts.append(time.perf_counter() - t0)
        s, a = s2, a2
    return median(ts[len(ts) // 4:])


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fewer steps (a rough check)")
    args = p.parse_args()
    n = 30 if args.quick else 120
    print("agent step / one np.copyto of Sigma (median over steps; this machine)")
    for M, nf, targets in [(3, 256, {"ktd": 3, "ktd-fb": 4}), (8, 332, {"ktd": 3})]:
        d = M * nf
        feats = RandomBlockFeatures(M, nf)
        c = time_copyto(d)
        res = {name: time_agent(name, feats, n) for name in ("ktd", "ktd-fb")}
        print(f"\nd = {d} (M = {M}): copyto {c * 1e3:.2f} ms")
        for name, t in res.items():
            tgt = f"(target <= {targets[name]})" if name in targets else ""
            print(f"  {name:16s} {t * 1e3:8.2f} ms  = {t / c:5.2f} x copyto {tgt}")
        print(f"  ktd-fb / ktd     {res['ktd-fb'] / res['ktd']:5.2f}" + ("   (target <= 1.5)" if d == 768 else ""))
        if d == 768 or not args.quick:
            tu = time_agent("ktd-fb-unknown", feats, max(n // 6, 10))
            print(f"  ktd-fb-unknown   {tu * 1e3:8.2f} ms  = {tu / c:5.2f} x copyto; "
                  f"/ ktd-fb = {tu / res['ktd-fb']:5.1f} (target <= 40)")
        tb = time_agent("bql-ps", feats, n)
        print(f"  bql-ps           {tb * 1e3:8.2f} ms  = {tb / c:5.2f} x copyto; / ktd-fb = {tb / res['ktd-fb']:5.1f} "
              f"(history of {n} labels; the L-BFGS refit grows with it)")


if __name__ == "__main__":
    with threadpool_limits(limits=1, user_api="blas"):
        main()
