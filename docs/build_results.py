"""``make results``: ``docs/results/`` and the generated blocks of ``docs/reproduction.md``.

    python docs/build_results.py [--out DIR] [--page PAGE]

Reads the committed per-trial records (``docs/results/records/*.csv``, each trial once: its
longest run), writes every table,
CSV and figure of :func:`ktdfb.experiments.results.write_results` into ``--out`` (default
``docs/results``) and refills each ``<!-- begin NAME -->...<!-- end NAME -->`` block of
``--page`` (default ``docs/reproduction.md``) with the output of that name.  A block whose
name is no output is an error (KeyError), so a page never keeps a block no one writes.
"""

from __future__ import annotations

import argparse
import pathlib
import re
import sys

from ktdfb.experiments.analysis import longest_trials
from ktdfb.experiments.results import write_results
from ktdfb.experiments.store import read_records

DOCS = pathlib.Path(__file__).resolve().parent
RESULTS = DOCS / "results"
_BLOCK = re.compile(r"(<!-- begin (?P<name>[\w.]+) -->\n)(.*?)(<!-- end (?P=name) -->)", re.S)


def fill_page(text: str, outputs: dict[str, str]) -> str:
    """``text`` with each block ``<!-- begin NAME -->...<!-- end NAME -->`` replaced by
    ``outputs[NAME]``; an unknown NAME raises KeyError."""
    return _BLOCK.sub(lambda m: m.group(1) + outputs[m.group("name")] + m.group(4), text)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=pathlib.Path, default=RESULTS, help="folder of the results (default docs/results)")
    p.add_argument("--page", type=pathlib.Path, default=DOCS / "reproduction.md",
                   help="the page whose generated blocks are refilled (default docs/reproduction.md)")
    args = p.parse_args(argv)
    differing: list = []
    records = longest_trials(read_records(sorted((RESULTS / "records").glob("*.csv")), differing), differing)
    written, skipped, outputs = write_results(records, args.out)
    args.page.write_text(fill_page(args.page.read_text(encoding="utf-8"), outputs), encoding="utf-8")
    if skipped:
        print(f"figures skipped: {skipped}", file=sys.stderr)
    print(f"wrote {', '.join(written)}, {args.page} ({len(records)} trials from records)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
