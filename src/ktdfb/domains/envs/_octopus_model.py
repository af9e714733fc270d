"""The octopus arm's mechanics (2009 RL-competition model, ``docs/octopus.md`` Secs. 1-3, 5, 6).

Private to :mod:`ktdfb.domains.envs.octopus`.  Two implementations of the same force law:

* :func:`derivative_reference`: plain numpy, one block per force term, written to be
  read against the spec; the oracle of the tests;
* :func:`integrate` / :func:`_derivative`: the compiled path (numba, scalar loops, no
  allocation per stage) that runs the 25 RK4 sub-steps of an RL step in ~0.1 ms.

Notation (docs/octopus.md Secs. 1-2): 11 node pairs i = 0..10 from base to tip; node ``i`` is
``upper_i`` and node ``11 + i`` is ``lower_i``.  Compartment k = 0..9 has the
corners d = upper_k, dt = upper_{k+1}, tv = lower_{k+1}, v = lower_k (clockwise at
rest, signed area A0 = +1).  The state s (82,) is the observation layout
``[theta, omega, (x, y, vx, vy) of upper_1..10, (x, y, vx, vy) of lower_1..10]``; the
base pair is not in s: it sits on the circle of radius r around c at angle theta.
"""

from __future__ import annotations

import math

import numpy as np

from ...maths.compiled import jit

__all__: list[str] = []

N_PAIRS = 11
N_COMP = 10
N_NODES = 2 * N_PAIRS
STATE_DIM = 2 + 8 * (N_PAIRS - 1)   # 82
ACTION_DIM = 2 + 3 * N_COMP         # 32

# docs/octopus.md Sec. 1: the initial pose and masses (the release's "parametrization #3")
UPPER0 = np.array([(0, 1), (1, 1), (2, 2), (3, 2), (4, 1), (5, 0), (6, 0), (7, 1), (8, 1), (9, 1), (10, 2)], float)
LOWER0 = UPPER0 - np.array([0.0, 1.0])
MASS_UPPER = np.array([0.79, 0.78, 0.77, 0.76, 0.75, 0.64, 0.63, 0.62, 0.61, 0.51, 0.59])
MASS_LOWER = np.array([0.99, 0.98, 0.97, 0.96, 0.95, 0.94, 0.93, 0.92, 0.91, 0.91, 0.99])
MASS = np.concatenate([MASS_UPPER, MASS_LOWER])
_POS0 = np.concatenate([UPPER0, LOWER0])

# docs/octopus.md Sec. 2: constants of the 2009 release
MU_T = 0.4            # tangential drag
MU_P = 1.0            # perpendicular drag
PRESSURE = 10.0
GRAVITY = 0.01
SURFACE = 3.3
MUSCLE_ACTIVE = 0.17
MUSCLE_PASSIVE = 0.04
MUSCLE_MIN_LENGTH = 0.1
MUSCLE_DAMPING = -1.0
TORQUE_COEF = 0.025
TARGET = (-0.4, 3.2)
H = 0.2               # RK4 step
N_SUBSTEPS = 25       # "t = 0; while t < 5: step; t += 0.2" runs 25 times

# docs/octopus.md Sec. 1: base pair
CENTRE = (0.5 * (UPPER0[0] + LOWER0[0]))                      # (0, 0.5)
RADIUS = 0.5 * float(np.hypot(*(UPPER0[0] - LOWER0[0])))      # 0.5
INERTIA = RADIUS * RADIUS * (MASS_UPPER[0] + MASS_LOWER[0])   # 0.445
THETA0 = math.atan2(UPPER0[0, 1] - CENTRE[1], UPPER0[0, 0] - CENTRE[0])  # pi / 2


