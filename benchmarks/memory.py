"""Peak memory of a short trial per agent: the process's peak resident set (ru_maxrss),
one fresh process per agent, beside the size of the agent's covariance state.

Run:  .venv/bin/python benchmarks/memory.py [--domain octopus] [--steps 60] [--agents ...]

The unknown-accuracy agent holds one lower triangle of Sigma per grid point (36 at the
default 6 x 6 grid), each a (d, d) array: 36 x 2656^2 x 8 B = 2.03 GB on the octopus.
Pruning grid points moves the survivors down inside that array (no second grid is made),
so the peak is that state plus the process's own.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

_CHILD = """
import json, resource, sys, time
from ktdfb.experiments.runner import TrialConfig, run_trial
from ktdfb.domains.presets import PRESETS
domain, agent, steps = sys.argv[1], sys.argv[2], int(sys.argv[3])
t0 = time.time()
rec = run_trial(TrialConfig.of(domain, agent, seed=0, steps=steps))
print(json.dumps({"peak_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
                  "dim": PRESETS[domain].features().dim, "s": time.time() - t0}))
"""


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--domain", default="octopus")
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--agents", nargs="+", default=["ktd", "ktd-fb", "bql-ps", "ktd-fb-unknown"])
    args = ap.parse_args()
    print(f"{args.domain}, {args.steps} steps, seed 0: peak resident memory of one trial's process")
    print("| agent | peak RSS (GB) | Sigma state (GB) |\n|---|---|---|")
    for agent in args.agents:
        out = subprocess.run([sys.executable, "-c", _CHILD, args.domain, agent, str(args.steps)],
                             capture_output=True, text=True, check=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        copies = 36 if agent == "ktd-fb-unknown" else 1
        print(f"| {agent} | {r['peak_gb']:.2f} | {copies * r['dim'] ** 2 * 8 / 1e9:.2f} |", flush=True)


if __name__ == "__main__":
    main()
