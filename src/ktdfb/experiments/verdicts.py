"""The paper's claims (its Sec. 5) as verdicts on the cells: held or not held, with the
evidence (p values of Welch's test, or the exact equality)."""

from __future__ import annotations

import math

from ..domains.presets import CLASSIC_DOMAINS, DOMAINS
from .analysis import welch_from_stats
from .cells import Cell, PAPER_SCALE, SETTINGS, counts_of

__all__ = ["ALPHA", "PAPER_SCALE_SETTINGS", "better", "claims", "claims_both"]


ALPHA = 0.05            # a claim of a difference holds at two-sided p < ALPHA


def better(domain, a: Cell, b: Cell) -> bool:
    """Cell ``a``'s count is better than ``b``'s in setting ``domain`` (fewer failures, or more successes)."""
    return a.mean < b.mean if counts_of(domain) == "failures" else a.mean > b.mean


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
        ok = better(d, fb, ot) and p < ALPHA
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
                 if better(d, a, b) and welch_from_stats(a.stats, b.stats) < ALPHA]
        ok = better(d, last, first) and p_all < ALPHA and not falls
        held.append(ok)
        evidence.append(f"{d} " + " -> ".join(f"{c.mean:.2f}" for _, c in up) + f" (rho 0.5 vs 1: p = {p_all:.2g}"
                        + "".join(f"; falls {ra:g} to {rb:g}" for ra, rb in falls) + ")")
    verdict = "not held" if not all(held) else ("held" if len(held) == len(settings) else "held where measured")
    return verdict, "; ".join(evidence)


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


PAPER_SCALE_SETTINGS = (*CLASSIC_DOMAINS, PAPER_SCALE)
"""the paper's own scale: the classic domains, and the octopus at the setting that brings
its counts to the paper's scale"""


def claims_both(cells, points, ktd3, adversarial) -> list[tuple[str, str, str, str]]:
    """[(claim, verdict at the default settings, verdict at the paper's scale, evidence)]:
    each claim over the four domains at their defaults, and again with the octopus at the
    paper's scale (:data:`PAPER_SCALE_SETTINGS`; its evidence is the octopus part, the
    classic domains' being the same)."""
    default = claims(cells, points, ktd3, adversarial)
    scale = claims(cells, points, ktd3, adversarial, PAPER_SCALE_SETTINGS)
    octo = claims(cells, points, ktd3, adversarial, (PAPER_SCALE,))
    return [(c, v, v2, f"{e}; {e2}") for (c, v, e), (_, v2, _), (_, _, e2) in zip(default, scale, octo)]
