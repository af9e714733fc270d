"""Summaries of stored trials: Table 2, the curves of Figures 2-3, significance tests."""

from __future__ import annotations

import json
import math
import warnings
from collections import defaultdict

import numpy as np
from scipy import stats

__all__ = ["PAPER_TABLE2", "PAPER_HORIZONS", "horizons", "finished_at", "curve", "curve_stats", "default_settings", "every_step_asked", "group",
           "longest_trials", "mean_se", "same_platform", "welch", "welch_from_stats"]

# Table 2 of the paper: finished episodes after 2000 steps (octopus: 4000), perfect trainer
PAPER_TABLE2 = {
    "pendulum": {"ktd-fb": (4.09, 0.14), "ktd-fb-unknown": (4.73, 0.13), "ktd": (104.70, 1.33)},
    "mountain-car": {"ktd-fb": (26.68, 0.33), "ktd-fb-unknown": (27.03, 0.30), "ktd": (6.62, 0.19)},
    "acrobot": {"ktd-fb": (13.11, 0.18), "ktd-fb-unknown": (13.35, 0.12), "ktd": (1.48, 0.06)},
    "octopus": {"ktd-fb": (5.55, 0.43), "ktd-fb-unknown": (2.38, 0.36), "ktd": (1.43, 0.26)},
}

# The paper's run lengths and trial counts: Table 2 caption (2000 steps, octopus 4000),
# Fig. 2 (5000 steps, octopus 12000; 100 trials, octopus 40), Fig. 3 (2000, octopus 12000)
PAPER_HORIZONS = {"table2": 2000, "figure2": 5000, "figure3": 2000, "trials": 100}
_OCTOPUS_HORIZONS = {"table2": 4000, "figure2": 12000, "figure3": 12000, "trials": 40}


def horizons(domain: str) -> dict:
    """{'table2', 'figure2', 'figure3': steps, 'trials': n} of the paper for ``domain``."""
    return dict(_OCTOPUS_HORIZONS if domain == "octopus" else PAPER_HORIZONS)


def finished_at(record: dict, step: int) -> int:
    """Episodes finished within the first ``step`` steps of a trial."""
    return int(np.searchsorted(np.asarray(record["episode_ends"], int), step, side="right"))


def curve(record: dict, steps: int) -> np.ndarray:
    """(steps,) cumulative finished episodes of one trial at steps 1..steps."""
    out = np.zeros(steps, dtype=np.int64)
    ends = np.asarray([e for e in record["episode_ends"] if e <= steps], int)
    np.add.at(out, ends - 1, 1)
    return np.cumsum(out)


