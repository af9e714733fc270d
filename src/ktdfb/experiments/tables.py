"""The results as text: Table 2 and the deviations in Markdown and CSV, Figures 2-3's
points as CSV, the claims table and the cost block of the page."""

from __future__ import annotations

import csv
import io
import math
import statistics

from ..domains.presets import DOMAINS
from .analysis import PAPER_TABLE2, welch_from_stats
from .cells import AGENTS, Cell, LABELS, SETTINGS, counts_of, setting_horizons, setting

__all__ = ["claims_markdown", "cost_markdown", "counts_note", "families_markdown", "deviations_markdown", "figure2_csv", "figure3_csv", "table2_markdown"]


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


def counts_note(settings) -> str:
    """What each setting's domain counts, from its preset, the settings of one count together:
    'pendulum failures (fewer is better), mountain-car, acrobot successes (more is better)'."""
    by: dict[str, list[str]] = {}
    for name in settings:
        by.setdefault(counts_of(name) or "episodes", []).append(name)
    better = {"failures": " (fewer is better)", "successes": " (more is better)"}
    return ", ".join(f"{', '.join(names)} {what}{better.get(what, '')}" for what, names in by.items())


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
    at = ", ".join(f"{d} {setting_horizons(d)['table2']}" for d in domains)
    note = (f"\nCounts: {counts_note(domains)}; finished "
            f"episodes after the first steps ({at}) with a perfect trainer (rho_tp = rho_tn = 1). "
            "p: Welch's two-sided t-test against KTD+FB.\n")
    return "\n".join(lines) + "\n" + note, _csv(rows)


def figure2_csv(curves) -> str:
    rows = [["domain", "agent", "step", "mean", "se", "trials"]]
    for (d, a), pts in curves.items():
        rows += [[d, a, t, repr(c.mean), repr(c.se), c.trials] for t, c in pts]
    return _csv(rows)


def figure3_csv(points) -> str:
    return _csv([["domain", "rho", "mean", "se", "trials"]]
                + [[d, repr(rho), repr(c.mean), repr(c.se), c.trials] for (d, rho), c in points.items()])


def _paper_stats(domain: str, agent: str) -> tuple[float, float, int]:
    """The paper's Table 2 cell as (mean, se, trials); nan where the paper has none."""
    pm, pse = PAPER_TABLE2[setting(domain)[0]].get(agent, (math.nan, math.nan))
    return pm, pse, setting_horizons(domain)["trials"]


def deviations_markdown(devs) -> tuple[str, str]:
    """The deviations table (:func:`deviations`'s rows) as Markdown and as CSV, with Welch's
    p of each cell against the paper's Table 2 cell (its 100 trials, the octopus' 40) and
    against the row's KTD+FB cell."""
    lines = ["| domain | variant | steps | KTD+FB | KTD | unknown rho | BQL+PS | trials | p vs paper (KTD+FB; KTD; unknown rho) "
             "| p vs KTD+FB (KTD; unknown rho; BQL+PS) | trials from |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    rows = [["domain", "agent", "variant", "steps", "mean", "se", "trials", "p_vs_paper", "p_vs_ktd_fb", "sources", "note"]]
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


def claims_markdown(items) -> str:
    lines = ["| claim of the paper | verdict (default settings) | verdict (the paper's scale: octopus at 2 "
             "sub-steps) | evidence |", "|---|---|---|---|"]
    lines += [f"| {c} | **{v}** | **{v2}** | {e} |" for c, v, v2, e in items]
    return "\n".join(lines) + "\n"


def cost_markdown(records) -> str:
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


def _cost_key(c: dict) -> tuple:
    """What a trial's cost depends on: its domain, agent, variant, length and label budget."""
    return c["domain"], c["agent"], c.get("variant", ""), c["steps"], float(c.get("label_budget", 1.0))


def families_markdown(records) -> str:
    """Each family of the page's cells (:data:`ktdfb.experiments.plan.FAMILIES`): its trials,
    their CPU hours from the records' ``cpu_s`` (each trial at the median of the recorded
    trials of its domain, agent, variant, length and budget; a trial with no recorded
    CPU time of its kind is counted apart) and the one command that reruns it."""
    from .plan import FAMILIES

    cpu: dict = {}
    for r in records:
        if r.get("cpu_s") is not None and not r.get("overflow"):
            cpu.setdefault(_cost_key(r["config"]), []).append(r["cpu_s"])
    median = {k: statistics.median(v) for k, v in cpu.items()}
    lines = ["| family | trials | CPU hours (recorded kinds) | trials of a kind without a recorded CPU time | command |",
             "|---|---|---|---|---|"]
    for name, command, plan in FAMILIES:
        cfgs = plan()
        known = [median[k] for k in (_cost_key(c.fields()) for c in cfgs) if k in median]
        unknown = len(cfgs) - len(known)
        lines.append(f"| {name} | {len(cfgs)} | {sum(known) / 3600:.1f} ({len(known)} trials) | {unknown} | "
                     f"`{command}` |")
    return "\n".join(lines) + "\n"

