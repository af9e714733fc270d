"""ktdfb: Bayesian reinforcement learning from rewards and a trainer's good/bad feedback.

Implements Hong et al. (IJCAI 2016): Kalman temporal difference learning (KTD) with
binary feedback through truncated-multivariate-normal moment matching (KTD+FB).

Public modules:

* the maths: :mod:`ktdfb.tmvn` (truncated multivariate normal moments), :mod:`ktdfb.ktd`
  (Alg. 1), :mod:`ktdfb.feedback` (Alg. 2);
* the agents: :mod:`ktdfb.agents`, :mod:`ktdfb.exploration`, :mod:`ktdfb.features`,
  :mod:`ktdfb.queries` (asking for labels under a budget);
* the domains: :mod:`ktdfb.envs`, :mod:`ktdfb.presets`, :mod:`ktdfb.references`,
  :mod:`ktdfb.trainers`, :mod:`ktdfb.examples.cartpole`;
* runs: :mod:`ktdfb.session`, :mod:`ktdfb.evaluation`;
* experiments: :mod:`ktdfb.experiments`, :mod:`ktdfb.experiments.runner`,
  :mod:`ktdfb.experiments.store`, :mod:`ktdfb.experiments.backends`,
  :mod:`ktdfb.experiments.analysis`;
* front ends: :mod:`ktdfb.cli` (the ``ktdfb`` command), :mod:`ktdfb.live`,
  :mod:`ktdfb.live.server` (the browser trainer).
"""

from .agents import (
    AGENTS,
    AgentConfig,
    BQLPSAgent,
    KTDAgent,
    KTDFBAgent,
    UnknownRhoKTDFBAgent,
    load_agent,
    make_agent,
)
from .envs import register_envs as _register_envs
from .feedback import difference_matrix, feedback_update
from .ktd import ProcessNoise, ktd_update

from .tmvn import (
    Moments,
    TmvnAccuracyWarning,
    complement_moments,
    log_upper_orthant_prob,
    plane_truncated_moments,
    truncated_moments,
    upper_orthant_prob,
)

__version__ = "0.9.0"

_register_envs()

__all__ = [
    "AGENTS",
    "AgentConfig",
    "BQLPSAgent",
    "KTDAgent",
    "KTDFBAgent",
    "UnknownRhoKTDFBAgent",
    "load_agent",
    "make_agent",
    "difference_matrix",
    "feedback_update",
    "ProcessNoise",
    "ktd_update",
    "Moments",
    "TmvnAccuracyWarning",
    "complement_moments",
    "log_upper_orthant_prob",
    "plane_truncated_moments",
    "truncated_moments",
    "upper_orthant_prob",
]
