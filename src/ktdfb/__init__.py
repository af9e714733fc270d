"""ktdfb: Bayesian reinforcement learning from rewards and a trainer's good/bad feedback.

Implements Hong et al. (IJCAI 2016): Kalman temporal difference learning (KTD) with
binary feedback through truncated-multivariate-normal moment matching (KTD+FB).

Public modules: :mod:`ktdfb.tmvn` (truncated multivariate normal moments).
"""

from .tmvn import (
    Moments,
    TmvnAccuracyWarning,
    complement_moments,
    log_upper_orthant_prob,
    plane_truncated_moments,
    truncated_moments,
    upper_orthant_prob,
)

__version__ = "0.1.0"

__all__ = [
    "Moments",
    "TmvnAccuracyWarning",
    "complement_moments",
    "log_upper_orthant_prob",
    "plane_truncated_moments",
    "truncated_moments",
    "upper_orthant_prob",
]
