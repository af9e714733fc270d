"""Acrobot (Sutton & Barto 1998, Sec. 11.3) with the book's dynamics, raw 4-D state."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ._draw import Canvas, RenderMixin, check_render_mode

__all__ = ["AcrobotEnv"]

M1 = M2 = 1.0
L1 = 1.0
LC1 = LC2 = 0.5
I1 = I2 = 1.0
G = 9.8
MAX_V1, MAX_V2 = 4 * math.pi, 9 * math.pi
TORQUES = (-1.0, 0.0, 1.0)


def _dsdt(s, a):
    """Derivative of (theta1, theta2, dtheta1, dtheta2) under torque a ("book" dynamics)."""
    th1, th2, dth1, dth2 = s
    d1 = M1 * LC1**2 + M2 * (L1**2 + LC2**2 + 2 * L1 * LC2 * math.cos(th2)) + I1 + I2
    d2 = M2 * (LC2**2 + L1 * LC2 * math.cos(th2)) + I2
    phi2 = M2 * LC2 * G * math.cos(th1 + th2 - math.pi / 2.0)
    phi1 = (-M2 * L1 * LC2 * dth2**2 * math.sin(th2) - 2 * M2 * L1 * LC2 * dth2 * dth1 * math.sin(th2)
            + (M1 * LC1 + M2 * L1) * G * math.cos(th1 - math.pi / 2) + phi2)
    ddth2 = ((a + d2 / d1 * phi1 - M2 * L1 * LC2 * dth1**2 * math.sin(th2) - phi2)
             / (M2 * LC2**2 + I2 - d2**2 / d1))
    ddth1 = -(d2 * ddth2 + phi1) / d1
    return np.array([dth1, dth2, ddth1, ddth2])


def _wrap(x, lo, hi):
    diff = hi - lo
    while x > hi:
        x -= diff
    while x < lo:
        x += diff
    return x


class AcrobotEnv(RenderMixin, gym.Env):
    """Swing the tip of a two-link underactuated arm above a line.

    Observation
        ``[theta1, theta2, dtheta1, dtheta2]``: theta1 from hanging down, theta2 relative
        to link 1 (both wrapped to [-pi, pi]); |dtheta1| <= 4 pi, |dtheta2| <= 9 pi.
    Action
        ``Discrete(3)``: torque -1, 0, +1 on the joint between the links.
    Transition Dynamics
        The book's equations (Gymnasium's ``book_or_nips="book"``), m = l = 1,
        lc = 0.5, I = 1, g = 9.8.  ``integrator="rk4"`` (default): one classic RK4 step
        of 0.2 s, exactly Gymnasium's ``AcrobotEnv`` (tested to 1e-12);
        ``integrator="euler"``: the book's 4 Euler steps of 0.05 s.  Angles are wrapped
        and velocities clipped after the step.
    Reward
        -1 per step, 0 on the step that reaches the goal (as Gymnasium).
    Starting State
        ``start="gymnasium"`` (default): U[-0.1, 0.1]^4; ``start="rest"``: the book's
        (0, 0, 0, 0).
    Episode End
        Terminated when -cos(theta1) - cos(theta1 + theta2) > 1.  No time limit.
    References
        Sutton & Barto (1998), Sec. 11.3; Gymnasium 1.x ``AcrobotEnv``.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 15}

    def __init__(self, integrator: str = "rk4", start: str = "gymnasium", render_mode: str | None = None):
        if integrator not in ("rk4", "euler"):
            raise ValueError(f"integrator must be 'rk4' or 'euler', got {integrator!r}")
        if start not in ("gymnasium", "rest"):
            raise ValueError(f"start must be 'gymnasium' or 'rest', got {start!r}")
        check_render_mode(render_mode)
        self.integrator, self.start, self.render_mode = integrator, start, render_mode
        self.action_space = spaces.Discrete(3)
        high = np.array([math.pi, math.pi, MAX_V1, MAX_V2])
        self.observation_space = spaces.Box(-high, high, dtype=np.float64)
        self.state = None

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if self.start == "gymnasium":
            self.state = self.np_random.uniform(-0.1, 0.1, size=4)
        else:
            self.state = np.zeros(4)
        return self._shown((self.state.copy(), {}))

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f"action must be in Discrete(3), got {action!r}")
        a = TORQUES[int(action)]
        s = np.array(self.state, dtype=float)
        if self.integrator == "rk4":
            dt = 0.2
            k1 = _dsdt(s, a)
            k2 = _dsdt(s + dt / 2.0 * k1, a)
            k3 = _dsdt(s + dt / 2.0 * k2, a)
            k4 = _dsdt(s + dt * k3, a)
            ns = s + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        else:
            ns = s
            for _ in range(4):
                ns = ns + 0.05 * _dsdt(ns, a)
        ns[0] = _wrap(ns[0], -math.pi, math.pi)
        ns[1] = _wrap(ns[1], -math.pi, math.pi)
        ns[2] = min(max(ns[2], -MAX_V1), MAX_V1)
        ns[3] = min(max(ns[3], -MAX_V2), MAX_V2)
        self.state = ns
        terminated = bool(-math.cos(ns[0]) - math.cos(ns[1] + ns[0]) > 1.0)
        return self._shown((ns.copy(), (0.0 if terminated else -1.0), terminated, False, {}))

    def _frame(self):
        c = Canvas(260, 260, (-2.2, 2.2), (-2.2, 2.2))
        c.line(-2.2, 1.0, 2.2, 1.0, (200, 200, 200), 2)
        th1, th2 = (0.0, 0.0) if self.state is None else (float(self.state[0]), float(self.state[1]))
        p1 = (math.sin(th1), -math.cos(th1))
        p2 = (p1[0] + math.sin(th1 + th2), p1[1] - math.cos(th1 + th2))
        c.line(0, 0, p1[0], p1[1], (40, 60, 200), 6)
        c.line(p1[0], p1[1], p2[0], p2[1], (40, 60, 200), 6)
        c.disc(0, 0, 5, (0, 0, 0))
        c.disc(p1[0], p1[1], 5, (220, 180, 0))
        return c.img
