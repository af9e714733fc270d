"""ktdfb: Bayesian reinforcement learning from rewards and a trainer's good/bad feedback.

Implements Hong et al. (IJCAI 2016): Kalman temporal difference learning (KTD) with
binary feedback through truncated-multivariate-normal moment matching (KTD+FB).

The layers, bottom up (``docs/layout.md``); each imports only from those below it:

* :mod:`ktdfb.maths`: the KTD update (:mod:`ktdfb.maths.ktd`, Alg. 1), the feedback
  update (:mod:`ktdfb.maths.feedback`, Alg. 2), truncated multivariate normals
  (:mod:`ktdfb.maths.tmvn`), the posterior as the agents store it
  (:mod:`ktdfb.maths.posterior`) and the compiled kernels;
* :mod:`ktdfb.agents`: settings (:mod:`ktdfb.agents.config`), the four agents,
  exploration (:mod:`ktdfb.agents.exploration`), features (:mod:`ktdfb.agents.features`),
  label queries (:mod:`ktdfb.agents.queries`);
* :mod:`ktdfb.domains`: environments (:mod:`ktdfb.domains.envs`), presets
  (:mod:`ktdfb.domains.presets`), reference policies (:mod:`ktdfb.domains.references`),
  simulated trainers (:mod:`ktdfb.domains.trainers`), a domain of one's own
  (:mod:`ktdfb.domains.examples.cartpole`);
* :mod:`ktdfb.runs`: a session, a trial or a live one (:mod:`ktdfb.runs.session`), and
  evaluation (:mod:`ktdfb.runs.evaluation`);
* :mod:`ktdfb.experiments`: trials (:mod:`ktdfb.experiments.runner`), stores
  (:mod:`ktdfb.experiments.store`), sweeps (:mod:`ktdfb.experiments.backends`), analysis
  (:mod:`ktdfb.experiments.analysis`) and the results page;
* :mod:`ktdfb.frontends`: the ``ktdfb`` command (:mod:`ktdfb.frontends.cli`), the browser
  trainer (:mod:`ktdfb.frontends.live`, :mod:`ktdfb.frontends.live.server`,
  :mod:`ktdfb.frontends.live.harness`) and the demo.

The names below are the everyday ones, re-exported here.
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
from .domains.envs import register_envs as _register_envs
from .maths.feedback import difference_matrix, feedback_update
from .maths.ktd import ProcessNoise, ktd_update

from .maths.tmvn import (
    Moments,
    TmvnAccuracyWarning,
    complement_moments,
    log_upper_orthant_prob,
    plane_truncated_moments,
    truncated_moments,
    upper_orthant_prob,
)

from ._version import __version__  # noqa: F401  (ktdfb.__version__)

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
