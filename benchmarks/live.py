"""Live trainer: labels lost, and latencies, at 20 steps per second in a real headless Chromium.

Run:  .venv/bin/python benchmarks/live.py [--screenshot docs/live_page.png]

A scripted person (Playwright, keyboard) gives the pendulum reference's verdict on
every shown step of a 400-step session with the unknown-accuracy agent, window 10.
Prints how many labels were sent, accepted and stored, the key-press -> server delay
(the page's clock against the server's, one machine) and the label -> update latency
(received -> the step's update applied), which the window sets by design: 10 steps at
20 steps/s = 0.5 s.  Needs the 'live' and 'browser-test' extras and a Chromium.
"""

from __future__ import annotations

import argparse
import pathlib
import shutil
import tempfile
import time

import numpy as np

from ktdfb.domains.envs import pendulum_heuristic
from ktdfb.experiments.store import Store
from ktdfb.frontends.live.harness import drive, serving
from ktdfb.frontends.live.server import LiveRunner, latency_summary
from ktdfb.runs.session import SessionConfig


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--screenshot", type=pathlib.Path, default=None)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--sps", type=float, default=20.0)
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    exe = shutil.which("chromium")
    with tempfile.TemporaryDirectory() as tmp, Store(pathlib.Path(tmp) / "s.sqlite") as store:
        runner = LiveRunner(SessionConfig("pendulum", "ktd-fb-unknown", seed=0, window=10),
                            steps_per_second=args.sps, store=store, session_id="bench", max_steps=args.steps)
        with serving(runner) as (url, _), sync_playwright() as p:
            browser = p.chromium.launch(executable_path=exe, headless=True, args=["--no-sandbox"])
            page = browser.new_context(bypass_csp=True, viewport={"width": 1100, "height": 760}).new_page()
            page.goto(url)
            page.wait_for_function("window.ktdfb.frame !== null", timeout=15000)
            t0 = time.time()
            drive(page, runner, args.steps / args.sps + 20, lambda s, a: pendulum_heuristic(s) == a)
            page.wait_for_function("window.ktdfb.ended !== undefined", timeout=30000)
            wall = time.time() - t0
            if args.screenshot:
                page.screenshot(path=str(args.screenshot), full_page=True)
            sent = page.evaluate("window.ktdfb.labels.length")
            replies = page.evaluate("window.ktdfb.replies")
            browser.close()
        rec = store.session("bench")
    acks = sum(r["type"] == "ack" for r in replies)
    d = np.array(runner.page_delays) * 1e3
    steady = [c - r for s, r, c in runner.latencies if s <= args.steps - runner.session.config.window]
    print(f"{args.steps} steps at {args.sps} steps/s in {wall:.1f} s; labels sent {sent}, accepted {acks}, "
          f"refused {sent - acks} (second press on one shown step), stored {len(rec['labels'])}")
    print(f"key press -> server: median {np.median(d):.1f} ms, p95 {np.percentile(d, 95):.1f} ms, "
          f"max {d.max():.1f} ms")
    print(f"label -> update (steps closed while running): median {np.median(steady) * 1e3:.0f} ms, "
          f"p95 {np.percentile(steady, 95) * 1e3:.0f} ms, max {max(steady) * 1e3:.0f} ms "
          f"(window {runner.session.config.window} steps = {runner.session.config.window / args.sps * 1e3:.0f} ms)")
    print("all labels:", latency_summary(runner))


if __name__ == "__main__":
    main()
