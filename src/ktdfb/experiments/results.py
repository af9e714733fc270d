"""The committed results: per-trial records and the few cells that survive only as
summaries, turned into Table 2, Figures 2-3, the deviations and the paper's claims.

``docs/results/`` holds the data (``records/*.csv``, as ``ktdfb export`` writes them, and
``summaries_without_records.csv``); ``make results`` calls ``ktdfb report --summaries``,
which calls :func:`write_results`.  Every output is a pure function of those files, so a
test regenerates them and compares.  The records are those the current code reproduces: a
version that changes some trials' results removes the records it invalidates (``CHANGELOG.md``
says which) and they are rerun.

A summary row is (mean, s.e., trials) of one cell over a named seed set, with the commit
that committed it.  It pools with the records of the same cell exactly
(:func:`ktdfb.experiments.analysis.pooled`), each seed counted once: records replace the
summary only when they hold every one of its seeds; records of some of its seeds are left
out (they are already counted in it).
"""

from __future__ import annotations

import csv
import io
import math
import pathlib
import re
import statistics
from dataclasses import dataclass, field

from ..agents import DISPLAY_NAMES
from ..domains.presets import DOMAINS, fewer_is_better
from . import fewer_labels, paper_scale
from .analysis import PAPER_TABLE2, every_step_asked, finished_at, horizons, mean_se, pooled, welch_from_stats

__all__ = ["AGENTS", "PAPER_SCALE", "PAPER_SCALE_SETTINGS", "SETTINGS", "claims_both", "setting", "Cell", "Summary", "claims", "deviations", "deviations_markdown", "figure2_curves", "figure3_adversarial", "figure3_ktd", "figure3_points",
           "fill_page", "read_summaries", "render", "seeds_text", "table2_cells", "table2_markdown",
           "write_results"]

PAPER_SCALE = "octopus (2 sub-steps)"
"""the octopus at the paper's own scale: the control step of 2 RK4 sub-steps (the 2009
release's 25 are the default), the one setting found that gives the paper's counts"""
PAPER_SCALE_VARIANT = "control step of 2 RK4 sub-steps (2009 release: 25)"
SETTINGS = DOMAINS + (PAPER_SCALE,)
"""the rows of Table 2 and the panels of the figures: each domain at its default settings,
and the octopus again at the paper's scale"""
_SETTING = {PAPER_SCALE: ("octopus", PAPER_SCALE_VARIANT)}


def setting(name: str) -> tuple[str, str]:
    """(domain, variant) of a setting of :data:`SETTINGS` (a domain: its default settings)."""
    return _SETTING.get(name, (name, ""))
AGENTS = ("ktd-fb", "ktd-fb-unknown", "ktd", "bql-ps")
LABELS = DISPLAY_NAMES
# the domains whose count is of failures (the pendulum): fewer is better; the others count successes
FEWER_IS_BETTER = {d for d in DOMAINS if fewer_is_better(d)}
SUMMARY_COLUMNS = ("figure", "domain", "agent", "variant", "rho_tp", "rho_tn", "step", "mean", "se", "trials",
                   "seeds", "code", "commit", "note")
FIGURE2_EVERY = 100     # Figure 2's curves are tabled every 100 steps
ALPHA = 0.05            # a claim of a difference holds at two-sided p < ALPHA


@dataclass(frozen=True)
class Summary:
    """One row of ``summaries_without_records.csv``: a cell (``figure``: table2, figure2,
    figure3 or deviation) whose trials survive only as (mean, se, trials) over ``seeds``."""
    figure: str
    domain: str
    agent: str
    variant: str
    rho: tuple[float, float]
    step: int
    mean: float
    se: float
    trials: int
    seeds: frozenset
    code: str
    commit: str
    note: str

    @property
    def stats(self) -> tuple[float, float, int]:
        return self.mean, self.se, self.trials


@dataclass
class Cell:
    """A cell's pooled (mean, s.e., trials) and where its trials come from."""
    mean: float
    se: float
    trials: int
    sources: list = field(default_factory=list)

    @property
    def stats(self) -> tuple[float, float, int]:
        return self.mean, self.se, self.trials


def seeds_text(seeds) -> str:
    """{0, 1, 2, 5} -> '0-2 5' (and back by :func:`_parse_seeds`)."""
    seeds, out, i = sorted(seeds), [], 0
    while i < len(seeds):
        j = i
        while j + 1 < len(seeds) and seeds[j + 1] == seeds[j] + 1:
            j += 1
        out.append(str(seeds[i]) if i == j else f"{seeds[i]}-{seeds[j]}")
        i = j + 1
    return " ".join(out)


