"""A results page's cells: one (mean, s.e., trials) per setting, agent and accuracy,
from the per-trial records (one per trial: its longest run).

A record counts toward a cell at a horizon when it holds that many steps and its
posterior did not overflow before (:func:`_valid_to`); a cell names the seeds it holds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..agents import DISPLAY_NAMES
from ..domains.presets import DOMAINS, PRESETS
from .analysis import finished_at, horizons, mean_se
from .plan import PAPER_SCALE_VARIANT

__all__ = ["AGENTS", "PAPER_SCALE", "SETTINGS", "Cell", "counts_of", "deviations", "figure2_curves", "figure3_adversarial",
           "figure3_ktd", "figure3_points", "seeds_text", "setting", "setting_horizons", "table2_cells"]


PAPER_SCALE = "octopus (2 sub-steps)"
"""the octopus at the paper's own scale: the control step of 2 RK4 sub-steps (the 2009
release's 25 are the default), the one setting found that brings the counts to the
paper's scale (KTD+FB's to the paper's own)"""




SETTINGS = DOMAINS + (PAPER_SCALE,)
"""the rows of Table 2 and the panels of the figures: each domain at its default settings,
and the octopus again at the paper's scale"""


_SETTING = {PAPER_SCALE: ("octopus", PAPER_SCALE_VARIANT)}


def setting(name: str) -> tuple[str, str]:
    """(domain, variant) of a setting of :data:`SETTINGS` (a domain: its default settings)."""
    return _SETTING.get(name, (name, ""))


def counts_of(name: str) -> str | None:
    """What a setting's domain counts, 'failures' or 'successes', from its built-in preset
    (None for a domain that is not built in: a record's domain is data, never imported)."""
    preset = PRESETS.get(setting(name)[0])
    return None if preset is None else preset.counts


AGENTS = ("ktd-fb", "ktd-fb-unknown", "ktd", "bql-ps")
"""the agents of :data:`ktdfb.agents.AGENTS` in the order of the paper's Table 2 columns"""


LABELS = DISPLAY_NAMES


FIGURE2_EVERY = 100     # Figure 2's curves are tabled every 100 steps


@dataclass
class Cell:
    """A cell's (mean, s.e., trials) and the seeds of its records."""
    mean: float
    se: float
    trials: int
    sources: list = field(default_factory=list)

    @property
    def stats(self) -> tuple[float, float, int]:
        return self.mean, self.se, self.trials


def seeds_text(seeds) -> str:
    """{0, 1, 2, 5} -> '0-2 5'."""
    seeds, out, i = sorted(seeds), [], 0
    while i < len(seeds):
        j = i
        while j + 1 < len(seeds) and seeds[j + 1] == seeds[j] + 1:
            j += 1
        out.append(str(seeds[i]) if i == j else f"{seeds[i]}-{seeds[j]}")
        i = j + 1
    return " ".join(out)


def _cell(values: dict) -> Cell:
    """One cell from its records' values {seed: finished episodes}."""
    cell = Cell(*mean_se(list(values.values())), len(values))
    if values:
        cell.sources.append(f"records {seeds_text(values)}")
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


def setting_horizons(name: str) -> dict:
    return horizons(setting(name)[0])


def table2_cells(records, domains=SETTINGS) -> dict:
    """{(domain, agent): Cell} at Table 2's horizon (2000 steps, octopus 4000), perfect
    trainer; ``records`` one per trial (:func:`ktdfb.experiments.analysis.longest_trials`)."""
    cells = {}
    for d in domains:
        h = setting_horizons(d)["table2"]
        for a in AGENTS:
            values = {s: finished_at(r, h) for s, r in _perfect(records, d, a, h).items()}
            cells[d, a] = _cell(values)
    return cells


