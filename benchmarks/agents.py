"""Agent step cost against the floor, one pass over Sigma, measured side by side.

Run:  .venv/bin/python benchmarks/agents.py [--quick]

A step is act(s') + observe(s, a, r, s', a', terminal=False, feedback).  Prints the
median step time of each agent divided by the median time of one np.copyto of Sigma
(d x d), at d = 768 (acrobot: 3 actions x 256 features, k = 2) and d = 2656 (octopus:
8 actions x 332 features, k = 7), with the issue's targets beside.  KTD, KTD+FB, the
unknown-accuracy agent and the copy are measured in alternating blocks, so that a drift
of the machine's speed reaches every ratio alike.  BLAS runs on one
thread, as in every trial (`ktdfb.experiments.runner`).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from threadpoolctl import threadpool_limits

from ktdfb.agents import kalman as ag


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


class Stepper:
    """One agent stepped through random states, a label on every ``feedback_every`` step."""

    def __init__(self, name, feats, feedback_every=1, **kw):
        self.agent = ag.make_agent(name, feats, seed=0, rho_tp=0.9, rho_tn=0.9, **kw)
        self.rng = np.random.default_rng(1)
        self.every = feedback_every
        self.t = 0
        self.s = self.rng.normal(size=4)
        self.a = self.agent.act(self.s)

    def step(self) -> float:
        """Wall time of one act(s') + observe(s, a, r, s', a', feedback)."""
        s2 = self.rng.normal(size=4)
        fb = bool(self.rng.random() < 0.5) if (self.t % self.every == 0) else None
        r = float(self.rng.normal())
        t0 = time.perf_counter()
        a2 = self.agent.act(s2)
        self.agent.observe(self.s, self.a, r, s2, a2, False, fb)
        dt = time.perf_counter() - t0
        self.s, self.a, self.t = s2, a2, self.t + 1
        return dt


def time_agent(name, feats, steps, feedback_every=1, **kw):
    st = Stepper(name, feats, feedback_every, **kw)
    ts = [st.step() for _ in range(steps)]
    return median(ts[len(ts) // 4:])


def time_side_by_side(names, feats, rounds, block, d):
    """Median step time of each agent and of one np.copyto of Sigma (d x d), measured in
    alternating blocks (``block[name]`` steps of each agent per round, the first quarter
    of each block dropped as warm-up; 10 copies per round), so that a drift of the
    machine's speed during the run reaches every ratio alike.  Each agent keeps its own
    state (its covariance warm in cache between its own steps, as in a real run)."""
    steppers = {n: Stepper(n, feats) for n in names}
    ts = {n: [] for n in names}
    S = np.random.default_rng(0).normal(size=(d, d))
    out = np.empty_like(S)
    np.copyto(out, S)
    ts["copyto"] = []
    for _ in range(rounds):
        for n in names:
            b = [steppers[n].step() for _ in range(block[n])]
            ts[n] += b[block[n] // 4:]
        for _ in range(10):
            t0 = time.perf_counter()
            np.copyto(out, S)
            ts["copyto"].append(time.perf_counter() - t0)
    return {n: median(v) for n, v in ts.items()}


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fewer steps (a rough check)")
    args = p.parse_args()
    n = 30 if args.quick else 120
    print("agent step / one np.copyto of Sigma (median over steps; this machine)")
    for M, nf, targets in [(3, 256, {"ktd": 3, "ktd-fb": 4}), (8, 332, {"ktd": 3})]:
        d = M * nf
        feats = RandomBlockFeatures(M, nf)
        names = ["ktd", "ktd-fb"] + (["ktd-fb-unknown"] if d == 768 or not args.quick else [])
        rounds = (3 if args.quick else 8) if d == 768 else (2 if args.quick else 3)
        block = {"ktd": 16, "ktd-fb": 16, "ktd-fb-unknown": 5 if d == 768 else 3}
        res = time_side_by_side(names, feats, rounds, block, d)
        c = res["copyto"]
        print(f"\nd = {d} (M = {M}): copyto {c * 1e3:.2f} ms; {rounds} rounds of alternating blocks "
              f"({', '.join(f'{block[x]} {x}' for x in names)} steps, 10 copies)")
        for name in ("ktd", "ktd-fb"):
            t = res[name]
            tgt = f"(target <= {targets[name]})" if name in targets else ""
            print(f"  {name:16s} {t * 1e3:8.2f} ms  = {t / c:5.2f} x copyto {tgt}")
        print(f"  ktd-fb / ktd     {res['ktd-fb'] / res['ktd']:5.2f}" + ("   (target <= 1.5)" if d == 768 else ""))
        if "ktd-fb-unknown" in res:
            tu = res["ktd-fb-unknown"]
            print(f"  ktd-fb-unknown   {tu * 1e3:8.2f} ms  = {tu / c:5.2f} x copyto; / ktd-fb = "
                  f"{tu / res['ktd-fb']:5.1f} (target <= 40)")
        tb = time_agent("bql-ps", feats, n)   # alone: its step grows with the label history
        print(f"  bql-ps           {tb * 1e3:8.2f} ms  = {tb / c:5.2f} x copyto; / ktd-fb = {tb / res['ktd-fb']:5.1f} "
              f"(history of {n} labels; the L-BFGS refit grows with it)")


if __name__ == "__main__":
    with threadpool_limits(limits=1, user_api="blas"):
        main()
