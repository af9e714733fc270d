"""Session 8's runs against the committed records of the same seeds and code by earlier
sessions (other machines): how many differ within the shorter run's steps, in which
episode they part, and whether the two machines' trials agree as samples.

    python docs/results/session8/platforms.py
"""

import pathlib

from ktdfb.experiments.analysis import _key_but_steps, _truncation_mismatch, finished_at, mean_se, welch
from ktdfb.experiments.store import read_csv_export

RESULTS = pathlib.Path(__file__).resolve().parent.parent


def records(session):
    return [r for p in sorted((RESULTS / session / "records").glob("*.csv")) for r in read_csv_export(p)]


def main():
    mine = [r for r in records("session8") if r["config"]["domain"] == "acrobot"]
    earlier = {s: records(s) for s in ("session6", "session7")}
    for agent in ("ktd-fb", "ktd-fb-unknown", "bql-ps"):
        ours = {r["config"]["seed"]: r for r in mine if r["config"]["agent"] == agent}
        compared, parted, pairs = 0, [], []
        for session, recs in earlier.items():
            for q in recs:
                r = ours.get(q["config"]["seed"])
                if r is None or q["config"]["agent"] != agent or q["config"]["steps"] == r["config"]["steps"] \
                        or _key_but_steps(q) != _key_but_steps(r):
                    continue
                short, long = sorted((q, r), key=lambda x: x["config"]["steps"])
                n = short["config"]["steps"]
                compared += 1
                if _truncation_mismatch(short, long) is not None:   # the test longest_trials makes
                    cut = [e for e in long["episode_ends"] if e <= n]
                    first = next((i for i, (x, y) in enumerate(zip(cut, short["episode_ends"])) if x != y),
                                 min(len(cut), len(short["episode_ends"])))
                    parted.append((q["config"]["seed"], session, first + 1))
                    pairs.append((finished_at(r, n), finished_at(q, n)))
        if not compared:
            continue
        print(f"acrobot {agent}: {compared} seeds run here and by an earlier session; {len(parted)} differ "
              f"(seed, session, first differing episode): {sorted(parted)}")
        if len(pairs) > 1:
            (mh, sh), (mt, st) = (mean_se(x) for x in zip(*pairs))
            print(f"  those seeds' finished episodes at the shorter run's length: here {mh:.2f} +- {sh:.2f}, "
                  f"there {mt:.2f} +- {st:.2f} (Welch p = {welch(*zip(*pairs)):.2g})")


if __name__ == "__main__":
    main()
