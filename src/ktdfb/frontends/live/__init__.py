"""Live trainer: a person gives good / bad labels in the browser while the agent learns.

``ktdfb live DOMAIN`` (:func:`ktdfb.frontends.live.server.serve`) runs a
:class:`ktdfb.runs.session.Session` and serves one page on 127.0.0.1; the page is just
another source of labels (the simulated trainer is the other).  Serving needs the
``live`` extra (``pip install 'ktdfb[live]'``: Starlette, uvicorn, websockets), imported
only when the server starts; this package imports without it.
"""

from __future__ import annotations

from .server import LiveRunner, make_app, serve

__all__ = ["LiveRunner", "serve", "make_app"]
