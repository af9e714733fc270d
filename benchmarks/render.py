"""Frame cost of render_mode="rgb_array" per domain: the Pillow canvas the environments
draw with against the numpy disc-stamping canvas they drew with before, in one run.

Run:  .venv/bin/python benchmarks/render.py [--frames N]

Each domain is stepped with random actions; the same states are drawn by both canvases
(the environment's own render() with its module's Canvas swapped), and the median time
per frame is printed with the ratio.
"""

from __future__ import annotations

import argparse
import importlib
import pathlib
import sys
import time

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import _numpy_canvas  # noqa: E402

import ktdfb  # noqa: E402,F401  (registers the environments)
from ktdfb.domains.presets import PRESETS  # noqa: E402

MODULES = {"pendulum": "ktdfb.domains.envs.pendulum", "mountain-car": "ktdfb.domains.envs.mountain_car",
           "acrobot": "ktdfb.domains.envs.acrobot", "octopus": "ktdfb.domains.envs.octopus"}


def _frame_ms(env, n):
    times = []
    for _ in range(n):
        env.step(env.action_space.sample())
        t0 = time.perf_counter()
        env.render()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=100)
    args = ap.parse_args()
    print(f"{'domain':14s} {'Pillow ms':>10s} {'numpy ms':>10s} {'ratio':>7s}")
    for domain, modname in MODULES.items():
        mod = importlib.import_module(modname)
        p = PRESETS[domain]
        res = {}
        for name, canvas in (("pillow", mod.Canvas), ("numpy", _numpy_canvas.Canvas)):
            saved, mod.Canvas = mod.Canvas, canvas
            try:
                env = gym.make(p.env_id, render_mode="rgb_array", **p.env_kwargs)
                env.reset(seed=0)
                env.action_space.seed(0)
                env.render()   # first frame: imports, caches
                res[name] = _frame_ms(env, args.frames)
                env.close()
            finally:
                mod.Canvas = saved
        print(f"{domain:14s} {res['pillow']:10.2f} {res['numpy']:10.2f} {res['numpy'] / res['pillow']:6.1f}x")


if __name__ == "__main__":
    main()
