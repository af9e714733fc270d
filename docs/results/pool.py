"""Table 2 cells pooled over sessions: the per-trial records committed by sessions 6 on
(``sessionN/records/*.csv``) with session 5's cells, whose records were lost (their stores
went with the machine; their table2.csv survives).  Pooling (mean, se, n) summaries of
disjoint seed sets is exact (``ktdfb.experiments.analysis.pooled``), and so is Welch's test
from them.  Each seed counts once: a seed recorded by several sessions under the session
whose record is kept (``analysis.longest_trials``); records of an earlier cell's seeds
replace that cell only when all of its seeds were run again (``combine``), and are left out
of it (and listed) otherwise.

Figure 2's curves (acrobot, 5000 steps) are pooled the same way with session 5's figure2.csv,
at its steps, into ``sessionN/acrobot_figure2_pooled.csv|png`` for each session from 7 on.

    python docs/results/pool.py    # writes sessionN/table2_pooled.md (and the figure): the records up to session N
"""

import csv
import math
import pathlib
from collections import defaultdict

import numpy as np

from ktdfb.experiments.analysis import PAPER_TABLE2, finished_at, horizons, longest_trials, mean_se, pooled, welch_from_stats
from ktdfb.experiments.store import read_csv_export

RESULTS = pathlib.Path(__file__).resolve().parent
AGENTS = ("ktd-fb", "ktd-fb-unknown", "ktd", "bql-ps")
# the earlier cells and the seeds each holds (docs/results/README.md, sessions 4-5)
EARLIER = {
    ("acrobot", "ktd-fb"): ("session5/acrobot/table2.csv", range(100)),
    ("acrobot", "ktd"): ("session5/acrobot/table2.csv", range(100)),
    ("acrobot", "ktd-fb-unknown"): ("session5/acrobot/table2.csv", range(10)),
    ("acrobot", "bql-ps"): ("session5/acrobot/table2.csv", [*range(30), *range(70, 100)]),
    ("octopus", "ktd-fb"): ("session5/octopus/table2.csv", range(3)),
    ("octopus", "ktd"): ("session5/octopus/table2.csv", range(3)),
    ("octopus", "bql-ps"): ("session5/octopus/table2.csv", range(1)),
}

# Figure 2 (5000 steps): session 5's figure2.csv (mean, se, n every 100 steps) and its seeds
EARLIER_FIGURE2 = {
    "acrobot": ("session5/acrobot/figure2.csv",
                {"ktd-fb": range(100), "ktd": range(100), "ktd-fb-unknown": range(10), "bql-ps": [0]}),
}


def earlier_cell(path, domain, agent):
    with open(RESULTS / path, newline="") as f:
        for r in csv.DictReader(f):
            if (r["domain"], r["agent"]) == (domain, agent):
                return float(r["mean"]), float(r["se"]), int(r["trials"])
    raise SystemExit(f"{path} has no cell {domain} {agent}")


def _same(x, y) -> bool:
    """Equal to the last digits kept; a one-trial s.e. is NaN here and 0 in a figure CSV."""
    if math.isnan(x):
        return math.isnan(y) or y == 0
    return abs(x - y) <= 1e-9 * max(1.0, abs(y))


def combine(mine, seeds, before):
    """The parts to pool for one cell: ``mine`` {seed: value} from the records, and the
    earlier cell, ``before`` = (mean, se, n) of ``seeds``; each seed counts once.  Returns
    (parts, again, aside).  If every earlier seed is among mine, the records replace the
    earlier cell (``again`` is "reproduced" when they give its numbers, else "replaced":
    another machine's run of the same code, ``ktdfb.experiments.runner``).  A partial
    overlap can't replace part of a summary: the earlier cell stands for its seeds and the
    overlapping records are left out of this cell (``aside``, sorted)."""
    overlap = set(mine) & set(seeds)
    if seeds and overlap == set(seeds):
        again = mean_se([mine[s] for s in seeds])
        same = all(_same(x, y) for x, y in zip(again, before[:2]))
        return [(*mean_se(list(mine.values())), len(mine))], "reproduced" if same else "replaced", []
    kept = [v for s, v in mine.items() if s not in overlap]
    parts = [(*mean_se(kept), len(kept))] if kept else []
    return ([before] if seeds else []) + parts, None, sorted(overlap)


def origins_of(path, seeds, n_earlier, again, aside, what, sessions, session_of_seed) -> list[str]:
    """Where a pooled cell's (or curve's) trials come from: the earlier file's seeds and
    count (unless all were run again), each session's seeds, whether the earlier ``what``
    was reproduced or replaced (``again``), and the records left out (``aside``)."""
    earlier = path.split("/")[0] if path else None
    frm = [f"{earlier} {seeds_text(seeds)}: {n_earlier}"] if seeds and not again else []
    frm += [f"{name} {seeds_text(ss)}: {len(ss)}" for name in sessions
            if (ss := [s for s, n in session_of_seed.items() if n == name and s not in aside])]
    if again == "reproduced":
        frm.append(f"{earlier}'s {what} reproduced exactly")
    elif again == "replaced":
        frm.append(f"{earlier}'s {what} replaced: its seeds run again differ")
    frm += [f"{name} {seeds_text(ss)} left out (counted in {earlier}'s {what})" for name in sessions
            if (ss := [s for s in aside if session_of_seed[s] == name])]
    return frm


