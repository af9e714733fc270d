"""The live-trainer web server: one page, one websocket, one session.

Protocol (JSON over ``/ws?token=T``; every message from the page carries ``token``):

* server -> page: ``{"type": "frame", "domain", "step", "state", "action",
  "action_name", "reward", "finished", "t", "open": [first, last], "paused", "sps",
  "control" (the number of pause / resume / speed changes so far), "window", "counts", "better", "scene" (what the page draws besides the state: the
  octopus arm's node positions, else null), "rho" (N x N posterior or null),
  "rho_grid", "asked" (under a label budget: whether the agent asks about this step, else
  null), "questions" ({"asked", "answered", "missed"} so far, or null)}`` after every step (the page draws the domain itself, interpolating
  between frames); ``{"type": "ack", "step", "label", "ignored"}`` for an accepted label
  (``ignored``: the agent learns from rewards only and does not use it) and
  ``{"type": "ack", "state": {"paused", "sps", "control"}}`` for pause / resume / speed;
  ``{"type": "error", "message"}`` for a refused message (which changes nothing);
  ``{"type": "history", "t", "finished", "goal", "state_names", "curve" ([step, finished]
  at each episode end),
  "marks" ([step, label] of each accepted label), "accepted", "refused", "questions"}``
  first on every connection (a page that reloads shows the session so far);
  ``{"type": "ended", "t", "finished", "why" (the step limit, Ctrl-C or SIGTERM),
  "commands" (watch, evaluate and replay of the session, or null without a store)}`` at
  the end, ``{"type": "stopped", "message"}`` if an error stopped the session.  The session steps only while a page is connected.
* page -> server: ``{"type": "label", "step": int, "good": bool, "token"}``,
  ``{"type": "pause" | "resume", "token"}``, ``{"type": "speed", "sps": number, "token"}``.
  Nothing else is accepted: no paths, no code, no unknown fields.

The label rule is :class:`ktdfb.runs.session.Session`'s: a label names the step the page
showed (``step``) and is accepted while that step is open (``window`` steps).
"""

from __future__ import annotations

import asyncio
import dataclasses
import contextlib
import importlib.resources
import io
import json
import math
import secrets
import signal
import sys
import time
from collections import deque

import numpy as np

from ..._version import __version__
from ..._checks import positive_int
from ...runs.session import SESSION_AGENT_BYTES
from ...runs.session import LabelRefused, Session, SessionConfig

__all__ = ["LiveRunner", "make_app", "serve", "bind", "is_loopback", "token_matches", "served_hosts",
           "FOREIGN_ORIGIN", "latency_summary", "latency_line"]

MAX_MESSAGE = 512          # bytes: every valid message is far smaller
SPEED_WINDOW = 20          # steps over which the achieved speed is measured
MIN_SPS, MAX_SPS = 0.2, 60.0


def _install_hint(e):
    return ImportError(f"the live trainer needs the 'live' extra: pip install 'ktdfb[live]' ({e})")


class MessageError(ValueError):
    """A message the server refuses."""


def token_matches(given, token: str) -> bool:
    """``given`` is the session token (constant time; any string, non-ASCII included)."""
    return isinstance(given, str) and secrets.compare_digest(given.encode("utf-8", "surrogatepass"),
                                                            token.encode("utf-8"))


def parse_message(text: str, token: str) -> dict:
    """Validate one page message; returns it or raises :class:`MessageError`."""
    size = len(text.encode("utf-8", "surrogatepass"))
    if size > MAX_MESSAGE:
        raise MessageError(f"message too long ({size} > {MAX_MESSAGE} bytes)")
    try:
        msg = json.loads(text)
    except (json.JSONDecodeError, RecursionError):
        raise MessageError("message is not JSON") from None
    if not isinstance(msg, dict):
        raise MessageError("message must be a JSON object")
    if not token_matches(msg.get("token"), token):
        raise MessageError("missing or wrong session token")
    kind = msg.get("type")
    fields = {"label": {"step", "good"}, "pause": set(), "resume": set(), "speed": {"sps"}}
    if kind not in fields:
        raise MessageError(f"unknown message type {kind!r} (label, pause, resume, speed)")
    extra = set(msg) - fields[kind] - {"type", "token", "sent"}
    missing = fields[kind] - set(msg)
    if extra or missing:
        raise MessageError(f"{kind} message: unexpected fields {sorted(extra)}, missing {sorted(missing)}")
    if kind == "label":
        if isinstance(msg["step"], bool) or not isinstance(msg["step"], int):
            raise MessageError(f"label step must be an integer, got {msg['step']!r}")
        if not isinstance(msg["good"], bool):
            raise MessageError(f"label good must be true or false, got {msg['good']!r}")
    if kind == "speed":
        v = msg["sps"]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (MIN_SPS <= v <= MAX_SPS):
            raise MessageError(f"speed sps must be a number in [{MIN_SPS}, {MAX_SPS}], got {v!r}")
    if "sent" in msg and (isinstance(msg["sent"], bool) or not isinstance(msg["sent"], (int, float))):
        raise MessageError("sent must be a number (the page's clock, ms)")
    return msg


