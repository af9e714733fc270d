"""CartPole-v1 (Gymnasium's own task) as a ktdfb domain: what a user writes for any task.

    ktdfb run ktdfb.domains.examples.cartpole:preset ktd-fb --steps 2000 --trials 4
    ktdfb live ktdfb.domains.examples.cartpole:preset

A domain is a :class:`ktdfb.domains.presets.DomainPreset`: the Gymnasium id, the number of
actions, the range of each state variable for the RBF features (a grid of Gaussian RBFs
per action, Table 1's construction), the prior, and a ``trainer_policy`` whose verdicts
a simulated trainer gives.  Nothing here is tuned: the ranges cover the states CartPole
visits before it fails (|x| <= 2.4, |theta| <= 0.21 rad), and the trainer's policy is the
textbook push-towards-the-lean rule, which keeps the pole up for hundreds of steps.
"""

from __future__ import annotations

from ..presets import DomainPreset

__all__ = ["preset", "lean_policy"]


def lean_policy(state) -> int:
    """Push the cart the way the pole leans and turns: 1 (right) if theta + 0.5 theta_dot > 0."""
    return int(state[2] + 0.5 * state[3] > 0.0)


def preset() -> DomainPreset:
    """CartPole-v1: 4 state variables (x, x_dot, theta, theta_dot), 2 actions, a reward of 1
    per step; a fall ends the episode (a failure: fewer are better) and the 500-step time
    limit restarts it without counting."""
    return DomainPreset(
        env_id="CartPole-v1", env_kwargs={}, n_actions=2,
        rbf_low=(-2.4, -3.0, -0.21, -3.0), rbf_high=(2.4, 3.0, 0.21, 3.0), rbf_centres=(3, 3, 5, 5),
        periodic=(False,) * 4, counts="failures", trainer_policy=lean_policy,
        state_names=("x", "x_dot", "theta", "theta_dot"), action_names=("push left", "push right"),
        goal="keep the pole on the cart upright (a fall is a failure; every 500 steps a restart)")
