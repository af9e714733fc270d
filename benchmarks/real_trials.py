"""Real trials, step by step: each agent's step in passes over Sigma, and its pieces.

Run:  .venv/bin/python benchmarks/real_trials.py --domains octopus acrobot \\
          --agents ktd ktd-fb bql-ps --rhos 1,1 0.8,0.7 --windows 0:100 450:550 1950:2050

For each domain, agent and trainer accuracy, one trial of the domain's preset with the
simulated trainer (``ktdfb run``'s trial, seed ``--seed``) is stepped to the end of the
last window.  Inside each window every step's CPU time is split into exclusive pieces:

* ``env``: the environment's step; ``features``: the feature maps;
* ``act``: the exploration rule and the Q-value posterior, less the pieces below;
* ``update``: Alg. 1 and the agent's own bookkeeping, less the pieces below;
* ``moments``: the feedback kernel (Alg. 2's y-space moments and factors);
* ``cov``: passes over Sigma (the fused kernel, BLAS updates and products);
* ``refit`` and ``prob-opt``: BQL+PS's L-BFGS refit and its probability of optimality;
* ``query``: under ``--label-budget B`` (below 1), the query rule's score of each step
  (``ktdfb.agents.queries``; ``--query RULE``, default ``active``).

Each piece is printed as a multiple of one ``np.copyto`` of the d x d Sigma, timed in the
same process before and after each window (the floor of a covariance step is one such
pass).  For the labelled steps of a window it also prints the median truncation
probability alpha, the share of labels by the route their feedback moments took
(``maths.feedback_kernels.mixture_item``: the tail bound alone, the light side at a looser
tolerance, or the direct QMC run) and the median QMC points per label (all 8 shifts;
each run's count is the smallest ``qmc_max_points`` at which the public engine does not
warn, found again outside the timed region).
``--grid-prune EPS`` sets the unknown-accuracy agent's ``grid_prune`` (default: the
domain preset's, 1e-9 on the octopus and 1e-30 elsewhere; 0 is the exact filter); its rows also print the mean number of
grid points in the mixture over the window's steps.
``--neighbour`` runs a second copy of the same command beside it, as experiments run.
BLAS runs on one thread, as in every trial.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
import warnings

import numpy as np
from threadpoolctl import threadpool_limits

from ktdfb.maths import posterior as post
from ktdfb.agents import kalman as ag
from ktdfb.maths import feedback_kernels as kern
from ktdfb.maths import tmvn
from ktdfb.domains.references import reference_policy
from ktdfb.runs.session import Session, SessionConfig
from ktdfb.domains.trainers import SimulatedTrainer

PIECES = ("env", "features", "act", "update", "moments", "cov", "refit", "prob-opt", "query")


class Clock:
    """Exclusive CPU time per piece: a nested piece's time is not counted in its caller's."""

    def __init__(self):
        self.total = dict.fromkeys(PIECES, 0.0)
        self.stack: list = []
        self.overhead = 0.0       # the benchmark's own work inside a timed call

    def untimed(self, fn, *args):
        t0 = time.process_time()
        out = fn(*args)
        dt = time.process_time() - t0
        self.overhead += dt
        if self.stack:
            self.stack[-1] += dt
        return out

    def wrap(self, piece, fn):
        def timed(*args, **kwargs):
            t0 = time.process_time()
            self.stack.append(0.0)
            try:
                return fn(*args, **kwargs)
            finally:
                inner = self.stack.pop()
                dt = time.process_time() - t0
                self.total[piece] += dt - inner
                if self.stack:
                    self.stack[-1] += dt
        return timed


_ORIGINAL = {name: getattr(ag, name) for name in ("_prob_optimal", "fused_feedback", "fused_feedback_grid")}
_ORIGINAL_POSTERIOR = (post.sym_update_prod_t, post.Posterior._apply, post.Posterior.prod)


def _restore():
    for name, fn in _ORIGINAL.items():
        setattr(ag, name, fn)
    post.sym_update_prod_t, post.Posterior._apply, post.Posterior.prod = _ORIGINAL_POSTERIOR


def _instrument(clock, sess, labels):
    """Wrap the pieces of this session's agent and of the agents module (undone by _restore)."""
    agent = sess.agent
    sess.env.step = clock.wrap("env", sess.env.step)
    agent._phi = clock.wrap("features", agent._phi)
    agent.act = clock.wrap("act", agent.act)
    agent.observe = clock.wrap("update", agent.observe)
    ag._prob_optimal = clock.wrap("prob-opt", ag._prob_optimal)
    post.sym_update_prod_t = clock.wrap("cov", post.sym_update_prod_t)
    post.Posterior._apply = clock.wrap("cov", post.Posterior._apply)
    post.Posterior.prod = clock.wrap("cov", post.Posterior.prod)
    if hasattr(agent, "_refit"):
        agent._refit = clock.wrap("refit", agent._refit)
    if sess.asker is not None:
        sess.asker.score_of = clock.wrap("query", sess.asker.score_of)
    fused = clock.wrap("moments", ag.fused_feedback)

    def feedback(Cs, Phi, action, h, Ph, s, mu1, beta, diag_add, *rest):
        labels.append(clock.untimed(_y_problem, Cs, Phi, action, h, Ph, s, mu1, beta, diag_add, rest[1], rest[2]))
        return fused(Cs, Phi, action, h, Ph, s, mu1, beta, diag_add, *rest)

    ag.fused_feedback = feedback
    grid = clock.wrap("moments", ag.fused_feedback_grid)
    ag.fused_feedback_grid = grid