def _warm_up(config: SessionConfig, steps: int = 3) -> None:
    """Step a throwaway copy of the session (labels on every step) so that the compiled
    kernels are loaded before the clock starts: otherwise the first steps a person sees
    stall for the load (measured: labels of steps 2-11 waited ~1 s instead of the
    window's 0.5 s at 20 steps/s with a cold process)."""
    w = Session(dataclasses.replace(config, window=1))   # a label closes with the next step
    for _ in range(steps):
        rec = w.step()
        if w.agent.uses_feedback:
            w.label(rec.step, True)
    w.flush()
    w.env.close()


def _scene(domain: str, state) -> dict | None:
    """What the page needs to draw a state besides the state itself: for the octopus, the
    arm's node positions (its state holds them only implicitly) and the fixed scene."""
    if domain != "octopus":
        return None
    from ...domains.envs.octopus import octopus_scene

    return octopus_scene(state)


class LiveRunner:
    """A session stepped in real time, with labels from the page and a log in the store.

    ``max_steps``: end the session after so many steps (None: until stopped).
    ``keep_history``: keep every closed :class:`ktdfb.runs.session.StepRecord` in ``history``.
    """

    def __init__(self, config: SessionConfig, *, steps_per_second: float = 5.0, store=None, session_id=None,
                 token: str | None = None, max_steps: int | None = None, keep_history: bool = False):
        if not (isinstance(steps_per_second, (int, float)) and MIN_SPS <= steps_per_second <= MAX_SPS):
            raise ValueError(f"steps_per_second must be in [{MIN_SPS}, {MAX_SPS}], got {steps_per_second!r}")
        positive_int("max_steps", max_steps, allow_none=True)
        if config.asks and config.horizon is None and max_steps is not None:
            config = dataclasses.replace(config, horizon=max_steps)   # the budget spread over the session
        self._closed: list = []
        self.history: list | None = [] if keep_history else None
        _warm_up(config)
        self.session = Session(config, on_close=self._closed.append)
        self.sps = float(steps_per_second)
        self.store = store
        self.token = token or secrets.token_urlsafe(16)
        self.session_id = session_id or time.strftime("%Y%m%d-%H%M%S-") + secrets.token_hex(3)
        self.max_steps = max_steps
        self.paused = False
        self.control = 0   # counts pause / resume / speed changes: a page ignores older frames' settings
        self.ended = False
        self.clients: set = set()
        self.latencies: list[tuple[int, float, float]] = []   # (step, label received, update applied)
        self.refused = 0
        self.page_delays: list[float] = []   # key press on the page -> label received (s)
        self.stop_reason: str | None = None
        """why the session ended: 'the step limit (N steps)', 'Ctrl-C', 'SIGTERM' (None while it runs)"""
        self._step_times: deque = deque(maxlen=SPEED_WINDOW)
        self.curve: list[tuple[int, int]] = []   # (step, finished episodes) at each episode end
        self.marks: list[tuple[int, bool]] = []  # (step, label) of every accepted label, for a page that reconnects
        self.questions = {"asked": 0, "answered": 0, "missed": 0}
        """under a label budget: steps the agent asked about, and of the closed ones, those
        that got a label before they closed and those that did not"""
        self.error = None
        if store is not None:
            store.put_session(self.session_id, self.session.config_dict(), __version__)

    # ------------------------------------------------------------------ state
    def frame(self, rec) -> dict:
        s = self.session
        rho = None
        if hasattr(s.agent, "rho_posterior"):
            rho = s.agent.rho_posterior().round(6).tolist()
        opened = s.open_steps
        return {"type": "frame", "domain": s.config.domain, "step": rec.step,
                "state": [float(x) for x in rec.state], "action": rec.action,
                "action_name": s.preset.action_name(rec.action),
                "reward": rec.reward, "finished": s.finished, "t": s.t,
                "open": [opened[0], opened[-1]] if opened else [rec.step, rec.step],
                "paused": self.paused, "sps": self.sps, "control": self.control, "window": s.config.window,
                "sps_achieved": None if self.achieved_sps is None else round(self.achieved_sps, 2),
                "counts": s.preset.counts, "better": s.preset.better, "scene": _scene(s.config.domain, rec.state),
                "asked": rec.asked, "questions": dict(self.questions) if s.asker is not None else None,
                "rho": rho, "rho_grid": list(s.agent.config.rho_grid) if rho is not None else None}

    def advance(self) -> dict:
        """One step, its closed steps logged; returns the frame to show."""
        finished = self.session.finished
        rec = self.session.step()
        self._step_times.append(time.perf_counter())
        if self.session.finished != finished:
            self.curve.append((self.session.t, self.session.finished))
        self.questions["asked"] += bool(rec.asked)
        self._log_closed()
        return self.frame(rec)

    @property
    def achieved_sps(self) -> float | None:
        """Steps per second over the last :data:`SPEED_WINDOW` steps (None: too few yet)."""
        t = self._step_times
        return (len(t) - 1) / (t[-1] - t[0]) if len(t) >= 3 and t[-1] > t[0] else None

    def history_message(self) -> dict:
        """What a page that (re)connects needs to show the session as it is: the learning
        curve, the label ticks and the counters."""
        s = self.session
        n = int(np.prod(s.env.observation_space.shape or ()))
        return {"type": "history", "t": s.t, "finished": s.finished, "curve": self.curve,
                "goal": s.preset.goal, "state_names": [s.preset.state_name(i) for i in range(n)],
                "marks": self.marks, "accepted": len(self.marks), "refused": self.refused,
                "questions": dict(self.questions) if self.session.asker is not None else None}

    def commands(self) -> list[str] | None:
        """The commands that look at this session afterwards (with a store)."""
        if self.store is None:
            return None
        sid, store = self.session_id, self.store.path
        dom = self.session.config.domain
        extra = "" if ":" not in dom else f" --domain {dom}"
        return [f"ktdfb watch {sid} --store {store} --gif {sid}.gif{extra}",
                f"ktdfb evaluate {sid} --store {store}{extra}", f"ktdfb replay {sid} --store {store}{extra}"]

    def ended_message(self) -> dict:
        return {"type": "ended", "t": self.session.t, "finished": self.session.finished,
                "why": self.stop_reason or "the session stopped", "commands": self.commands()}

    @property
    def done_stepping(self) -> bool:
        return self.max_steps is not None and self.session.t >= self.max_steps

    def _log_closed(self):
        done, self._closed[:] = list(self._closed), []
        if self.history is not None:
            self.history.extend(done)
        for r in done:
            if r.label is not None:
                self.latencies.append((r.step, r.label_wall, r.closed_wall))
            if r.asked:
                self.questions["answered" if r.label is not None else "missed"] += 1
        if self.store is not None:
            self.store.add_labels(self.session_id, done)
            self.store.add_asked(self.session_id, [r.step for r in done if r.asked])

    def finish(self):
        """Close every open step and record the final posterior (idempotent)."""
        if self.ended:
            return
        self.session.flush()
        self._log_closed()
        self.ended = True
        if self.store is not None:
            # the agent is the one copy of the posterior, its digest checks a replay; a posterior
            # over SESSION_AGENT_BYTES keeps its means only (replay --save-agent rebuilds it)
            buf = io.BytesIO()
            digest = self.session.agent.save(buf, domain=self.session.config.domain,
                                             max_bytes=SESSION_AGENT_BYTES)
            self.store.finish_session(self.session_id, self.session.t, self.session.finished, digest,
                                      agent=buf.getbuffer())

    def handle(self, text: str) -> dict | None:
        """Apply one page message; returns the reply (ack or error)."""
        try:
            msg = parse_message(text, self.token)
            if self.ended:
                raise MessageError("the session has ended")
            kind = msg["type"]
            if kind == "label":
                rec = self.session.label(msg["step"], msg["good"])
                self.marks.append((rec.step, bool(rec.label)))
                if "sent" in msg:
                    self.page_delays.append(rec.label_wall - msg["sent"] / 1000.0)
                # an agent that learns from rewards only (KTD) logs the label and ignores it
                return {"type": "ack", "step": rec.step, "label": rec.label,
                        "ignored": not self.session.agent.uses_feedback}
            if kind == "pause":
                self.paused = True
            elif kind == "resume":
                self.paused = False
            elif kind == "speed":
                self.sps = float(msg["sps"])
            self.control += 1
            return {"type": "ack", "state": {"paused": self.paused, "sps": self.sps, "control": self.control}}
        except (MessageError, LabelRefused) as e:
            self.refused += 1
            return {"type": "error", "message": str(e)}

    # ------------------------------------------------------------------ loop
    async def run(self):
        """Step at ``sps`` while a page is connected and not paused, until ended; an error
        ends the session."""
        try:
            await self._run()
        except asyncio.CancelledError:
            raise
        except Exception as e:
            self.error = f"{type(e).__name__}: {e}"
            print(f"ktdfb live: the session stopped: {self.error}", file=sys.stderr, flush=True)
            self.ended = True
            await self.broadcast({"type": "stopped", "message": f"the session stopped: {self.error}"})

    async def _run(self):
        next_t = time.perf_counter()
        while not self.ended:
            if self.done_stepping or self.stop_reason is not None:
                if self.stop_reason is None:
                    self.stop_reason = f"the step limit ({self.max_steps} steps, --max-steps)"
                    # the last steps stay open for late labels, as any step does
                    await asyncio.sleep((self.session.config.window + 1) / self.sps)
                self.finish()
                break
            if self.paused or not self.clients:   # nobody watching: the clock holds
                await asyncio.sleep(0.02)
                next_t = time.perf_counter()
                self._step_times.clear()        # the speed is the speed while stepping
                continue
            frame = self.advance()
            await self.broadcast(frame)
            next_t += 1.0 / self.sps
            delay = next_t - time.perf_counter()
            if delay < -1.0:            # far behind (a slow step): do not try to catch up
                next_t = time.perf_counter()
            await asyncio.sleep(max(delay, 0.0))
        await self.broadcast(self.ended_message())

    async def broadcast(self, msg: dict):
        text = json.dumps(msg)
        for ws in list(self.clients):
            try:
                await ws.send_text(text)
            except Exception:   # a closed page: forget it
                self.clients.discard(ws)


