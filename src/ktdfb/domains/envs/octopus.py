"""The octopus arm of the 2009 RL competition (Yekutieli et al. 2005 model), from ``docs/octopus.md``.

A 2-D arm of 10 quadrilateral compartments (11 node pairs) in water, held at a
rotating base: muscles along its upper (dorsal) and lower (ventral) sides and across
it (transverse), a soft constant-area pressure, quadratic anisotropic drag, gravity
above the water surface.  The task: touch the target (-0.4, 3.2) with any compartment.
The mechanics live in :mod:`ktdfb.domains.envs._octopus_model`.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import _octopus_model as model
from ._draw import Canvas, RenderMixin, check_render_mode

__all__ = ["OctopusArmEnv", "DISCRETE_ACTIONS", "octopus_heuristic", "octopus_inputs", "octopus_scene",
           "OCTOPUS_INPUT_LOW", "OCTOPUS_INPUT_HIGH"]

TIME_LIMIT = 100_000


def _obs_bound() -> np.ndarray:
    """Bounds no reachable state leaves: |theta| <= 2 pi (wrapped before each step, one
    step turns < pi), |omega| <= 10, positions within 20 of the base (the arm is 12.1
    long at rest), speeds <= 10 (observed: |omega| <= 0.31, |v| <= 0.21)."""
    b = np.full(model.STATE_DIM, 10.0)
    b[0] = 2 * math.pi
    for off in (2, 42):
        b[off:off + 40:4] = b[off + 1:off + 40:4] = 20.0
    return b


OBS_BOUND = _obs_bound()
TOUCH_REWARD, STEP_REWARD = 20.0, -1.0


def _discrete_actions() -> np.ndarray:
    """The 8 representative actions (docs/octopus.md Sec. 5) as rows of the 32-dim action."""
    acts = np.zeros((8, model.ACTION_DIM))
    acts[0, 0] = 1.0                      # rotate base counter-clockwise
    acts[1, 1] = 1.0                      # rotate base clockwise
    for a, (offset, comps) in enumerate([(2, range(5)), (3, range(5)), (4, range(5)),
                                         (2, range(5, 10)), (3, range(5, 10)), (4, range(5, 10))], start=2):
        for k in comps:                   # 2/5 dorsal, 3/6 transverse, 4/7 ventral; base half first
            acts[a, offset + 3 * k] = 1.0
    acts.setflags(write=False)
    return acts


DISCRETE_ACTIONS = _discrete_actions()


def _wrap_angle(x: float) -> float:
    """Into [-pi, pi] by whole turns (exact when already inside)."""
    while x > math.pi:
        x -= 2.0 * math.pi
    while x < -math.pi:
        x += 2.0 * math.pi
    return x


class OctopusArmEnv(RenderMixin, gym.Env):
    """Touch a target with a simulated octopus arm.

    Observation
        ``Box(82)``, raw and unnormalised: ``[theta, omega]`` of the base, then
        ``(x, y, vx, vy)`` of upper nodes 1..10 (``obs[2:42]``) and of lower nodes
        1..10 (``obs[42:82]``); ``obs[38:42]`` and ``obs[78:82]`` are the tip pair.
        theta starts at pi/2 and is returned unwrapped (it is wrapped into [-pi, pi]
        at the start of the next step, as in the original).
    Action
        ``Discrete(8)`` (default): the representative actions of the 2009 release,
        :data:`DISCRETE_ACTIONS` (0/1 rotate the base CCW/CW; 2/3/4 dorsal /
        transverse / ventral muscles of compartments 0..4; 5/6/7 the same for 5..9).
        ``continuous=True``: ``Box(0, 1, (32,))``: ``a[0]`` CCW and ``a[1]`` CW base
        torque (not clamped), then (dorsal, transverse, ventral) of compartments 0..9
        (clamped to [0, 1] inside the simulator).
    Transition Dynamics
        25 classic RK4 steps of 0.2 (5 time units) per step, actions held constant;
        deterministic.  ``substeps=n`` holds an action for n RK4 steps instead (a
        shorter or longer control step: not the 2009 task, a sensitivity).
    Reward
        ``R - sum(a) / 32`` with R = 20 on the step that touches the target, else -1
        (discrete actions: -1.03125 for 0-1, -1.15625 for 2-7).
    Starting State
        Always the same rest pose: a zig-zag along +x from the base, velocities 0.
    Episode End
        Terminated when the target lies inside a compartment after a step.  Truncated
        after ``max_steps`` steps (the task's 100 000; the paper's forced restart after
        1500 steps without a touch is applied by the experiment runner).  A step after
        the end returns the same observation, reward 0 and ``terminated=True``.
    References
        Yekutieli et al. (2005); Engel et al. (2005); 2009 RL-competition octopus task,
        as specified in ``docs/octopus.md``.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 10}

    def __init__(self, continuous: bool = False, max_steps: int = TIME_LIMIT, render_mode: str | None = None,
                 substeps: int = model.N_SUBSTEPS):
        if not isinstance(continuous, (bool, np.bool_)):
            raise ValueError(f"continuous must be a bool, got {continuous!r}")
        if not (isinstance(max_steps, (int, np.integer)) and not isinstance(max_steps, bool) and max_steps >= 1):
            raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}")
        check_render_mode(render_mode)
        if not (isinstance(substeps, (int, np.integer)) and not isinstance(substeps, bool) and substeps >= 1):
            raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
        self.continuous, self.max_steps, self.render_mode = bool(continuous), int(max_steps), render_mode
        self.substeps = int(substeps)
        self.action_space = (spaces.Box(0.0, 1.0, (model.ACTION_DIM,), dtype=np.float64) if self.continuous
                             else spaces.Discrete(len(DISCRETE_ACTIONS)))
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, dtype=np.float64)
        self.state = None
        self._steps_left = self.max_steps
        self._ended = False

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state = model.initial_state()
        self._steps_left = self.max_steps
        self._ended = False
        return self._shown((self.state.copy(), {"touched": False}))

    def _action_vector(self, action) -> np.ndarray:
        if self.continuous:
            a = np.asarray(action, dtype=float)
            if a.shape != (model.ACTION_DIM,) or not np.isfinite(a).all():
                raise ValueError(f"action must be a finite array of shape ({model.ACTION_DIM},), "
                                 f"got shape {a.shape}")
            return a
        if not self.action_space.contains(action):
            raise ValueError(f"action must be in Discrete(8), got {action!r}")
        return DISCRETE_ACTIONS[int(action)]

    def step(self, action):
        a = self._action_vector(action)
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        if self._ended:
            return self.state.copy(), 0.0, True, False, {"touched": False}
        s = np.array(self.state, dtype=float)
        s[0] = _wrap_angle(float(s[0]))
        s = model.integrate(s, a, self.substeps)
        self.state = s
        touched = model.contains_target(s)
        reward = (TOUCH_REWARD if touched else STEP_REWARD) - float(a.sum()) / model.ACTION_DIM
        self._steps_left -= 1
        truncated = self._steps_left <= 0 and not touched
        self._ended = touched or truncated
        return self._shown((s.copy(), reward, touched, truncated, {"touched": touched}))

    def compartment_areas(self) -> np.ndarray:
        """Signed areas (10,) of the compartments in the current state (rest: all +1)."""
        pos, _ = model.nodes_from_state(self.state)
        return np.array([model.signed_area(pos[c, 0], pos[c, 1]) for c in model.COMP_CORNERS])

    def _frame(self):
        s = model.initial_state() if self.state is None else self.state
        pos, _ = model.nodes_from_state(s)
        c = Canvas(480, 360, (-8.0, 12.0), (-8.0, 7.0), background=(235, 245, 255))
        water_top = model.SURFACE
        c.fill_above(water_top, (250, 250, 250))   # air above the surface
        c.line(-8.0, water_top, 12.0, water_top, (30, 90, 200), 2)
        for corners in model.COMP_CORNERS:
            xs = list(pos[corners, 0]) + [pos[corners[0], 0]]
            ys = list(pos[corners, 1]) + [pos[corners[0], 1]]
            c.polyline(xs, ys, (150, 60, 40), 2)
        c.polyline(pos[:model.N_PAIRS, 0], pos[:model.N_PAIRS, 1], (200, 80, 40), 3)     # dorsal side
        c.polyline(pos[model.N_PAIRS:, 0], pos[model.N_PAIRS:, 1], (120, 40, 20), 3)     # ventral side
        c.disc(model.CENTRE[0], model.CENTRE[1], 6, (60, 60, 60))
        c.disc(model.TARGET[0], model.TARGET[1], 5, (220, 30, 30))
        return c.img


