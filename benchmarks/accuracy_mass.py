"""Where the unknown-accuracy agent's posterior over the trainer's accuracy ends, under a
label budget: its mass on the true (rho_tp, rho_tn) cell at the end of each trial.

Run:  .venv/bin/python benchmarks/accuracy_mass.py [--domains pendulum mountain-car acrobot]
          [--seeds 0:20] [--budgets 0.1 1] [--rules active random] [--jobs 2]
          [--records docs/results/records/*_budget.csv] [--out benchmarks/data/accuracy_mass.csv]

Each trial is ``ktdfb run``'s (KTD+FB with unknown accuracy, a trainer of rho = (0.8, 0.7),
2000 steps, the seed's trial) run again with its final agent kept; the grid posterior's
mass on the cell (0.8, 0.7) is read from it, and its mass within one grid step (0.1) of it
in each rate (the 3 x 3 cells around it). With ``--records``, each rerun's finished
episodes must equal its committed record's (the trial is a pure function of its
configuration and code), so the masses belong to the records' trials.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import csv
import pathlib
import statistics
import sys
import tempfile

import numpy as np

from ktdfb.runs.evaluation import load_trained
from ktdfb.experiments.runner import TrialConfig, run_trial
from ktdfb.experiments.store import read_csv_export

RHO = (0.8, 0.7)


def _trial(job):
    domain, budget, rule, seed = job
    cfg = TrialConfig.of(domain, "ktd-fb-unknown", *RHO, seed=seed, steps=2000, label_budget=budget,
                         query=rule if budget < 1.0 else "active")
    with tempfile.TemporaryDirectory() as tmp:
        path = pathlib.Path(tmp) / "agent.npz"
        rec = run_trial(cfg, save_agent=path)
        agent, _ = load_trained(path)
    grid = list(agent.config.rho_grid)
    post = agent.rho_posterior()
    i, j = grid.index(RHO[0]), grid.index(RHO[1])
    near = float(post[max(i - 1, 0):i + 2, max(j - 1, 0):j + 2].sum())
    return job, rec["key"], rec["finished"], rec["labels"], float(post[i, j]), near


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--domains", nargs="*", default=["pendulum", "mountain-car", "acrobot"])
    ap.add_argument("--seeds", default="0:20", help="FIRST:STOP (default 0:20)")
    ap.add_argument("--budgets", type=float, nargs="*", default=[0.1, 1.0], help="B = 1: every step asked")
    ap.add_argument("--rules", nargs="*", default=["active", "random"])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--records", nargs="*", default=[], help="record CSVs to check the reruns against")
    ap.add_argument("--out", type=pathlib.Path, default=None, help="a CSV of the per-trial masses")
    args = ap.parse_args()
    first, stop = (int(x) for x in args.seeds.split(":"))
    known = {r["key"]: r for p in args.records for r in read_csv_export(p)}
    jobs = [(d, b, rule, s) for d in args.domains for b in args.budgets
            for rule in (args.rules if b < 1.0 else ["every step"]) for s in range(first, stop)]
    rows, bad = [], []
    with cf.ProcessPoolExecutor(args.jobs) as pool:
        for (d, b, rule, s), key, finished, labels, mass, near in pool.map(_trial, jobs):
            rec = known.get(key)
            if rec is not None and rec["finished"] != finished:
                bad.append((d, rule, s, rec["finished"], finished))
            rows.append({"domain": d, "label_budget": b, "query": rule, "seed": s, "finished": finished,
                         "labels": labels, "mass": mass, "mass_within_0.1": near, "record": "same" if rec is not None else "none"})
    print(f"KTD+FB, unknown accuracy, trainer rho = {RHO}, 2000 steps, seeds {first}-{stop - 1}: the grid "
          "posterior's mass on the true cell at the trial's end (the grid: 36 cells)")
    print("| domain | B | rule | trials | labels | mass: median | min | max | within 0.1 of it: median | "
          "checked against records |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for d in args.domains:
        for b in args.budgets:
            for rule in args.rules if b < 1.0 else ["every step"]:
                sel = [r for r in rows if (r["domain"], r["label_budget"], r["query"]) == (d, b, rule)]
                m = [r["mass"] for r in sel]
                print(f"| {d} | {b:g} | {rule} | {len(m)} | {statistics.fmean(r['labels'] for r in sel):.0f} | "
                      f"{statistics.median(m):.3f} | {min(m):.3f} | {max(m):.3f} | "
                      f"{statistics.median(r['mass_within_0.1'] for r in sel):.3f} | "
                      f"{sum(r['record'] == 'same' for r in sel)} |")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with open(args.out, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(sorted(rows, key=lambda r: (r["domain"], r["query"], r["seed"])))
    if bad:
        print(f"reruns that differ from their records: {bad}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    np.seterr(all="ignore")
    sys.exit(main())
