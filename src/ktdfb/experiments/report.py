"""The files ``ktdfb report`` and ``ktdfb reproduce`` write from a set of trials: Table 2
(Markdown and CSV, :func:`ktdfb.experiments.results.table2_markdown`), Figure 2 and
Figure 3 (PNG and CSV, :mod:`ktdfb.experiments.plots`; skipped, with the reason, without
matplotlib)."""

from __future__ import annotations

import csv
import pathlib

from .analysis import horizons
from .results import table2_cells, table2_markdown

__all__ = ["write_report"]


def _write_csv(path, rows) -> None:
    with open(path, "w", newline="") as f:
        csv.writer(f).writerows(rows)


def write_report(records, domains, out, *, head: str, table=True, figure2_steps=None, figure3=None):
    """Write table2.md (``head`` then the table) and table2.csv (unless ``table`` is False) and, where asked, the figures
    into ``out``: Figure 2 at ``figure2_steps`` ({domain: horizon}; None: not drawn) and
    Figure 3 from ``figure3`` = (its records, its rhos) (None: not drawn).  ``records``: one
    per trial.  Returns (the table's Markdown, the names written, why figures were
    skipped or None)."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t2 = [r for r in records if r["config"]["steps"] >= horizons(r["config"]["domain"])["table2"]]
    md, table_csv = table2_markdown(table2_cells(t2, (), domains), domains)
    written = []
    if table:
        (out / "table2.md").write_text(head + md)
        (out / "table2.csv").write_text(table_csv)
        written += ["table2.md", "table2.csv"]
    try:
        from .plots import figure2, figure3 as draw_figure3

        if figure2_steps is not None:
            _write_csv(out / "figure2.csv", figure2(records, domains, figure2_steps, out / "figure2.png"))
            written += ["figure2.png", "figure2.csv"]
        if figure3 is not None:
            f3_records, rhos = figure3
            _write_csv(out / "figure3.csv", draw_figure3(f3_records, domains, rhos,
                                                         {d: horizons(d)["figure3"] for d in domains},
                                                         out / "figure3.png"))
            written += ["figure3.png", "figure3.csv"]
    except ImportError as e:
        return md, written, str(e)
    return md, written, None
