"""Per-domain settings as data: Table 1 and every setting the paper leaves open.

Each field says where its value comes from.  One preset per domain; every agent of a
domain uses the same preset (nothing is tuned per agent).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .features import ActionBlockedRBF

__all__ = ["DomainPreset", "PRESETS"]


@dataclass(frozen=True)
class DomainPreset:
    """Settings of one domain."""

    env_id: str
    """registered Gymnasium id"""
    env_kwargs: dict
    """keyword arguments of the environment"""
    n_actions: int
    """M"""
    rbf_low: tuple
    """lower bounds of the RBF normalisation, per state variable"""
    rbf_high: tuple
    """upper bounds"""
    rbf_centres: tuple
    """centres per state variable (Table 1: 5x5 = 25, 5x5 = 25, 4^4 = 256)"""
    periodic: tuple
    """state variables that are angles (wrapped distances)"""
    prior_var: float
    """prior N(0, prior_var I) (Table 1)"""
    sigma_r: float = 0.5
    """reward noise standard deviation (Table 1)"""
    gamma: float = 0.95
    """discount: the paper gives 0.95 for the pendulum only; the same is used everywhere"""
    counts: str = "successes"
    """what Table 2 counts: 'failures' (pendulum) or 'successes' (goal reached); run lengths
    (Table 2: 2000 steps, Fig. 2: 5000, Fig. 3: 2000) and the paper's values live in
    :mod:`ktdfb.experiments`"""

    def features(self) -> ActionBlockedRBF:
        """The Table 1 features: Gaussian RBF grid per action, width = centre spacing."""
        return ActionBlockedRBF(self.rbf_low, self.rbf_high, self.rbf_centres, self.n_actions,
                                periodic=self.periodic, width=1.0)


PRESETS = {
    "pendulum": DomainPreset(
        env_id="ktdfb/InvertedPendulum-v0", env_kwargs={"noise": 10.0}, n_actions=3,
        # theta over the non-failed range; theta_dot: balancing stays within +-2, a
        # falling pendulum reaches ~5.5 rad/s: +-3 covers the states that matter
        rbf_low=(-math.pi / 2, -3.0), rbf_high=(math.pi / 2, 3.0), rbf_centres=(5, 5),
        periodic=(False, False), prior_var=1.0, counts="failures"),
    "mountain-car": DomainPreset(
        env_id="ktdfb/MountainCar-v0", env_kwargs={"start": "1998"}, n_actions=3,
        rbf_low=(-1.2, -0.07), rbf_high=(0.5, 0.07), rbf_centres=(5, 5),
        periodic=(False, False), prior_var=0.1),
    "acrobot": DomainPreset(
        env_id="ktdfb/Acrobot-v0", env_kwargs={"integrator": "rk4", "start": "gymnasium"}, n_actions=3,
        rbf_low=(-math.pi, -math.pi, -4 * math.pi, -9 * math.pi),
        rbf_high=(math.pi, math.pi, 4 * math.pi, 9 * math.pi), rbf_centres=(4, 4, 4, 4),
        periodic=(True, True, False, False), prior_var=1.0),
}