def _muscles():
    """The 30 muscles: endpoints (p1, p2), rest length, (active, passive, damping) gains, action index."""
    p1, p2, rest, gains, act = [], [], [], [], []
    for k in range(N_COMP):
        width = float(np.hypot(*(UPPER0[k + 1] - LOWER0[k + 1])))
        # dorsal upper_k - upper_{k+1}, transverse upper_{k+1} - lower_{k+1}, ventral lower_{k+1} - lower_k
        for a_idx, (i, j) in zip((2 + 3 * k, 3 + 3 * k, 4 + 3 * k),
                                 ((k, k + 1), (k + 1, N_PAIRS + k + 1), (N_PAIRS + k + 1, N_PAIRS + k))):
            length = float(np.hypot(*(_POS0[j] - _POS0[i])))
            scale = length if a_idx == 3 + 3 * k else 0.5 * width * width / length
            p1.append(i)
            p2.append(j)
            rest.append(length)
            gains.append((MUSCLE_ACTIVE * scale, MUSCLE_PASSIVE * scale, MUSCLE_DAMPING * scale))
            act.append(a_idx)
    return (np.array(p1, np.int64), np.array(p2, np.int64), np.array(rest), np.array(gains),
            np.array(act, np.int64))


MUSCLE_P1, MUSCLE_P2, MUSCLE_REST, MUSCLE_GAINS, MUSCLE_ACTION = _muscles()
# corners of compartment k in the cyclic order d -> dt -> tv -> v
COMP_CORNERS = np.array([(k, k + 1, N_PAIRS + k + 1, N_PAIRS + k) for k in range(N_COMP)], np.int64)


def signed_area(px, py):
    """A = 1/2 (tv - d) x (dt - v) for corners in the order d, dt, tv, v (docs/octopus.md Sec. 2, pressure)."""
    ax, ay = px[2] - px[0], py[2] - py[0]
    bx, by = px[1] - px[3], py[1] - py[3]
    return 0.5 * (ax * by - ay * bx)


REST_AREA = np.array([signed_area(_POS0[c, 0], _POS0[c, 1]) for c in COMP_CORNERS])   # all +1


def initial_state() -> np.ndarray:
    """The reset pose (docs/octopus.md Sec. 1): rest geometry, zero velocities, theta = pi / 2."""
    s = np.zeros(STATE_DIM)
    s[0] = THETA0
    for i in range(1, N_PAIRS):
        s[2 + 4 * (i - 1):4 + 4 * (i - 1)] = UPPER0[i]
        s[42 + 4 * (i - 1):44 + 4 * (i - 1)] = LOWER0[i]
    return s


def nodes_from_state(s):
    """Positions and velocities (22, 2) of all nodes, the base pair from (theta, omega)."""
    s = np.asarray(s, float)
    pos = np.empty((N_NODES, 2))
    vel = np.empty((N_NODES, 2))
    e = RADIUS * np.array([math.cos(s[0]), math.sin(s[0])])
    pos[0] = CENTRE + e
    pos[N_PAIRS] = CENTRE - e
    vel[0] = s[1] * np.array([-e[1], e[0]])
    vel[N_PAIRS] = -vel[0]
    up = s[2:42].reshape(10, 4)
    lo = s[42:82].reshape(10, 4)
    pos[1:N_PAIRS], vel[1:N_PAIRS] = up[:, :2], up[:, 2:]
    pos[N_PAIRS + 1:], vel[N_PAIRS + 1:] = lo[:, :2], lo[:, 2:]
    return pos, vel


def _rot_cw(v):
    """rot^-(x, y) = (y, -x)."""
    return np.stack([v[..., 1], -v[..., 0]], axis=-1)


