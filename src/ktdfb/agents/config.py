"""The agents' settings: one frozen :class:`AgentConfig`, checked once, when it is made."""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass

from .._checks import positive_int
from ..maths.feedback import check_rho
from ..maths.ktd import ProcessNoise
from .exploration import EXPLORATION_RULES

__all__ = ["AgentConfig"]


@dataclass(frozen=True)
class AgentConfig:
    """Settings shared by all agents (one place; nothing is mutated after parsing)."""

    gamma: float = 0.95
    """discount factor of the TD target h = phi(s, a) - gamma phi(s', a')"""
    sigma_r: float = 0.5
    """reward noise standard deviation (Table 1)"""
    prior_mean: float = 0.0
    """prior mean of every weight"""
    prior_var: float = 1.0
    """prior variance of every weight (prior N(prior_mean, prior_var I))"""
    noise_kind: str = "none"
    """process noise: 'none', 'isotropic' (q I) or 'forgetting' (eta Sigma)"""
    noise_value: float = 0.0
    """q or eta of the process noise"""
    exploration: str = "ucb"
    """'ucb' (the paper's), 'thompson' or 'vpi'"""
    ucb_c: float = 2.0
    """UCB bonus c (Sec. 5)"""
    rho_tp: float = 1.0
    """trainer true-positive rate (known-rho agents)"""
    rho_tn: float = 1.0
    """trainer true-negative rate (known-rho agents)"""
    rho_grid: tuple = (0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
    """grid of each of rho_tp, rho_tn for the unknown-accuracy agent (Sec. 4)"""
    grid_prune: float = 1e-30
    """unknown-accuracy agent: a grid point whose weight falls below grid_prune times the
    largest weight is dropped for good (no more moments, no more passes over its Sigma);
    0 is the paper's exact filter, where a point leaves only when its weight underflows
    to 0 in double precision.  The default, 1e-30, gave the exact filter's episode ends
    in every trial measured (docs/performance.md, "Lazy accuracy grid"; docs/agents.md:
    what pruning can change); the octopus preset sets 1e-9
    (:attr:`ktdfb.domains.presets.DomainPreset.agent`)"""
    bqlps_lambda: float = 1e-3
    """L2 penalty lambda ||v||^2 of the BQL+PS feedback policy"""
    bqlps_maxiter: int = 20
    """L-BFGS iterations per refit of the BQL+PS feedback policy"""
    bqlps_refit_labels: int = 0
    """0 (the default, ``docs/algorithms.md`` Sec. 6): BQL+PS refits after every label.  R > 0:
    after every label while it holds at most R, then after every (labels / R)-th, so
    that a label's refit cost stays that of an R-label history (a refit reads the whole
    history); fewer refits change the trajectory, since each stops at ``bqlps_maxiter``
    iterations (docs/agents.md, docs/performance.md)"""

    def __post_init__(self):
        self.validate()

    def changed(self, **changes) -> AgentConfig:
        """This configuration with ``changes`` (ValueError naming a setting that does not exist;
        the result is checked as any configuration is, when made)."""
        bad = set(changes) - set(self.__dataclass_fields__)
        if bad:
            raise ValueError(f"unknown agent setting(s): {sorted(bad)}")
        return dataclasses.replace(self, **changes)

    def with_accuracy_of(self, other: AgentConfig) -> AgentConfig:
        """This configuration with ``other``'s ``rho_tp`` and ``rho_tn``, not checked again:
        ``other`` checked them when it was made, and no other setting's check involves them
        (how a session hands its trainer's accuracy to its agent)."""
        if not isinstance(other, AgentConfig):
            raise ValueError(f"other must be an AgentConfig, got {other!r}"[:200])
        if (self.rho_tp, self.rho_tn) == (other.rho_tp, other.rho_tn):
            return self
        out = copy.copy(self)
        object.__setattr__(out, "rho_tp", other.rho_tp)
        object.__setattr__(out, "rho_tn", other.rho_tn)
        return out

    def validate(self) -> AgentConfig:
        """Every setting checked (ValueError naming it); run when the configuration is made."""
        def finite_pos(name, v, strict=True):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and (v > 0 if strict else v >= 0)):
                raise ValueError(f"{name} must be a finite number {'>' if strict else '>='} 0, got {v!r}")

        if not (isinstance(self.gamma, (int, float)) and 0.0 <= self.gamma <= 1.0):
            raise ValueError(f"gamma must be in [0, 1], got {self.gamma!r}")
        finite_pos("sigma_r", self.sigma_r)
        finite_pos("prior_var", self.prior_var)
        if not math.isfinite(self.prior_mean):
            raise ValueError(f"prior_mean must be finite, got {self.prior_mean!r}")
        ProcessNoise(self.noise_kind, self.noise_value)
        if self.exploration not in EXPLORATION_RULES:
            raise ValueError(f"exploration must be one of {sorted(EXPLORATION_RULES)}, got {self.exploration!r}")
        finite_pos("ucb_c", self.ucb_c, strict=False)
        check_rho(self.rho_tp, self.rho_tn)
        if len(self.rho_grid) < 1 or not all(0.0 <= g <= 1.0 for g in self.rho_grid):
            raise ValueError(f"rho_grid must hold values in [0, 1], got {self.rho_grid!r}")
        if not (isinstance(self.grid_prune, (int, float)) and not isinstance(self.grid_prune, bool)
                and 0.0 <= self.grid_prune < 1.0):
            raise ValueError(f"grid_prune must be a number in [0, 1), got {self.grid_prune!r}")
        finite_pos("bqlps_lambda", self.bqlps_lambda, strict=False)
        positive_int("bqlps_maxiter", self.bqlps_maxiter)
        if not (isinstance(self.bqlps_refit_labels, int) and not isinstance(self.bqlps_refit_labels, bool)
                and self.bqlps_refit_labels >= 0):
            raise ValueError(f"bqlps_refit_labels must be an int >= 0, got {self.bqlps_refit_labels!r}")
        return self
