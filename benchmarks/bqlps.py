"""The BQL+PS refit against its floor, one read of the label history, side by side.

Run:  .venv/bin/python benchmarks/bqlps.py
      .venv/bin/python benchmarks/bqlps.py --against OTHER/src [--domains ...] [--steps N] [--rounds R]

After every label BQL+PS refits its feedback policy v by L-BFGS on the whole history
(``BQLPSAgent._refit``, ``bqlps_maxiter`` = 20).  Each evaluation of the objective and
its gradient reads the T stored state features (T x n, action-blocked features) at
least once; that read (``Psi.sum()``) is the floor's unit here, as one np.copyto of Sigma
is for a covariance update.  Printed per (n, M, T): the read, one objective evaluation,
one refit (median of rounds, measured in alternating blocks), the evaluations a refit
makes, and the refit over its evaluations' cost (above 1: the optimizer's own work).
The history is random positive features and random labels with a perfect trainer's
likelihood; the cost does not depend on the values.  A trial's BQL+PS cost is the sum
over its labels.  A second table gives the refit's cost per label as the agent spends it
(``BQLPSAgent._absorb_label``) with ``bqlps_refit_labels = 500`` (refits spaced out beyond
500 labels), averaged over the labels up to the T-th (the last 50 for T = 500, where every
label is refitted, the last 400 beyond), against the cost at T = 500, and the same with a
refit after every label (``bqlps_refit_labels = 0``, the default; its last 10 labels).
BLAS on one thread.

``--against SRC`` instead times whole BQL+PS trials (``ktdfb run``'s trial, seed 0, a perfect
trainer, ``--steps`` steps, default 2000 as in the demo) of each domain asked for, on this
package and on the one in another checkout's ``src`` (``git worktree add /tmp/old REV``),
alternated ``--rounds`` times (default 2) in fresh processes whose kernels are already
cached: the spread of each and the ratio of their means, and whether the two trials'
records are equal (their episode ends, restarts and label counts).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time

import numpy as np
from _timing import fresh_env, span
from threadpoolctl import threadpool_limits

from ktdfb.agents import BQLPSAgent


def main():
    rng = np.random.default_rng(0)
    print("BQL+PS refit on a history of T labels (median of rounds; ms unless said)")
    print("  n    M      T |  read  | objective (x read) | refit (evaluations) | refit / (evaluations x objective)")
    for n, M, label in [(25, 3, "pendulum / mountain car"), (256, 3, "acrobot"), (332, 8, "octopus")]:
        # the refit sees only the stored (T, n) history, so the agent needs no real features
        agent = BQLPSAgent(lambda s: None, n_actions=M, dim=M * n, seed=0, rho_tp=1.0, rho_tn=1.0)
        v0 = 0.1 * rng.normal(size=M * n)
        for T in (500, 2000, 5000):
            Psi = rng.random((T, n)) / n
            acts = rng.integers(0, M, T)
            good = rng.random(T) < 0.5
            res = {"read": [], "objective": [], "refit": []}
            evals = []
            rounds = 5
            for _ in range(rounds):
                t0 = time.perf_counter()
                for _ in range(10):
                    Psi.sum()
                res["read"].append((time.perf_counter() - t0) / 10)
                t0 = time.perf_counter()
                for _ in range(5):
                    agent._objective(v0, Psi, acts, good)
                res["objective"].append((time.perf_counter() - t0) / 5)
                agent.v = v0.copy()
                t0 = time.perf_counter()
                r = agent._refit(Psi, acts, good)
                res["refit"].append(time.perf_counter() - t0)
                evals.append(r.nfev)
            m = {k: float(np.median(x)) * 1e3 for k, x in res.items()}
            ne = float(np.median(evals))
            print(f"{n:4d} {M:4d} {T:6d} | {m['read']:6.3f} | {m['objective']:7.3f} ({m['objective'] / m['read']:5.1f} x) "
                  f"| {m['refit']:8.2f} ({ne:4.0f})     | {m['refit'] / (ne * m['objective']):5.2f}   {label}")


class _BlockedFeatures:
    """Stands for action-blocked features (the agent then stores psi(s) per label)."""

    def __init__(self, n):
        self.n_features = n

    def state_features(self, s):
        raise NotImplementedError

    def __call__(self, s):
        raise NotImplementedError


def per_label():
    rng = np.random.default_rng(1)
    print("\nrefit cost per label as the agent spends it (mean over the labels up to the T-th; ms)")
    print("  n    M      T | spaced (x T = 500) | every label (x T = 500)")
    for n, M, label in [(256, 3, "acrobot"), (332, 8, "octopus")]:
        base = {}
        for T in (500, 2000, 10000):
            row = []
            for every in (500, 0):
                agent = BQLPSAgent(_BlockedFeatures(n), n_actions=M, dim=M * n, seed=0, rho_tp=1.0,
                                   rho_tn=1.0, bqlps_refit_labels=every)
                # the labels (T - w, T]: a history of T - w labels, refitted at its last one
                labels = (50 if T <= 500 else 400) if every else 10
                for _ in range(T - labels):
                    agent._push_label(rng.random(n) / n, int(rng.integers(M)), bool(rng.random() < 0.5))
                agent._fitted_at = T - labels
                agent.v = 0.1 * rng.normal(size=M * n)
                t0 = time.process_time()
                for _ in range(labels):
                    agent._absorb_label(rng.random(n) / n, int(rng.integers(M)), bool(rng.random() < 0.5))
                cost = (time.process_time() - t0) / labels * 1e3
                base.setdefault(every, cost)
                row.append(f"{cost:8.2f} ({cost / base[every]:5.1f} x)")
            print(f"{n:4d} {M:4d} {T:6d} | {row[0]:>18s} | {row[1]:>18s}   {label}", flush=True)


_TRIAL = """
import hashlib, json, sys, time
from ktdfb.experiments.runner import TrialConfig, run_trial
domain, steps = sys.argv[1], int(sys.argv[2])
run_trial(TrialConfig.of(domain, "bql-ps", seed=0, steps=20))          # kernels loaded or compiled
t0 = time.perf_counter()
rec = run_trial(TrialConfig.of(domain, "bql-ps", seed=0, steps=steps))
dt = time.perf_counter() - t0
same = {k: rec[k] for k in ("finished", "labels", "episode_ends", "restarts", "overflow")}   # not its times
print(json.dumps({"s": dt, "record": hashlib.sha256(repr(same).encode()).hexdigest()}))
"""


def against(other, domains, steps, rounds):
    """Whole BQL+PS trials on this package and on ``other``, alternated ``rounds`` times."""
    print(f"BQL+PS trials of {steps} steps, this package against {other} ({rounds} rounds, alternated)")
    print(f"| domain | this (s) | {other} (s) | ratio | same record |\n|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as cache:
        for domain in domains:
            times = {None: [], other: []}
            digests = set()
            for _ in range(rounds):
                for src in (None, other):
                    out = subprocess.run([sys.executable, "-c", _TRIAL, domain, str(steps)], env=fresh_env(cache, src),
                                         check=True, capture_output=True, text=True).stdout
                    res = json.loads(out.strip().splitlines()[-1])
                    times[src].append(res["s"])
                    digests.add(res["record"])
            mine, theirs = times[None], times[other]
            print(f"| {domain} | {span(mine)} | {span(theirs)} | {np.mean(mine) / np.mean(theirs):.3f} "
                  f"| {'yes' if len(digests) == 1 else 'no'} |", flush=True)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--against", metavar="SRC", help="time whole trials against the package in SRC")
    ap.add_argument("--domains", nargs="+", default=["pendulum", "mountain-car", "acrobot"])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    if args.against:
        against(args.against, args.domains, args.steps, args.rounds)
    else:
        with threadpool_limits(limits=1, user_api="blas"):
            main()
            per_label()
