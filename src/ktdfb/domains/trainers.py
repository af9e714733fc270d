"""Simulated trainers: a reference policy whose verdicts are flipped with known rates.

For (state, agent action) the truth is "good" when the action equals the reference
policy's action.  A good action is labelled good with probability rho_tp, a bad one bad
with probability rho_tn (rho < 0.5: an adversarial trainer).  With probability
``silence`` the trainer says nothing (None).  The environment stays reward-only: the
noise lives in this wrapper (bsuite's habit).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..maths.feedback import check_rho

__all__ = ["Label", "SimulatedTrainer"]


@dataclass(frozen=True, slots=True)
class Label:
    """One logged verdict."""

    step: int
    state: tuple
    action: int
    reference_action: int
    truth: bool
    label: bool | None


class SimulatedTrainer:
    """Feedback from ``policy(state) -> action`` with accuracy (rho_tp, rho_tn).

    Parameters
    ----------
    policy : callable state -> int, the reference (optimal-ish) policy
    rho_tp, rho_tn : in [0, 1]
    silence : probability in [0, 1) of giving no label on a step
    seed : seed of the trainer's own rng (independent of the environment's and agent's)
    log : keep every label in ``self.labels``
    n_actions : if given, the policy's answer is checked to be an action in [0, n_actions)
        (a user's ``trainer_policy`` is checked on every use; a mistake is one line)
    """

    def __init__(self, policy, rho_tp: float, rho_tn: float, *, silence: float = 0.0, seed=None,
                 log: bool = False, n_actions: int | None = None):
        if not callable(policy):
            raise ValueError("policy must be callable: state -> action")
        self.rho_tp, self.rho_tn = check_rho(rho_tp, rho_tn)
        if not (0.0 <= silence < 1.0):
            raise ValueError(f"silence must be in [0, 1), got {silence!r}")
        self.policy = policy
        self.silence = float(silence)
        self.rng = np.random.default_rng(seed)
        self.log = bool(log)
        self.labels: list[Label] = []
        self.step = 0
        self.n_actions = n_actions

    def __call__(self, state, action) -> bool | None:
        """The label for ``action`` in ``state``: True (good), False (bad) or None."""
        ref = self.policy(state)
        if isinstance(ref, bool) or not isinstance(ref, (int, np.integer)) or (
                self.n_actions is not None and not 0 <= ref < self.n_actions):
            raise ValueError(f"the trainer's policy returned {ref!r} for a state: it must return an action, an int "
                             + (f"in [0, {self.n_actions})" if self.n_actions is not None else "")
                             + " (DomainPreset.trainer_policy)")
        ref = int(ref)
        truth = int(action) == ref
        # draw both numbers every step so the stream does not depend on the answers
        u_silent, u_flip = self.rng.random(2)
        if u_silent < self.silence:
            label = None
        elif truth:
            label = bool(u_flip < self.rho_tp)
        else:
            label = not bool(u_flip < self.rho_tn)
        if self.log:
            self.labels.append(Label(self.step, tuple(np.asarray(state, float).tolist()), int(action), ref,
                                     truth, label))
        self.step += 1
        return label
