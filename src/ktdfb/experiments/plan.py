"""What ``ktdfb reproduce`` runs: the trials of Table 2 and Figures 2-3 at the paper's
horizons and trial counts (:func:`ktdfb.experiments.analysis.horizons`), the octopus at the
paper's scale (:func:`paper_scale_plan`) and the label budgets beyond the paper
(:func:`fewer_labels_plan`).  :data:`FAMILIES` names each family of the results page's
cells with the one command that reruns it."""

from __future__ import annotations

from ..agents import AGENTS
from ..agents.queries import DEFAULT_QUERY
from ..domains.presets import CLASSIC_DOMAINS, DOMAINS
from .analysis import horizons
from .fewer_labels import BUDGETS, RULES, STEPS
from .runner import TrialConfig

__all__ = ["FAMILIES", "FEWER_LABELS", "FIG3_RHOS", "PAPER_SCALE_VARIANT", "fewer_labels_plan", "paper_scale_plan",
           "reproduce_plan"]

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


PAPER_SCALE_VARIANT = "control step of 2 RK4 sub-steps (2009 release: 25)"
"""the octopus at the paper's own scale: the variant whose counts are the paper's"""
PAPER_SCALE_RHOS = (0.5, 0.6, 0.7, 0.8, 0.9)
"""Figure 3's accuracies at the paper's scale, besides rho = 1 (the agents' own trials)"""


def paper_scale_plan(n_trials=None) -> list[TrialConfig]:
    """The octopus at the paper's scale (:data:`PAPER_SCALE_VARIANT`), in the paper's design:
    each agent's 40 trials of 12000 steps with a perfect trainer (Table 2 is read at step
    4000 of them, Figure 2 to 12000), KTD+FB's at each rho of :data:`PAPER_SCALE_RHOS`, and
    the adversarial check (rho = 0, 10 trials of Table 2's 4000 steps, beside rho = 1's
    first 4000).  ``n_trials`` replaces the 40 (and the check's 10, where smaller)."""
    hz = horizons("octopus")
    n = n_trials or hz["trials"]
    v = PAPER_SCALE_VARIANT
    cfgs = [TrialConfig.of("octopus", a, 1.0, 1.0, s, hz["figure2"], variant=v) for a in AGENTS for s in range(n)]
    cfgs += [TrialConfig.of("octopus", "ktd-fb", r, r, s, hz["figure3"], variant=v)
             for r in PAPER_SCALE_RHOS for s in range(n)]
    cfgs += [TrialConfig.of("octopus", "ktd-fb", 0.0, 0.0, s, hz["table2"], variant=v) for s in range(min(n, 10))]
    return cfgs


FEWER_LABELS: dict[str, dict[str, tuple]] = {
    "ktd-fb": {"rhos": ((1.0, 1.0), (0.8, 0.7)), "budgets": BUDGETS},
    "ktd-fb-unknown": {"rhos": ((0.8, 0.7),), "budgets": (0.05, 0.1, 0.2)},
}
"""the label-budget design on the classic domains (20 trials of 2000 steps per cell, each
rule of :data:`ktdfb.experiments.fewer_labels.RULES` below B = 1): per agent, the trainer's
accuracies and the budgets; the octopus: KTD+FB at rho = 1, B in :data:`FEWER_LABELS_OCTOPUS`, 10 trials of
4000 steps"""
FEWER_LABELS_OCTOPUS = (0.05, 0.2)


def fewer_labels_plan(domains, n_trials=None) -> list[TrialConfig]:
    """The results page's "Fewer labels" trials on ``domains`` (:data:`FEWER_LABELS`):
    each cell's seeds 0..19 (octopus 0..9, ``n_trials`` replacing either) at the section's
    horizon (:data:`ktdfb.experiments.fewer_labels.STEPS`)."""
    cfgs = []
    for d in domains:
        if d == "octopus":
            design: dict[str, dict[str, tuple]] = {"ktd-fb": {"rhos": ((1.0, 1.0),), "budgets": FEWER_LABELS_OCTOPUS}}
            n = n_trials or 10
        else:
            design, n = FEWER_LABELS, n_trials or 20
        for agent, cell in design.items():
            for (tp, tn) in cell["rhos"]:
                for b in cell["budgets"]:
                    for q in (RULES if b < 1.0 else (DEFAULT_QUERY,)):
                        cfgs += [TrialConfig.of(d, agent, tp, tn, s, STEPS[d], label_budget=b, query=q)
                                 for s in range(n)]
    return cfgs


def _deviation_plan():
    from .deviations import DEFAULT_AGENTS, variant_trials
    from .variants import VARIANTS

    return variant_trials([v for v in VARIANTS if not v.default], DEFAULT_AGENTS)


FAMILIES = (
    ("Table 2, Figures 2-3: the classic domains", "ktdfb reproduce all --store full.sqlite --out full",
     lambda: reproduce_plan("all", CLASSIC_DOMAINS)[0]),
    ("the octopus (default settings)", "ktdfb reproduce all --domains octopus --store octopus.sqlite --out octopus",
     lambda: reproduce_plan("all", ("octopus",))[0]),
    ("the octopus at the paper's scale", "ktdfb reproduce paper-scale --store paper_scale.sqlite --out paper_scale",
     paper_scale_plan),
    ("fewer labels", f"ktdfb reproduce fewer-labels --domains {' '.join(DOMAINS)} "
     "--store fewer.sqlite --out fewer", lambda: fewer_labels_plan(DOMAINS)),
    ("deviations (KTD+FB and KTD)", "python -m ktdfb.experiments.deviations --store deviations.sqlite",
     _deviation_plan),
)
"""(name, the command that reruns it, its trials) of each family of the results page's cells;
each command takes ``--address tcp://HOST:PORT`` to run on a Dask cluster"""