def figure2_curves(records) -> dict:
    """{(domain, agent): [(step, Cell), ...]} every :data:`FIGURE2_EVERY` steps up to
    Figure 2's horizon (5000 steps, octopus 12000); a curve needs trials of that length."""
    out = {}
    for d in SETTINGS:
        h = setting_horizons(d)["figure2"]
        for a in AGENTS:
            recs = _perfect(records, d, a, h)
            rows = []
            for t in range(FIGURE2_EVERY, h + 1, FIGURE2_EVERY):
                cell = _cell({s: finished_at(r, t) for s, r in recs.items()})
                if cell.trials:
                    rows.append((t, cell))
            if rows and len(rows) == h // FIGURE2_EVERY:
                out[d, a] = rows
    return out


def figure3_points(records) -> dict:
    """{(domain, rho): Cell} of KTD+FB with rho_tp = rho_tn = rho at Figure 3's horizon
    (2000 steps, octopus 12000)."""
    out = {}
    for d in SETTINGS:
        h = setting_horizons(d)["figure3"]
        dom, variant = setting(d)
        rhos = {r["config"]["rho_tp"] for r in records if r["config"]["domain"] == dom
                and r["config"]["agent"] == "ktd-fb" and r["config"]["rho_tp"] == r["config"]["rho_tn"]
                and r["config"].get("variant", "") == variant and _valid_to(r, h)}
        if len(rhos) < 2:
            continue
        for rho in sorted(rhos):
            values = {s: finished_at(r, h) for s, r in _perfect(records, d, "ktd-fb", h, (rho, rho)).items()}
            out[d, rho] = _cell(values)
    return out


def deviations(records) -> list[tuple[str, str, int, dict]]:
    """The deviation runs: [(domain, variant, steps, {agent: (Cell, note)})], in the order
    of :data:`ktdfb.experiments.variants.VARIANTS`, at Table 2's horizon, with a perfect
    trainer.  A variant's cell is its records (trials with that variant in their key); a
    domain's default variant is its default trials,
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
            bad = _overflowed(records, v.domain, a, h, v.key_name)
            if values or bad:
                cell = _cell(values)
                by_agent[a] = (cell, f"{bad} of {cell.trials + bad} overflowed" if bad else "")
        if by_agent:
            rows.append((i, (v.domain, v.name, h, by_agent)))
            ran.setdefault(v.domain, set()).update(by_agent)
    return [row for _, row in sorted(rows, key=lambda r: r[0])]


def figure3_ktd(records, cells, points) -> dict:
    """{domain: Cell} of KTD at Figure 3's horizon, to set beside KTD+FB at rho = 0.5: the
    Table 2 cell where the two horizons agree (the classic domains), else KTD's records over
    the seeds of the rho = 0.5 point (the octopus: 12000 steps against Table 2's 4000)."""
    out = {}
    for d in SETTINGS:
        if (d, 0.5) not in points:
            continue
        h = setting_horizons(d)["figure3"]
        if h == setting_horizons(d)["table2"]:
            out[d] = cells[d, "ktd"]
            continue
        seeds = _perfect(records, d, "ktd-fb", h, (0.5, 0.5)).keys()
        out[d] = _over_seeds(_perfect(records, d, "ktd", h), seeds, h)
    return out


def _over_seeds(by_seed: dict, seeds, steps: int) -> Cell:
    """The cell of the records ``by_seed`` ({seed: record}) of ``seeds``, at ``steps``."""
    return _cell({s: finished_at(by_seed[s], steps) for s in seeds if s in by_seed})


def figure3_adversarial(records, points) -> dict:
    """{domain: ((Cell, label), (Cell, label))}: KTD+FB with an adversarial trainer
    (rho = 0) beside a perfect one (rho = 1).  Where Figure 3's horizon is Table 2's (the
    classic domains), the two Figure 3 points as they are; else (the octopus: 12000 steps against
    4000) each rho = 0 trial beside the same seed at rho = 1, at Figure 3's horizon, or at
    Table 2's where no rho = 0 trial reaches Figure 3's (the label then names the step)."""
    out = {}
    for d in SETTINGS:
        fig3, table2 = setting_horizons(d)["figure3"], setting_horizons(d)["table2"]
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