def curve_stats(records, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """(mean, s.e.) over trials of the cumulative finished episodes at steps 1..steps, in
    memory of a few curves whatever the number of trials: the sums of the counts and of
    their squares are accumulated trial by trial (exact in double precision while a
    trial's count stays below 2**26); s.e. 0 for one trial."""
    n = len(records)
    s1, s2 = np.zeros(steps), np.zeros(steps)
    for r in records:
        c = curve(r, steps).astype(float)
        s1 += c
        s2 += c * c
    mean = s1 / n
    if n < 2:
        return mean, np.zeros(steps)
    var = np.maximum(s2 - s1 * mean, 0.0) / (n - 1)
    return mean, np.sqrt(var / n)


def default_settings(records) -> tuple[list, list]:
    """(the trials at the default settings that ran to their end, the others): Table 2 and
    the figures are of the first; deviation variants and trials whose posterior overflowed
    go to the results page's deviations table."""
    kept: list[dict] = []
    aside: list[dict] = []
    for r in records:
        (aside if r["config"].get("variant") or r.get("overflow") or not every_step_asked(r) else kept).append(r)
    return kept, aside


def every_step_asked(record) -> bool:
    """The trainer was asked about every step (a label budget of 1: the paper's setting);
    trials under a smaller budget are the results page's "Fewer labels" section's."""
    return record["config"].get("label_budget", 1.0) >= 1.0


def group(records, *, rho=None):
    """{(domain, agent, rho_tp, rho_tn): [records sorted by seed]}."""
    g = defaultdict(list)
    for r in records:
        c = r["config"]
        g[(c["domain"], c["agent"], c["rho_tp"], c["rho_tn"])].append(r)
    for k in g:
        g[k].sort(key=lambda r: r["config"]["seed"])
    return g


def _version_key(version: str) -> tuple:
    """'0.10.1' -> (0, 10, 1): versions compared as numbers, not as text."""
    return tuple(int(x) if x.isdigit() else -1 for x in str(version).split("."))


def _newer(r, than) -> bool:
    """Whether stored trial r replaces ``than`` (the same domain, agent, rho and seed):
    it is longer, or as long and of newer code."""
    a, b = r["config"]["steps"], than["config"]["steps"]
    return a > b or (a == b and _version_key(r.get("version", "")) > _version_key(than.get("version", "")))


def _key_but_steps(r):
    """A stored trial's key (its configuration and code fingerprint) without its length,
    as text; None for a record without a key."""
    if "key" not in r:
        return None
    k = json.loads(r["key"])
    k.pop("steps", None)
    return json.dumps(k, sort_keys=True)


def same_platform(a, b) -> bool:
    """Whether two stored trials say they ran on one platform
    (:func:`ktdfb.experiments.runner.numerics_platform`): only then must two runs of one
    configuration and code agree bit for bit.  A record written before records named their
    platform (0.4.0 exports) says ''."""
    return bool(a.get("platform")) and a.get("platform") == b.get("platform")


def _truncation_mismatch(short, long) -> str | None:
    """The first field (episode ends, forced restarts) in which ``short`` is not ``long``
    cut at its length, or None: a trial of the same configuration and code as a longer one
    is its first steps (trials are pure functions of their configuration, and no step
    depends on how many follow), on one platform."""
    n = short["config"]["steps"]
    for field in ("episode_ends", "restarts"):
        if list(short.get(field, [])) != [e for e in long.get(field, []) if e <= n]:
            return field
    return None


def longest_trials(records, differing: list | None = None) -> list[dict]:
    """One trial per (domain, agent, rho, seed): the longest (a seed run for 2000 steps and
    again for 5000 is the same trial, truncated, and counts once; not under a label budget,
    whose runs of different lengths are different trials); of equal length, the one
    of the newest code.  Each other run of the same code (shorter, or as long: the same
    key twice) is checked against the longest: on the same platform (:func:`same_platform`)
    a mismatch is an error (ValueError); on another platform, or where a record does not
    say, the runs may differ (the last bits of BLAS and vectorised reductions, runner
    module), and each (other, longest) pair that does is appended to ``differing`` if given."""
    by_trial = defaultdict(list)
    for r in records:
        c = r["config"]
        # under a label budget the questions are spread over the trial's length, so runs of
        # different lengths are different trials (every step asked, the shorter is a prefix)
        by_trial[c["domain"], c["agent"], c["rho_tp"], c["rho_tn"], c["seed"], c.get("variant", ""),
                 c.get("label_budget", 1.0), c.get("query", ""),
                 None if every_step_asked(r) else c["steps"]].append(r)
    out = []
    for rs in by_trial.values():
        same_code = defaultdict(list)   # the runs of one configuration and code, any length
        for r in rs if len(rs) > 1 else ():
            if (k := _key_but_steps(r)) is not None:
                same_code[k].append(r)
        for runs in same_code.values():
            longest = max(runs, key=lambda r: r["config"]["steps"])
            for r in runs:
                n = r["config"]["steps"]
                if r is longest or (field := _truncation_mismatch(r, longest)) is None:
                    continue
                if same_platform(r, longest):
                    c = r["config"]
                    raise ValueError(f"{c['domain']} {c['agent']} rho=({c['rho_tp']}, {c['rho_tn']}) seed {c['seed']}: "
                                     f"its {n}-step trial's {field} are not those of its {longest['config']['steps']}"
                                     f"-step trial up to step {n}, on the same platform: not the same computation")
                if differing is not None:
                    differing.append((r, longest))
        best = rs[0]
        for r in rs[1:]:
            if _newer(r, best):
                best = r
        out.append(best)
    return out


def mean_se(x) -> tuple[float, float]:
    """(mean, standard error) of the values ``x``, the same to the last bit in whatever order
    they come (they are summed sorted), so that two cells of the same trials' counts
    compare equal exactly (the claims' "held exactly"); s.e. NaN for one value."""
    x = np.sort(np.asarray(x, float))
    if x.size == 0:
        return math.nan, math.nan
    return float(x.mean()), float(x.std(ddof=1) / math.sqrt(x.size)) if x.size > 1 else math.nan


def welch(a, b) -> float:
    """Two-sided p-value of Welch's t-test of equal means (NaN: a group has fewer than 2
    values, so there is no test)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.size < 2 or b.size < 2:
        return math.nan
    if a.std() == 0 and b.std() == 0:
        return 0.0 if a.mean() != b.mean() else 1.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # one constant group is fine for Welch
        return float(stats.ttest_ind(a, b, equal_var=False).pvalue)


def welch_from_stats(a: tuple, b: tuple) -> float:
    """:func:`welch` from ``(mean, se, n)`` summaries of the two groups (the same p-value
    as from their trials)."""
    (ma, sa, na), (mb, sb, nb) = a, b
    if na < 2 or nb < 2:
        return math.nan
    if sa == 0 and sb == 0:
        return 0.0 if ma != mb else 1.0
    return float(stats.ttest_ind_from_stats(ma, sa * math.sqrt(na), na, mb, sb * math.sqrt(nb), nb,
                                            equal_var=False).pvalue)
