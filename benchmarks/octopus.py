"""Octopus arm: time per RL step (25 RK4 sub-steps), compiled path against the numpy reference.

Run:  .venv/bin/python benchmarks/octopus.py

Prints the median time of one ``env.step`` (Gymnasium API, touch test included), of the
compiled integrator alone, and of the same 25 RK4 sub-steps driven by the plain numpy
force law (``derivative_reference``, the tests' oracle), with their ratio.  The issue's
target: at most 1 ms per RL step (the original Java simulator's speed).
"""

from __future__ import annotations


import numpy as np
from _timing import median_time

from ktdfb.domains.envs import _octopus_model as om
from ktdfb.domains.envs.octopus import DISCRETE_ACTIONS, OctopusArmEnv


def reference_step(s, a):
    for _ in range(om.N_SUBSTEPS):
        k1 = om.derivative_reference(s, a)
        k2 = om.derivative_reference(s + om.H / 2 * k1, a)
        k3 = om.derivative_reference(s + om.H / 2 * k2, a)
        k4 = om.derivative_reference(s + om.H * k3, a)
        s = s + om.H / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return s


def main():
    rng = np.random.default_rng(0)
    env = OctopusArmEnv()
    env.reset()

    def env_step():
        _, _, term, _, _ = env.step(int(rng.integers(8)))
        if term:
            env.reset()

    t_env = median_time(env_step, 3000)
    s = om.initial_state()
    a = DISCRETE_ACTIONS[3]
    t_int = median_time(lambda: om.integrate(s, a), 3000)
    t_ref = median_time(lambda: reference_step(s, a), 5)
    print(f"env.step (compiled, Gymnasium API)   {t_env * 1e3:7.3f} ms  (target <= 1 ms)")
    print(f"integrate only (25 RK4 sub-steps)    {t_int * 1e3:7.3f} ms")
    print(f"numpy reference force law, same step {t_ref * 1e3:7.1f} ms  = {t_ref / t_int:.0f} x the compiled path")


if __name__ == "__main__":
    main()
