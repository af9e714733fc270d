"""How accurate KTD+FB's feedback moments must be: real octopus steps replayed at several
QMC tolerances against a reference at 10x the default accuracy.

Run:  .venv/bin/python benchmarks/feedback_accuracy.py [--steps 1500 --rhos 1,1 0.8,0.7]

One real KTD+FB octopus trial (the preset, the simulated trainer, seed ``--seed``) is
recorded; its transitions and labels are then replayed through fresh KTD+FB agents whose
feedback moments use QMC tolerance ``rtol`` (``tmvn.DEFAULT_QMC_RTOL`` is what the
agents use; the reference uses a tenth of it and its own QMC seed).  After every update
the replayed agent's Q-value posterior in the next state is compared with the reference
agent's: the largest difference of the Q-value means in units of the reference's
posterior standard deviation (median and maximum over steps), and the share of steps
whose greedy action agrees.  Also printed: the CPU time per step of each replay.
BLAS on one thread.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from threadpoolctl import threadpool_limits

from ktdfb.maths import tmvn
from ktdfb.agents import make_agent
from ktdfb.domains.references import reference_policy
from ktdfb.runs.session import Session, SessionConfig
from ktdfb.domains.trainers import SimulatedTrainer

TOLERANCES = (1e-3, 3e-4)


def _record(rho, steps, seed):
    history = []
    sess = Session(SessionConfig("octopus", "ktd-fb", *rho, seed=seed), on_close=history.append)
    trainer = SimulatedTrainer(reference_policy("octopus"), *rho, seed=sess.trainer_seed)
    for _ in range(steps):
        sess.step(trainer)
    return sess.preset, history


def _replay(preset, history, rho, rtol, seed):
    """Q-value posteriors in each next state after each update, and the CPU time per step."""
    agent = make_agent("ktd-fb", preset.features(), config=preset.agent, rho_tp=rho[0], rho_tn=rho[1],
                       seed=seed)
    old, tmvn.DEFAULT_QMC_RTOL = tmvn.DEFAULT_QMC_RTOL, rtol
    out = []
    t0 = time.process_time()
    try:
        agent.act(history[0].state)
        for r in history:
            if r.next_action is not None:
                agent.act(r.next_state)
            agent.observe(r.state, r.action, r.reward, r.next_state, r.next_action, r.terminal, r.label)
            out.append(agent.q_posterior(r.next_state))
    finally:
        tmvn.DEFAULT_QMC_RTOL = old
    return out, (time.process_time() - t0) / len(history)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--rhos", nargs="+", default=["1,1", "0.8,0.7"])
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(f"{'rho':8s} {'qmc_rtol':>8s} {'ms/step':>8s} {'|dQ| / sd: median':>18s} {'max':>8s} "
          f"{'greedy agrees':>13s}")
    with threadpool_limits(1):
        for rho_text in args.rhos:
            rho = tuple(float(x) for x in rho_text.split(","))
            preset, history = _record(rho, args.steps, args.seed)
            ref, t_ref = _replay(preset, history, rho, tmvn.DEFAULT_QMC_RTOL / 10, seed=12345)
            print(f"{rho_text:8s} {tmvn.DEFAULT_QMC_RTOL / 10:8.0e} {1e3 * t_ref:8.1f} {'(reference)':>18s}",
                  flush=True)
            for rtol in TOLERANCES:
                got, t = _replay(preset, history, rho, rtol, seed=args.seed + 1)
                dq = np.array([np.max(np.abs(q[0] - r[0]) / np.sqrt(np.diag(r[1]))) for q, r in zip(got, ref)])
                agree = np.mean([np.argmax(q[0]) == np.argmax(r[0]) for q, r in zip(got, ref)])
                print(f"{rho_text:8s} {rtol:8.0e} {1e3 * t:8.1f} {np.median(dq):18.2e} {dq.max():8.2e} "
                      f"{100 * agree:12.2f}%", flush=True)


if __name__ == "__main__":
    main()