def _parse_seeds(text: str) -> frozenset:
    seeds: set[int] = set()
    for part in text.split():
        lo, _, hi = part.partition("-")
        seeds.update(range(int(lo), int(hi or lo) + 1))
    return frozenset(seeds)


def read_summaries(path) -> list[Summary]:
    """The rows of a summaries CSV (:data:`SUMMARY_COLUMNS`); a row that does not parse
    raises ValueError naming its line."""
    out = []
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        if tuple(reader.fieldnames or ()) != SUMMARY_COLUMNS:
            raise ValueError(f"{path}: the header must be {','.join(SUMMARY_COLUMNS)}")
        for line, r in enumerate(reader, start=2):
            try:
                s = Summary(r["figure"], r["domain"], r["agent"], r["variant"], (float(r["rho_tp"]), float(r["rho_tn"])),
                            int(r["step"]), float(r["mean"]), float(r["se"]), int(r["trials"]), _parse_seeds(r["seeds"]),
                            r["code"], r["commit"], r["note"])
            except (TypeError, ValueError) as e:
                raise ValueError(f"{path} line {line}: {e}") from None
            if s.figure not in ("table2", "figure2", "figure3", "deviation"):
                raise ValueError(f"{path} line {line}: figure must be table2, figure2, figure3 or deviation")
            out.append(s)
    return out


def _summary_counts(values: dict, summary: Summary | None) -> bool:
    """Whether a cell's summary is part of it: it exists and its records do not hold every
    one of its seeds (module docstring)."""
    return summary is not None and not summary.seeds <= set(values)


def _combine(values: dict, summary: Summary | None) -> Cell:
    """One cell from its records' values {seed: finished episodes} and the summary of the
    same cell, if any, each seed once (module docstring)."""
    if summary is None or not _summary_counts(values, summary):
        cell = Cell(*mean_se(list(values.values())), len(values))
        if values:
            cell.sources.append(f"records {seeds_text(values)}")
        return cell
    kept = {s: v for s, v in values.items() if s not in summary.seeds}
    parts = [summary.stats] + ([(*mean_se(list(kept.values())), len(kept))] if kept else [])
    cell = Cell(*pooled(parts))
    cell.sources.append(f"summary {summary.commit} {seeds_text(summary.seeds)}")
    if kept:
        cell.sources.append(f"records {seeds_text(kept)}")
    return cell


def _valid_to(r, steps) -> bool:
    """The record holds its trial's first ``steps`` steps: it is that long and its
    posterior did not overflow before (a record's ``overflow``: the step that failed)."""
    return r["config"]["steps"] >= steps and not 0 < r.get("overflow", 0) <= steps


def _of_cell(records, domain, agent, rho, variant):
    """The records of one cell: (domain, agent, rho) at the settings of ``variant``
    (``domain`` may be a setting of :data:`SETTINGS`, which names its variant)."""
    domain, variant = (domain, variant) if variant else setting(domain)
    return (r for r in records
            if (r["config"]["domain"], r["config"]["agent"], r["config"].get("variant", "")) == (domain, agent, variant)
            and (r["config"]["rho_tp"], r["config"]["rho_tn"]) == rho)


def _perfect(records, domain, agent, steps, rho=(1.0, 1.0), variant=""):
    """The records of one cell (default settings unless ``variant``) that hold its first
    ``steps`` steps, by seed."""
    return {r["config"]["seed"]: r for r in _of_cell(records, domain, agent, rho, variant) if _valid_to(r, steps)}


def _overflowed(records, domain, agent, steps, variant) -> int:
    """Trials of a cell (perfect trainer) whose posterior overflowed within its first ``steps`` steps."""
    return sum(1 for r in _of_cell(records, domain, agent, (1.0, 1.0), variant) if 0 < r.get("overflow", 0) <= steps)


def _summary(summaries, figure, domain, agent, step, rho=(1.0, 1.0), variant=""):
    for s in summaries:
        if (s.figure, s.domain, s.agent, s.step, s.rho, s.variant) == (figure, domain, agent, step, rho, variant):
            return s
    return None


def _horizons(name: str) -> dict:
    return horizons(setting(name)[0])


def table2_cells(records, summaries=(), domains=SETTINGS) -> dict:
    """{(domain, agent): Cell} at Table 2's horizon (2000 steps, octopus 4000), perfect
    trainer; ``records`` one per trial (:func:`ktdfb.experiments.analysis.longest_trials`)."""
    cells = {}
    for d in domains:
        h = _horizons(d)["table2"]
        for a in AGENTS:
            values = {s: finished_at(r, h) for s, r in _perfect(records, d, a, h).items()}
            cells[d, a] = _combine(values, _summary(summaries, "table2", d, a, h))
    return cells


