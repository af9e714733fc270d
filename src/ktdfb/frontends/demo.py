"""`make demo`: the main job on embedded defaults.

The quick reproduction of Table 2 (and Figures 2-3) for the three classic domains:
two trials per setting, 2000 steps, about two minutes on 2 cores (122-135 s measured,
its kernels compiling included).  Prints our numbers beside the paper's and where it wrote
the table, the figures and the CSVs.  The full run is
``ktdfb reproduce all --out DIR --store DIR/store.sqlite`` (100 trials).
"""

from __future__ import annotations

import argparse
import pathlib
import sys

from .cli import main as cli_main


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m ktdfb.frontends.demo", description=__doc__.splitlines()[0])
    p.add_argument("--out", type=pathlib.Path, required=True, help="output directory")
    p.add_argument("--trials", type=int, default=2, help="trials per setting (default 2)")
    args = p.parse_args(argv)
    print("ktdfb demo: quick reproduction of Table 2 and Figures 2-3 "
          f"(pendulum, mountain car, acrobot; {args.trials} trials per setting)\n", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    return cli_main(["reproduce", "all", "--quick", "--trials", str(args.trials), "--out", str(args.out),
                     "--store", str(args.out / "store.sqlite")])


if __name__ == "__main__":
    sys.exit(main())
