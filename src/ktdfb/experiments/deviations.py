"""Which unstated setting moves a Table 2 entry, and by how much.

    python -m ktdfb.experiments.deviations --out deviations.md [--trials 10] [--jobs 2] [--match TEXT]

Table 2's setting (2000 steps, perfect trainer) is rerun with one setting the paper does
not give changed at a time, for the agents whose entries differ most from the paper's
(docs/reproduction.md, "Deviations"): the mountain car's start distribution, discount, prior and
the quality of the trainer's reference; the pendulum's RBF width; the acrobot's integrator,
start, discount, reference and RBF width; process noise (none, q I or forgetting, in every
domain and the octopus); the octopus' 83rd feature input, control step and trainer's heuristic.
The exploration constant (c = 2) and the reward noise (sigma_r) are given by the paper;
their variants are sensitivities, not candidates.  The reference is the shipped one
unless the variant says otherwise (its mean steps per episode in the variant's
environment, 100 episodes, is printed beside).  Each variant is applied to every agent of
its domain alike (nothing is tuned per agent).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import functools
import importlib.resources
import math
import pathlib
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from threadpoolctl import threadpool_limits

from ..envs.octopus import octopus_heuristic, octopus_inputs
from ..presets import PRESETS
from ..references import LinearGreedyPolicy, reference_features, evaluate_policy, reference_policy, train_reference
from ..session import Session, SessionConfig
from ..trainers import SimulatedTrainer
from .analysis import PAPER_TABLE2, mean_se

__all__ = ["VARIANTS", "run_variant", "main"]


def octopus_inputs_constant(obs) -> np.ndarray:
    """The octopus' feature inputs with the 83rd (the tip-to-target distance) held at 0:
    its 4 RBFs become constant features, as a bias channel would be."""
    x = octopus_inputs(obs)
    x[-1] = 0.0
    return x


# (domain, variant name, preset changes, agent setting changes[, the trainer's reference])
# reference: {"file": name in ktdfb/data}, {"train": train_reference keyword arguments} or
# {"heuristic": octopus_heuristic keyword arguments}
VARIANTS = [
    ("mountain-car", "default (1998 start, gamma 0.95)", {}, {}),
    ("mountain-car", "Gymnasium start", {"env_kwargs": {"start": "gymnasium"}}, {}),
    ("mountain-car", "gamma 0.99", {"gamma": 0.99}, {}),
    ("mountain-car", "prior N(0, I)", {"prior_var": 1.0}, {}),
    ("mountain-car", "reference: KTD 5000 steps", {}, {}, {"train": {"steps": 5000, "seed": 0}}),
    ("mountain-car", "reference: KTD 15000 steps", {}, {}, {"train": {"steps": 15000, "seed": 0}}),
    ("pendulum", "default (UCB c = 2, sigma_r 0.5)", {}, {}),
    ("pendulum", "UCB c = 0.5", {}, {"ucb_c": 0.5}),
    ("pendulum", "UCB c = 8", {}, {"ucb_c": 8.0}),
    ("pendulum", "sigma_r = 2", {"sigma_r": 2.0}, {}),
    ("pendulum", "RBF width 0.5 x spacing", {"rbf_width": 0.5}, {}),
    ("pendulum", "RBF width 2 x spacing", {"rbf_width": 2.0}, {}),
    ("acrobot", "default (RK4, Gymnasium start)", {}, {}),
    ("acrobot", "book Euler integrator", {"env_kwargs": {"integrator": "euler", "start": "gymnasium"}}, {}),
    ("acrobot", "start at rest", {"env_kwargs": {"integrator": "rk4", "start": "rest"}}, {}),
    ("acrobot", "gamma 0.99", {"gamma": 0.99}, {}),
    ("acrobot", "reference: the first (103.4 steps)", {}, {}, {"file": "reference_acrobot_v1.npz"}),
    ("acrobot", "UCB c = 0.5", {}, {"ucb_c": 0.5}),
    ("acrobot", "UCB c = 8", {}, {"ucb_c": 8.0}),
    ("acrobot", "sigma_r = 2", {"sigma_r": 2.0}, {}),
    ("acrobot", "RBF width 0.5 x spacing", {"rbf_width": 0.5}, {}),
    ("acrobot", "RBF width 2 x spacing", {"rbf_width": 2.0}, {}),
    # process noise: the paper's KTD (Alg. 1) has none written, KTD in general has one
    ("pendulum", "process noise 0.01 I", {}, {"noise_kind": "isotropic", "noise_value": 0.01}),
    ("mountain-car", "process noise 0.001 I", {}, {"noise_kind": "isotropic", "noise_value": 0.001}),
    ("acrobot", "process noise 0.001 I", {}, {"noise_kind": "isotropic", "noise_value": 0.001}),
    ("acrobot", "process noise 0.01 I", {}, {"noise_kind": "isotropic", "noise_value": 0.01}),
    ("acrobot", "process noise 0.03 I", {}, {"noise_kind": "isotropic", "noise_value": 0.03}),
    ("acrobot", "forgetting (Sigma_w = 0.005 Sigma)", {}, {"noise_kind": "forgetting", "noise_value": 0.005}),
    ("acrobot", "forgetting (Sigma_w = 0.01 Sigma)", {}, {"noise_kind": "forgetting", "noise_value": 0.01}),
    ("acrobot", "forgetting (Sigma_w = 0.02 Sigma)", {}, {"noise_kind": "forgetting", "noise_value": 0.02}),
    ("pendulum", "forgetting (Sigma_w = 0.01 Sigma)", {}, {"noise_kind": "forgetting", "noise_value": 0.01}),
    ("mountain-car", "forgetting (Sigma_w = 0.01 Sigma)", {}, {"noise_kind": "forgetting", "noise_value": 0.01}),
    ("octopus", "default (no process noise)", {}, {}),
    ("octopus", "forgetting (Sigma_w = 0.01 Sigma)", {}, {"noise_kind": "forgetting", "noise_value": 0.01}),
    # the 83rd feature input is our guess (specs/octopus.md Sec. 12): the tip-to-target distance
    ("octopus", "83rd input constant (no tip-to-target distance)", {"rbf_inputs": octopus_inputs_constant}, {}),
    ("octopus", "83rd input constant and forgetting (Sigma_w = 0.01 Sigma)", {"rbf_inputs": octopus_inputs_constant},
     {"noise_kind": "forgetting", "noise_value": 0.01}),
    # the paper's "time step" may be a shorter control step than the 2009 release's 25 RK4 sub-steps
    ("octopus", "control step of 5 RK4 sub-steps (2009 release: 25)", {"env_kwargs": {"substeps": 5}}, {}),
    ("octopus", "control step of 2 RK4 sub-steps (2009 release: 25)", {"env_kwargs": {"substeps": 2}}, {}),
    # the trainer's heuristic is a guess too (specs/octopus.md Sec. 11): weaker versions of it
    ("octopus", "reference: heuristic, bend threshold 3", {}, {}, {"heuristic": {"threshold": 3.0}}),
    ("octopus", "reference: heuristic, bend threshold 10", {}, {}, {"heuristic": {"threshold": 10.0}}),
]
AGENTS = ("ktd-fb", "ktd")
LABELS = {"ktd-fb": "KTD+FB", "ktd-fb-unknown": "unknown rho", "ktd": "KTD", "bql-ps": "BQL+PS"}


@functools.lru_cache(maxsize=None)
def variant_reference(idx: int):
    """The trainer's policy of variant ``idx`` (the shipped reference unless it says otherwise)."""
    domain, ref = VARIANTS[idx][0], (VARIANTS[idx][4] if len(VARIANTS[idx]) > 4 else None)
    if ref is None:
        return reference_policy(domain)
    if "heuristic" in ref:
        return functools.partial(octopus_heuristic, **ref["heuristic"])
    if "file" in ref:
        res = importlib.resources.files("ktdfb") / "data" / ref["file"]
        with importlib.resources.as_file(res) as path, np.load(path) as f:
            return LinearGreedyPolicy(reference_features(domain), np.array(f["w"]))
    return train_reference(domain, progress=False, **ref["train"])


