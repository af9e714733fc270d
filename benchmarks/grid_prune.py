"""The unknown-accuracy agent's grid pruning (AgentConfig.grid_prune) against the exact
filter, on real trials: finished episodes, greedy-action agreement, step time.

Run:  .venv/bin/python benchmarks/grid_prune.py --domains pendulum --seeds 20 --eps 1e-6

For each domain, trainer accuracy and seed: the exact filter's trial (grid_prune = 0,
its greedy action recorded after every update), the pruned agent's own trial (its
finished episodes), and the pruned agent fed the exact trial's transitions and labels
(its greedy action compared with the exact one's at every step).
Prints per cell the mean finished episodes of both with the Welch p, the share of steps
whose greedy actions agree, the grid points left at the end, and the ratio of the two
agents' CPU time per step measured side by side.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ktdfb.agents import make_agent
from ktdfb.experiments.analysis import welch
from ktdfb.domains.references import reference_policy
from ktdfb.runs.session import Session, SessionConfig
from ktdfb.domains.trainers import SimulatedTrainer


def _trial(domain, rho, seed, steps, eps, history=None):
    sess = Session(SessionConfig(domain, "ktd-fb-unknown", *rho, seed=seed),
                   agent_overrides={"grid_prune": eps}, on_close=None if history is None else history.append)
    trainer = SimulatedTrainer(reference_policy(domain), *rho, seed=sess.trainer_seed)
    greedy = []
    t0 = time.process_time()
    for _ in range(steps):
        rec = sess.step(trainer)
        greedy.append(sess.agent.greedy(rec.next_state))
    return sess, greedy, (time.process_time() - t0) / steps


def _replay_greedy(domain, history, eps):
    p = Session(SessionConfig(domain, "ktd")).preset
    agent = make_agent("ktd-fb-unknown", p.features(), config=p.agent, grid_prune=eps, seed=0)
    agent.act(history[0].state)
    out = []
    for r in history:
        if r.next_action is not None:
            agent.act(r.next_state)
        agent.observe(r.state, r.action, r.reward, r.next_state, r.next_action, r.terminal, r.label)
        out.append(agent.greedy(r.next_state))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--domains", nargs="+", default=["pendulum", "mountain-car", "acrobot"])
    ap.add_argument("--rhos", nargs="+", default=["1,1", "0.8,0.7"])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--eps", type=float, default=1e-6)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--per-seed", action="store_true", help="also print one line per seed as it finishes")
    args = ap.parse_args()
    print(f"{'domain':13s} {'rho':9s} {'exact':>13s} {'pruned':>13s} {'Welch p':>8s} {'greedy agree':>12s} "
          f"{'points left':>11s} {'time ratio':>10s}")
    for domain in args.domains:
        for rho_text in args.rhos:
            rho = tuple(float(x) for x in rho_text.split(","))
            fin_e, fin_p, agree, left, ratio = [], [], [], [], []
            for seed in range(args.first_seed, args.first_seed + args.seeds):
                history = []
                exact, g_exact, t_e = _trial(domain, rho, seed, args.steps, 0.0, history)
                # the pruned agent's greedy action after each update on the exact trial's data
                g_pruned = _replay_greedy(domain, history, args.eps)
                pruned, _, t_p = _trial(domain, rho, seed, args.steps, args.eps)
                fin_e.append(exact.finished)
                fin_p.append(pruned.finished)
                agree.append(np.mean(np.array(g_exact) == np.array(g_pruned)))
                left.append(pruned.agent.alive.size)
                ratio.append(t_p / t_e)
                if args.per_seed:
                    print(f"  seed {seed}: {domain} {rho_text} exact {fin_e[-1]} pruned {fin_p[-1]} "
                          f"agree {100 * agree[-1]:.3f}% left {left[-1]} ratio {ratio[-1]:.2f}", flush=True)
            me, mp = np.mean(fin_e), np.mean(fin_p)
            print(f"{domain:13s} {rho_text:9s} {me:13.2f} {mp:13.2f} {welch(fin_e, fin_p):8.3f} "
                  f"{100 * np.mean(agree):11.3f}% {np.mean(left):11.1f} {np.median(ratio):10.2f}", flush=True)


if __name__ == "__main__":
    main()
