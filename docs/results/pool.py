"""Table 2 cells pooled over sessions: the per-trial records committed by sessions 6 on
(``sessionN/records/*.csv``) with session 5's cells, whose records were lost (their stores
went with the machine; their table2.csv survives).  Pooling (mean, se, n) summaries of
disjoint seed sets is exact (``ktdfb.experiments.analysis.pooled``), and so is Welch's test
from them; a recorded seed inside an earlier cell's seeds is refused unless every seed of
that cell was run again and gives its numbers.  A seed recorded by several sessions counts
once (``analysis.longest_trials``), under the session whose record is kept.

    python docs/results/pool.py    # writes sessionN/table2_pooled.md: the records up to session N
"""

import csv
import math
import pathlib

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


def earlier_cell(path, domain, agent):
    with open(RESULTS / path, newline="") as f:
        for r in csv.DictReader(f):
            if (r["domain"], r["agent"]) == (domain, agent):
                return float(r["mean"]), float(r["se"]), int(r["trials"])
    raise SystemExit(f"{path} has no cell {domain} {agent}")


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


def pooled_table(sessions=None) -> str:
    """The markdown of table2_pooled.md from the records of ``sessions`` (default: all)."""
    sessions = record_sessions() if sessions is None else list(sessions)
    # the records: the longest perfect-trainer trial of each seed, counted at Table 2's horizon
    records, session_of = [], {}
    for name in sessions:
        for path in sorted((RESULTS / name / "records").glob("*.csv")):
            for r in read_csv_export(path):
                records.append(r)
                session_of[id(r)] = name
    longest = {}
    for r in longest_trials(records):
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
            parts, frm, reproduced = [], [], None
            if (d, agent) in EARLIER:
                path, seeds = EARLIER[d, agent]
                before = earlier_cell(path, d, agent)
                overlap = set(mine) & set(seeds)
                if overlap == set(seeds):   # every earlier seed run again: a reproduction, not more trials
                    again = mean_se([mine[s] for s in seeds])
                    if any(abs(x - y) > 1e-9 * max(1.0, abs(y)) for x, y in zip(again, before)):
                        raise SystemExit(f"{d} {agent}: seeds {seeds_text(seeds)} give {again}, {path} {before}")
                    reproduced = f"{path.split('/')[0]}'s cell reproduced exactly"
                elif overlap:
                    raise SystemExit(f"{d} {agent}: seeds {seeds_text(overlap)} are in {path} already")
                else:
                    parts.append(before)
                    frm.append(f"{path.split('/')[0]} {seeds_text(seeds)}: {before[2]}")
            if mine:
                parts.append((*mean_se(list(mine.values())), len(mine)))
                for name in sessions:
                    theirs = [s for s in mine if session_of[id(longest[d, agent, s])] == name]
                    if theirs:
                        frm.append(f"{name} {seeds_text(theirs)}: {len(theirs)}")
            if reproduced:
                frm.append(reproduced)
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
            "its row (their seeds disjoint; checked), exactly, and Welch's two-sided test is computed from the "
            "pooled summaries. "
            "Finished episodes after 2000 steps (octopus 4000), perfect trainer.\n\n"
            + "\n".join(lines + tests) + "\n")
    return text


def outputs() -> dict:
    """Each table2_pooled.md this script writes, with its text: one per session with
    records, pooling its records and the earlier sessions' (the latest: everything)."""
    names = record_sessions()
    return {RESULTS / name / "table2_pooled.md": pooled_table(names[:i + 1]) for i, name in enumerate(names)}


def main():
    for path, text in outputs().items():
        path.write_text(text)
        print(path.relative_to(RESULTS.parent.parent))
    print(text)


if __name__ == "__main__":
    main()
