"""One session's runs against the committed records of the same seeds and code by each
other session (so other machines) and by all together: how many differ within the shorter
run's steps, in which episode they part, how many of the pairs say one platform
(``runner.numerics_platform``), and whether the differing trials agree as samples.

    python docs/results/platforms.py session8 session6 session7           # session 8's runs against 6-7's
    python docs/results/platforms.py session9 session6 session7 session8
"""

import pathlib
import sys

from ktdfb.experiments.analysis import _key_but_steps, _truncation_mismatch, finished_at, mean_se, same_platform, welch
from ktdfb.experiments.store import read_csv_export

RESULTS = pathlib.Path(__file__).resolve().parent


def records(session):
    return [r for p in sorted((RESULTS / session / "records").glob("*.csv")) for r in read_csv_export(p)]


def compare(mine, theirs, agent) -> tuple[int, int, list, list]:
    """``mine``'s runs of ``agent`` against another session's (``theirs``) runs of the same
    seed and code: (compared, of them on one platform, [(seed, first differing episode)],
    [(mine's, theirs) finished episodes at the shorter length, for those that differ])."""
    ours = {}
    for r in mine:
        if r["config"]["agent"] == agent:
            ours.setdefault(r["config"]["seed"], []).append(r)
    compared, same, parted, pairs = 0, 0, [], []
    for q in theirs:
        if q["config"]["agent"] != agent:
            continue
        for r in ours.get(q["config"]["seed"], ()):
            if _key_but_steps(q) != _key_but_steps(r):
                continue
            short, long = sorted((q, r), key=lambda x: x["config"]["steps"])
            n = short["config"]["steps"]
            compared += 1
            same += same_platform(q, r)
            if _truncation_mismatch(short, long) is not None:   # the test longest_trials makes
                cut = [e for e in long["episode_ends"] if e <= n]
                first = next((i for i, (x, y) in enumerate(zip(cut, short["episode_ends"])) if x != y),
                             min(len(cut), len(short["episode_ends"])))
                parted.append((q["config"]["seed"], first + 1))
                pairs.append((finished_at(r, n), finished_at(q, n)))
    return compared, same, parted, pairs


def main(argv):
    if len(argv) < 2:
        raise SystemExit("usage: python docs/results/platforms.py SESSION EARLIER_SESSION...")
    session, *others = argv
    mine = [r for r in records(session) if r["config"]["domain"] == "acrobot"]
    earlier = {s: records(s) for s in others}
    for agent in ("ktd-fb", "ktd-fb-unknown", "bql-ps"):
        each = {other: got for other, recs in earlier.items() if (got := compare(mine, recs, agent))[0]}
        if len(each) > 1:   # all together: the sums of each session's
            each[" + ".join(each)] = [sum(x, start=type(x[0])()) for x in zip(*each.values())]
        for other, (compared, same, parted, pairs) in each.items():
            print(f"acrobot {agent}, {session} against {other}: {compared} runs of one seed and code ({same} said "
                  f"one platform); {len(parted)} differ (seed, first differing episode): "
                  f"{sorted(parted)}")
            if len(pairs) > 1:
                (mh, sh), (mt, st) = (mean_se(x) for x in zip(*pairs))
                print(f"  those seeds' finished episodes at the shorter run's length: {session} {mh:.2f} +- {sh:.2f}, "
                      f"{other} {mt:.2f} +- {st:.2f} (Welch p = {welch(*zip(*pairs)):.2g})")


if __name__ == "__main__":
    main(sys.argv[1:])
