"""What a first run costs in compiled kernels: numba's compile time per kernel on an empty
cache, and the wall time of ``ktdfb run DOMAIN AGENT --steps 20 --trials 1 --jobs 1`` per
built-in domain and agent, cold (an empty numba cache of its own) and warm (that cache
filled by the cold run).

Run:  .venv/bin/python benchmarks/compile.py [--domains ...] [--agents ...] [--kernels-only | --runs-only]
          [--against OTHER/src [--rounds N]]

The kernels part runs, in one fresh process with an empty cache, a 20-step trial of every
domain and agent asked for, and records each compilation numba reports (its
``numba:compile`` events): a kernel's time includes the kernels it compiles inside it,
so the table gives each kernel's own time (its time less its nested compilations) and
its total.  A second table splits out LLVM's time per code library (numba's private
codegen methods, wrapped in that process only): module passes, machine code and
function passes.  Each run of the runs part is a fresh process with ``NUMBA_CACHE_DIR`` set to a
folder of its own.  ``--against SRC`` times each cold run a second time, right after, on
the package in another checkout's ``src`` (``git worktree add /tmp/old REV``), and prints
the ratio of the two; ``--rounds N`` alternates the two N times (the spread of each, and
the ratio of their means), for a machine whose timings wander.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time

from _timing import fresh_env, span

DOMAINS = ("pendulum", "mountain-car", "acrobot", "octopus")
AGENTS = ("ktd", "ktd-fb", "ktd-fb-unknown", "bql-ps")

_KERNELS = """
import json, sys, time
from numba.core import event
from ktdfb.experiments.runner import TrialConfig, run_trial

stack, own, total = [], {}, {}

class Listener(event.Listener):
    def on_start(self, ev):
        stack.append([time.perf_counter(), 0.0])

    def on_end(self, ev):
        t0, inner = stack.pop()
        dt = time.perf_counter() - t0
        d = ev.data.get("dispatcher")
        name = getattr(getattr(d, "py_func", None), "__qualname__", str(d))
        mod = getattr(getattr(d, "py_func", None), "__module__", "")
        key = f"{mod}.{name}"
        own[key] = own.get(key, 0.0) + dt - inner
        total[key] = total.get(key, 0.0) + dt
        if stack:
            stack[-1][1] += dt

event.register("numba:compile", Listener())

# LLVM's share, per code library (numba's private codegen API, wrapped for this measurement
# only): module passes, machine code and function passes, in seconds
from numba.core import codegen
llvm = {}

def _timed(cls, name, slot):
    inner = getattr(cls, name)

    def wrapper(self, *args):
        t0 = time.perf_counter()
        try:
            return inner(self, *args)
        finally:
            llvm.setdefault(self.name, [0.0, 0.0, 0.0])[slot] += time.perf_counter() - t0
    setattr(cls, name, wrapper)

_timed(codegen.CPUCodeLibrary, "_optimize_final_module", 0)
_timed(codegen.JITCodeLibrary, "_finalize_specific", 1)
_timed(codegen.CPUCodeLibrary, "_optimize_functions", 2)
for domain, agent in json.loads(sys.argv[1]):
    t0 = time.perf_counter()
    run_trial(TrialConfig.of(domain, agent, seed=0, steps=20))
    print(json.dumps({"run": [domain, agent], "s": time.perf_counter() - t0}), flush=True)
print(json.dumps({"own": own, "total": total, "llvm": llvm}))
"""


def _cold_warm(domain, agent, src=None):
    """Wall seconds of the run on an empty cache of its own, then on that cache."""
    argv = [sys.executable, "-m", "ktdfb.frontends.cli", "run", domain, agent, "--steps", "20", "--trials", "1",
            "--jobs", "1", "--quiet"]
    times = []
    with tempfile.TemporaryDirectory() as cache:
        for _ in range(2):
            t0 = time.perf_counter()
            subprocess.run(argv, capture_output=True, check=True, env=fresh_env(cache, src))
            times.append(time.perf_counter() - t0)
    return times


def kernels(pairs):
    with tempfile.TemporaryDirectory() as cache:
        out = subprocess.run([sys.executable, "-c", _KERNELS, json.dumps(pairs)], capture_output=True, text=True,
                             env=fresh_env(cache), check=True)
    lines = [json.loads(x) for x in out.stdout.strip().splitlines()]
    for r in lines[:-1]:
        print(f"first 20-step trial of {r['run'][0]} {r['run'][1]} in the same process: {r['s']:.1f} s")
    own, total = lines[-1]["own"], lines[-1]["total"]
    print(f"\n{len(own)} kernels compiled, {sum(own.values()):.1f} s in all\n")
    print("| kernel | own compile (s) | with its nested kernels (s) |\n|---|---|---|")
    for k in sorted(own, key=own.get, reverse=True):
        print(f"| {k} | {own[k]:.2f} | {total[k]:.2f} |")
    llvm = lines[-1]["llvm"]
    sums = [sum(v[i] for v in llvm.values()) for i in range(3)]
    print(f"\nLLVM: {sum(sums):.1f} s over {len(llvm)} code libraries: module passes {sums[0]:.1f} s, "
          f"machine code {sums[1]:.1f} s, function passes {sums[2]:.1f} s (each library with the ones it calls "
          f"linked in); the ten costliest:\n")
    print("| library | module passes (s) | machine code (s) | function passes (s) |\n|---|---|---|---|")
    for k in sorted(llvm, key=lambda k: -sum(llvm[k]))[:10]:
        m, c, f = llvm[k]
        print(f"| {k.split('$')[0][:60]} | {m:.2f} | {c:.2f} | {f:.2f} |")



def runs(pairs, against=None, rounds=1):
    """The table of cold and warm runs; with ``against``, each cold run alternated with one on
    the other package, ``rounds`` times (the spread of each, and the ratio of their means)."""
    if against is None:
        print("| domain | agent | cold (s) | warm (s) |\n|---|---|---|---|")
    else:
        print(f"| domain | agent | cold (s) | warm (s) | cold, {against} (s) | cold ratio |\n|---|---|---|---|---|---|")
    for domain, agent in pairs:
        if against is None:
            cold, warm = _cold_warm(domain, agent)
            print(f"| {domain} | {agent} | {cold:.1f} | {warm:.1f} |", flush=True)
            continue
        colds, warms, others = [], [], []
        for _ in range(rounds):
            cold, warm = _cold_warm(domain, agent)
            colds.append(cold)
            warms.append(warm)
            others.append(_cold_warm(domain, agent, against)[0])
        print(f"| {domain} | {agent} | {span(colds)} | {span(warms)} | {span(others)} | "
              f"{sum(colds) / sum(others):.2f} |", flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--domains", nargs="+", default=list(DOMAINS))
    ap.add_argument("--agents", nargs="+", default=list(AGENTS))
    ap.add_argument("--kernels-only", action="store_true")
    ap.add_argument("--runs-only", action="store_true")
    ap.add_argument("--against", metavar="SRC", help="also time each cold run on the package in SRC (another "
                    "checkout's src folder, put first on PYTHONPATH), side by side")
    ap.add_argument("--rounds", type=int, default=1, help="with --against: alternate the two cold runs this many "
                    "times (default 1)")
    args = ap.parse_args()
    pairs = [[d, a] for d in args.domains for a in args.agents]
    if not args.runs_only:
        kernels(pairs)
        print()
    if not args.kernels_only:
        runs(pairs, args.against, args.rounds)


if __name__ == "__main__":
    main()
