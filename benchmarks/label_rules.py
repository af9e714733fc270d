"""The query rules side by side: KTD+FB's finished episodes under a label budget, per rule.

Run:  .venv/bin/python benchmarks/label_rules.py [--seeds 600:620] [--jobs 2]

For each classic domain, KTD+FB with a perfect trainer at the budget its target names
(pendulum and acrobot B = 0.1, mountain car B = 0.02), 2000 steps, seeds ``--seeds``
(600-619 by default: none of the results page's): every step asked (B = 1), then each
rule of ``ktdfb.agents.queries`` at that budget.  It prints the mean finished episodes (+- s.e.)
and the labels given per trial, and Welch's p of each rule against ``random``.  Every
number is a function of the seeds and the code (the trials are ``ktdfb run``'s).
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf

from ktdfb.experiments.analysis import mean_se, welch
from ktdfb.experiments.runner import TrialConfig, run_trial
from ktdfb.agents.queries import QUERY_RULES

BUDGET = {"pendulum": 0.1, "mountain-car": 0.02, "acrobot": 0.1}


def _trial(job):
    domain, budget, rule, seed = job
    rec = run_trial(TrialConfig.of(domain, "ktd-fb", seed=seed, steps=2000, label_budget=budget, query=rule))
    return job, rec["finished"], rec["labels"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="600:620", help="FIRST:STOP (default 600:620)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--domains", nargs="*", default=list(BUDGET))
    args = ap.parse_args()
    first, stop = (int(x) for x in args.seeds.split(":"))
    jobs = [(d, b, rule, s) for d in args.domains for b, rules in ((1.0, ("every step",)), (BUDGET[d], QUERY_RULES))
            for rule in rules for s in range(first, stop)]
    runs = {}
    with cf.ProcessPoolExecutor(args.jobs) as pool:
        for (d, b, rule, _), finished, labels in pool.map(_trial, [(d, b, "active" if r == "every step" else r, s)
                                                                     for d, b, r, s in jobs]):
            runs.setdefault((d, b, "every step" if b == 1.0 else rule), []).append((finished, labels))
    print(f"seeds {first}-{stop - 1}, 2000 steps, KTD+FB, perfect trainer")
    print("| domain | B | rule | finished | labels | p against random |")
    print("|---|---|---|---|---|---|")
    for d in args.domains:
        rand = [f for f, _ in runs[d, BUDGET[d], "random"]]
        for b, rule in [(1.0, "every step")] + [(BUDGET[d], r) for r in QUERY_RULES]:
            f = [x for x, _ in runs[d, b, rule]]
            m, se = mean_se(f)
            lab = sum(n for _, n in runs[d, b, rule]) / len(f)
            p = "" if rule == "random" else f"{welch(f, rand):.2g}"
            print(f"| {d} | {b:g} | {rule} | {m:.2f} +- {se:.2f} | {lab:.0f} | {p} |")


if __name__ == "__main__":
    main()
