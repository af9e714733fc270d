"""Feature evaluation and environment steps beside a KTD update, per domain.

Run:  .venv/bin/python benchmarks/envs.py

Prints the median time of Phi_s = features(s) (all actions), of one environment step
and of one KTD agent step (act + observe) for each preset, and the ratio
features / KTD step (the issue asks for features well below a KTD update).
"""

from __future__ import annotations


import gymnasium as gym
from _timing import median_time

import ktdfb  # noqa: F401
from ktdfb.agents import KTDAgent
from ktdfb.domains.presets import PRESETS


def main():
    print(f"{'domain':14s} {'features':>10s} {'env step':>10s} {'KTD step':>10s} {'features/KTD':>13s}")
    for name, p in PRESETS.items():
        env = gym.make(p.env_id, **p.env_kwargs)
        s, _ = env.reset(seed=0)
        feats = p.features()
        agent = KTDAgent(feats, config=p.agent, seed=0)
        states = [env.reset(seed=i)[0] for i in range(50)]
        it = iter(range(10**9))
        tf = median_time(lambda: feats(states[next(it) % 50]), 400)
        te = median_time(lambda: env.step(1), 400)
        k = iter(range(10**9))

        def ktd_step():
            i = next(k)
            s1, s2 = states[i % 50], states[(i + 1) % 50]
            a2 = agent.act(s2)
            agent.observe(s1, 1, -1.0, s2, a2, False)

        tk = median_time(ktd_step, 300)
        print(f"{name:14s} {tf * 1e6:8.1f}us {te * 1e6:8.1f}us {tk * 1e6:8.1f}us {tf / tk:13.2f}")


if __name__ == "__main__":
    main()
