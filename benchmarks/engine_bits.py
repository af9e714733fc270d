"""Do two versions of the compiled engines give the same numbers, bit for bit?

Run:  .venv/bin/python benchmarks/engine_bits.py --against OTHER/src [--problems N]

Draws ``N`` seeded random problems (k = 1-7 constraints, a third with a free coordinate,
means from near the boundary to deep in a tail) and computes, for each, the truncated and
the complement moments (``maths.tmvn``), the log probability alone (of the problem, and of
a batch of three around it), and the feedback posterior of y for a random label and
accuracy (``maths.feedback.feedback_y_posterior``), once with this checkout's package
and once with the package in ``OTHER/src`` (``git worktree add /tmp/old REV``), each in a
fresh process with an empty numba cache of its own; prints how many values each gave and
whether their bytes are equal.  A change meant to leave results alone (how kernels are
compiled, not what they compute) passes it before the record rerun check.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile

from _timing import fresh_env

_DUMP = """
import sys, warnings
import numpy as np
from ktdfb.maths import tmvn
from ktdfb.maths.feedback import feedback_y_posterior

warnings.simplefilter("ignore")
rng = np.random.default_rng(20261225)
out, failed = [], 0
for n in range(int(sys.argv[2])):
    k = int(rng.integers(1, 8))
    A = rng.normal(size=(k, k))
    S = A @ A.T + rng.uniform(0.01, 1.0) * np.eye(k)
    m = rng.normal(scale=rng.choice([0.3, 1.0, 4.0]), size=k)
    lo = rng.normal(scale=2.0, size=k)
    if k > 1 and rng.uniform() < 0.3:
        lo[rng.integers(k)] = -np.inf
    for f in (tmvn.truncated_moments, tmvn.complement_moments):
        try:
            r = f(m, S, lo, rng=np.random.default_rng(n))
            out += [np.ravel(np.asarray(x, float)) for x in (r.prob, r.log_prob, r.mean, r.cov)]
        except (ValueError, FloatingPointError):
            failed += 1
            out.append(np.array([-1.0]))
    try:   # probabilities alone (for k <= 2 a kernel of their own), one problem and a batch of three
        out.append(np.ravel(tmvn.log_upper_orthant_prob(m, S, lo, rng=np.random.default_rng(n))))
        out.append(np.ravel(tmvn.log_upper_orthant_prob(np.stack([m, m + 0.5, m - 0.5]), np.stack([S, S, 2 * S]), lo,
                                                        rng=np.random.default_rng(n))))
    except (ValueError, FloatingPointError):
        failed += 1
        out.append(np.array([-1.0]))
    good, rho = bool(rng.uniform() < 0.5), float(rng.choice([0.0, 0.2, 0.5, 0.7, 0.8, 0.9, 1.0]))
    try:
        out += [np.ravel(np.asarray(x, float)) for x in feedback_y_posterior(m, S, good, rho, rho,
                                                                             rng=np.random.default_rng(n))]
    except (ValueError, FloatingPointError):
        failed += 1
        out.append(np.array([-1.0]))
np.save(sys.argv[1], np.concatenate(out))
print(failed)
"""


def _dump(path, problems, src=None):
    with tempfile.TemporaryDirectory() as cache:
        out = subprocess.run([sys.executable, "-c", _DUMP, path, str(problems)], capture_output=True, text=True,
                             env=fresh_env(cache, src), check=True)
    return int(out.stdout.split()[-1])


def main():
    import numpy as np

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", metavar="SRC", required=True, help="the other checkout's src folder")
    ap.add_argument("--problems", type=int, default=3000, help="random problems (default 3000)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        ours, theirs = os.path.join(tmp, "ours.npy"), os.path.join(tmp, "theirs.npy")
        failed = (_dump(ours, args.problems), _dump(theirs, args.problems, args.against))
        a, b = np.load(ours), np.load(theirs)
    same = a.shape == b.shape and a.tobytes() == b.tobytes()
    print(f"{args.problems} problems: {a.size} values here, {b.size} in {args.against}; calls that raised: "
          f"{failed[0]} and {failed[1]}; bit for bit the same: {'yes' if same else 'NO'}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
