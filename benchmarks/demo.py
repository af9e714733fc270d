"""What ``make demo``'s job costs once installed: the wall time of the demo
(``python -m ktdfb.frontends.demo``), cold (an empty numba cache of its own: the kernels
compile) and warm (that cache filled by the cold run).

Run:  .venv/bin/python benchmarks/demo.py [--against OTHER/src] [--rounds N]

``--against SRC`` times a cold demo of the package in another checkout's ``src``
(``git worktree add /tmp/old REV``) after each round's, alternating the two ``--rounds``
times, and prints the spread of each and the ratio of their means.  Installing is not
timed here: ``git clone`` then ``PIP_NO_CACHE_DIR=1 make demo`` on a fresh clone times
the whole (docs/performance.md).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time

from _timing import fresh_env, span


def _demo(cache: str, src: str | None = None) -> float:
    """Wall seconds of one demo, writing into a temporary folder, with numba's cache ``cache``."""
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "ktdfb.frontends.demo", "--out", out], capture_output=True, check=True,
                       env=fresh_env(cache, src))
        return time.perf_counter() - t0



def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--against", metavar="SRC", help="also time a cold demo of the package in SRC (another "
                    "checkout's src folder, put first on PYTHONPATH), alternating")
    ap.add_argument("--rounds", type=int, default=1, help="rounds of cold and warm (and --against's cold) runs")
    args = ap.parse_args()
    colds, warms, others = [], [], []
    for _ in range(args.rounds):
        with tempfile.TemporaryDirectory() as cache:
            colds.append(_demo(cache))
            warms.append(_demo(cache))
        if args.against:
            with tempfile.TemporaryDirectory() as cache:
                others.append(_demo(cache, args.against))
        print(f"round {len(colds)}: cold {colds[-1]:.1f} s, warm {warms[-1]:.1f} s"
              + (f", cold {args.against} {others[-1]:.1f} s" if others else ""), flush=True)
    print(f"\ndemo cold {span(colds)} s, warm {span(warms)} s")
    if others:
        print(f"{args.against}: cold {span(others)} s; ratio of the cold means {sum(colds) / sum(others):.2f}")


if __name__ == "__main__":
    main()