def figure2_curves(records, summaries) -> dict:
    """{(domain, agent): [(step, Cell), ...]} every :data:`FIGURE2_EVERY` steps up to
    Figure 2's horizon (5000 steps, octopus 12000); a curve needs trials of that length."""
    out = {}
    for d in SETTINGS:
        h = _horizons(d)["figure2"]
        for a in AGENTS:
            recs = _perfect(records, d, a, h)
            rows = []
            for t in range(FIGURE2_EVERY, h + 1, FIGURE2_EVERY):
                cell = _combine({s: finished_at(r, t) for s, r in recs.items()}, _summary(summaries, "figure2", d, a, t))
                if cell.trials:
                    rows.append((t, cell))
            if rows and len(rows) == h // FIGURE2_EVERY:
                out[d, a] = rows
    return out


def figure3_points(records, summaries) -> dict:
    """{(domain, rho): Cell} of KTD+FB with rho_tp = rho_tn = rho at Figure 3's horizon
    (2000 steps, octopus 12000)."""
    out = {}
    for d in SETTINGS:
        h = _horizons(d)["figure3"]
        dom, variant = setting(d)
        rhos = {r["config"]["rho_tp"] for r in records if r["config"]["domain"] == dom
                and r["config"]["agent"] == "ktd-fb" and r["config"]["rho_tp"] == r["config"]["rho_tn"]
                and r["config"].get("variant", "") == variant and _valid_to(r, h)}
        rhos |= {s.rho[0] for s in summaries if s.figure == "figure3" and s.domain == d}
        if len(rhos) < 2:
            continue
        for rho in sorted(rhos):
            values = {s: finished_at(r, h) for s, r in _perfect(records, d, "ktd-fb", h, (rho, rho)).items()}
            out[d, rho] = _combine(values, _summary(summaries, "figure3", d, "ktd-fb", h, (rho, rho)))
    return out


def deviations(records, summaries) -> list[tuple[str, str, int, dict]]:
    """The deviation runs: [(domain, variant, steps, {agent: (Cell, note)})], in the order
    of :data:`ktdfb.experiments.variants.VARIANTS`, at Table 2's horizon, with a perfect
    trainer.  A variant's cell pools its records (trials with that variant in their key)
    with its summary, each seed once; a domain's default variant is its default trials,
    for the agents its other variants ran.  ``note`` says how many trials overflowed before
    the horizon (they are left out)."""
    from .variants import VARIANTS

    rows: list = []
    ran: dict[str, set] = {}
    # the default rows last, once the agents each domain's variants ran are known
    for i, v in sorted(((i, v) for i, v in enumerate(VARIANTS) if v.domain in DOMAINS), key=lambda iv: iv[1].default):
        h = horizons(v.domain)["table2"]
        by_agent = {}
        for a in (ran.get(v.domain, ()) if v.default else AGENTS):
            values = {s: finished_at(r, h) for s, r in _perfect(records, v.domain, a, h, variant=v.key_name).items()}
            summary = _summary(summaries, "deviation", v.domain, a, h, variant=v.name)
            bad = _overflowed(records, v.domain, a, h, v.key_name)
            if values or summary is not None or bad:
                cell = _combine(values, summary)
                notes = [summary.note] if _summary_counts(values, summary) and summary.note else []
                if bad:
                    notes.append(f"{bad} of {cell.trials + bad} overflowed")
                by_agent[a] = (cell, "; ".join(notes))
        if by_agent:
            rows.append((i, (v.domain, v.name, h, by_agent)))
            ran.setdefault(v.domain, set()).update(by_agent)
    return [row for _, row in sorted(rows, key=lambda r: r[0])]


# ---------------------------------------------------------------- the claims of Sec. 5


def _better(domain, a: Cell, b: Cell) -> bool:
    return a.mean < b.mean if setting(domain)[0] in FEWER_IS_BETTER else a.mean > b.mean


def _settings_of(cells) -> list[str]:
    """The settings ``cells`` ({(setting, ...): ...}) holds, in :data:`SETTINGS`' order."""
    have = {k[0] for k in cells}
    return [d for d in SETTINGS if d in have]


def _beats(cells, other, settings=DOMAINS) -> tuple[str, str]:
    """KTD+FB against ``other`` in every setting: the verdict and the evidence."""
    held, missing, evidence = [], [], []
    for d in settings:
        fb, ot = cells[d, "ktd-fb"], cells[d, other]
        if fb.trials < 2 or ot.trials < 2:
            missing.append(d)
            continue
        p = welch_from_stats(fb.stats, ot.stats)
        ok = _better(d, fb, ot) and p < ALPHA
        held.append(ok)
        evidence.append(f"{d} {fb.mean:.2f} vs {ot.mean:.2f}, p = {p:.2g}{'' if ok else ' (not held)'}")
    evidence += [f"{d}: not yet measured" for d in missing]
    verdict = "not held" if not all(held) else ("held" if not missing else "held where measured")
    return verdict, "; ".join(evidence)


