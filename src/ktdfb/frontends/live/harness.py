"""A live session served in a background thread, and a scripted person at its page.

:func:`serving` runs the page's server (uvicorn, ``ktdfb[live]``) on a free loopback port
for the length of a ``with`` block; :func:`drive` plays a trainer at an open page (a
Playwright page, or anything with its ``evaluate`` and ``keyboard.press``), pressing g or
b on each step it is shown.  The browser tests and ``benchmarks/live.py`` drive the page
with them, and so can a study that wants its own interface measured the same way.
"""

from __future__ import annotations

import contextlib
import socket
import threading
import time

import numpy as np

from .server import make_app

__all__ = ["drive", "free_port", "serving"]


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def serving(runner, *, start_timeout: float = 20.0):
    """Serve ``runner`` (a :class:`~ktdfb.frontends.live.server.LiveRunner`) on a free
    loopback port in a daemon thread; yields (the page's address with its token, the
    port).  The server stops when the block ends.  RuntimeError if it has not started
    within ``start_timeout`` seconds."""
    import uvicorn

    port = free_port()
    server = uvicorn.Server(uvicorn.Config(make_app(runner), host="127.0.0.1", port=port, log_level="warning"))
    th = threading.Thread(target=server.run, daemon=True)
    th.start()
    t0 = time.time()
    while not server.started:
        if time.time() - t0 > start_timeout:
            raise RuntimeError("the live server did not start")
        time.sleep(0.05)
    try:
        yield f"http://127.0.0.1:{port}/?token={runner.token}", port
    finally:
        server.should_exit = True
        th.join(10)


def drive(page, runner, seconds: float, verdict) -> None:
    """A scripted person for up to ``seconds`` or until ``runner`` ends: reads the step the
    page shows and presses g where ``verdict(state, action)`` is true, b otherwise, once
    per step."""
    done = set()
    t_end = time.time() + seconds
    while time.time() < t_end and not runner.ended:
        f = page.evaluate("window.ktdfb.frame && {step: window.ktdfb.frame.step, "
                          "state: window.ktdfb.frame.state, action: window.ktdfb.frame.action}")
        if f and f["step"] not in done:
            page.keyboard.press("g" if verdict(np.array(f["state"]), f["action"]) else "b")
            # the page labels the step it shows at the key press (rarely one later than read)
            done.add(page.evaluate("window.ktdfb.labels.length ? window.ktdfb.labels.at(-1).step : 0"))
            done.add(f["step"])
        else:
            time.sleep(0.005)