SECURITY_HEADERS = {
    "Cache-Control": "no-store", "X-Frame-Options": "DENY", "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    # 'self' covers the page's own ws:// origin (CSP 3); no other host may be reached
    "Content-Security-Policy": "default-src 'self' 'unsafe-inline' data:; connect-src 'self'; img-src data:",
}


def _page() -> str:
    return (importlib.resources.files("ktdfb.frontends") / "live" / "page.html").read_text(encoding="utf-8")


def make_app(runner: LiveRunner, hosts=()):
    """The ASGI application serving ``runner``: Starlette's, behind the same-origin checks
    of :func:`_same_origin_only` (``hosts``: more names of this machine that a ``Host``
    header may give, besides the address a connection reached)."""
    try:
        from starlette.applications import Starlette
        from starlette.responses import HTMLResponse, PlainTextResponse
        from starlette.routing import Route, WebSocketRoute
        from starlette.websockets import WebSocketDisconnect
    except ImportError as e:
        raise _install_hint(e) from None

    async def page(request):
        return HTMLResponse(_page(), headers=SECURITY_HEADERS)

    async def health(request):
        return PlainTextResponse("ok", headers=SECURITY_HEADERS)

    async def ws_endpoint(websocket):
        if not token_matches(websocket.query_params.get("token", ""), runner.token):
            # accepted and closed with 4401, so the page can say why (a refused handshake
            # reaches a page as a bare failure)
            await websocket.accept()
            await websocket.close(code=4401, reason="wrong or missing session token")
            return
        await websocket.accept()
        runner.clients.add(websocket)
        try:
            await websocket.send_text(json.dumps(runner.history_message()))   # a page that reloads sees the session so far
            if runner.session.current is not None:
                await websocket.send_text(json.dumps(runner.frame(runner.session.current)))
            if runner.ended:
                await websocket.send_text(json.dumps(runner.ended_message()))
            while True:
                message = await websocket.receive()
                if message["type"] == "websocket.disconnect":
                    break
                if message.get("text") is not None:
                    reply = runner.handle(message["text"])
                else:   # a binary frame: refused like any other bad message
                    runner.refused += 1
                    reply = {"type": "error", "message": "binary messages are not accepted (send JSON text)"}
                await websocket.send_text(json.dumps(reply))
        except WebSocketDisconnect:
            pass
        finally:
            runner.clients.discard(websocket)

    @contextlib.asynccontextmanager
    async def lifespan(app):
        task = asyncio.create_task(runner.run())
        try:
            yield
        finally:
            runner.finish()
            task.cancel()

    app = Starlette(routes=[Route("/", page), Route("/health", health), WebSocketRoute("/ws", ws_endpoint)],
                    lifespan=lifespan)
    return _same_origin_only(app, tuple(hosts))