def seeds_text(seeds):
    seeds, out, i = sorted(seeds), [], 0
    while i < len(seeds):
        j = i
        while j + 1 < len(seeds) and seeds[j + 1] == seeds[j] + 1:
            j += 1
        out.append(str(seeds[i]) if i == j else f"{seeds[i]}-{seeds[j]}")
        i = j + 1
    return ", ".join(out)


def fmt(m, se, n):
    if n == 0:
        return "not run"
    return f"{m:.2f}" if math.isnan(se) else f"{m:.2f} +- {se:.2f}"


def record_sessions() -> list[str]:
    """The sessions with committed per-trial records, in order."""
    return sorted((p.name for p in RESULTS.glob("session*") if (p / "records").is_dir()),
                  key=lambda name: int(name.removeprefix("session")))


def _records(sessions, differing=None):
    """The records of ``sessions``, one per seed (``longest_trials``; a seed's runs on two
    platforms that differ are appended to ``differing``), with the session of each."""
    records, session_of = [], {}
    for name in sessions:
        for path in sorted((RESULTS / name / "records").glob("*.csv")):
            for r in read_csv_export(path):
                records.append(r)
                session_of[id(r)] = name
    return longest_trials(records, differing), session_of


def pooled_table(sessions=None) -> str:
    """The markdown of table2_pooled.md from the records of ``sessions`` (default: all)."""
    sessions = record_sessions() if sessions is None else list(sessions)
    # the records: the longest perfect-trainer trial of each seed, counted at Table 2's horizon
    differing = []
    records, session_of = _records(sessions, differing)
    longest = {}
    for r in records:
        c = r["config"]
        if c["rho_tp"] == 1.0 == c["rho_tn"] and c["steps"] >= horizons(c["domain"])["table2"]:
            longest[c["domain"], c["agent"], c["seed"]] = r
    domains = sorted({k[0] for k in longest} | {k[0] for k in EARLIER}, key=list(PAPER_TABLE2).index)
    lines = ["| domain | agent | ours (mean +- s.e.) | trials | from (seeds: trials) | paper | ours / paper |",
             "|---|---|---|---|---|---|---|"]
    cells = {}
    for d in domains:
        for agent in AGENTS:
            mine = {s: finished_at(r, horizons(d)["table2"]) for (dd, a, s), r in longest.items()
                    if (dd, a) == (d, agent)}
            path, seeds = EARLIER.get((d, agent), (None, ()))
            before = earlier_cell(path, d, agent) if path else None
            parts, again, aside = combine(mine, seeds, before)
            frm = origins_of(path, seeds, before and before[2], again, aside, "cell", sessions,
                             {s: session_of[id(longest[d, agent, s])] for s in mine})
            m, se, n = cells[d, agent] = pooled(parts)
            pm, pse = PAPER_TABLE2[d].get(agent, (math.nan, math.nan))
            paper = "-" if math.isnan(pm) else f"{pm:.2f} +- {pse:.2f}"
            ratio = "-" if math.isnan(pm) or n == 0 else f"{m / pm:.2f}"
            lines.append(f"| {d} | {agent} | {fmt(m, se, n)} | {n} | {'; '.join(frm) or '-'} | {paper} | {ratio} |")
    tests = ["", "| domain | KTD+FB vs BQL+PS: p | KTD+FB vs KTD: p |", "|---|---|---|"]
    for d in domains:
        ps = [welch_from_stats(cells[d, "ktd-fb"], cells[d, other]) for other in ("bql-ps", "ktd")]
        tests.append(f"| {d} | " + " | ".join("too few trials" if math.isnan(p) else f"{p:.2g}" for p in ps) + " |")
    text = ("# Table 2, pooled over sessions\n\n`python docs/results/pool.py`: each cell pools the trials "
            f"recorded by {', '.join(sessions)} (sessionN/records/*.csv) with the earlier table2.csv cell named in "
            "its row (each seed once: a record of one of its seeds is left out, and listed, unless all were run "
            "again), exactly, and Welch's two-sided test is computed from the "
            "pooled summaries. "
            "Finished episodes after 2000 steps (octopus 4000), perfect trainer.\n\n"
            + "\n".join(lines + tests) + "\n")
    if differing:
        runs = defaultdict(list)
        for short, long in differing:
            c = short["config"]
            runs[c["domain"], c["agent"], session_of[id(short)], c["steps"], session_of[id(long)], long["config"]["steps"]
                 ].append(c["seed"])
        text += ("\nRuns of one seed by two sessions (so on two machines) that differ within the shorter run's "
                 "steps; the longer is kept (one code gives the same bits only on one platform, "
                 "`ktdfb.experiments.runner`; records from before the platform was recorded do not say theirs):\n\n"
                 + "".join(f"* {d} {a}: seed{'s' * (len(ss) > 1)} {seeds_text(ss)} ({len(ss)}): {s1}'s {n1}-step "
                           f"run{'s' * (len(ss) > 1)} against {s2}'s {n2}-step\n"
                           for (d, a, s1, n1, s2, n2), ss in sorted(runs.items())))
    return text


