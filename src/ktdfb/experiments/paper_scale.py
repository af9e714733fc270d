"""The octopus at the paper's own scale, agent by agent: what the agents do differently
there, from the per-trial records (the results page's "The octopus at the paper's scale").

For each agent's 12000-step trials at :data:`ktdfb.experiments.cells.PAPER_SCALE`'s
variant, with a perfect trainer: the step of the first success (the arm's first touch of
the target), and the successes and the mean episode length in each window of
:data:`WINDOW` steps.  An episode's length is the steps from the previous end (or the
start) to its end; a restart after the preset's episode limit ends no episode, so a window
without a success has no length.  :func:`findings` says in words which of the paper's
claims hold there, and how KTD+FB and BQL+PS compare.
"""

from __future__ import annotations

import statistics

from .analysis import welch_from_stats
from .cells import PAPER_SCALE, setting_horizons
from .verdicts import ALPHA, better

__all__ = ["WINDOW", "STEPS", "agent_rows", "findings", "markdown"]

WINDOW = 2000
STEPS = 12000


def _trials(records, agent, variant):
    return [r for r in records if r["config"]["domain"] == "octopus" and r["config"]["agent"] == agent
            and r["config"].get("variant", "") == variant and (r["config"]["rho_tp"], r["config"]["rho_tn"]) == (1.0, 1.0)
            and r["config"]["steps"] >= STEPS and not r.get("overflow")
            and r["config"].get("label_budget", 1.0) >= 1.0]


def agent_rows(records, agents, variant) -> list[dict]:
    """Per agent: trials, the first success's step (median and range over trials; a trial
    without one counts as not touching), and per window the mean successes and the median
    episode length."""
    rows = []
    for a in agents:
        trials = _trials(records, a, variant)
        if not trials:
            continue
        firsts = [r["episode_ends"][0] for r in trials if r["episode_ends"]]
        windows = []
        for lo in range(0, STEPS, WINDOW):
            hi = lo + WINDOW
            counts, lengths = [], []
            for r in trials:
                ends = [e for e in r["episode_ends"] if e <= STEPS]
                counts.append(sum(1 for e in ends if lo < e <= hi))
                prev = [0] + ends
                lengths += [e - b for b, e in zip(prev, ends) if lo < e <= hi]
            windows.append((statistics.fmean(counts), statistics.median(lengths) if lengths else None))
        rows.append({"agent": a, "trials": len(trials), "touched": len(firsts),
                     "first": (statistics.median(firsts), min(firsts), max(firsts)) if firsts else None,
                     "windows": windows})
    return rows


def markdown(rows, names) -> str:
    """The table of :func:`agent_rows`' ``rows``: an agent per row, the first success, then
    each window's mean successes and median episode length (steps)."""
    heads = [f"{lo}-{lo + WINDOW}" for lo in range(0, STEPS, WINDOW)]
    lines = ["| agent | trials | first success: median (range) | " + " | ".join(heads) + " |",
             "|---|---|---|" + "---|" * len(heads)]
    for row in rows:
        f = row["first"]
        first = "never" if f is None else (f"{f[0]:.0f} ({f[1]}-{f[2]})"
                                           + ("" if row["touched"] == row["trials"]
                                              else f", {row['trials'] - row['touched']} never"))
        cells = [f"{m:.2f}" + ("" if n is None else f" / {n:.0f}") for m, n in row["windows"]]
        lines.append(f"| {names.get(row['agent'], row['agent'])} | {row['trials']} | {first} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _standing(a, b) -> tuple[str, float]:
    """How cell ``a`` stands against cell ``b`` at the paper's scale: ("ahead of" | "level
    with" | "behind", Welch's p); a difference needs p < :data:`ALPHA`."""
    p = welch_from_stats(a.stats, b.stats)
    if not p < ALPHA:
        return "level with", p
    return ("ahead of" if better(PAPER_SCALE, a, b) else "behind"), p


def findings(cells, curves, claims, rows, names) -> str:
    """The page's answer in words, at the paper's scale: which of the paper's claims hold
    (``claims``: :func:`ktdfb.experiments.verdicts.claims_both`, its third column), and BQL+PS
    against KTD+FB at Table 2's horizon (``cells``), at Figure 2's (``curves``' last points)
    and in what they do (``rows``: :func:`agent_rows`): the first success and the windows'
    successes and episode lengths.  Empty without both agents' trials."""
    fb, bq = cells.get((PAPER_SCALE, "ktd-fb")), cells.get((PAPER_SCALE, "bql-ps"))
    by = {r["agent"]: r for r in rows}
    if fb is None or bq is None or fb.trials < 2 or bq.trials < 2 or not {"ktd-fb", "bql-ps"} <= set(by):
        return ""
    held = [c for c, _, v, _ in claims if v.startswith("held")]
    not_held = [c for c, _, v, _ in claims if not v.startswith("held")]
    n = sorted({cells[PAPER_SCALE, a].trials for a in by})
    trials = f"{n[0]}" if len(n) == 1 else f"{n[0]}-{n[-1]}"
    out = [f"At the paper's scale (the classic domains, and the octopus at 2 sub-steps with {trials} trials per "
           f"agent), {len(held)} of the paper's {len(claims)} claims "
           "hold: " + "; ".join(f'"{c}"' for c in held) + "."
           + (" Not held: " + "; ".join(f'"{c}"' for c in not_held) + "." if not_held else "")]
    table2 = setting_horizons(PAPER_SCALE)["table2"]
    where, p = _standing(bq, fb)
    out.append(f"At Table 2's horizon (step {table2}) BQL+PS is {where} KTD+FB: {bq.mean:.2f} +- {bq.se:.2f} "
               f"against {fb.mean:.2f} +- {fb.se:.2f} (p = {p:.2g}).")

    def does(agent):
        row = by[agent]
        first = "never touches the target" if row["first"] is None else \
            f"first touches the target at a median step of {row['first'][0]:.0f}"
        (m0, n0), (m1, n1) = row["windows"][0], row["windows"][-1]
        later = sum(m for (m, _), lo in zip(row["windows"], range(0, STEPS, WINDOW)) if lo >= table2)
        lengths = "" if n0 is None or n1 is None else f", median episode {n0:.0f} -> {n1:.0f} steps"
        return (f"{names.get(agent, agent)} {first}, finishes {m0:.2f} episodes in the first {WINDOW} steps and "
                f"{m1:.2f} in the last{lengths}, and {later:.2f} after step {table2}")

    out.append("What they do (the table above): " + does("ktd-fb") + "; " + does("bql-ps") + ".")
    end_fb, end_bq = dict(curves.get((PAPER_SCALE, "ktd-fb"), [])).get(STEPS), \
        dict(curves.get((PAPER_SCALE, "bql-ps"), [])).get(STEPS)
    if end_fb is not None and end_bq is not None:
        where, p = _standing(end_bq, end_fb)
        out.append(f"At Figure 2's horizon (step {STEPS}) BQL+PS is {where} KTD+FB: {end_bq.mean:.2f} +- "
                   f"{end_bq.se:.2f} against {end_fb.mean:.2f} +- {end_fb.se:.2f} (p = {p:.2g}).")
    return " ".join(out) + "\n"