def run_variant(args) -> int | None:
    """Finished episodes of one (variant, agent, seed) in 2000 steps with a perfect trainer
    (None: the posterior overflowed, as forgetting can)."""
    idx, agent, seed, steps = args
    domain, _, preset_changes, agent_changes = VARIANTS[idx][:4]
    preset = dataclasses.replace(PRESETS[domain], **preset_changes)
    sess = Session(SessionConfig(domain, agent, 1.0, 1.0, seed), preset=preset, agent_overrides=agent_changes)
    trainer = (SimulatedTrainer(variant_reference(idx), 1.0, 1.0, seed=sess.trainer_seed)
               if sess.agent.uses_feedback else None)
    with threadpool_limits(limits=1, user_api="blas"):   # as run_trial
        try:
            for _ in range(steps):
                sess.step(trainer)
        except FloatingPointError:
            return None
    return sess.finished


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m ktdfb.experiments.deviations", description=__doc__.splitlines()[0])
    p.add_argument("--out", type=pathlib.Path, required=True, help="markdown file to write")
    p.add_argument("--trials", type=int, default=10)
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--match", default="", help="only the variants whose 'domain variant' contains this text")
    p.add_argument("--agents", nargs="+", default=list(AGENTS), choices=list(LABELS),
                   help=f"agents to run (default: {' '.join(AGENTS)})")
    a = p.parse_args(argv)
    if a.trials < 2 or a.steps < 1 or a.jobs < 1:
        p.error("--trials must be >= 2, --steps and --jobs >= 1")
    chosen = [i for i, v in enumerate(VARIANTS) if a.match in f"{v[0]} {v[1]}"]
    if not chosen:
        p.error(f"--match {a.match!r}: no variant matches")
    jobs = [(i, ag, s, a.steps) for i in chosen for ag in a.agents for s in range(a.trials)]
    t0 = time.time()
    with ProcessPoolExecutor(a.jobs) as ex:
        res = list(ex.map(run_variant, jobs, chunksize=4))
    wall = time.time() - t0
    by = {}
    for (i, ag, _, _), n in zip(jobs, res):
        by.setdefault((i, ag), []).append(n)
    lines = ["# Unstated settings against Table 2\n",
             f"`python -m ktdfb.experiments.deviations --out {a.out} --trials {a.trials} --jobs {a.jobs}"
             f"{f' --match {a.match!r}' if a.match else ''}"
             f"{' --agents ' + ' '.join(a.agents) if list(a.agents) != list(AGENTS) else ''}`: "
             f"{len(jobs)} trials of {a.steps} steps, {wall:.0f} s on this machine. Finished episodes "
             "(pendulum: failures, fewer is better) with a perfect trainer, mean +- s.e.\n",
             "| domain | variant | " + " | ".join(f"{LABELS[ag]} | paper {LABELS[ag]}" for ag in a.agents)
             + " | reference steps/episode |",
             "|---|---|" + "---|---|" * len(a.agents) + "---|"]
    quality = {}   # reference steps per episode, per (domain, reference, environment)
    for i, (domain, name, preset_changes, *rest) in enumerate(VARIANTS):
        if i not in chosen:
            continue
        key = (domain, json.dumps(rest[1] if len(rest) > 1 else None, sort_keys=True),
               json.dumps(preset_changes.get("env_kwargs"), sort_keys=True))
        if key not in quality and domain != "pendulum":
            with threadpool_limits(limits=1, user_api="blas"):
                preset = dataclasses.replace(PRESETS[domain], **preset_changes)
                quality[key] = evaluate_policy(variant_reference(i), domain, preset=preset)["mean_steps"]
        q_cell = f"{quality[key]:.1f}" if key in quality else "-"
        cells = []
        for ag in a.agents:
            ok = [n for n in by[(i, ag)] if n is not None]
            pm = PAPER_TABLE2[domain][ag][0] if ag in PAPER_TABLE2[domain] else math.nan   # no BQL+PS column
            bad = len(by[(i, ag)]) - len(ok)
            if len(ok) >= 2:
                m, se = mean_se(ok)
                cell = f"{m:.2f} +- {se:.2f}"   # two or more trials: se is defined
            else:
                cell = "-"
            cells += [cell + (f" ({bad} of {len(by[(i, ag)])} overflowed)" if bad else ""),
                      "-" if math.isnan(pm) else f"{pm:.2f}"]
        lines.append(f"| {domain} | {name} | " + " | ".join(cells) + f" | {q_cell} |")
    text = "\n".join(lines) + "\n"
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
