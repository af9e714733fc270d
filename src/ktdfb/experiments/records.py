"""What a stored trial's record may hold, checked field by field (one place).

A store (:mod:`ktdfb.experiments.store`) keeps rows and types them; whether a row is a
record this code could have written (a built-in domain or a user's ``package.module:name``,
a known agent and variant, rho in [0, 1], episode ends that are steps of the trial, a key
that names the row's configuration) is decided here, as is reading a session's final
posterior from its bytes.  Nothing a record names is imported or called: names are looked
up among the built-in ones.
"""

from __future__ import annotations

import json
import math
import re

__all__ = ["check_record", "final_arrays", "int_list"]


def int_list(text: str, what: str) -> list[int]:
    """``text`` as a JSON list of integers (ValueError naming ``what`` if it is not)."""
    try:
        v = json.loads(text)
    except ValueError:
        raise ValueError(f"{what} must be a JSON list of integers") from None
    if not (isinstance(v, list) and all(isinstance(x, int) and not isinstance(x, bool) for x in v)):
        raise ValueError(f"{what} must be a JSON list of integers")
    return v


_USER_DOMAIN = re.compile(r"[A-Za-z_][\w.]*:[A-Za-z_][\w.]*")
_VERSION = re.compile(r"\d{1,4}\.\d{1,4}\.\d{1,4}([.+-]?[A-Za-z0-9]{1,40}){0,4}")


def final_arrays(blob: bytes) -> dict:
    """The arrays of a session's final posterior (.npz bytes), read as untrusted data:
    every member a numeric array whose size the zip declares within the store's limit."""
    from ..agents.saved import read_arrays

    return read_arrays(blob, "the final posterior")


def check_record(rec: dict) -> None:
    """``rec`` (a store's row or an export's, its fields typed) is a record this code could
    have written; ValueError naming the first field that is not."""
    from ..agents import AGENTS
    from ..agents.queries import QUERY_RULES
    from ..domains.presets import PRESETS
    from ..runs.session import SEED_MAX
    from .runner import DOMAINS, KEY_DEFAULTS, MAX_STEPS
    from .variants import find_variant

    c = rec["config"]
    agents = sorted(AGENTS)
    if c["domain"] not in DOMAINS and not _USER_DOMAIN.fullmatch(c["domain"]):
        raise ValueError(f"domain must be one of {', '.join(DOMAINS)} or a user's package.module:name, "
                         f"got {c['domain']!r}"[:200])
    if c["agent"] not in agents:
        raise ValueError(f"agent must be one of {', '.join(agents)}, got {c['agent']!r}"[:200])
    counts = PRESETS[c["domain"]].counts if c["domain"] in PRESETS else None
    if rec["counts"] not in ("failures", "successes") or counts not in (None, rec["counts"]):
        raise ValueError(f"counts must be {counts or 'failures or successes'!r}, got {rec['counts']!r}"[:200])
    if not _VERSION.fullmatch(rec["version"]):
        raise ValueError(f"version must be a package version such as 0.9.0, got {rec['version']!r}"[:200])
    for name in ("platform", "variant"):
        text = rec[name] if name == "platform" else c[name]
        if len(text) > 1000 or any(ch < " " for ch in text):
            raise ValueError(f"{name} must be one line of at most 1000 characters")
    if c["steps"] > MAX_STEPS:
        raise ValueError(f"steps must be at most {MAX_STEPS}, got {c['steps']}")
    for name in ("rho_tp", "rho_tn"):
        if not 0.0 <= c[name] <= 1.0:       # NaN fails too
            raise ValueError(f"{name} must be in [0, 1], got {c[name]!r}")
    if not 0 <= c["seed"] <= SEED_MAX:
        raise ValueError(f"seed must be in [0, 2**63 - 1], got {c['seed']}")
    if c["steps"] < 1:
        raise ValueError(f"steps must be positive, got {c['steps']}")
    for name in ("episode_ends", "restarts"):
        v = rec[name]
        if any(not 1 <= x <= c["steps"] for x in v) or any(a >= b for a, b in zip(v, v[1:])):
            raise ValueError(f"{name} must be increasing steps in [1, {c['steps']}]")
    if rec["finished"] != len(rec["episode_ends"]):
        raise ValueError(f"finished = {rec['finished']} but {len(rec['episode_ends'])} episode ends")
    if not 0 <= rec["overflow"] <= c["steps"] or (rec["overflow"] and rec["episode_ends"]
                                                   and rec["episode_ends"][-1] >= rec["overflow"]):
        raise ValueError(f"overflow must be 0 or a step in [1, {c['steps']}] after the last episode end, "
                         f"got {rec['overflow']}")
    find_variant(c["domain"], c["variant"])     # ValueError naming the domain's variants
    if not (math.isfinite(rec["wall_s"]) and rec["wall_s"] >= 0):
        raise ValueError(f"wall_s must be a finite number >= 0, got {rec['wall_s']!r}")
    if rec.get("cpu_s") is not None and not (math.isfinite(rec["cpu_s"]) and rec["cpu_s"] >= 0):
        raise ValueError(f"cpu_s must be empty or a finite number >= 0, got {rec['cpu_s']!r}")
    try:
        key = json.loads(rec["key"])
    except ValueError:
        raise ValueError("key is not the JSON of a trial configuration") from None
    if not 0.0 < c["label_budget"] <= 1.0 or (c["query"] not in QUERY_RULES if c["label_budget"] < 1.0
                                               else c["query"] != ""):
        raise ValueError(f"label_budget must be in (0, 1] with a query rule below 1 (one of "
                         f"{', '.join(QUERY_RULES)}), got {c['label_budget']!r}, {c['query']!r}"[:200])
    if rec.get("labels") is not None and not 0 <= rec["labels"] <= c["steps"]:
        raise ValueError(f"labels must be empty or in [0, {c['steps']}], got {rec['labels']}")
    if not isinstance(key, dict) or any(key.get(k, KEY_DEFAULTS.get(k)) != v for k, v in c.items()):
        raise ValueError("key does not name this row's configuration")
