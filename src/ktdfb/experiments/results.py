"""The results page: every output ``make results`` writes from the committed records.

``docs/results/`` holds the data (``records/*.csv``, as ``ktdfb export`` writes them: one
row per trial); ``make results`` runs ``docs/build_results.py``, which
calls :func:`write_results` and refills the page's blocks.  Every output is a pure
function of those files, so a test regenerates them and compares.  The records are those
the current code reproduces: a version that changes some trials' results removes the
records it invalidates (``CHANGELOG.md`` says which) and they are rerun.  The cells are built in :mod:`ktdfb.experiments.cells`, the
claims judged in :mod:`ktdfb.experiments.verdicts`, the text written in
:mod:`ktdfb.experiments.tables` and the figures drawn in :mod:`ktdfb.experiments.plots`.
"""

from __future__ import annotations

import pathlib

from . import fewer_labels, paper_scale
from .analysis import every_step_asked
from .cells import (AGENTS, LABELS, PAPER_SCALE_VARIANT, deviations, figure2_curves, figure3_adversarial, figure3_ktd,
                    figure3_points, table2_cells)
from .plots import draw_results
from .tables import (claims_markdown, cost_markdown, deviations_markdown, families_markdown, figure2_csv,
                     figure3_csv, table2_markdown)
from .verdicts import claims_both

__all__ = ["render", "write_results"]


def render(records) -> dict[str, str]:
    """Every text output, by name: ``table2.md``/``.csv``, ``figure2.csv``,
    ``figure3.csv``, ``deviations.md``/``.csv``, ``claims.md``, ``cost.md``, ``paper_scale.md`` and
    ``paper_scale_findings.md`` (the page's blocks)."""
    return _render(records, *_compute(records))


def _render(records, cells, curves, points) -> dict[str, str]:
    t2_md, t2_csv = table2_markdown(cells)
    dev_md, dev_csv = deviations_markdown(deviations(records))
    claims = claims_both(cells, points, figure3_ktd(records, cells, points), figure3_adversarial(records, points))
    octopus = paper_scale.agent_rows(records, AGENTS, PAPER_SCALE_VARIANT)
    return {"table2.md": t2_md, "table2.csv": t2_csv, "figure2.csv": figure2_csv(curves),
            "figure3.csv": figure3_csv(points), "deviations.md": dev_md, "deviations.csv": dev_csv,
            "claims.md": claims_markdown(claims),
            "cost.md": cost_markdown(records),
            "paper_scale.md": paper_scale.markdown(octopus, LABELS),
            "paper_scale_findings.md": paper_scale.findings(cells, curves, claims, octopus, LABELS)}


def _compute(records):
    return table2_cells(records), figure2_curves(records), figure3_points(records)


_PAGE_ONLY = ("claims.md", "cost.md", "families.md", "paper_scale.md", "paper_scale_findings.md",
              "fewer_labels.md", "fewer_labels_targets.md")
"""the outputs only the page shows (the others are files of ``docs/results``)"""


def write_results(records, out) -> tuple[list[str], str | None, dict[str, str]]:
    """Write :func:`render`'s files (all but :data:`_PAGE_ONLY`, which only the page shows)
    and the figures into ``out``; returns (the names written, why the figures were skipped
    or None, every output by name: the page's blocks, which the docs build writes into
    ``docs/reproduction.md``: ``docs/build_results.py``)."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    asked = fewer_labels.cells(records)                    # beyond the paper: under a label budget
    families = families_markdown(records)                  # every family's cost, budgets included
    records = [r for r in records if every_step_asked(r)]   # the paper's setting: every step asked
    parts = _compute(records)
    outputs = _render(records, *parts)
    outputs.update({"fewer_labels.md": fewer_labels.markdown(asked), "fewer_labels.csv": fewer_labels.csv_text(asked),
                    "fewer_labels_targets.md": fewer_labels.targets_markdown(asked), "families.md": families})
    written = []
    for name, text in outputs.items():
        if name not in _PAGE_ONLY:
            (out / name).write_text(text, encoding="utf-8")
            written.append(name)
    skipped = None
    try:
        written += draw_results(parts[1], parts[2], out)
        if fewer_labels.figure(asked, out / "fewer_labels.png"):
            written.append("fewer_labels.png")
    except ImportError as e:
        skipped = str(e)
    return written, skipped, outputs