# ---------------------------------------------------------------- the trainer's reference

TARGET = np.array(model.TARGET)


def _centre_line(obs):
    """Midpoints m_0..m_10 of the node pairs (m_0 is the base centre)."""
    pos, _ = model.nodes_from_state(obs)
    return 0.5 * (pos[:model.N_PAIRS] + pos[model.N_PAIRS:])


BEND_THRESHOLD = 1.0
"""|B1| + |B2| (radians of summed turning) above which the heuristic unfolds the arm."""


def octopus_heuristic(obs, threshold: float = BEND_THRESHOLD) -> int:
    """The paper's trainer: "unfolds arm whenever it is bent and rotates the base towards the target".

    docs/octopus.md Sec. 10: on the centre line m_i with segment angles phi_i and turning angles
    kappa_i = wrap(phi_{i+1} - phi_i), bends B1 = sum_{i<4} kappa_i (base half) and
    B2 = sum_{i>=4} kappa_i.  If |B1| + |B2| > threshold: transverse contraction of the
    more bent half (action 3 if |B1| >= |B2|, else 6); otherwise rotate the base toward
    the target (0 if the target lies CCW of the first segment, else 1).
    """
    m = _centre_line(obs)
    seg = np.diff(m, axis=0)
    phi = np.arctan2(seg[:, 1], seg[:, 0])
    kappa = (np.diff(phi) + np.pi) % (2 * np.pi) - np.pi
    b1, b2 = kappa[:4].sum(), kappa[4:].sum()
    if abs(b1) + abs(b2) > threshold:
        return 3 if abs(b1) >= abs(b2) else 6
    to_target = TARGET - m[0]
    rel = (math.atan2(to_target[1], to_target[0]) - phi[0] + math.pi) % (2 * math.pi) - math.pi
    return 0 if rel > 0 else 1