def node_forces_reference(s, action):
    """Net force (22, 2) on every node and the torque on the base (docs/octopus.md Sec. 2), plain numpy."""
    action = np.asarray(action, float)
    pos, vel = nodes_from_state(s)
    force = np.zeros((N_NODES, 2))
    # 1. gravity and buoyancy: weightless under water
    force[:, 1] -= GRAVITY * MASS
    force[pos[:, 1] < SURFACE, 1] += GRAVITY * MASS[pos[:, 1] < SURFACE]
    # 2. pressure: p (rot^- e_in + rot^- e_out) on every corner of every compartment
    for corners, rest in zip(COMP_CORNERS, REST_AREA):
        q = pos[corners]
        area = signed_area(q[:, 0], q[:, 1])
        d_area = abs(area) - abs(rest)
        p = np.sign(area) * np.sign(d_area) * math.sqrt(PRESSURE * abs(d_area))
        e_out = np.roll(q, -1, axis=0) - q
        e_in = q - np.roll(q, 1, axis=0)
        force[corners] += p * _rot_cw(e_in) + p * _rot_cw(e_out)
    # 3. muscles: contractile spring with passive tone and damping
    a_m = np.clip(action[MUSCLE_ACTION], 0.0, 1.0)
    for m in range(MUSCLE_P1.size):
        i, j = MUSCLE_P1[m], MUSCLE_P2[m]
        delta = pos[j] - pos[i]
        length = math.hypot(*delta)
        u = delta / length
        c_a, c_p, c_d = MUSCLE_GAINS[m]
        ratio = length / MUSCLE_REST[m]
        f = (c_a * a_m[m] + c_p) * (ratio - MUSCLE_MIN_LENGTH) if ratio > MUSCLE_MIN_LENGTH else 0.0
        f += c_d * float((vel[i] - vel[j]) @ u)
        force[i] += f * u
        force[j] -= f * u
    # 4. quadratic anisotropic drag on the non-base nodes, axis along their own side
    for side in (0, N_PAIRS):
        for i in range(1, N_PAIRS):
            n = side + i
            t = pos[n] - pos[n - 1]
            norm = math.hypot(*t)
            t = t / norm if norm > 0 else t
            vt_s = float(vel[n] @ t)
            v_t = vt_s * t
            v_n = vel[n] - v_t
            force[n] += -MU_T * abs(vt_s) * v_t - MU_P * math.hypot(*v_n) * v_n
    # 5. base rotation: torque command plus the moments of the base pair's forces
    torque = TORQUE_COEF * (action[0] - action[1])
    for n in (0, N_PAIRS):
        arm = pos[n] - CENTRE
        torque += arm[0] * force[n, 1] - arm[1] * force[n, 0]
    return force, torque


def derivative_reference(s, action) -> np.ndarray:
    """ds/dt of the 82-dim state under the 32-dim action (docs/octopus.md Secs. 2-3), plain numpy."""
    force, torque = node_forces_reference(s, action)
    _, vel = nodes_from_state(s)
    # 6. free nodes
    ds = np.empty(STATE_DIM)
    ds[0] = s[1]
    ds[1] = torque / INERTIA
    acc = force / MASS[:, None]
    for side, off in ((0, 2), (N_PAIRS, 42)):
        blk = ds[off:off + 40].reshape(10, 4)
        blk[:, :2] = vel[side + 1:side + N_PAIRS]
        blk[:, 2:] = acc[side + 1:side + N_PAIRS]
    return ds


def contains_target(s) -> bool:
    """Whether the target lies inside any compartment (docs/octopus.md Sec. 6: non-zero winding, float32 vertices)."""
    pos, _ = nodes_from_state(s)
    return bool(_touch(pos[:, 0].copy(), pos[:, 1].copy()))


# ----------------------------------------------------------------------------------
# compiled path


@jit
def _nodes(s, px, py, vx, vy):
    e_x = RADIUS * math.cos(s[0])
    e_y = RADIUS * math.sin(s[0])
    px[0] = CENTRE[0] + e_x
    py[0] = CENTRE[1] + e_y
    px[N_PAIRS] = CENTRE[0] - e_x
    py[N_PAIRS] = CENTRE[1] - e_y
    vx[0] = s[1] * -e_y
    vy[0] = s[1] * e_x
    vx[N_PAIRS] = -vx[0]
    vy[N_PAIRS] = -vy[0]
    for i in range(1, N_PAIRS):
        o = 2 + 4 * (i - 1)
        px[i], py[i], vx[i], vy[i] = s[o], s[o + 1], s[o + 2], s[o + 3]
        o = 42 + 4 * (i - 1)
        n = N_PAIRS + i
        px[n], py[n], vx[n], vy[n] = s[o], s[o + 1], s[o + 2], s[o + 3]


