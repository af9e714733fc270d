"""A variant's committed trials against the default trials of the same seeds: per seed,
the finished episodes at each horizon and whether the episode ends agree step for step,
then each horizon's means and Welch's p.

Run:  .venv/bin/python benchmarks/variant_vs_default.py --domain octopus --agent ktd-fb \\
          --variant "reference: heuristic, bend threshold 10" [--horizons 4000]

Reads ``docs/results/records`` (the perfect trainer's records of one agent).  Two trials of
one seed end the same episodes at the same steps when the variant changes nothing the
trial does; where a variant changes only rounding, agreement in every seed is the
strongest evidence a record gives, and Welch's p compares the cells where they differ.
"""

from __future__ import annotations

import argparse
import pathlib

from ktdfb.experiments.analysis import finished_at, mean_se, welch
from ktdfb.experiments.cells import _perfect
from ktdfb.experiments.store import read_csv_export
from ktdfb.experiments.variants import find_variant

RECORDS = pathlib.Path(__file__).resolve().parents[1] / "docs" / "results" / "records"


def by_seed(records, domain, agent, variant, steps):
    """The perfect trainer's records of one cell that hold ``steps`` steps, by seed (the
    results page's own selection)."""
    return _perfect(records, domain, agent, steps, variant=variant)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--domain", required=True)
    ap.add_argument("--agent", required=True)
    ap.add_argument("--variant", required=True, help="the variant's name (ktdfb.experiments.variants)")
    ap.add_argument("--horizons", type=int, nargs="+", default=None,
                    help="steps at which to count finished episodes (default: the variant's longest trial)")
    args = ap.parse_args()
    v = find_variant(args.domain, args.variant)
    if v.default:
        ap.error(f"--variant names the default settings of {args.domain!r}: nothing to compare")
    path = RECORDS / f"{args.domain}_{args.agent}.csv"
    if not path.exists():
        ap.error(f"no records of {args.agent!r} on {args.domain!r} ({path.name})")
    records = read_csv_export(path)
    ran = by_seed(records, args.domain, args.agent, v.name, 1)
    if not ran:
        ap.error(f"no records of the variant {v.name!r}")
    horizons = args.horizons or [max(r["config"]["steps"] for r in ran.values())]
    for h in horizons:
        var = by_seed(records, args.domain, args.agent, v.name, h)
        dflt = by_seed(records, args.domain, args.agent, "", h)
        seeds = sorted(set(var) & set(dflt))
        same = [s for s in seeds if [e for e in var[s]["episode_ends"] if e <= h]
                == [e for e in dflt[s]["episode_ends"] if e <= h]]
        print(f"steps {h}: {len(seeds)} seeds with both ({len(var)} variant, {len(dflt)} default)")
        for s in seeds:
            a, b = finished_at(dflt[s], h), finished_at(var[s], h)
            print(f"  seed {s}: default {a}, variant {b}, episode ends {'same' if s in same else 'DIFFERENT'}")
        if len(seeds) >= 2:
            a = [finished_at(dflt[s], h) for s in seeds]
            b = [finished_at(var[s], h) for s in seeds]
            (ma, sa), (mb, sb) = mean_se(a), mean_se(b)
            p = welch(a, b)
            print(f"  finished, default {ma:.2f} +- {sa:.2f}; variant {mb:.2f} +- {sb:.2f}; Welch p {p:.3g}; "
                  f"episode ends the same in {len(same)} of {len(seeds)} seeds")


if __name__ == "__main__":
    main()
