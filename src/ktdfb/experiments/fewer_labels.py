"""The results page's "Fewer labels" section (beyond the paper): finished episodes against
the labels given, when the agent asks its trainer about a share B of the steps
(:mod:`ktdfb.agents.queries`).

A cell is (domain, agent, trainer accuracy, query rule, B), read at the section's horizon
(:data:`STEPS`: 2000 steps on the classic domains, 4000 on the octopus) from per-trial
records at the default settings.  Under a budget a cell holds trials of the horizon's
length (the questions are spread over the trial: :mod:`ktdfb.agents.queries`); at B = 1, every
step asked (the paper's trial, the same for both rules), a longer trial counts its first
:data:`STEPS` steps.  Every output is a pure function of the records, as the rest of the page.
"""

from __future__ import annotations

import csv
import io
import math
from collections import defaultdict

from ..agents import DISPLAY_NAMES
from ..domains.presets import fewer_is_better
from .analysis import finished_at, mean_se, welch

__all__ = ["STEPS", "BUDGETS", "RULES", "TARGETS", "cells", "comparisons", "targets", "csv_text", "markdown",
           "targets_markdown", "figure"]

STEPS = {"pendulum": 2000, "mountain-car": 2000, "acrobot": 2000, "octopus": 4000}
"""the horizon each domain's cells are read at"""
BUDGETS = (0.02, 0.05, 0.1, 0.2, 0.5, 1.0)
TARGETS = {"pendulum": 0.1, "acrobot": 0.1, "mountain-car": 0.02}
"""the budget at which ``active`` is held to its target on each classic domain"""
RULES = ("active", "random")
"""the query rules each budget below 1 is run and compared under"""
_COLUMNS = ("domain", "agent", "rho_tp", "rho_tn", "query", "label_budget", "steps", "trials", "labels_mean",
            "mean", "se", "seeds")


def _cell_of(record):
    c = record["config"]
    if c.get("variant") or record.get("overflow") or c["domain"] not in STEPS:
        return None
    b = float(c.get("label_budget", 1.0))
    if c["steps"] < STEPS[c["domain"]] or (b < 1.0 and c["steps"] != STEPS[c["domain"]]):
        return None
    return c["domain"], c["agent"], (c["rho_tp"], c["rho_tn"]), (c.get("query") or "") if b < 1.0 else "", b


def cells(records) -> dict:
    """{(domain, agent, (rho_tp, rho_tn), query, B): {'finished': {seed: n}, 'labels':
    {seed: n}}}: each trial once by seed (a longer trial is read at the horizon; its labels
    are counted over the whole trial only where it is the horizon's length, so B = 1 trials
    longer than the horizon count B x the horizon)."""
    out: dict = defaultdict(lambda: {"finished": {}, "labels": {}})
    for r in records:
        key = _cell_of(r)
        if key is None:
            continue
        steps, seed = STEPS[key[0]], r["config"]["seed"]
        cell = out[key]
        if seed in cell["finished"] and r["config"]["steps"] != steps:
            continue          # a trial of the horizon's length is read as is
        cell["finished"][seed] = finished_at(r, steps)
        labels = r.get("labels")
        if r["config"]["steps"] == steps and labels is not None:
            cell["labels"][seed] = int(labels)
        elif key[4] >= 1.0:
            cell["labels"][seed] = steps   # every step asked: the perfect and the noisy trainer answer each
    return dict(out)


def _stats(cell) -> tuple[float, float, int, float]:
    f = list(cell["finished"].values())
    m, se = mean_se(f)
    lab = list(cell["labels"].values())
    return m, se, len(f), (sum(lab) / len(lab) if lab else math.nan)


def comparisons(cs) -> list[dict]:
    """One row per (domain, agent, rho, B < 1) with both rules: their (mean, se, trials,
    labels) and Welch's p of ``active`` against ``random``."""
    rows = []
    groups = sorted({k[:3] + (k[4],) for k in cs if k[4] < 1.0})
    for dom, agent, rho, b in groups:
        a, r = cs.get((dom, agent, rho, "active", b)), cs.get((dom, agent, rho, "random", b))
        if a is None or r is None:
            continue
        seeds = sorted(set(a["finished"]) & set(r["finished"]))
        p = welch([a["finished"][s] for s in seeds], [r["finished"][s] for s in seeds])
        rows.append({"domain": dom, "agent": agent, "rho": rho, "B": b, "active": _stats(a), "random": _stats(r),
                     "p": p})
    return rows


def targets(cs) -> list[dict]:
    """The targets of KTD+FB with ``active`` and a perfect trainer at :data:`TARGETS`' budget:
    at least 90% of the every-step count (pendulum, which counts failures: at most 1.1 x
    its every-step failures plus 1), and ahead of ``random`` at p < 0.01."""
    rows = []
    for dom, b in TARGETS.items():
        every = cs.get((dom, "ktd-fb", (1.0, 1.0), "", 1.0))
        a = cs.get((dom, "ktd-fb", (1.0, 1.0), "active", b))
        r = cs.get((dom, "ktd-fb", (1.0, 1.0), "random", b))
        if every is None or a is None or r is None:
            continue
        e, am, rm = _stats(every)[0], _stats(a)[0], _stats(r)[0]
        fewer = fewer_is_better(dom)
        bound = 1.1 * e + 1.0 if fewer else 0.9 * e
        reached = am <= bound if fewer else am >= bound
        p = welch(list(a["finished"].values()), list(r["finished"].values()))
        ahead = (am < rm) if fewer else (am > rm)
        rows.append({"domain": dom, "B": b, "every": _stats(every), "active": _stats(a), "random": _stats(r),
                     "bound": bound, "reached": reached, "p": p, "beats": ahead and p < 0.01})
    return rows