FOREIGN_ORIGIN = 4403
"""the close code of a websocket opened from another origin (or ``Origin: null``)"""


def served_hosts(server, extra=()) -> set:
    """The ``Host`` values that name the address a connection reached (``server``: the
    ASGI scope's (address, port) of this end of it): the address itself, and ``localhost``
    where it is a loopback address; ``extra``: more names of it (``--host``)."""
    if not server:
        return set()
    addr, port = server[0], server[1]
    names = {f"[{addr}]" if ":" in addr else addr, *extra}
    try:
        import ipaddress

        if ipaddress.ip_address(addr.split("%")[0]).is_loopback:
            names |= {"localhost", "127.0.0.1", "[::1]"}
    except ValueError:
        pass
    return {f"{n}:{port}" for n in names} | ({*names} if port == 80 else set())


def _same_origin_only(app, extra_hosts):
    """``app`` behind two checks, and with the security headers on every response (404
    and 405 included): a request whose ``Host`` does not name the address it reached gets
    403 (a page of another site that a DNS name was pointed at this machine cannot read
    it), and a websocket whose ``Origin`` is another site's, or ``null``, is accepted and
    closed at once with :data:`FOREIGN_ORIGIN`, the session token notwithstanding (a page
    of another site cannot drive a session: cross-site websocket hijacking).  A client
    that sends no ``Origin`` is not a browser, which always sends one."""
    from starlette.responses import PlainTextResponse

    secure = [(k.lower().encode("latin-1"), v.encode("latin-1")) for k, v in SECURITY_HEADERS.items()]

    async def guarded(scope, receive, send):
        if scope["type"] not in ("http", "websocket"):
            return await app(scope, receive, send)
        headers = {}
        for k, v in scope.get("headers", ()):
            headers.setdefault(k.decode("latin-1").lower(), v.decode("latin-1"))
        host = headers.get("host", "")
        origin = headers.get("origin")
        if scope["type"] == "http":
            async def send_secure(message):
                if message["type"] == "http.response.start":
                    have = {k.lower() for k, _ in message.get("headers", ())}
                    message = {**message, "headers": list(message.get("headers", ()))
                               + [(k, v) for k, v in secure if k not in have]}
                await send(message)

            if host not in served_hosts(scope.get("server"), extra_hosts):
                resp = PlainTextResponse(f"this server answers only for its own address, not {host[:100]!r}",
                                         status_code=403)
                return await resp(scope, receive, send_secure)
            return await app(scope, receive, send_secure)
        foreign = host not in served_hosts(scope.get("server"), extra_hosts) or (
            origin is not None and origin != f"http://{host}")
        if foreign:
            message = await receive()
            if message["type"] == "websocket.connect":
                await send({"type": "websocket.accept"})
                await send({"type": "websocket.close", "code": FOREIGN_ORIGIN,
                            "reason": "a page of another origin cannot open this session"})
            return None
        return await app(scope, receive, send)

    return guarded