def _unknown_close(cells, settings=DOMAINS) -> tuple[str, str]:
    """The unknown-accuracy agent within 20% of the known-accuracy agent (the paper's own
    Table 2 gap is up to 16%, pendulum) in every setting."""
    held, evidence = [], []
    for d in settings:
        fb, un = cells[d, "ktd-fb"], cells[d, "ktd-fb-unknown"]
        if fb.trials < 2 or un.trials < 2:
            evidence.append(f"{d}: not yet measured")
            continue
        ratio = un.mean / fb.mean
        p = welch_from_stats(fb.stats, un.stats)
        held.append(abs(ratio - 1) <= 0.2)
        evidence.append(f"{d} ratio {ratio:.3f}, p = {p:.2g}")
    measured = len(held) == len(settings)
    verdict = "not held" if not all(held) else ("held" if measured else "held where measured")
    return verdict, "; ".join(evidence)


def _same(a: Cell, b: Cell) -> bool:
    return a.trials == b.trials and a.mean == b.mean and (a.se == b.se or (math.isnan(a.se) and math.isnan(b.se)))


def _exact(pairs, settings=DOMAINS) -> tuple[str, str]:
    """Exact equalities between Figure 3 points (or a Table 2 cell): ``pairs`` gives, per
    setting, the two (Cell, label) to compare."""
    held, evidence = [], []
    for d in settings:
        got = pairs(d)
        if got is None:
            evidence.append(f"{d}: not yet measured")
            continue
        (a, la), (b, lb) = got
        ok = _same(a, b)
        held.append(ok)
        evidence.append(f"{d} {la} {a.mean:.2f} {'=' if ok else '!='} {lb} {b.mean:.2f} ({a.trials} trials)")
    verdict = "not held" if not all(held) else ("held exactly" if len(held) == len(settings) else "held exactly where measured")
    return verdict, "; ".join(evidence)


def _improves(points, settings=DOMAINS) -> tuple[str, str]:
    """KTD+FB's count improves with rho from 0.5 to 1 in every setting: rho = 1 is better
    than rho = 0.5 (p < ALPHA), and no step of 0.1 is significantly worse (a plateau near
    rho = 1 is not a fall)."""
    held, evidence = [], []
    for d in settings:
        up = sorted((rho, c) for (dd, rho), c in points.items() if dd == d and rho >= 0.5)
        if len(up) < 2 or up[0][0] != 0.5 or up[-1][0] != 1.0:   # the claim spans rho 0.5 to 1
            evidence.append(f"{d}: not yet measured")
            continue
        if min(up[0][1].trials, up[-1][1].trials) < 2:            # no test on one trial
            evidence.append(f"{d}: not yet measured ({up[0][1].trials} trial(s) at rho 0.5, "
                            f"{up[-1][1].trials} at 1)")
            continue
        first, last = up[0][1], up[-1][1]
        p_all = welch_from_stats(first.stats, last.stats)
        falls = [(ra, rb) for (ra, a), (rb, b) in zip(up, up[1:])
                 if _better(d, a, b) and welch_from_stats(a.stats, b.stats) < ALPHA]
        ok = _better(d, last, first) and p_all < ALPHA and not falls
        held.append(ok)
        evidence.append(f"{d} " + " -> ".join(f"{c.mean:.2f}" for _, c in up) + f" (rho 0.5 vs 1: p = {p_all:.2g}"
                        + "".join(f"; falls {ra:g} to {rb:g}" for ra, rb in falls) + ")")
    verdict = "not held" if not all(held) else ("held" if len(held) == len(settings) else "held where measured")
    return verdict, "; ".join(evidence)


def figure3_ktd(records, cells, points) -> dict:
    """{domain: Cell} of KTD at Figure 3's horizon, to set beside KTD+FB at rho = 0.5: the
    Table 2 cell where the two horizons agree (the classic domains), else KTD's records over
    the seeds of the rho = 0.5 point (the octopus: 12000 steps against Table 2's 4000)."""
    out = {}
    for d in SETTINGS:
        if (d, 0.5) not in points:
            continue
        h = _horizons(d)["figure3"]
        if h == _horizons(d)["table2"]:
            out[d] = cells[d, "ktd"]
            continue
        seeds = _perfect(records, d, "ktd-fb", h, (0.5, 0.5)).keys()
        out[d] = _over_seeds(_perfect(records, d, "ktd", h), seeds, h)
    return out


