"""Live trainer: a person gives good / bad labels in the browser while the agent learns.

``ktdfb live DOMAIN`` (:func:`ktdfb.live.server.serve`) runs a
:class:`ktdfb.session.Session` and serves one page on 127.0.0.1; the page is just
another source of labels (the simulated trainer is the other).  Needs the ``live``
extra (``pip install 'ktdfb[live]'``: Starlette, uvicorn, websockets); imported lazily.
"""

from __future__ import annotations

__all__ = ["LiveRunner", "serve", "make_app"]


def __getattr__(name):
    if name in __all__:
        from . import server

        return getattr(server, name)
    raise AttributeError(name)
