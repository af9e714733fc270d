"""The settings the paper leaves open, as data: one :class:`Variant` changes one of them.

A trial with a variant (:attr:`ktdfb.experiments.runner.TrialConfig.variant`, its name)
runs through the same runner and store as every other trial; its name is part of the
trial's key.  The default settings are the variant named ``""``: each domain's entry
marked ``default`` gives them their row's name in the deviations table, and its trials are
the default trials themselves.

The exploration constant (c = 2) and the reward noise (sigma_r) are given by the paper;
their variants are sensitivities, not candidates.  The trainer's reference is the shipped
one unless the variant says otherwise.  Each variant is applied to every agent of its
domain alike (nothing is tuned per agent).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.resources
from dataclasses import dataclass, field

import numpy as np

from ..domains.envs.octopus import octopus_heuristic, octopus_inputs
from ..domains.presets import PRESETS, DomainPreset
from ..domains.references import LinearGreedyPolicy, reference_features, reference_policy, train_reference

__all__ = ["Variant", "VARIANTS", "find_variant", "octopus_inputs_constant"]


def octopus_inputs_constant(obs) -> np.ndarray:
    """The octopus' feature inputs with the 83rd (the tip-to-target distance) held at 0:
    its 4 RBFs become constant features, as a bias channel would be."""
    x = octopus_inputs(obs)
    x[-1] = 0.0
    return x


@dataclass(frozen=True)
class Variant:
    """One unstated setting changed: ``preset_changes`` (fields of the domain's
    :class:`~ktdfb.domains.presets.DomainPreset`), ``agent_changes`` (fields of
    :class:`~ktdfb.agents.AgentConfig`) and ``reference``, the trainer's policy: None (the
    shipped one), ``{"file": name in ktdfb/domains/data}``, ``{"train": train_reference keyword
    arguments}`` or ``{"heuristic": octopus_heuristic keyword arguments}``.
    ``default``: the domain's default settings (its trials are the default trials).
    ``agents``: the agents that read the changed setting (None: every agent); another
    agent's trial under the variant would be its default trial over again."""

    domain: str
    name: str
    preset_changes: dict = field(default_factory=dict)
    agent_changes: dict = field(default_factory=dict)
    reference: dict | None = None
    default: bool = False
    agents: tuple | None = None

    @property
    def key_name(self) -> str:
        """The name in a trial's key: ``""`` for the default settings."""
        return "" if self.default else self.name

    def preset(self) -> DomainPreset:
        return dataclasses.replace(PRESETS[self.domain], **self.preset_changes)

    def trainer_policy(self):
        """The simulated trainer's policy (built once per process)."""
        return _reference(self.domain, self.name)


def _default(domain: str, name: str) -> Variant:
    return Variant(domain, name, default=True)


def _noise(domain: str, kind: str, value: float, name: str, preset_changes=None) -> Variant:
    return Variant(domain, name, preset_changes or {}, {"noise_kind": kind, "noise_value": value})


