"""The size of a live session's store, and how long watch's and evaluate's loading and
replay take, per domain: a session of the default agent (unknown accuracy) stepped
without a page or labels, then finished as ``ktdfb live`` finishes it.

Run:  .venv/bin/python benchmarks/session_sizes.py [DOMAIN ...] [--steps 100] [--label-every K]

With no label every grid point holds the same posterior, stored once; ``--label-every K``
labels every K-th step with the trainer's reference verdict (the posteriors then differ,
and the points that labels have not pruned are stored each).
"""

from __future__ import annotations

import argparse
import pathlib
import subprocess
import sys
import tempfile
import time

from ktdfb.experiments.store import Store
from ktdfb.frontends.live.server import LiveRunner
from ktdfb.domains.references import reference_policy
from ktdfb.runs.session import SessionConfig


def _timed(argv):
    t0 = time.time()
    out = subprocess.run([sys.executable, "-m", "ktdfb.frontends.cli", *argv], capture_output=True, text=True)
    return time.time() - t0, (out.stdout.strip().splitlines() or [""])[-1][:90], out.returncode


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("domains", nargs="*", default=["pendulum", "mountain-car", "acrobot", "octopus"])
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--label-every", type=int, default=0, help="label every K-th step (default 0: none)")
    args = ap.parse_args()
    folder = pathlib.Path(tempfile.mkdtemp())
    print(f"labels: {'every ' + str(args.label_every) + ' steps' if args.label_every else 'none'}")
    print(f"| domain | store after {args.steps} steps (MB) | finish (s) | evaluate --episodes 5 (s) | replay (s) |")
    print("|---|---|---|---|---|")
    for dom in args.domains:
        path = folder / f"{dom}.sqlite"
        with Store(path) as st:
            runner = LiveRunner(SessionConfig(dom, "ktd-fb-unknown", window=10), store=st, session_id="s",
                                max_steps=args.steps)
            policy = reference_policy(dom) if args.label_every else None
            for _ in range(args.steps):
                frame = runner.advance()
                if policy is not None and frame["step"] % args.label_every == 0:
                    rec = runner.session.current
                    runner.session.label(rec.step, int(policy(rec.state)) == rec.action)
            t0 = time.time()
            runner.finish()
            finish = time.time() - t0
        size = sum(f.stat().st_size for f in folder.glob(f"{dom}.sqlite*")) / 1e6
        ev, _, rc_ev = _timed(["evaluate", "s", "--store", str(path), "--episodes", "5"])
        rp, said, rc_rp = _timed(["replay", "s", "--store", str(path)])
        ok = "" if rc_ev == rc_rp == 0 else f" (evaluate exit {rc_ev}, replay exit {rc_rp}: {said})"
        print(f"| {dom} | {size:.1f} | {finish:.1f} | {ev:.1f} | {rp:.1f} |{ok}", flush=True)
        path.unlink()


if __name__ == "__main__":
    main()
