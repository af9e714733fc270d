"""The agents layer: settings, agent classes, exploration, features, label queries.

Modules: :mod:`~ktdfb.agents.config` (:class:`AgentConfig`), :mod:`~ktdfb.agents.kalman`
(the four agents, their registry and saved files), :mod:`~ktdfb.agents.exploration`,
:mod:`~ktdfb.agents.features`, :mod:`~ktdfb.agents.queries` (asking for labels under a
budget) and :mod:`~ktdfb.agents.saved` (reading a saved agent as untrusted data).  The
names below are re-exported here.  The agents build on :mod:`ktdfb.maths` only.
"""

from .config import AgentConfig
from .kalman import (
    AGENTS,
    DISPLAY_NAMES,
    BQLPSAgent,
    GreedyPolicy,
    KTDAgent,
    KTDFBAgent,
    UnknownRhoKTDFBAgent,
    load_agent,
    load_greedy,
    make_agent,
)

__all__ = [
    "AgentConfig",
    "KTDAgent",
    "KTDFBAgent",
    "UnknownRhoKTDFBAgent",
    "BQLPSAgent",
    "AGENTS",
    "DISPLAY_NAMES",
    "make_agent",
    "load_agent",
    "load_greedy",
    "GreedyPolicy",
]
