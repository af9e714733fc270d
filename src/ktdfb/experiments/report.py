"""The files ``ktdfb report`` and ``ktdfb reproduce`` write from a set of trials: Table 2
(Markdown and CSV, :func:`ktdfb.experiments.tables.table2_markdown`), Figure 2 and
Figure 3 (PNG and CSV, :mod:`ktdfb.experiments.plots`; skipped, with the reason, without
matplotlib)."""

from __future__ import annotations

import csv
import pathlib

from .analysis import horizons, longest_trials
from .cells import table2_cells
from .tables import table2_markdown

__all__ = ["report_stored", "write_report"]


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
    md, table_csv = table2_markdown(table2_cells(t2, domains), domains)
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


def report_stored(records, domains, out, differing: list, *, command: str):
    """``ktdfb report``'s files from stored trials of the default settings (``records``, of
    ``domains``): a seed counts once per (agent, rho), its longest trial
    (:func:`~ktdfb.experiments.analysis.longest_trials`, which appends to ``differing`` the
    pairs that differ across platforms and raises ValueError for those that differ on one);
    Figure 2 at its horizon or the longest stored perfect-trainer trial, Figure 3 where
    two or more rhos have Table 2-long KTD+FB trials.  Returns (the table's Markdown, the
    names written, why figures were skipped or None, Figure 2's horizon per domain, a note
    on the differing trials or '')."""
    versions = sorted({r.get("version", "?") for r in records})
    n_stored, records = len(records), longest_trials(records, differing)
    named: dict = {}       # each trial once, however many of its runs differ: (domain, agent, rho, seed)
    for a, _ in differing:
        c = a["config"]
        named.setdefault((c["domain"], c["agent"], c["rho_tp"], c["rho_tn"], c["seed"]),
                         f"{c['agent']} seed {c['seed']}" + ("" if c["rho_tp"] == c["rho_tn"] == 1.0
                                                              else f" rho ({c['rho_tp']}, {c['rho_tn']})"))
    seeds = ", ".join(named[k] for k in sorted(named))
    note = (f" {len(differing)} stored trial(s) differ from another run of the same seed and code on another "
            f"platform, or one that does not say its platform ({seeds}): the longest (first) is kept."
            if differing else "")
    hz = {d: horizons(d) for d in domains}
    longest = {d: max((r["config"]["steps"] for r in records if r["config"]["domain"] == d
                       and r["config"]["rho_tp"] == 1.0 == r["config"]["rho_tn"]), default=0) for d in domains}
    f2 = {d: min(hz[d]["figure2"], longest[d]) for d in domains}
    f3_recs = [r for r in records if r["config"]["steps"] >= hz[r["config"]["domain"]]["table2"]
               and r["config"]["agent"] == "ktd-fb" and r["config"]["rho_tp"] == r["config"]["rho_tn"]]
    rhos = sorted({r["config"]["rho_tp"] for r in f3_recs})
    head = (f"# Table 2 (from a store)\n\n`{command}`: "
            f"{n_stored} stored trials of {', '.join(domains)} (code {', '.join(versions)}), {len(records)} after "
            "keeping the longest of each (agent, rho, seed); the trials column says how many each cell has. "
            f"The kept trials' own run times sum to {sum(r['wall_s'] for r in records):.0f} s (one core each).{note}\n\n")
    md, written, skipped = write_report(records, domains, out, head=head,
                                        figure2_steps=f2 if any(f2.values()) else None,
                                        figure3=(f3_recs, rhos) if len(rhos) > 1 else None)
    return md, written, skipped, f2, note
