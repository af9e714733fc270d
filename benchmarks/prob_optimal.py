"""BQL+PS's probability of optimality on real octopus states: accuracy and cost per tolerance.

Run:  .venv/bin/python benchmarks/prob_optimal.py [--steps 2000 --states 40]

BQL+PS samples its action from pi ~ pi_R * pi_v, where pi_R(a) = Pr(a is optimal) are
M orthant probabilities of the Q-value posterior (k = M - 1 = 7 on the octopus).  The
states and posteriors are a real KTD octopus trial's (its Q-value posterior is BQL+PS's
pi_R), taken at evenly spaced steps.  For each QMC tolerance (relative s.e. of each
probability) it prints the median time of the M probabilities, and against a reference at
1e-5 the largest total-variation distance between the sampled action's distribution with
the approximate and with the reference pi_R, for pi_v uniform and for pi_v the reference
policy's one-hot softened to 0.9 (the distance is the largest chance per step that the
sampled action differs).  BLAS on one thread.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
from threadpoolctl import threadpool_limits

from ktdfb.agents import kalman as ag
from ktdfb.maths import tmvn
from ktdfb.domains.references import reference_policy
from ktdfb.runs.session import Session, SessionConfig

TOLERANCES = (tmvn.DEFAULT_QMC_RTOL, 1e-3, 3e-3, 1e-2, 3e-2)


def _posteriors(steps, n_states, seed):
    sess = Session(SessionConfig("octopus", "ktd", seed=seed))
    teacher = reference_policy("octopus")
    every = max(1, steps // n_states)
    out = []
    while sess.t < steps:
        rec = sess.step()
        if sess.t % every == 0:
            q_mean, q_cov = sess.agent.q_posterior(rec.next_state)
            pv = np.full(q_mean.size, 0.1 / (q_mean.size - 1))
            pv[int(teacher(rec.next_state))] = 0.9
            out.append((q_mean, q_cov, pv))
    return out


def _tv(p, q, pv):
    a, b = p * pv, q * pv
    return 0.5 * np.abs(a / a.sum() - b / b.sum()).sum()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--states", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    with threadpool_limits(1):
        posts = _posteriors(args.steps, args.states, args.seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ref = [ag._prob_optimal(m, C, np.random.default_rng(1), rtol=1e-5, max_points=2**18)
                   for m, C, _ in posts]
        print(f"{len(posts)} octopus states (KTD trial, seed {args.seed}, steps up to {args.steps}); "
              f"median smallest pi_R {np.median([r.min() for r in ref]):.2e}")
        print(f"{'qmc_rtol':>9s} {'ms / call':>9s} {'max TV, pi_v uniform':>21s} {'max TV, pi_v 0.9':>17s}")
        for rtol in TOLERANCES:
            ts, tv_u, tv_t = [], [], []
            for (m, C, pv), r in zip(posts, ref):
                rng = np.random.default_rng(2)
                t0 = time.process_time()
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    p = ag._prob_optimal(m, C, rng, rtol=rtol)
                ts.append(time.process_time() - t0)
                tv_u.append(_tv(p, r, np.ones_like(pv)))
                tv_t.append(_tv(p, r, pv))
            print(f"{rtol:9.0e} {1e3 * np.median(ts):9.2f} {max(tv_u):21.2e} {max(tv_t):17.2e}", flush=True)


if __name__ == "__main__":
    main()
