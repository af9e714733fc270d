"""How many grid points each pruning threshold would leave, from real trials.

Run:  .venv/bin/python benchmarks/grid_survivors.py --domains octopus --rhos 1,1 --steps 4000 \\
          --window 500:4000 --eps 1e-30 1e-25 1e-20 1e-16 1e-12 1e-9 1e-6

Per domain, trainer accuracy and seed (``--seeds N`` from ``--first-seed``), one trial of
the unknown-accuracy agent (``ktdfb run``'s trial) with ``grid_prune`` = the smallest
``--eps``.  Pruning removes points without touching the others (each grid posterior is
updated on its own, and the survivors' relative weights do not depend on who else is
left), so the trial tells every larger threshold's grid too: under threshold eps, a point
is in the mixture after step t when its weight has stayed >= eps x the largest at every
step up to t.  For each eps it prints the mean number of points over the window (the
unknown-accuracy step costs about one known-accuracy step per point:
``docs/performance.md``), the points left at the end, and the share of the window's steps
where the greedy action of eps's mixture (the mixture mean's argmax over the survivors,
renormalised) equals the greedy action of the run's own mixture, on the run's states: the
agreement a larger threshold would have along this trajectory, not a trial of its own
(``benchmarks/grid_prune.py`` runs those).  One line per seed as it finishes, then the
cell's means and its lowest trial.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from ktdfb.domains.references import reference_policy
from ktdfb.runs.session import Session, SessionConfig
from ktdfb.domains.trainers import SimulatedTrainer


def run(domain, rho, steps, window, eps_list, seed, agree_window=None):
    agree_window = window if agree_window is None else agree_window
    eps_list = sorted(eps_list)
    sess = Session(SessionConfig(domain, "ktd-fb-unknown", *rho, seed=seed),
                   agent_overrides={"grid_prune": eps_list[0]})
    agent = sess.agent
    trainer = SimulatedTrainer(reference_policy(domain), *rho, seed=sess.trainer_seed)
    n = agent.log_weights.size
    lowest = np.zeros(n)                 # each point's lowest log-weight relative to the largest so far
    logs = np.log(eps_list)
    count = np.zeros(len(eps_list))
    agree = np.zeros(len(eps_list))
    inside = agreed_steps = 0
    t0 = time.time()
    for t in range(steps):
        rec = sess.step(trainer)
        lw = agent.log_weights
        rel = np.full(n, -math.inf)
        rel[agent.alive] = lw - lw.max()
        np.minimum(lowest, rel, out=lowest)
        counting = window[0] <= t < window[1]
        agreeing = agree_window[0] <= t < agree_window[1]
        inside += counting
        agreed_steps += agreeing
        if agreeing:
            qm = agent._grid.mus @ agent._phi(rec.next_state).T     # (alive, actions)
            ref = None
        for e, le in enumerate(logs if counting or agreeing else ()):
            surv = lowest[agent.alive] >= le
            if counting:
                count[e] += surv.sum()
            if agreeing:
                w = np.exp(lw[surv] - lw[surv].max())
                a = int(np.argmax((w / w.sum()) @ qm[surv]))
                ref = a if ref is None else ref
                agree[e] += a == ref
        if (t + 1) % 250 == 0:
            print(f"  step {t + 1}/{steps}: {agent.alive.size} points, {time.time() - t0:.0f} s",
                  file=sys.stderr, flush=True)
    return [(eps, count[e] / inside, int((lowest >= logs[e]).sum()), agree[e] / agreed_steps)
            for e, eps in enumerate(eps_list)]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--domains", nargs="+", default=["octopus"])
    ap.add_argument("--rhos", nargs="+", default=["1,1"])
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--window", default="500:4000")
    ap.add_argument("--eps", nargs="+", type=float, default=[1e-30, 1e-25, 1e-20, 1e-16, 1e-12, 1e-9, 1e-6])
    ap.add_argument("--agree-window", default=None,
                    help="LO:HI steps over which the greedy action is compared (default: --window)")
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--first-seed", type=int, default=0)
    args = ap.parse_args()

    def steps_window(option, text):
        lo, hi = (int(x) for x in text.split(":"))
        if not 0 <= lo < hi <= args.steps:
            ap.error(f"{option} must be LO:HI with 0 <= LO < HI <= --steps, got {text!r}")
        return lo, hi

    lo, hi = steps_window("--window", args.window)
    agree_window = (lo, hi) if args.agree_window is None else steps_window("--agree-window", args.agree_window)
    if any(not 0.0 < e < 1.0 for e in args.eps):
        ap.error("--eps values must lie in (0, 1)")
    if args.seeds < 1:
        ap.error("--seeds must be at least 1")
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    for domain in args.domains:
        for rho_text in args.rhos:
            rho = tuple(float(x) for x in rho_text.split(","))
            cells = []
            for seed in seeds:
                rows = run(domain, rho, args.steps, (lo, hi), args.eps, seed, agree_window)
                cells.append(rows)
                print(f"{domain} rho {rho_text} seed {seed}: " + "  ".join(
                    f"{eps:.0e}: {mean:.2f} pts {100 * ag:.2f}%" for eps, mean, _, ag in rows), flush=True)
            print(f"\n{domain}, rho = {rho_text}, seeds {seeds.start}-{seeds.stop - 1}, points over steps "
                  f"{lo}-{hi}, greedy action over steps {agree_window[0]}-{agree_window[1]}")
            print(f"{'eps':>8s} {'mean points':>11s} {'points at end':>13s} {'greedy agrees':>13s} {'lowest trial':>12s}")
            for e, eps in enumerate(sorted(args.eps)):
                mean = np.mean([c[e][1] for c in cells])
                end = np.mean([c[e][2] for c in cells])
                ags = [c[e][3] for c in cells]
                print(f"{eps:8.0e} {mean:11.2f} {end:13.1f} {100 * np.mean(ags):12.3f}% {100 * min(ags):11.3f}%")
            print(flush=True)


if __name__ == "__main__":
    main()
