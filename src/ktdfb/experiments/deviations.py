"""Which unstated setting moves a Table 2 entry, and by how much.

    python -m ktdfb.experiments.deviations --store deviations.sqlite [--trials 10] [--jobs 2]
        [--match TEXT] [--agents ktd-fb ktd] [--address tcp://HOST:PORT]

Table 2's setting (its horizon: 2000 steps, octopus 4000; perfect trainer) is rerun under
each chosen variant of :data:`ktdfb.experiments.variants.VARIANTS` (one unstated setting
changed at a time, applied to every agent alike), as trials of the sweep runner: each
variant's name is in its trials' keys, the store resumes a killed run, and ``ktdfb export``
writes the records that ``make results`` turns into the results page's deviations table.
A domain's default variant is its default trials (shared with Table 2).  The trainer's
reference quality in the variant's environment (mean steps per episode over 100 episodes)
is printed beside, for the variants that change the reference or the environment.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

from threadpoolctl import threadpool_limits

from ..agents import AGENTS as AGENT_CLASSES
from ..domains.presets import fewer_is_better
from ..domains.references import evaluate_policy
from .analysis import horizons
from .backends import run_sweep
from .cells import AGENTS, deviations
from .tables import deviations_markdown
from .runner import TrialConfig
from .store import Store, StoreError
from .variants import VARIANTS, Variant

__all__ = ["variant_trials", "main"]

DEFAULT_AGENTS = ("ktd-fb", "ktd")


def variant_trials(variants, agents=DEFAULT_AGENTS, trials: int = 10) -> list[TrialConfig]:
    """The trials of each variant: seeds 0..trials-1 of each agent at Table 2's horizon.

    A variant gets no trials of an agent that cannot see it: one that ignores the labels
    (KTD) where it changes only the trainer's reference, and one outside its ``agents``;
    they would be the agent's default trials over again.
    """
    return [TrialConfig.of(v.domain, a, 1.0, 1.0, s, horizons(v.domain)["table2"], variant=v.key_name)
            for v in variants for a in agents if not _blind(v, a) for s in range(trials)]


def _blind(v: Variant, agent: str) -> bool:
    """Whether ``agent``'s trials cannot see variant ``v``: the agent is not among
    ``v.agents``, or v changes only the reference, which only labels carry, and the agent
    does not use labels."""
    if v.agents is not None and agent not in v.agents:
        return True
    return (v.reference is not None and not v.preset_changes and not v.agent_changes
            and not AGENT_CLASSES[agent].uses_feedback)


def _reference_quality(variants: list[Variant]) -> list[str]:
    """Mean steps per episode of each distinct (domain, reference, environment) among the
    variants that change one (not in a domain that counts failures, as the pendulum does: its
    reference balances, and an episode it finishes is a fall)."""
    lines, seen = [], set()
    for v in variants:
        if fewer_is_better(v.domain) or (v.reference is None and "env_kwargs" not in v.preset_changes):
            continue
        key = (v.domain, json.dumps(v.reference, sort_keys=True), json.dumps(v.preset_changes.get("env_kwargs"),
                                                                             sort_keys=True))
        if key in seen:
            continue
        seen.add(key)
        with threadpool_limits(limits=1, user_api="blas"):
            q = evaluate_policy(v.trainer_policy(), v.domain, preset=v.preset())["mean_steps"]
        lines.append(f"| {v.domain} | {v.name} | {q:.1f} |")
    return (["| domain | variant | reference steps per episode |", "|---|---|---|"] + lines) if lines else []


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m ktdfb.experiments.deviations", description=__doc__.splitlines()[0])
    p.add_argument("--store", type=pathlib.Path, required=True, help="SQLite store of the trials (resumable)")
    p.add_argument("--trials", type=int, default=10, help="seeds 0..trials-1 per variant and agent (default 10)")
    p.add_argument("--jobs", type=int, default=None, help="local worker processes (default: all cores)")
    p.add_argument("--address", default=None, help="Dask scheduler tcp://HOST:PORT (needs ktdfb[cluster])")
    p.add_argument("--match", default="", help="only the variants whose 'domain variant' contains this text")
    p.add_argument("--agents", nargs="+", default=list(DEFAULT_AGENTS), choices=list(AGENTS),
                   help=f"agents to run (default: {' '.join(DEFAULT_AGENTS)})")
    p.add_argument("--quality", action="store_true", help="also print the trainer's reference quality")
    p.add_argument("--quiet", action="store_true", help="no progress")
    a = p.parse_args(argv)
    if a.trials < 2 or (a.jobs is not None and a.jobs < 1):
        p.error("--trials must be >= 2 and --jobs >= 1")
    chosen = [v for v in VARIANTS if a.match in f"{v.domain} {v.name}"]
    if not chosen:
        p.error(f"--match {a.match!r}: no variant matches")
    cfgs = variant_trials(chosen, a.agents, a.trials)
    try:
        store = Store(a.store)
    except StoreError as e:
        p.error(f"--store {a.store}: {e}")
    with store:
        records = list(run_sweep(cfgs, store=store, jobs=a.jobs, address=a.address, quiet=a.quiet).values())
    names = {(v.domain, v.name) for v in chosen}
    rows = [row for row in deviations(records) if (row[0], row[1]) in names]
    print(deviations_markdown(rows)[0])
    if a.quality:
        print("\n".join(_reference_quality(chosen)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