def is_loopback(host: str) -> bool:
    """Every address ``host`` names is a loopback address (127.0.0.0/8, ::1); OSError if
    ``host`` names no address."""
    import ipaddress
    import socket

    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError) as e:
        raise OSError(f"--host {host!r} is not an address ({e})") from None
    return bool(infos) and all(ipaddress.ip_address(str(i[4][0]).split("%")[0]).is_loopback for i in infos)


def bind(host: str = "127.0.0.1", port: int = 8000):
    """A listening socket on (host, port); OSError (with a one-line message) if that
    address cannot be bound (in use, not this machine's, not an address)."""
    import socket

    try:
        family, kind, proto, _, addr = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM,
                                                          flags=socket.AI_PASSIVE)[0]
    except (socket.gaierror, UnicodeError) as e:
        raise OSError(f"--host {host!r} is not an address of this machine ({e})") from None
    sock = socket.socket(family, kind, proto)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(addr)
        sock.listen(128)
    except OSError as e:
        sock.close()
        raise OSError(e.errno, f"cannot listen on {host} port {port}: {e.strerror}") from None
    sock.set_inheritable(True)
    return sock


def page_url(runner: LiveRunner, sock) -> str:
    host, port = sock.getsockname()[:2]
    return f"http://{f'[{host}]' if ':' in host else host}:{port}/?token={runner.token}"