VARIANTS: tuple[Variant, ...] = (
    _default("mountain-car", "default (1998 start, gamma 0.95)"),
    Variant("mountain-car", "Gymnasium start", {"env_kwargs": {"start": "gymnasium"}}),
    Variant("mountain-car", "gamma 0.99", agent_changes={"gamma": 0.99}),
    Variant("mountain-car", "prior N(0, I)", agent_changes={"prior_var": 1.0}),
    Variant("mountain-car", "reference: KTD 5000 steps", reference={"train": {"steps": 5000, "seed": 0}}),
    Variant("mountain-car", "reference: KTD 15000 steps", reference={"train": {"steps": 15000, "seed": 0}}),
    _default("pendulum", "default (UCB c = 2, sigma_r 0.5)"),
    Variant("pendulum", "UCB c = 0.5", agent_changes={"ucb_c": 0.5}),
    Variant("pendulum", "UCB c = 8", agent_changes={"ucb_c": 8.0}),
    Variant("pendulum", "sigma_r = 2", agent_changes={"sigma_r": 2.0}),
    Variant("pendulum", "RBF width 0.5 x spacing", {"rbf_width": 0.5}),
    Variant("pendulum", "RBF width 2 x spacing", {"rbf_width": 2.0}),
    _default("acrobot", "default (RK4, Gymnasium start)"),
    Variant("acrobot", "book Euler integrator", {"env_kwargs": {"integrator": "euler", "start": "gymnasium"}}),
    Variant("acrobot", "start at rest", {"env_kwargs": {"integrator": "rk4", "start": "rest"}}),
    Variant("acrobot", "gamma 0.99", agent_changes={"gamma": 0.99}),
    Variant("acrobot", "reference: the first (103.4 steps)", reference={"file": "reference_acrobot_v1.npz"}),
    Variant("acrobot", "UCB c = 0.5", agent_changes={"ucb_c": 0.5}),
    Variant("acrobot", "UCB c = 8", agent_changes={"ucb_c": 8.0}),
    Variant("acrobot", "sigma_r = 2", agent_changes={"sigma_r": 2.0}),
    Variant("acrobot", "RBF width 0.5 x spacing", {"rbf_width": 0.5}),
    Variant("acrobot", "RBF width 2 x spacing", {"rbf_width": 2.0}),
    # process noise: the paper's KTD (Alg. 1) has none written, KTD in general has one
    _noise("pendulum", "isotropic", 0.01, "process noise 0.01 I"),
    _noise("mountain-car", "isotropic", 0.001, "process noise 0.001 I"),
    _noise("acrobot", "isotropic", 0.001, "process noise 0.001 I"),
    _noise("acrobot", "isotropic", 0.01, "process noise 0.01 I"),
    _noise("acrobot", "isotropic", 0.03, "process noise 0.03 I"),
    _noise("acrobot", "forgetting", 0.005, "forgetting (Sigma_w = 0.005 Sigma)"),
    _noise("acrobot", "forgetting", 0.01, "forgetting (Sigma_w = 0.01 Sigma)"),
    _noise("acrobot", "forgetting", 0.02, "forgetting (Sigma_w = 0.02 Sigma)"),
    _noise("pendulum", "forgetting", 0.01, "forgetting (Sigma_w = 0.01 Sigma)"),
    _noise("mountain-car", "forgetting", 0.01, "forgetting (Sigma_w = 0.01 Sigma)"),
    _default("octopus", "default (no process noise)"),
    _noise("octopus", "forgetting", 0.01, "forgetting (Sigma_w = 0.01 Sigma)"),
    # the 83rd feature input is our guess (docs/octopus.md Sec. 11): the tip-to-target distance
    Variant("octopus", "83rd input constant (no tip-to-target distance)", {"rbf_inputs": octopus_inputs_constant}),
    _noise("octopus", "forgetting", 0.01, "83rd input constant and forgetting (Sigma_w = 0.01 Sigma)",
           {"rbf_inputs": octopus_inputs_constant}),
    # the paper's "time step" may be a shorter control step than the 2009 release's 25 RK4 sub-steps
    Variant("octopus", "control step of 5 RK4 sub-steps (2009 release: 25)", {"env_kwargs": {"substeps": 5}}),
    Variant("octopus", "control step of 2 RK4 sub-steps (2009 release: 25)", {"env_kwargs": {"substeps": 2}}),
    # the trainer's heuristic is a guess too (docs/octopus.md Sec. 10): weaker versions of it
    Variant("octopus", "reference: heuristic, bend threshold 3", reference={"heuristic": {"threshold": 3.0}}),
    Variant("octopus", "reference: heuristic, bend threshold 10", reference={"heuristic": {"threshold": 10.0}}),
    # the lazy grid's threshold: the octopus preset's is 1e-9 (presets.py), the other domains' 1e-30
    Variant("octopus", "lazy grid, grid_prune 1e-30 (the other domains' default)", agent_changes={"grid_prune": 1e-30},
            agents=("ktd-fb-unknown",)),
)


def find_variant(domain: str, name: str) -> Variant:
    """The variant of ``domain`` called ``name`` (``""``: the default settings);
    ValueError naming the choices if there is none."""
    for v in VARIANTS:
        if v.domain == domain and (v.name == name or (name == "" and v.default)):
            return v
    if name == "":
        return Variant(domain, "", default=True)   # a domain without listed variants (a user's preset)
    names = [v.name for v in VARIANTS if v.domain == domain and not v.default]
    raise ValueError(f"variant must be one of {names or 'none'} for domain {domain!r} (or '' for the default "
                     f"settings), got {name!r}")


@functools.cache
def _reference(domain: str, name: str):
    ref = find_variant(domain, name).reference
    if ref is None:
        return reference_policy(domain)
    if "heuristic" in ref:
        return functools.partial(octopus_heuristic, **ref["heuristic"])
    if "file" in ref:
        res = importlib.resources.files("ktdfb.domains") / "data" / ref["file"]
        with importlib.resources.as_file(res) as path, np.load(path) as f:
            return LinearGreedyPolicy(reference_features(domain), np.array(f["w"]))
    return train_reference(domain, progress=False, **ref["train"])