def _y_problem(Cs, Phi, action, h, Ph, s, mu1, beta, diag_add, w_in, w_out):
    """(m, S, w_in, w_out) of the label's y-space problem, as fused_feedback forms it."""
    D = ag.difference_matrix(Phi.shape[0], action)
    A = D @ Phi
    SbA = beta * (Cs @ D.T) + diag_add * A.T
    P1 = SbA - np.outer(Ph, h @ SbA) / s
    S = A @ P1
    return A @ mu1, 0.5 * (S + S.T), w_in, w_out


def _points(fn, m, S, rtol):
    """QMC points per shift that ``fn`` (a public tmvn function) uses at ``rtol``: the
    smallest power-of-two cap at which it does not warn (its loop doubles from the minimum)."""
    n = tmvn.QMC_MIN_POINTS
    while n < tmvn.DEFAULT_QMC_MAX_POINTS:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            try:
                fn(m, S, np.zeros(m.size), rng=0, qmc_rtol=rtol, qmc_max_points=n)
                return n
            except tmvn.TmvnAccuracyWarning:
                n *= 2
    return n


def _route(m, S, w_in, w_out, rtol):
    """(route, QMC points) of one label's feedback moments, as ``maths.feedback_kernels.mixture_item``
    takes them: 'exact' (k <= 3), 'bound' (no integration), 'light' (the light side at a
    looser tolerance) or 'direct' (the orthant, and the complement where needed, to rtol)."""
    k = m.size
    if k < kern.SUBTRACT_MIN_K:
        return "exact", 0
    p_out, p_in = kern.tail_bounds(m, S)
    pieces = 8 * (k - 3)        # the complement's QMC pieces, 8 shifts each
    if w_in >= w_out:           # the orthant piece, or its light complement
        if p_out <= kern.TAIL_MAX_P:
            G, H = kern.tail_factors(p_out)
            if H <= rtol:
                return "bound", 0
            if G < 1.0:
                return "light", pieces * _points(tmvn.complement_moments, m, S, min(rtol / G, kern.TAIL_RTOL_MAX))
        return "direct", 8 * _points(tmvn.truncated_moments, m, S, rtol)
    if p_in <= kern.TAIL_MAX_P:  # both pieces; a light orthant
        G, H = kern.tail_factors(p_in)
        if H <= rtol:
            return "bound", 0
        if G < 1.0:
            return "light", 8 * _points(tmvn.truncated_moments, m, S, min(rtol / G, kern.TAIL_RTOL_MAX))
    elif p_out <= kern.TAIL_MAX_P:   # a light complement
        if w_in == 0.0:
            return "direct", pieces * _points(tmvn.complement_moments, m, S, rtol)
        G, H = kern.tail_factors(p_out)
        f = max(1.0, w_out / w_in)
        if H * f <= rtol:
            return "bound", 0
        if G * f < 1.0:
            return "light", pieces * _points(tmvn.complement_moments, m, S, min(rtol / (G * f), kern.TAIL_RTOL_MAX))
    n = 8 * _points(tmvn.truncated_moments, m, S, rtol)
    if tmvn.upper_orthant_prob(m, S, np.zeros(k), rng=0) > kern.SUBTRACT_BELOW:
        n += pieces * _points(tmvn.complement_moments, m, S, rtol)
    return "direct", n


def _label_stats(problems, rtol):
    """Per window: median alpha; the share of labels by route (``_route``); the median QMC
    points of a label (all 8 shifts; a complement's pieces counted at the cap of the most
    demanding one)."""
    if not problems:
        return float("nan"), "", float("nan")
    alphas, routes, points = [], [], []
    for m, S, w_in, w_out in problems:
        alphas.append(tmvn.upper_orthant_prob(m, S, np.zeros(m.size), rng=0))
        route, n = _route(m, S, w_in, w_out, rtol)
        routes.append(route)
        points.append(n)
    if routes.count("exact") == len(routes):
        return float(np.median(alphas)), "closed form", 0.0
    share = "/".join(f"{100 * routes.count(r) / len(routes):.0f}" for r in ("bound", "light", "direct"))
    return float(np.median(alphas)), share, float(np.median(points))