def csv_text(cs) -> str:
    """``fewer_labels.csv``: one row per cell."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(_COLUMNS)
    for (dom, agent, rho, q, b), cell in sorted(cs.items(), key=lambda kv: (kv[0][0], kv[0][1], kv[0][2],
                                                                            kv[0][4], kv[0][3])):
        m, se, n, lab = _stats(cell)
        seeds = sorted(cell["finished"])
        w.writerow([dom, agent, rho[0], rho[1], q, b, STEPS[dom], n, f"{lab:.1f}", f"{m:.3f}",
                    "" if math.isnan(se) else f"{se:.3f}", f"{seeds[0]}-{seeds[-1]}" if seeds else ""])
    return buf.getvalue()


def _fmt(stats) -> str:
    m, se, n, _ = stats
    return f"{m:.2f} +- {se:.2f}" if not math.isnan(se) else f"{m:.2f}"


def _p(p) -> str:
    return "" if math.isnan(p) else ("< 0.0001" if p < 1e-4 else f"{p:.4f}")


_NAMES = DISPLAY_NAMES


def markdown(cs) -> str:
    """``fewer_labels.md``: per domain and (agent, accuracy), each budget's count under
    ``active`` and ``random`` (mean +- s.e., trials), the labels given and Welch's p."""
    rows = comparisons(cs)
    lines = ["| domain | agent | rho | B | labels | active | random | p (Welch) |", "|---|---|---|---|---|---|---|---|"]
    groups = sorted({(r["domain"], r["agent"], r["rho"]) for r in rows}, key=lambda g: (list(STEPS).index(g[0]),
                                                                                      g[1], -g[2][0]))
    for dom, agent, rho in groups:
        every = cs.get((dom, agent, rho, "", 1.0))
        if every is not None:
            lines.append(f"| {dom} | {_NAMES.get(agent, agent)} | {rho[0]:g}, {rho[1]:g} | 1 | {_stats(every)[3]:.0f} | "
                         f"{_fmt(_stats(every))} ({_stats(every)[2]}) | (every step) | |")
        for r in (r for r in rows if (r["domain"], r["agent"], r["rho"]) == (dom, agent, rho)):
            a, rd = r["active"], r["random"]
            lines.append(f"| {dom} | {_NAMES.get(agent, agent)} | {rho[0]:g}, {rho[1]:g} | {r['B']:g} | {a[3]:.0f} | "
                         f"{_fmt(a)} ({a[2]}) | {_fmt(rd)} ({rd[2]}) | {_p(r['p'])} |")
    return "\n".join(lines) + "\n"


def targets_markdown(cs) -> str:
    """``fewer_labels_targets.md``: each target, the measured numbers and held / missed."""
    lines = ["| domain | B | every step | bound | active | random | active reaches the bound | "
             "active beats random (p < 0.01) |", "|---|---|---|---|---|---|---|---|"]
    for t in targets(cs):
        word = "at most" if fewer_is_better(t["domain"]) else "at least"
        lines.append(f"| {t['domain']} | {t['B']:g} | {_fmt(t['every'])} | {word} {t['bound']:.2f} | {_fmt(t['active'])} | "
                     f"{_fmt(t['random'])} | {'yes' if t['reached'] else 'no, by ' + format(abs(t['active'][0] - t['bound']), '.2f')}"
                     f" | {'yes' if t['beats'] else 'no'} (p {_p(t['p'])}) |")
    return "\n".join(lines) + "\n"


_STYLE = {("ktd-fb", (1.0, 1.0)): ("KTD+FB, perfect", "tab:red"),
          ("ktd-fb", (0.8, 0.7)): ("KTD+FB, rho 0.8/0.7", "tab:purple"),
          ("ktd-fb-unknown", (0.8, 0.7)): ("unknown accuracy, rho 0.8/0.7", "tab:orange")}


def figure(cs, path) -> bool:
    """``fewer_labels.png``: a panel per domain, finished episodes (mean +- s.e.) against
    labels given per trial (log scale), a line per rule, agent and accuracy (solid:
    ``active``, dashed: ``random``; each line ends at its B = 1 cell where there is one).
    False where there is nothing to draw."""
    from matplotlib.ticker import NullFormatter

    from .plots import pyplot, title

    domains = [d for d in STEPS if any(k[0] == d and k[4] < 1.0 for k in cs)]   # a domain with a budget run
    if not domains:
        return False
    plt = pyplot()
    fig, axes = plt.subplots(1, len(domains), figsize=(4.2 * len(domains), 3.6), squeeze=False)
    for ax, dom in zip(axes[0], domains):
        for (agent, rho), (label, color) in _STYLE.items():
            every = cs.get((dom, agent, rho, "", 1.0))
            for rule, ls in zip(RULES, ("-", "--")):
                pts = [(_stats(c)) for (d, a, r, q, b), c in sorted(cs.items(), key=lambda kv: kv[0][4])
                       if (d, a, r, q) == (dom, agent, rho, rule)]
                if every is not None:
                    pts.append(_stats(every))
                if len(pts) < 2 and not (pts and every is None):
                    continue
                x = [p[3] for p in pts]
                m = [p[0] for p in pts]
                se = [0.0 if math.isnan(p[1]) else p[1] for p in pts]
                ax.errorbar(x, m, yerr=se, color=color, ls=ls, marker="o", ms=3, lw=1.2, capsize=2,
                            label=f"{label}, {rule}")
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(NullFormatter())   # a span under a decade labels its minor ticks
        ax.set_title(title(dom) + f", {STEPS[dom]} steps")
        ax.set_xlabel("labels given per trial")
        ax.set_ylabel("finished episodes")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=100, metadata={"Software": None})
    plt.close(fig)
    return True