def _over_seeds(by_seed: dict, seeds, steps: int) -> Cell:
    """The cell of the records ``by_seed`` ({seed: record}) of ``seeds``, at ``steps``."""
    return _combine({s: finished_at(by_seed[s], steps) for s in seeds if s in by_seed}, None)


def figure3_adversarial(records, points) -> dict:
    """{domain: ((Cell, label), (Cell, label))}: KTD+FB with an adversarial trainer
    (rho = 0) beside a perfect one (rho = 1).  Where Figure 3's horizon is Table 2's (the
    classic domains, whose points come partly from summaries, which keep no per-seed
    counts), the two Figure 3 points as they are; else (the octopus: 12000 steps against
    4000) each rho = 0 trial beside the same seed at rho = 1, at Figure 3's horizon, or at
    Table 2's where no rho = 0 trial reaches Figure 3's (the label then names the step)."""
    out = {}
    for d in SETTINGS:
        fig3, table2 = _horizons(d)["figure3"], _horizons(d)["table2"]
        if fig3 == table2:
            if (d, 0.0) in points and (d, 1.0) in points:
                out[d] = ((points[d, 0.0], "rho 0"), (points[d, 1.0], "rho 1"))
            continue
        for h in (fig3, table2):
            zero = _perfect(records, d, "ktd-fb", h, (0.0, 0.0))
            one = _perfect(records, d, "ktd-fb", h)
            seeds = [s for s in zero if s in one]
            if seeds:
                at = "" if h == fig3 else f" at step {h}"
                out[d] = ((_over_seeds(zero, seeds, h), f"rho 0{at}"), (_over_seeds(one, seeds, h), f"rho 1{at}"))
                break
    return out


def claims(cells, points, ktd3, adversarial, settings=DOMAINS) -> list[tuple[str, str, str]]:
    """The claims of the paper's Sec. 5 over ``settings``: [(claim, verdict, evidence)];
    ``ktd3``: KTD at Figure 3's horizon, :func:`figure3_ktd`; ``adversarial``: rho = 0
    beside rho = 1, :func:`figure3_adversarial`."""

    def half_vs_ktd(d):
        return None if (d, 0.5) not in points or d not in ktd3 else \
            ((points[d, 0.5], "rho 0.5"), (ktd3[d], "KTD"))

    return [
        ("KTD+FB beats BQL+PS in every domain (Table 2)", *_beats(cells, "bql-ps", settings)),
        ("KTD+FB beats KTD in every domain (Table 2)", *_beats(cells, "ktd", settings)),
        ("unknown accuracy is close to known (Table 2; here: within 20%)", *_unknown_close(cells, settings)),
        ("rho = 0.5 reduces KTD+FB to KTD (Fig. 3)", *_exact(half_vs_ktd, settings)),
        ("an adversarial trainer (rho = 0) teaches as much as a perfect one (Fig. 3)",
         *_exact(adversarial.get, settings)),
        ("learning improves with the trainer's accuracy (Fig. 3, rho 0.5 to 1; no significant fall)",
         *_improves(points, settings)),
    ]


PAPER_SCALE_SETTINGS = ("pendulum", "mountain-car", "acrobot", PAPER_SCALE)
"""the paper's own scale: the classic domains, and the octopus at the setting that gives
the paper's counts"""


def claims_both(cells, points, ktd3, adversarial) -> list[tuple[str, str, str, str]]:
    """[(claim, verdict at the default settings, verdict at the paper's scale, evidence)]:
    each claim over the four domains at their defaults, and again with the octopus at the
    paper's scale (:data:`PAPER_SCALE_SETTINGS`; its evidence is the octopus part, the
    classic domains' being the same)."""
    default = claims(cells, points, ktd3, adversarial)
    scale = claims(cells, points, ktd3, adversarial, PAPER_SCALE_SETTINGS)
    octo = claims(cells, points, ktd3, adversarial, (PAPER_SCALE,))
    return [(c, v, v2, f"{e}; {e2}") for (c, v, e), (_, v2, _), (_, _, e2) in zip(default, scale, octo)]


# ---------------------------------------------------------------- rendering


def _fmt(c: Cell) -> str:
    if c.trials == 0:
        return "not run"
    return f"{c.mean:.2f}" if math.isnan(c.se) else f"{c.mean:.2f} +- {c.se:.2f}"


def _p(p: float) -> str:
    return "-" if math.isnan(p) else f"{p:.2g}"


def _csv(rows) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    return buf.getvalue()