def pooled_figure2(domain, sessions=None):
    """Figure 2's curves of ``domain`` pooled like Table 2's cells, at the earlier CSV's
    steps: {agent: [(step, mean, se, n), ...]} and the trials' origins {agent: text}."""
    sessions = record_sessions() if sessions is None else list(sessions)
    path, earlier_seeds = EARLIER_FIGURE2[domain]
    horizon = horizons(domain)["figure2"]
    before = {}
    with open(RESULTS / path, newline="") as f:
        for r in csv.DictReader(f):
            before.setdefault(r["agent"], {})[int(r["step"])] = (float(r["mean"]), float(r["se"]), int(r["trials"]))
    records, session_of = _records(sessions)
    curves, origins = {}, {}
    for agent in AGENTS:
        mine = {r["config"]["seed"]: r for r in records if (r["config"]["domain"], r["config"]["agent"]) == (domain, agent)
                and r["config"]["rho_tp"] == 1.0 == r["config"]["rho_tn"] and r["config"]["steps"] >= horizon}
        seeds = earlier_seeds.get(agent, ())
        steps = sorted(before.get(agent, {})) or list(range(100, horizon + 1, 100))
        rows, agains, aside = [], set(), []
        for t in steps:
            parts, again, aside = combine({s: finished_at(r, t) for s, r in mine.items()}, seeds,
                                          before.get(agent, {}).get(t, (math.nan, math.nan, 0)))
            rows.append((t, *pooled(parts)))
            agains.add(again)
        # a curve run again is reproduced only if it is at every step
        again = "replaced" if "replaced" in agains else again
        if rows[-1][3]:
            curves[agent] = rows
            origins[agent] = "; ".join(origins_of(path, seeds, len(seeds), again, aside, "curve", sessions,
                                                  {s: session_of[id(r)] for s, r in mine.items()}))
    return curves, origins


def figure2_csv(curves, origins, domain) -> str:
    """The CSV of ``pooled_figure2``'s curves: one row per agent and step."""
    lines = ["domain,agent,step,mean,se,trials,from"]
    for agent, rows in curves.items():
        lines += [f'{domain},{agent},{t},{m!r},{se!r},{n},"{origins[agent]}"' for t, m, se, n in rows]
    return "\n".join(lines) + "\n"


def figure2_png(curves, domain, path):
    """``pooled_figure2``'s curves drawn as ``ktdfb report`` draws Figure 2 (mean, s.e. band)."""
    from ktdfb.experiments.plots import AGENT_STYLE, TITLES, _plt, draw_curve, figure2_axes

    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.2, 3.8))
    for agent, rows in curves.items():
        t, m, se, n = (np.array(c, float) for c in zip(*rows))
        trials = int(n[-1])
        draw_curve(ax, agent, f"{AGENT_STYLE[agent][0]} ({trials} trial{'' if trials == 1 else 's'})", t, m,
                   np.nan_to_num(se))
    figure2_axes(ax, domain)
    ax.set_title(TITLES.get(domain, domain) + ", pooled")
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# the first session whose records draw a pooled Figure 2
FIGURE2_FROM = "session7"


def figure2_sessions(names) -> list[list[str]]:
    """The session lists each pooled Figure 2 is drawn from: the records up to each session
    from FIGURE2_FROM on."""
    first = names.index(FIGURE2_FROM)
    return [names[:i + 1] for i in range(first, len(names))]


def outputs(curves=None) -> dict:
    """Each text file this script writes, with its text: one table2_pooled.md per session with
    records, pooling its records and the earlier sessions' (the latest: everything), and from
    session 7 on each session's pooled Figure 2 CSV.  ``curves``, if a dict, is filled with
    each CSV's (curves, domain) for drawing."""
    names = record_sessions()
    out = {RESULTS / name / "table2_pooled.md": pooled_table(names[:i + 1]) for i, name in enumerate(names)}
    for upto in figure2_sessions(names):
        for domain in EARLIER_FIGURE2:
            c, origins = pooled_figure2(domain, upto)
            path = RESULTS / upto[-1] / f"{domain}_figure2_pooled.csv"
            out[path] = figure2_csv(c, origins, domain)
            if curves is not None:
                curves[path] = (c, domain)
    return out


def main():
    curves = {}
    for path, text in outputs(curves).items():
        path.write_text(text)
        print(path.relative_to(RESULTS.parent.parent))
    for path, (c, domain) in curves.items():
        png = path.with_suffix(".png")
        figure2_png(c, domain, png)
        print(png.relative_to(RESULTS.parent.parent))


if __name__ == "__main__":
    main()
