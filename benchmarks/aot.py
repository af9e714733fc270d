"""Would compiling ahead of time shorten a first run, and keep the bits?  The feedback
kernel (``maths.feedback_kernels.fused_feedback``, the root of most of a first KTD+FB
run's compiling) built as an extension module with numba's ahead-of-time compiler
(``numba.pycc``, pending deprecation in numba), against the same kernel compiled just in
time.

Run:  .venv/bin/python benchmarks/aot.py [--domain pendulum] [--steps 300] [--rho 1] [--cpus host x86-64]

Three fresh processes, each with an empty numba cache of its own:
1. a ``--steps`` KTD+FB trial of ``--domain`` with a trainer of accuracy ``--rho``, recording the arguments of every call of
   the kernel and timing its first call (its whole call tree compiled just in time);
2. per ``--cpus`` target, ``numba.pycc`` building the kernel for the classic domains'
   signature, timed (``x86-64``: a generic CPU of the architecture, what a wheel built
   for others would hold; ``host``: this machine's);
3. every recorded call replayed through each built module and through the kernel
   compiled just in time, comparing the returned values and every array the kernel
   writes, byte for byte.
Needs a C compiler (pycc links the module with distutils' compiler).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import subprocess
import sys
import tempfile

from _timing import fresh_env

_RECORD = """
import json, pickle, sys, time, warnings
import ktdfb.agents.kalman as K
from ktdfb.experiments.runner import TrialConfig, run_trial

warnings.simplefilter("ignore")
kernel, calls, first = K.fused_feedback, [], []

def recording(*args):
    calls.append(pickle.dumps(args))
    t0 = time.perf_counter()
    out = kernel(*args)
    if not first:
        first.append(time.perf_counter() - t0)
    return out

K.fused_feedback = recording
rho = float(sys.argv[4])
run_trial(TrialConfig.of(sys.argv[1], "ktd-fb", rho, rho, seed=0, steps=int(sys.argv[2])))
pickle.dump(calls, open(sys.argv[3], "wb"))
print(first[0], json.dumps([", ".join(map(str, s)) for s in kernel.signatures]))
"""

_BUILD = """
import sys, time, warnings
warnings.simplefilter("ignore")
from numba import types as t
from numba.pycc import CC
from ktdfb.maths.feedback_kernels import fused_feedback

f, i = t.float64, t.int64
F2, C2, C1 = t.Array(f, 2, "F"), t.Array(f, 2, "C"), t.Array(f, 1, "C")
# the signature the agents give the kernel on the classic domains (step 1 checks it)
sig = t.Tuple((i, f, t.boolean))(F2, t.Array(f, 2, "C", readonly=True), i, C1, C1, f, C1, f, f, C2, f, f,
                                 t.none, t.none, f, i, f, F2, F2, F2, C1)
cc = CC(sys.argv[1])
cc.output_dir = sys.argv[2]
cc.target_cpu = sys.argv[3]
cc.export("fused_feedback", sig)(fused_feedback.py_func)
t0 = time.perf_counter()
cc.compile()
print(time.perf_counter() - t0, ", ".join(map(str, sig.args)))
"""

_COMPARE = """
import copy, importlib, pickle, sys, warnings
import numpy as np
warnings.simplefilter("ignore")
sys.path.insert(0, sys.argv[2])
from ktdfb.maths.feedback_kernels import fused_feedback

def same(a, b):
    return all(np.asarray(x).tobytes() == np.asarray(y).tobytes() for x, y in zip(a, b))

calls = [pickle.loads(c) for c in pickle.load(open(sys.argv[1], "rb"))]
for name in sys.argv[3:]:
    aot = importlib.import_module(name).fused_feedback
    equal = 0
    for args in calls:
        a, b = copy.deepcopy(args), copy.deepcopy(args)
        ra, rb = fused_feedback(*a), aot(*b)
        equal += same(ra, rb) and same([x for x in a if isinstance(x, np.ndarray)],
                                       [x for x in b if isinstance(x, np.ndarray)])
    print(name, len(calls), equal)
"""


def _run(code, args, cache):
    out = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True,
                         env=fresh_env(cache), check=True)
    return out.stdout.strip().splitlines()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--domain", default="pendulum")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--rho", type=float, default=1.0, help="the trainer's accuracy (rho_tp = rho_tn)")
    ap.add_argument("--cpus", nargs="+", default=["host", "x86-64"])
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        (tmp / "jit").mkdir()
        first, sigs = _run(_RECORD, [args.domain, args.steps, tmp / "calls.pkl", args.rho], tmp / "jit")[-1].split(" ", 1)
        print(f"just in time: the kernel's first call took {float(first):.1f} s (its call tree compiled)")
        names = []
        for cpu in args.cpus:
            name = "fused_feedback_" + cpu.replace("-", "_")
            (tmp / name).mkdir()
            secs, sig = _run(_BUILD, [name, tmp, cpu], tmp / name)[-1].split(" ", 1)
            print(f"ahead of time, target CPU {cpu}: built in {float(secs):.1f} s")
            names.append(name)
        if names and json.loads(sigs) != [sig]:
            print(f"the trial called the kernel with {json.loads(sigs)}, not only the signature built ({sig})")
        for line in _run(_COMPARE, [tmp / "calls.pkl", tmp, *names], tmp / "jit"):
            name, n, equal = line.split()
            print(f"{name}: {equal} of {n} recorded calls give the just-in-time kernel's bytes")


if __name__ == "__main__":
    main()
