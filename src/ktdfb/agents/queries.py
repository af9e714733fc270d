"""Asking for labels under a budget: which steps a trainer is asked about.

The paper's trainer labels every step.  A person cannot, so an agent that learns from
feedback may ask about a fraction ``B`` of the steps (its *label budget*) and choose which
by a *query rule*.  Each step, after the agent has chosen action a in state s, the rule
gives the step a score; a pacer asks when the score clears a running threshold, spending
the budget without looking ahead.

Notation (as in docs/agents.md, "Asking for labels"): Q ~ N(q, C) is the agent's
posterior over the M Q-values of s (what ``act`` computed); p = Pr(a is optimal) =
Pr(Q_a >= Q_b for every b), an (M - 1)-dimensional orthant probability of the
differences D_a Q; h(x) = -x log2 x - (1 - x) log2 (1 - x) the binary entropy.  The
trainer says "good" with probability rho_tp when a is optimal and 1 - rho_tn when it is
not (Sec. 3), so Pr(good) = g = rho_tp p + (1 - rho_tn)(1 - p).

=================  ========================================================================
rule               score of the step
=================  ========================================================================
``"active"``       I = h(g) - p h(rho_tp) - (1 - p) h(rho_tn): the bits of information the
                   label carries about whether a is optimal (eq. 1 of docs/agents.md); 0 for
                   an uninformative trainer (rho = 0.5), h(p) for a perfect one
``"uncertainty"``  h(p): how unsure the agent is that a is optimal, whatever the trainer
``"early"``        a uniform draw, paced early (the schedule without a score)
``"random"``       a uniform draw, paced evenly: B of the steps, chosen uniformly
=================  ========================================================================

With unknown accuracy the rates are the posterior means of rho_tp and rho_tn over the
grid (the label's information about optimality, the accuracy marginalised).

The pacer.  Labels are worth most while the agent knows least, so the budget is spent
early: over a horizon of H steps (the trial's length, a live session's step limit;
:data:`DEFAULT_HORIZON` where none is known) the questions allowed by step t are
A(t) = B H (t / H)^SPEND (SPEND = :data:`SPEND`), B t after H, so A(H) = B H.  The
questions of a trial so depend on its length: under a budget, a trial of N steps is not
the first N steps of a longer one (every step asked, it is).  Let n be the questions asked so far; the
step is asked about when it is owed one (n + 1 <= A(t)) and either its score reaches the
threshold tau or the agent has fallen ``BEHIND`` questions behind (n + 1 + BEHIND <=
A(t)).  So n never exceeds A(t) and never falls more than ``BEHIND`` + 1 below it: a
trial of H steps asks B H within ``BEHIND`` + 1 questions.  tau tracks the (1 - r)-quantile
of log10 of the scores, r = min(1, A'(t)) the rate the schedule asks for at step t
(tau <- tau + ETA ([score >= tau] - r), a stochastic-approximation quantile), so that the
questions go to the highest-scoring steps as they come.  The ``random`` rule is paced
evenly instead, A(t) = B t: B of the steps, chosen uniformly; ``early`` is the same
uniform draw under the early schedule (what the schedule alone is worth).
"""

from __future__ import annotations

import math

import numpy as np

from ..maths import tmvn
from ..maths.feedback import difference_matrix

__all__ = ["QUERY_RULES", "DEFAULT_QUERY", "DEFAULT_HORIZON", "SPEND", "Asker", "allowance", "binary_entropy", "label_information", "check_budget"]

QUERY_RULES = ("active", "uncertainty", "early", "random")
DEFAULT_QUERY = "active"
BEHIND = 2
"""questions the pacer may fall behind its budget before it asks whatever the score"""
ETA = 0.05
"""the threshold's step, in decades of the score"""
SPEND = 0.4
"""the early schedule's exponent: A(t) = B H (t / H)^SPEND questions by step t"""
DEFAULT_HORIZON = 2000
"""the horizon of a session whose length is not known (a live session without a step limit)"""
_FLOOR = 1e-300


def check_budget(label_budget, query) -> tuple[float, str]:
    """(label_budget, query) checked: a budget in (0, 1] and a known rule (ValueError)."""
    if isinstance(label_budget, bool) or not isinstance(label_budget, (int, float)) or not (
            0.0 < label_budget <= 1.0):
        raise ValueError(f"label_budget must be a number in (0, 1], got {label_budget!r}"[:200])
    if query not in QUERY_RULES:
        raise ValueError(f"query must be one of {', '.join(QUERY_RULES)}, got {query!r}"[:200])
    return float(label_budget), query