# ---------------------------------------------------------------- feature inputs

def _input_bounds():
    """Per-input ranges of :func:`octopus_inputs` for the RBF centres.

    theta: [-pi, pi] (periodic); omega: +-0.3 (observed +-0.31 under random actions);
    node i's x, y: the base centre +- the rest arm length to node i (a node cannot be
    further away); velocities: +-0.2 (observed +-0.21); tip-to-target distance:
    [0, 14] (the target is 3.9 from the base centre, the arm 14 long at most).
    """
    reach = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(model.UPPER0, axis=0).T))])
    lo, hi = [-math.pi, -0.3], [math.pi, 0.3]
    for _side in range(2):
        for i in range(1, model.N_PAIRS):
            r = reach[i] + 1.0
            lo += [model.CENTRE[0] - r, model.CENTRE[1] - r, -0.2, -0.2]
            hi += [model.CENTRE[0] + r, model.CENTRE[1] + r, 0.2, 0.2]
    lo.append(0.0)
    hi.append(14.0)
    return np.array(lo), np.array(hi)


OCTOPUS_INPUT_LOW, OCTOPUS_INPUT_HIGH = _input_bounds()


def octopus_inputs(obs) -> np.ndarray:
    """The 83 scalar inputs of the octopus features: the 82 observations with theta
    wrapped into [-pi, pi], and the distance from the tip pair's midpoint to the target."""
    obs = np.asarray(obs, dtype=float)
    if obs.shape != (model.STATE_DIM,):
        raise ValueError(f"obs must have shape ({model.STATE_DIM},), got {obs.shape}")
    x = np.empty(model.STATE_DIM + 1)
    x[:model.STATE_DIM] = obs
    x[0] = (obs[0] + math.pi) % (2 * math.pi) - math.pi
    tip = 0.5 * (obs[38:40] + obs[78:80])
    x[-1] = math.hypot(tip[0] - TARGET[0], tip[1] - TARGET[1])
    return x


def octopus_scene(state) -> dict:
    """What drawing a state needs besides the state: the arm's node positions (rounded to
    4 decimals; the state holds them only implicitly), the node pairs, the target, the
    centre of the base and the water surface.  JSON-ready (the live page draws it)."""
    pos, _ = model.nodes_from_state(np.asarray(state, float))
    return {"nodes": np.round(pos, 4).tolist(), "pairs": model.N_PAIRS, "target": list(model.TARGET),
            "centre": [float(c) for c in model.CENTRE], "surface": model.SURFACE}