@jit
def _derivative(s, action_m, torque_cmd, mass, corners, rest_area, m1, m2, m_rest, gains,
                px, py, vx, vy, fx, fy, out):
    """out = ds/dt (the same law as :func:`derivative_reference`); action_m: clamped muscle activations."""
    _nodes(s, px, py, vx, vy)
    for n in range(N_NODES):
        fx[n] = 0.0
        fy[n] = -GRAVITY * mass[n]
        if py[n] < SURFACE:
            fy[n] += GRAVITY * mass[n]
    for k in range(N_COMP):
        c0, c1, c2, c3 = corners[k, 0], corners[k, 1], corners[k, 2], corners[k, 3]
        area = 0.5 * ((px[c2] - px[c0]) * (py[c1] - py[c3]) - (py[c2] - py[c0]) * (px[c1] - px[c3]))
        d_area = abs(area) - abs(rest_area[k])
        p = math.sqrt(PRESSURE * abs(d_area))
        if (area < 0.0) != (d_area < 0.0):
            p = -p
        if area == 0.0 or d_area == 0.0:
            p = 0.0
        for c in range(4):
            n = corners[k, c]
            prv = corners[k, (c + 3) % 4]
            nxt = corners[k, (c + 1) % 4]
            ein_x, ein_y = px[n] - px[prv], py[n] - py[prv]
            eout_x, eout_y = px[nxt] - px[n], py[nxt] - py[n]
            fx[n] += p * ein_y + p * eout_y
            fy[n] += -p * ein_x + -p * eout_x
    for m in range(m1.size):
        i, j = m1[m], m2[m]
        dx, dy = px[j] - px[i], py[j] - py[i]
        length = math.sqrt(dx * dx + dy * dy)
        ux, uy = dx / length, dy / length
        ratio = length / m_rest[m]
        f = 0.0
        if ratio > MUSCLE_MIN_LENGTH:
            f = (gains[m, 0] * action_m[m] + gains[m, 1]) * (ratio - MUSCLE_MIN_LENGTH)
        f += gains[m, 2] * ((vx[i] - vx[j]) * ux + (vy[i] - vy[j]) * uy)
        fx[i] += f * ux
        fy[i] += f * uy
        fx[j] -= f * ux
        fy[j] -= f * uy
    for side in (0, N_PAIRS):
        for i in range(1, N_PAIRS):
            n = side + i
            tx, ty = px[n] - px[n - 1], py[n] - py[n - 1]
            norm = math.sqrt(tx * tx + ty * ty)
            if norm > 0.0:
                tx, ty = tx / norm, ty / norm
            vts = vx[n] * tx + vy[n] * ty
            vtx, vty = vts * tx, vts * ty
            vnx, vny = vx[n] - vtx, vy[n] - vty
            vn = math.sqrt(vnx * vnx + vny * vny)
            fx[n] += -MU_T * abs(vts) * vtx - MU_P * vn * vnx
            fy[n] += -MU_T * abs(vts) * vty - MU_P * vn * vny
    torque = torque_cmd
    for n in (0, N_PAIRS):
        torque += (px[n] - CENTRE[0]) * fy[n] - (py[n] - CENTRE[1]) * fx[n]
    out[0] = s[1]
    out[1] = torque / INERTIA
    for i in range(1, N_PAIRS):
        for side, off in ((0, 2), (N_PAIRS, 42)):
            n = side + i
            o = off + 4 * (i - 1)
            out[o] = vx[n]
            out[o + 1] = vy[n]
            out[o + 2] = fx[n] / mass[n]
            out[o + 3] = fy[n] / mass[n]