def _copy_time(d, reps=15):
    a, b = np.ones((d, d)), np.empty((d, d))
    ts = []
    for _ in range(reps):
        t0 = time.process_time()
        np.copyto(b, a)
        ts.append(time.process_time() - t0)
    return float(np.median(ts))


def run(domain, agent, rho, windows, seed, grid_prune=None, ask=None):
    overrides = {"grid_prune": grid_prune} if agent == "ktd-fb-unknown" and grid_prune is not None else None
    ask = ask if ask and agent != "ktd" else {}
    warm = Session(SessionConfig(domain, agent, *rho, seed=seed + 1, **ask), agent_overrides=overrides)   # kernels loaded
    warm_trainer = SimulatedTrainer(reference_policy(domain), *rho, seed=warm.trainer_seed)
    for _ in range(20):
        warm.step(warm_trainer)
    sess = Session(SessionConfig(domain, agent, *rho, seed=seed, **ask), agent_overrides=overrides)
    trainer = SimulatedTrainer(reference_policy(domain), *rho, seed=sess.trainer_seed)
    clock, labels = Clock(), []
    _instrument(clock, sess, labels)
    try:
        return sess.agent.dim, _windows(sess, trainer, clock, labels, windows)
    finally:
        _restore()


def _windows(sess, trainer, clock, labels, windows):
    d = sess.agent.dim
    rows = []
    for lo, hi in windows:
        while sess.t < lo:
            sess.step(trainer)
        copy = _copy_time(d)
        clock.total = dict.fromkeys(PIECES, 0.0)
        clock.overhead = 0.0
        labels.clear()
        alive = getattr(sess.agent, "alive", None)
        points = 0
        t0 = time.process_time()
        for _ in range(hi - lo):
            sess.step(trainer)
            if alive is not None:
                points += sess.agent.alive.size
        step = (time.process_time() - t0 - clock.overhead) / (hi - lo)
        copy = 0.5 * (copy + _copy_time(d))
        pieces = {p: v / (hi - lo) / copy for p, v in clock.total.items()}
        grid = points / (hi - lo) if alive is not None else float("nan")
        rows.append((lo, hi, step * 1e3, step / copy, pieces, _label_stats(list(labels), tmvn.DEFAULT_QMC_RTOL), grid))
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--domains", nargs="+", default=["octopus", "acrobot"])
    ap.add_argument("--agents", nargs="+", default=["ktd", "ktd-fb", "bql-ps"])
    ap.add_argument("--rhos", nargs="+", default=["1,1", "0.8,0.7"])
    ap.add_argument("--windows", nargs="+", default=["0:100", "450:550", "1950:2050"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--grid-prune", type=float, default=None,
                    help="the unknown-accuracy agent's grid_prune (default: the domain preset's; 0: the exact filter)")
    ap.add_argument("--neighbour", action="store_true", help="run a second copy of this command beside it")
    ap.add_argument("--label-budget", type=float, default=1.0, help="the share of steps asked (default 1: every step)")
    ap.add_argument("--query", default="active", help="the query rule under a budget below 1 (default active)")
    args = ap.parse_args()
    neighbour = None
    if args.neighbour:
        argv = [a for a in sys.argv[1:] if a != "--neighbour"]
        neighbour = subprocess.Popen([sys.executable, __file__, *argv], stdout=subprocess.DEVNULL)
    windows = [tuple(int(x) for x in w.split(":")) for w in args.windows]
    print(f"{'domain':8s} {'agent':15s} {'rho':8s} {'steps':>10s} {'ms':>7s} {'copies':>6s} "
          + " ".join(f"{p:>8s}" for p in PIECES) + f" {'alpha':>7s} {'bound/light/direct %':>20s} {'points':>7s} {'grid':>5s}")
    try:
        with threadpool_limits(1):
            for domain in args.domains:
                for agent in args.agents:
                    for rho_text in args.rhos:
                        if agent == "ktd" and rho_text != args.rhos[0]:
                            continue   # KTD ignores the labels
                        rho = tuple(float(x) for x in rho_text.split(","))
                        ask = ({"label_budget": args.label_budget, "query": args.query} if args.label_budget < 1
                               else None)
                        d, rows = run(domain, agent, rho, windows, args.seed, args.grid_prune, ask)
                        for lo, hi, ms, copies, pieces, (alpha, routes, points), grid in rows:
                            print(f"{domain:8s} {agent:15s} {rho_text:8s} {lo:>5d}-{hi:<4d} {ms:7.2f} {copies:6.2f} "
                                  + " ".join(f"{pieces[p]:8.2f}" for p in PIECES)
                                  + f" {alpha:7.4f} {routes:>20s} {points:7.0f} {grid:5.1f}", flush=True)
    finally:
        if neighbour is not None:
            neighbour.terminate()


if __name__ == "__main__":
    main()
