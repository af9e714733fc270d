"""Rerun committed records in full under the current code and say which give the same
episode ends, bit for bit.

Run:  .venv/bin/python benchmarks/rerun_records.py --agent ktd-fb-unknown \\
          --domains pendulum mountain-car acrobot [--seeds 0:100] [--steps N]

Only records that name this machine's platform are rerun (``ktdfb.experiments.runner.
numerics_platform``; records of other platforms cannot be checked here).  Each is rerun
for its whole length, not the test suite's first episode (``tests/test_results.py``),
so this is the check a change that may move last bits (such as the lazy grid's default,
``AgentConfig.grid_prune``) needs before the stored cells can keep their records.
One line per record, then a count per domain.
"""

from __future__ import annotations

import argparse
import pathlib
import time

from threadpoolctl import threadpool_limits

from ktdfb.experiments.runner import TrialConfig, numerics_platform, run_trial
from ktdfb.experiments.store import read_csv_export

RECORDS = pathlib.Path(__file__).resolve().parents[1] / "docs" / "results" / "records"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--agent", required=True)
    ap.add_argument("--domains", nargs="+", default=["pendulum", "mountain-car", "acrobot"])
    ap.add_argument("--seeds", default="0:100", help="LO:HI, the seeds to rerun (default 0:100)")
    ap.add_argument("--steps", type=int, default=None, help="only the records of this many steps (default: all)")
    args = ap.parse_args()
    lo, hi = (int(x) for x in args.seeds.split(":"))
    here = numerics_platform()
    with threadpool_limits(1):
        for domain in args.domains:
            path = RECORDS / f"{domain}_{args.agent}.csv"
            recs = sorted((r for r in (read_csv_export(path) if path.exists() else [])
                           if r.get("platform") == here and lo <= r["config"]["seed"] < hi
                           and args.steps in (None, r["config"]["steps"])),
                          key=lambda r: (r["config"]["seed"], r["config"]["steps"]))
            same = 0
            for r in recs:
                t0 = time.process_time()
                again = run_trial(TrialConfig.from_record(r["config"]))
                ok = again["episode_ends"] == r["episode_ends"]
                same += ok
                variant = f" variant {r['config']['variant']!r}" if r["config"].get("variant") else ""
                print(f"{domain}{variant} seed {r['config']['seed']} steps {r['config']['steps']}: "
                      f"{'same' if ok else 'DIFFERENT'} ({len(r['episode_ends'])} episode ends stored, "
                      f"{len(again['episode_ends'])} now; {time.process_time() - t0:.0f} s)", flush=True)
            print(f"{domain} {args.agent}: {same} of {len(recs)} records of this platform rerun bit for bit", flush=True)


if __name__ == "__main__":
    main()