@jit
def _integrate(s, action, n_sub, h, mass, corners, rest_area, m1, m2, m_rest, gains, m_act):
    """n_sub classic RK4 steps of size h from s (in place), actions held constant."""
    action_m = np.empty(m1.size)
    for m in range(m1.size):
        action_m[m] = min(max(action[m_act[m]], 0.0), 1.0)
    torque_cmd = TORQUE_COEF * (action[0] - action[1])
    px, py = np.empty(N_NODES), np.empty(N_NODES)
    vx, vy = np.empty(N_NODES), np.empty(N_NODES)
    fx, fy = np.empty(N_NODES), np.empty(N_NODES)
    k1, k2, k3, k4 = np.empty(STATE_DIM), np.empty(STATE_DIM), np.empty(STATE_DIM), np.empty(STATE_DIM)
    tmp = np.empty(STATE_DIM)
    for _ in range(n_sub):
        _derivative(s, action_m, torque_cmd, mass, corners, rest_area, m1, m2, m_rest, gains,
                    px, py, vx, vy, fx, fy, k1)
        for q in range(STATE_DIM):
            tmp[q] = s[q] + h / 2.0 * k1[q]
        _derivative(tmp, action_m, torque_cmd, mass, corners, rest_area, m1, m2, m_rest, gains,
                    px, py, vx, vy, fx, fy, k2)
        for q in range(STATE_DIM):
            tmp[q] = s[q] + h / 2.0 * k2[q]
        _derivative(tmp, action_m, torque_cmd, mass, corners, rest_area, m1, m2, m_rest, gains,
                    px, py, vx, vy, fx, fy, k3)
        for q in range(STATE_DIM):
            tmp[q] = s[q] + h * k3[q]
        _derivative(tmp, action_m, torque_cmd, mass, corners, rest_area, m1, m2, m_rest, gains,
                    px, py, vx, vy, fx, fy, k4)
        for q in range(STATE_DIM):
            s[q] = s[q] + h / 6.0 * (k1[q] + 2.0 * k2[q] + 2.0 * k3[q] + k4[q])


def integrate(s, action, n_sub: int = N_SUBSTEPS, h: float = H) -> np.ndarray:
    """The state after n_sub RK4 steps (one RL step by default); s is not modified."""
    out = np.array(s, dtype=float)
    _integrate(out, np.asarray(action, dtype=float), n_sub, h, MASS, COMP_CORNERS, REST_AREA,
               MUSCLE_P1, MUSCLE_P2, MUSCLE_REST, MUSCLE_GAINS, MUSCLE_ACTION)
    return out


def derivative(s, action) -> np.ndarray:
    """ds/dt by the compiled kernel (for tests against :func:`derivative_reference`)."""
    s = np.asarray(s, dtype=float)
    action = np.asarray(action, dtype=float)
    action_m = np.clip(action[MUSCLE_ACTION], 0.0, 1.0)
    buf = [np.empty(N_NODES) for _ in range(6)]
    out = np.empty(STATE_DIM)
    _derivative(s, action_m, TORQUE_COEF * (action[0] - action[1]), MASS, COMP_CORNERS, REST_AREA,
                MUSCLE_P1, MUSCLE_P2, MUSCLE_REST, MUSCLE_GAINS, *buf, out)  # type: ignore[call-arg]
    return out


@jit
def _touch(px, py):
    """Target inside any compartment: non-zero winding number with float32 vertices."""
    tx, ty = np.float32(TARGET[0]), np.float32(TARGET[1])
    for k in range(N_COMP):
        ids = (k, k + 1, N_PAIRS + k + 1, N_PAIRS + k)
        wn = 0
        for c in range(4):
            a, b = ids[c], ids[(c + 1) % 4]
            ax, ay = np.float32(px[a]), np.float32(py[a])
            bx, by = np.float32(px[b]), np.float32(py[b])
            cross = (np.float64(bx) - ax) * (np.float64(ty) - ay) - (np.float64(tx) - ax) * (np.float64(by) - ay)
            if ay <= ty:
                if by > ty and cross > 0:
                    wn += 1
            elif by <= ty and cross < 0:
                wn -= 1
        if wn != 0:
            return True
    return False
