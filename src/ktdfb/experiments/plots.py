"""Figures 2 and 3 in the paper's style (matplotlib, the ``plot`` extra, imported lazily)."""

from __future__ import annotations

import pathlib

import numpy as np

from ..agents import DISPLAY_NAMES
from .analysis import curve_stats, finished_at, group, mean_se
from .cells import AGENTS, PAPER_SCALE, SETTINGS, counts_of, setting_horizons

__all__ = ["draw_curve", "draw_results", "figure2", "figure2_axes", "figure3", "figure3_panel", "pyplot", "title"]

_COLOURS = {"ktd-fb": "tab:red", "ktd-fb-unknown": "tab:orange", "bql-ps": "tab:blue", "ktd": "tab:gray"}
AGENT_STYLE = {a: (DISPLAY_NAMES[a], c) for a, c in _COLOURS.items()}
"""each agent's (name, colour) in the figures, in the order they are drawn"""
TITLES = {"pendulum": "Inverted pendulum", "mountain-car": "Mountain car", "acrobot": "Acrobot",
          "octopus": "Octopus arm", PAPER_SCALE: "Octopus arm, paper's scale"}
"""each setting's name in the figures (:func:`title` adds what its domain counts)"""


def title(name: str) -> str:
    """A panel's title: the setting's name and what its domain counts, e.g. 'Inverted pendulum
    (failures)' (:func:`ktdfb.experiments.cells.counts_of`)."""
    counts = counts_of(name)
    return TITLES.get(name, name) + ("" if counts is None else f" ({counts})")


def pyplot():
    """matplotlib.pyplot on the Agg backend, or an ImportError that says how to install it."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ImportError("figures need matplotlib: pip install 'ktdfb[plot]'") from None
    return plt


def _steps(steps, domain) -> int:
    """``steps`` is one horizon for all domains or a {domain: horizon} mapping."""
    return int(steps[domain]) if isinstance(steps, dict) else int(steps)


def draw_curve(ax, agent, label, t, mean, se) -> None:
    """One agent's curve of Figure 2: its mean, and a band of one s.e. either side."""
    color = AGENT_STYLE[agent][1]
    ax.plot(t, mean, color=color, label=label, lw=1.5)
    ax.fill_between(t, mean - se, mean + se, color=color, alpha=0.25, lw=0)


def figure2_axes(ax, domain) -> None:
    """Figure 2's title, axis labels and grid for one domain's panel."""
    ax.set_title(title(domain))
    ax.set_xlabel("time step")
    ax.set_ylabel("finished episodes")
    ax.grid(alpha=0.3)


def figure3_panel(ax, domain, rhos, means, ses, steps) -> None:
    """One domain's panel of Figure 3: KTD+FB's count after ``steps`` against rho, with
    one s.e. bars."""
    ax.errorbar(rhos, means, yerr=ses, marker="o", color="tab:red", capsize=3, lw=1.5)
    ax.axvline(0.5, color="gray", lw=0.8, ls=":")
    ax.set_title(title(domain))
    ax.set_xlabel("rho_TP = rho_TN (< 0.5: adversarial)")
    ax.set_ylabel(f"finished episodes in {steps} steps")
    ax.grid(alpha=0.3)


def figure2(records, domains, steps, path):
    """Finished episodes over time steps, mean and s.e. band per agent; returns CSV rows.

    ``steps``: the horizon, one int or {domain: int} (the octopus runs 12000)."""
    plt = pyplot()
    g = group(records)
    fig, axes = plt.subplots(1, len(domains), figsize=(4.2 * len(domains), 3.4), squeeze=False)
    rows = [["domain", "agent", "step", "mean", "se", "trials"]]
    all_steps = steps
    for ax, d in zip(axes[0], domains):
        steps = _steps(all_steps, d)
        t = np.arange(1, steps + 1)
        for agent, (label, _) in AGENT_STYLE.items():
            recs = [r for r in g.get((d, agent, 1.0, 1.0), []) if r["config"]["steps"] >= steps]
            if not recs:
                continue
            m, se = curve_stats(recs, steps)
            draw_curve(ax, agent, label, t, m, se)
            for s in range(99, steps, max(steps // 50, 1)):
                rows.append([d, agent, s + 1, float(m[s]), float(se[s]), len(recs)])
        figure2_axes(ax, d)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, loc="upper left")     # each panel names its own curves
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return rows


def figure3(records, domains, rhos, steps, path):
    """KTD+FB finished episodes after ``steps`` (int or {domain: int}) against
    rho_tp = rho_tn (incl. rho < 0.5)."""
    plt = pyplot()
    g = group(records)
    fig, axes = plt.subplots(1, len(domains), figsize=(4.2 * len(domains), 3.4), squeeze=False)
    rows = [["domain", "rho", "mean", "se", "trials"]]
    all_steps = steps
    for ax, d in zip(axes[0], domains):
        steps = _steps(all_steps, d)
        ms, ses = [], []
        for rho in rhos:
            v = [finished_at(r, steps) for r in g.get((d, "ktd-fb", rho, rho), [])]
            m, se = mean_se(v)
            ms.append(m)
            ses.append(se if se == se else 0.0)
            rows.append([d, rho, m, se, len(v)])
        figure3_panel(ax, d, rhos, ms, ses, steps)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return rows


def draw_results(curves, points, out: pathlib.Path) -> list[str]:
    """figure2.png and figure3.png (matplotlib, the ``plot`` extra), byte-stable: no
    metadata that changes between runs."""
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
                          [float(np.nan_to_num(c.se)) for _, c in pts], setting_horizons(d)["figure3"])
        fig.tight_layout()
        fig.savefig(out / "figure3.png", dpi=100, metadata=meta)
        plt.close(fig)
        written.append("figure3.png")
    return written
