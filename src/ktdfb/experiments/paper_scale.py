"""The octopus at the paper's own scale, agent by agent: what the agents do differently
there, from the per-trial records (the results page's "The octopus at the paper's scale").

For each agent's 12000-step trials at :data:`ktdfb.experiments.cells.PAPER_SCALE`'s
variant, with a perfect trainer: the step of the first success (the arm's first touch of
the target), and the successes and the mean episode length in each window of
:data:`WINDOW` steps.  An episode's length is the steps from the previous end (or the
start) to its end; a restart after the preset's episode limit ends no episode, so a window
without a success has no length.
"""

from __future__ import annotations

import statistics

__all__ = ["WINDOW", "STEPS", "agent_rows", "markdown"]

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


def markdown(records, agents, variant, names) -> str:
    """The table: an agent per row, the first success, then each window's mean successes
    and median episode length (steps)."""
    heads = [f"{lo}-{lo + WINDOW}" for lo in range(0, STEPS, WINDOW)]
    lines = ["| agent | trials | first success: median (range) | " + " | ".join(heads) + " |",
             "|---|---|---|" + "---|" * len(heads)]
    for row in agent_rows(records, agents, variant):
        f = row["first"]
        first = "never" if f is None else (f"{f[0]:.0f} ({f[1]}-{f[2]})"
                                           + ("" if row["touched"] == row["trials"]
                                              else f", {row['trials'] - row['touched']} never"))
        cells = [f"{m:.2f}" + ("" if n is None else f" / {n:.0f}") for m, n in row["windows"]]
        lines.append(f"| {names.get(row['agent'], row['agent'])} | {row['trials']} | {first} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
