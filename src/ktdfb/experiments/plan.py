"""What ``ktdfb reproduce`` runs: the trials of Table 2 and Figures 2-3 at the paper's
horizons and trial counts (:func:`ktdfb.experiments.analysis.horizons`)."""

from __future__ import annotations

from ..agents import AGENTS
from ..agents.queries import DEFAULT_QUERY
from .analysis import horizons
from .runner import TrialConfig

__all__ = ["FIG3_RHOS", "reproduce_plan"]

#: ``reproduce``'s default domains (the octopus' trials take hours)
#: Figure 3's accuracies rho_tp = rho_tn, the adversarial side included
FIG3_RHOS = tuple(round(0.1 * i, 1) for i in range(11))


def reproduce_plan(what: str, domains, n_trials=None, quick=False, *, label_budget=1.0, query=DEFAULT_QUERY):
    """The trials ``ktdfb reproduce`` runs: (configs, horizons per domain, trials per
    domain, the rhos of Figure 3).  One run per (domain, agent, seed) serves Table 2
    and Figure 2 (at Figure 2's horizon when both are wanted); Figure 3 reuses the
    rho = 1 runs when they are at least as long as its horizon.  ``label_budget`` and
    ``query`` apply to the agents that learn from feedback (KTD takes no labels)."""
    def of(d, a, r, s, n):
        ask = {"label_budget": label_budget, "query": query} if AGENTS[a].uses_feedback else {}
        return TrialConfig.of(d, a, r, r, s, n, **ask)

    rhos = (0.0, 0.5, 1.0) if quick else FIG3_RHOS
    want_t2 = what in ("table2", "all")
    want_f2 = what in ("figure2", "all")
    want_f3 = what in ("figure3", "all")
    hz = {d: horizons(d) for d in domains}
    if quick:   # Figure 2 cut to Table 2's horizon
        for h in hz.values():
            h["figure2"] = h["table2"]
    trials = {d: n_trials or (4 if quick else hz[d]["trials"]) for d in domains}
    # one run per (domain, agent, seed) serves Table 2 and Figure 2 (the longer horizon)
    steps = {d: hz[d]["figure2"] if want_f2 else hz[d]["table2"] for d in domains}
    cfgs = []
    if want_t2 or want_f2:
        cfgs += [of(d, a, 1.0, s, steps[d]) for d in domains for a in AGENTS for s in range(trials[d])]
    if want_f3:
        cfgs += [of(d, "ktd-fb", r, s, hz[d]["figure3"]) for d in domains for r in rhos
                 for s in range(trials[d])
                 if not (r == 1.0 and steps[d] >= hz[d]["figure3"] and (want_t2 or want_f2))]
    return cfgs, hz, trials, rhos