def table2_markdown(cells, domains=SETTINGS) -> tuple[str, str]:
    """Table 2 as Markdown (ours, the trials and where they come from, the paper's value,
    the ratio, Welch's p against KTD+FB) and as CSV: the one renderer of ``ktdfb report``,
    ``ktdfb reproduce`` and the results page."""
    lines = ["| domain | agent | ours (mean +- s.e.) | trials | paper | ours / paper | p vs KTD+FB | trials from |",
             "|---|---|---|---|---|---|---|---|"]
    rows = [["domain", "agent", "mean", "se", "trials", "paper_mean", "paper_se", "ratio", "p_vs_ktd_fb", "sources"]]
    for d in domains:
        for a in AGENTS:
            c = cells[d, a]
            pm, pse, _ = _paper_stats(d, a)
            ratio = c.mean / pm if c.trials and not math.isnan(pm) else math.nan
            p = math.nan if a == "ktd-fb" else welch_from_stats(cells[d, "ktd-fb"].stats, c.stats)
            paper = "-" if math.isnan(pm) else f"{pm:.2f} +- {pse:.2f}"
            lines.append(f"| {d} | {a} | {_fmt(c)} | {c.trials} | {paper} | "
                         f"{'-' if math.isnan(ratio) else f'{ratio:.2f}'} | {_p(p)} | {'; '.join(c.sources) or '-'} |")
            rows.append([d, a, repr(c.mean), repr(c.se), c.trials, repr(pm), repr(pse), repr(ratio), repr(p),
                         "; ".join(c.sources)])
    at = ", ".join(f"{d} {_horizons(d)['table2']}" for d in domains)
    note = ("\nCounts: pendulum failures (fewer is better), other domains successes (more is better); finished "
            f"episodes after the first steps ({at}) with a perfect trainer (rho_tp = rho_tn = 1). "
            "p: Welch's two-sided t-test against KTD+FB.\n")
    return "\n".join(lines) + "\n" + note, _csv(rows)


def _figure2_csv(curves) -> str:
    rows = [["domain", "agent", "step", "mean", "se", "trials"]]
    for (d, a), pts in curves.items():
        rows += [[d, a, t, repr(c.mean), repr(c.se), c.trials] for t, c in pts]
    return _csv(rows)


def _figure3_csv(points) -> str:
    return _csv([["domain", "rho", "mean", "se", "trials"]]
                + [[d, repr(rho), repr(c.mean), repr(c.se), c.trials] for (d, rho), c in points.items()])


def _paper_stats(domain: str, agent: str) -> tuple[float, float, int]:
    """The paper's Table 2 cell as (mean, se, trials); nan where the paper has none."""
    pm, pse = PAPER_TABLE2[setting(domain)[0]].get(agent, (math.nan, math.nan))
    return pm, pse, _horizons(domain)["trials"]