def serve(runner: LiveRunner, host: str = "127.0.0.1", port: int = 8000, *, sock=None, quiet: bool = False):
    """Run the server until interrupted (or ``max_steps``); prints the page's address once
    the socket listens (``sock``: one from :func:`bind`, else bound here)."""
    try:
        import uvicorn
    except ImportError as e:
        raise _install_hint(e) from None
    sock = sock if sock is not None else bind(host, port)
    if not quiet:
        print(f"ktdfb live: session {runner.session_id} ({runner.session.config.domain}, "
              f"{runner.session.config.agent}); open {page_url(runner, sock)}", flush=True)
    named = f"[{host}]" if ":" in host else host
    config = uvicorn.Config(make_app(runner, hosts=(named,)), log_level="warning", lifespan="on")

    class Server(uvicorn.Server):
        def handle_exit(self, sig, frame):
            # Ctrl-C or SIGTERM: the session ends as at its step limit (saved, the pages told
            # why), then the server stops; a second Ctrl-C stops it at once
            if runner.stop_reason is not None and sig == signal.SIGINT:
                self.force_exit = True
            runner.stop_reason = runner.stop_reason or {signal.SIGINT: "Ctrl-C",
                                                         signal.SIGTERM: "SIGTERM"}.get(sig, f"signal {sig}")

    server = Server(config)

    async def main():
        serve_task = asyncio.create_task(server.serve(sockets=[sock]))
        while not serve_task.done():
            if runner.ended or (runner.stop_reason is not None and not runner.clients):
                break
            await asyncio.sleep(0.1)
        await asyncio.sleep(0.2)          # the last frames and the end message reach the pages
        if not runner.ended:
            runner.finish()
        server.should_exit = True
        await serve_task

    try:
        asyncio.run(main())
    finally:
        sock.close()
    runner.finish()
    return runner


def latency_summary(runner: LiveRunner) -> dict:
    """Label-received to update-applied latency over the session's labels (seconds)."""
    lat = np.array([c - r for _, r, c in runner.latencies if c is not None and r is not None])
    if lat.size == 0:
        return {"labels": 0}
    return {"labels": int(lat.size), "median_s": float(np.median(lat)), "p95_s": float(np.percentile(lat, 95)),
            "max_s": float(lat.max()), "expected_s": runner.session.config.window / runner.sps
            if math.isfinite(runner.sps) else None}


def latency_line(runner: LiveRunner) -> str:
    """:func:`latency_summary` as a short line for a person."""
    s = latency_summary(runner)
    if not s["labels"]:
        return "no labels"
    expected = f" (the window's {s['expected_s']:.2f} s expected)" if s["expected_s"] is not None else ""
    return (f"{s['labels']} labels, each applied {s['median_s']:.2f} s after it arrived (median; 95% within "
            f"{s['p95_s']:.2f} s, at most {s['max_s']:.2f} s){expected}")
