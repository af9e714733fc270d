"""The reruns against the summaries they replaced: each row of the summaries file that the
results page once pooled (``docs/results/summaries_without_records.csv``, removed in
0.12.0; read from git) beside the committed records of the same cell and seeds, with
z = (records - summary) / the two standard errors combined.  A row of one trial is
compared with the spread between its cell's trials.  docs/reproduction.md quotes it.

Run:  .venv/bin/python benchmarks/summaries_vs_records.py [--rev 4335348] [--top 12]
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import pathlib
import subprocess

from ktdfb.experiments import cells
from ktdfb.experiments.analysis import every_step_asked, finished_at, longest_trials, mean_se
from ktdfb.experiments.store import read_records

ROOT = pathlib.Path(__file__).resolve().parents[1]
SUMMARIES = "docs/results/summaries_without_records.csv"


def _seeds(text):
    out = set()
    for part in text.split():
        lo, _, hi = part.partition("-")
        out.update(range(int(lo), int(hi or lo) + 1))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rev", default="4335348", help="a commit that still holds the summaries file")
    ap.add_argument("--top", type=int, default=12, help="rows to print, largest |z| first")
    args = ap.parse_args()
    text = subprocess.run(["git", "show", f"{args.rev}:{SUMMARIES}"], cwd=ROOT, capture_output=True, text=True,
                          check=True).stdout
    records = [r for r in longest_trials(read_records(sorted((ROOT / "docs/results/records").glob("*.csv")), []))
               if every_step_asked(r)]
    rows = []
    for s in csv.DictReader(io.StringIO(text)):
        variant = "" if s["variant"].startswith("default") else s["variant"]   # a default row is the default trials
        rho, step = (float(s["rho_tp"]), float(s["rho_tn"])), int(s["step"])
        have = cells._perfect(records, s["domain"], s["agent"], step, rho, variant)
        vals = [finished_at(have[k], step) for k in sorted(_seeds(s["seeds"])) if k in have]
        m, se = mean_se(vals)
        if len(vals) == 1:
            _, se_all = mean_se([finished_at(r, step) for r in have.values()])
            spread = math.sqrt(2) * se_all * math.sqrt(len(have))
        else:
            spread = math.hypot(se, float(s["se"]))
        gap = m - float(s["mean"])
        z = gap / spread if spread > 0 else (0.0 if abs(gap) < 1e-9 else math.inf)
        rows.append((abs(z), z, s, m, se, len(vals)))
    rows.sort(key=lambda r: r[0], reverse=True)
    same = sum(1 for r in rows if abs(r[3] - float(r[2]["mean"])) < 0.005)
    print(f"{len(rows)} summary rows against their records; equal to 0.005: {same}; |z| > 2: "
          f"{sum(1 for r in rows if r[0] > 2)}\n")
    print("| z | figure | domain | agent | variant | step | summary (trials) | records (trials) |\n|---|---|---|---|---|---|---|---|")
    for _, z, s, m, se, n in rows[:args.top]:
        print(f"| {z:+.2f} | {s['figure']} | {s['domain']} | {s['agent']} | {s['variant']} | {s['step']} | "
              f"{float(s['mean']):.2f} +- {float(s['se']):.2f} ({s['trials']}) | {m:.2f} +- {se:.2f} ({n}) |")


if __name__ == "__main__":
    main()