def deviations_markdown(devs) -> tuple[str, str]:
    """The deviations table (:func:`deviations`'s rows) as Markdown and as CSV, with Welch's
    p of each cell against the paper's Table 2 cell (its 100 trials, the octopus' 40) and
    against the row's KTD+FB cell."""
    lines = ["| domain | variant | steps | KTD+FB | KTD | unknown rho | BQL+PS | trials | p vs paper (KTD+FB; KTD; unknown rho) "
             "| p vs KTD+FB (KTD; unknown rho; BQL+PS) | trials from |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    rows = [list(SUMMARY_COLUMNS[1:4]) + ["steps", "mean", "se", "trials", "p_vs_paper", "p_vs_ktd_fb", "sources", "note"]]
    for d, v, t, by in devs:
        cols, vs_paper, vs_fb = [], {}, {}
        for a in ("ktd-fb", "ktd", "ktd-fb-unknown", "bql-ps"):
            if a not in by:
                cols.append("-")
                continue
            c, note = by[a]
            vs_paper[a] = welch_from_stats(c.stats, _paper_stats(d, a))   # nan where the paper has no cell
            vs_fb[a] = welch_from_stats(by["ktd-fb"][0].stats, c.stats) if a != "ktd-fb" and "ktd-fb" in by else math.nan
            cols.append(_fmt(c) + (f" ({note})" if note else ""))
            rows.append([d, a, v, t, repr(c.mean), repr(c.se), c.trials, repr(vs_paper[a]), repr(vs_fb[a]),
                         "; ".join(c.sources), note])
        n = sorted({c.trials for c, _ in by.values()})
        sources = sorted({src for c, _ in by.values() for src in c.sources})
        paper = "; ".join(_p(vs_paper.get(a, math.nan)) for a in ("ktd-fb", "ktd", "ktd-fb-unknown"))
        fb = "; ".join(_p(vs_fb.get(a, math.nan)) for a in ("ktd", "ktd-fb-unknown", "bql-ps"))
        lines.append(f"| {d} | {v} | {t} | " + " | ".join(cols) + f" | {'/'.join(map(str, n))} | {paper} | {fb} "
                     f"| {'; '.join(sources)} |")
    return "\n".join(lines) + "\n", _csv(rows)


def _claims(items) -> str:
    lines = ["| claim of the paper | verdict (default settings) | verdict (the paper's scale: octopus at 2 "
             "sub-steps) | evidence |", "|---|---|---|---|"]
    lines += [f"| {c} | **{v}** | **{v2}** | {e} |" for c, v, v2, e in items]
    return "\n".join(lines) + "\n"


def _cost(records) -> str:
    """The recorded trials' own run times by domain, agent and length: ``wall_s`` (one
    core each, on the machines that ran them, with what else ran there) and ``cpu_s`` (the
    trial's own CPU time, recorded since 0.8.2), and what the octopus reproduction costs."""
    groups: dict = {}
    for r in records:
        c = r["config"]
        if c.get("variant"):
            continue   # the deviation runs: not part of the reproduction's cost
        groups.setdefault((DOMAINS.index(c["domain"]), AGENTS.index(c["agent"]), c["steps"]), []).append(r)
    lines = ["| domain | agent | steps | trials recorded | wall s per trial (median) | CPU s per trial (median, trials) "
             "| wall hours in all |", "|---|---|---|---|---|---|---|"]
    cpu = {}
    for (d, a, steps), runs in sorted(groups.items()):
        wall = [r["wall_s"] for r in runs]
        cpus = [r["cpu_s"] for r in runs if r.get("cpu_s") is not None]
        cpu_text = "-"
        if cpus:   # medians: the mean of the middle two for an even count
            cpu[DOMAINS[d], AGENTS[a], steps] = statistics.median(cpus)
            cpu_text = f"{_seconds(cpu[DOMAINS[d], AGENTS[a], steps])} ({len(cpus)})"
        lines.append(f"| {DOMAINS[d]} | {LABELS[AGENTS[a]]} | {steps} | {len(runs)} | {_seconds(statistics.median(wall))} | "
                     f"{cpu_text} | {sum(wall) / 3600:.2f} |")
    return "\n".join(lines) + "\n\n" + _projected_cost(cpu, "octopus") + "\n"


def _seconds(x: float) -> str:
    """Whole seconds, or two significant digits below 10 s (a classic trial takes 0.3 s)."""
    return f"{x:.0f}" if x >= 10 else f"{x:.2g}"


def _projected_cost(cpu: dict, domain: str) -> str:
    """What ``ktdfb reproduce all --domains DOMAIN`` costs, per agent: its trials
    (:func:`ktdfb.experiments.plan.reproduce_plan`) times the median CPU time of the
    recorded trials of the same agent and length (``cpu``: {(domain, agent, steps): s})."""
    from .plan import reproduce_plan
    count: dict = {}
    for c in reproduce_plan("all", [domain])[0]:
        count[c.agent, c.steps] = count.get((c.agent, c.steps), 0) + 1
    parts, total, missing = [], 0.0, []
    for a in AGENTS:
        runs = {steps: n for (agent, steps), n in count.items() if agent == a}
        n, steps = sum(runs.values()), "/".join(str(s) for s in sorted(runs))
        if all((domain, a, s) in cpu for s in runs):
            h = sum(n_s * cpu[domain, a, s] for s, n_s in runs.items()) / 3600
            total += h
            parts.append(f"{LABELS[a]} {h:.1f} h ({n} trials of {steps} steps)")
        else:
            missing.append(LABELS[a])
            parts.append(f"{LABELS[a]}: no trial of {steps} steps with its CPU time recorded ({n} trials)")
    if len(missing) == len(parts):
        told = "no CPU hours measured yet"
    else:
        told = f"{total:.1f} CPU hours in all" + (f", without {', '.join(missing)}" if missing else "")
    return (f"`ktdfb reproduce all --domains {domain}`, at the median CPU time of each agent's recorded trials: "
            + "; ".join(parts) + f"; {told}.")


def render(records, summaries) -> dict[str, str]:
    """Every text output, by name: ``table2.md``/``.csv``, ``figure2.csv``,
    ``figure3.csv``, ``deviations.md``/``.csv``, ``claims.md`` and ``cost.md`` (the page's blocks)."""
    return _render(records, summaries, *_compute(records, summaries))


def _render(records, summaries, cells, curves, points) -> dict[str, str]:
    t2_md, t2_csv = table2_markdown(cells)
    dev_md, dev_csv = deviations_markdown(deviations(records, summaries))
    return {"table2.md": t2_md, "table2.csv": t2_csv, "figure2.csv": _figure2_csv(curves),
            "figure3.csv": _figure3_csv(points), "deviations.md": dev_md, "deviations.csv": dev_csv,
            "claims.md": _claims(claims_both(cells, points, figure3_ktd(records, cells, points),
                                             figure3_adversarial(records, points))),
            "cost.md": _cost(records),
            "paper_scale.md": paper_scale.markdown(records, AGENTS, PAPER_SCALE_VARIANT, LABELS)}


def _compute(records, summaries):
    return table2_cells(records, summaries), figure2_curves(records, summaries), figure3_points(records, summaries)


def _figures(curves, points, out: pathlib.Path) -> list[str]:
    """figure2.png and figure3.png (matplotlib, the ``plot`` extra), byte-stable: no
    metadata that changes between runs."""
    import numpy as np

    from .plots import AGENT_STYLE, draw_curve, figure2_axes, figure3_panel, pyplot

    plt = pyplot()
    meta = {"Software": None}
    written = []
    domains = [d for d in SETTINGS if any(k[0] == d for k in curves)]
    if domains:
        fig, axes = plt.subplots(1, len(domains), figsize=(4.2 * len(domains), 3.4), squeeze=False)
        for ax, d in zip(axes[0], domains):
            for a in AGENTS:
                if (d, a) in curves:
                    t = np.array([p[0] for p in curves[d, a]], float)
                    m = np.array([p[1].mean for p in curves[d, a]])
                    se = np.nan_to_num(np.array([p[1].se for p in curves[d, a]]))
                    draw_curve(ax, a, f"{AGENT_STYLE[a][0]} ({curves[d, a][-1][1].trials})", t, m, se)
            figure2_axes(ax, d)
            ax.legend(fontsize=7, loc="upper left")
        fig.tight_layout()
        fig.savefig(out / "figure2.png", dpi=100, metadata=meta)
        plt.close(fig)
        written.append("figure2.png")
    domains = [d for d in SETTINGS if any(k[0] == d for k in points)]
    if domains:
        fig, axes = plt.subplots(1, len(domains), figsize=(4.2 * len(domains), 3.4), squeeze=False)
        for ax, d in zip(axes[0], domains):
            pts = sorted((rho, c) for (dd, rho), c in points.items() if dd == d)
            figure3_panel(ax, d, [r for r, _ in pts], [c.mean for _, c in pts],
                          [float(np.nan_to_num(c.se)) for _, c in pts], _horizons(d)["figure3"])
        fig.tight_layout()
        fig.savefig(out / "figure3.png", dpi=100, metadata=meta)
        plt.close(fig)
        written.append("figure3.png")
    return written


_BLOCK = re.compile(r"(<!-- begin (?P<name>[\w.]+) -->\n)(.*?)(<!-- end (?P=name) -->)", re.S)


def fill_page(text: str, outputs: dict[str, str]) -> str:
    """``text`` with each block ``<!-- begin NAME -->...<!-- end NAME -->`` replaced by
    ``outputs[NAME]``; an unknown NAME raises KeyError."""
    return _BLOCK.sub(lambda m: m.group(1) + outputs[m.group("name")] + m.group(4), text)


_PAGE_ONLY = ("claims.md", "cost.md", "paper_scale.md", "fewer_labels.md", "fewer_labels_targets.md")
"""the outputs only the page shows (the others are files of ``docs/results``)"""


def write_results(records, summaries, out, page=None) -> tuple[list[str], str | None]:
    """Write :func:`render`'s files (all but ``claims.md`` and ``cost.md``, which only the page shows)
    and the figures into ``out``, and refill ``page``'s blocks; returns (the names written,
    why the figures were skipped or None), as :func:`ktdfb.experiments.report.write_report`."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    asked = fewer_labels.cells(records)                    # beyond the paper: under a label budget
    records = [r for r in records if every_step_asked(r)]   # the paper's setting: every step asked
    parts = _compute(records, summaries)
    outputs = _render(records, summaries, *parts)
    outputs.update({"fewer_labels.md": fewer_labels.markdown(asked), "fewer_labels.csv": fewer_labels.csv_text(asked),
                    "fewer_labels_targets.md": fewer_labels.targets_markdown(asked)})
    written = []
    for name, text in outputs.items():
        if name not in _PAGE_ONLY:
            (out / name).write_text(text, encoding="utf-8")
            written.append(name)
    skipped = None
    try:
        written += _figures(parts[1], parts[2], out)
        if fewer_labels.figure(asked, out / "fewer_labels.png"):
            written.append("fewer_labels.png")
    except ImportError as e:
        skipped = str(e)
    if page is not None:
        page = pathlib.Path(page)
        page.write_text(fill_page(page.read_text(encoding="utf-8"), outputs), encoding="utf-8")
        written.append(str(page))
    return written, skipped