def allowance(t: int, budget: float, horizon: int, early: bool = True) -> tuple[float, float]:
    """(A(t), r(t)): the questions the pacer allows by step t, and the rate min(1, A'(t))
    it asks for there; even pacing (``early=False``) is A(t) = B t, r = B."""
    if not early or t >= horizon:
        return budget * t, budget
    x = t / horizon
    return budget * horizon * x ** SPEND, min(1.0, budget * SPEND * x ** (SPEND - 1.0))


def binary_entropy(x: float) -> float:
    """h(x) in bits (0 at 0 and 1)."""
    if x <= 0.0 or x >= 1.0:
        return 0.0
    return -(x * math.log2(x) + (1.0 - x) * math.log2(1.0 - x))


def label_information(p: float, rho_tp: float, rho_tn: float) -> float:
    """I = h(g) - p h(rho_tp) - (1 - p) h(rho_tn), g = rho_tp p + (1 - rho_tn)(1 - p): the
    mutual information in bits between the label and the event "the action is optimal"."""
    g = rho_tp * p + (1.0 - rho_tn) * (1.0 - p)
    return max(0.0, binary_entropy(g) - p * binary_entropy(rho_tp) - (1.0 - p) * binary_entropy(rho_tn))


def prob_action_optimal(q_mean, q_cov, action: int, rng) -> float:
    """Pr(Q_action >= Q_b for every b) under Q ~ N(q_mean, q_cov): one orthant probability
    of the M - 1 differences (exact for M <= 3, QMC with ``rng`` above)."""
    D = difference_matrix(q_mean.size, action)
    cov = D @ q_cov @ D.T
    return float(tmvn.upper_orthant_prob(D @ q_mean, 0.5 * (cov + cov.T), np.zeros(q_mean.size - 1), rng=rng))


class Asker:
    """Which steps to ask the trainer about, at ``label_budget`` of the steps by ``query``.

    ``seed``: the asker's own stream (the random rule's draws, QMC points of p): the
    agent's, the environment's and the trainer's streams are not touched.  ``offered``,
    ``asked``: steps seen and questions asked so far; ``scores``: the last score.
    """

    def __init__(self, label_budget: float, query: str, *, seed=None, horizon: int | None = None):
        self.budget, self.query = check_budget(label_budget, query)
        if horizon is not None and (isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer))
                                    or horizon < 1):
            raise ValueError(f"horizon must be a positive integer, got {horizon!r}"[:200])
        self.horizon = DEFAULT_HORIZON if horizon is None else int(horizon)
        self.rng = np.random.default_rng(seed)
        self.offered = self.asked = 0
        self.tau = math.log10(max(self.budget, 1e-3)) - 1.0   # a start the quantile moves from
        self.score: float | None = None

    def score_of(self, agent, state, action) -> float:
        """The rule's score of asking about ``action`` in ``state`` (what ``agent.act``
        last computed for it: :meth:`ktdfb.agents.KTDAgent.q_of_last_act`)."""
        if self.query in ("random", "early"):
            return float(self.rng.random())
        q_mean, q_cov = agent.q_of_last_act(state)
        p = prob_action_optimal(q_mean, q_cov, int(action), self.rng)
        if self.query == "uncertainty":
            return binary_entropy(p)
        rho_tp, rho_tn = agent.trainer_accuracy()
        return label_information(p, rho_tp, rho_tn)

    def ask(self, agent, state, action) -> bool:
        """Whether to ask about this step (counted as offered, and asked if so)."""
        self.offered += 1
        if self.budget >= 1.0:
            self.asked += 1
            return True
        self.score = self.score_of(agent, state, action)
        allowed, rate = allowance(self.offered, self.budget, self.horizon, self.query != "random")
        above = math.log10(max(self.score, _FLOOR)) >= self.tau
        self.tau += ETA * ((1.0 if above else 0.0) - rate)
        owed = allowed - self.asked
        ask = owed >= 1.0 - 1e-9 and (above or owed >= 1.0 + BEHIND - 1e-9)
        self.asked += ask
        return ask
