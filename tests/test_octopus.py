"""The octopus arm (issue 5): the original's trace, the force law against its plain
reference, Newton's third law, long-run stability, the task, heuristic and features."""

from __future__ import annotations

import dataclasses
import math
import pathlib

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ktdfb  # noqa: F401  (registers the ids)
from ktdfb.domains.envs import _octopus_model as om
from ktdfb.domains.envs.octopus import DISCRETE_ACTIONS, OctopusArmEnv, octopus_heuristic, octopus_inputs
from ktdfb.domains.presets import PRESETS

TRACE = pathlib.Path(__file__).parent / "data" / "octopus_trace_action1_12steps.txt"
# the original's trace is matched to 1e-9 for this many steps; later steps diverge by
# the model's amplification of rounding order (docs/environments.md, "Octopus arm")
TRACE_STEPS_MATCHED = 7
AREA_BAND = (0.95, 1.05)   # documented band of compartment area / rest area


def _random_states(n, seed):
    """States visited under random discrete actions (a spread of poses and speeds)."""
    rng = np.random.default_rng(seed)
    s = om.initial_state()
    out = []
    for _ in range(n):
        for _ in range(int(rng.integers(1, 30))):
            s = om.integrate(s, DISCRETE_ACTIONS[rng.integers(8)])
        out.append(s.copy())
    return out


def test_check_env_discrete_and_continuous():
    env = gym.make("ktdfb/OctopusArm-v0")
    assert env.spec.max_episode_steps is None
    assert env.action_space == gym.spaces.Discrete(8) and env.observation_space.shape == (82,)
    check_env(env.unwrapped, skip_render_check=True)
    cont = OctopusArmEnv(continuous=True)
    assert cont.action_space.shape == (32,)
    check_env(cont, skip_render_check=True)


def test_reset_pose_is_the_spec_geometry():
    obs, info = OctopusArmEnv().reset(seed=3)
    assert obs[0] == math.pi / 2 and obs[1] == 0.0 and not info["touched"]
    up, lo = obs[2:42].reshape(10, 4), obs[42:82].reshape(10, 4)
    assert np.array_equal(up[:, :2], om.UPPER0[1:]) and np.array_equal(lo[:, :2], om.LOWER0[1:])
    assert not up[:, 2:].any() and not lo[:, 2:].any()
    assert np.array_equal(om.REST_AREA, np.ones(10))
    assert om.INERTIA == pytest.approx(0.445) and om.MASS.sum() == pytest.approx(17.9)


def test_trace_of_the_original_simulator():
    trace = np.loadtxt(TRACE)
    assert trace.shape == (12, 82)
    env = OctopusArmEnv()
    env.reset()
    for t in range(TRACE_STEPS_MATCHED):
        obs, r, term, trunc, _ = env.step(1)
        assert np.abs(obs - trace[t]).max() <= 1e-9, f"step {t + 1}"
        assert r == -1.03125 and not term and not trunc


def test_compiled_force_law_equals_the_numpy_reference():
    rng = np.random.default_rng(1)
    for s in _random_states(15, seed=2):
        a = rng.uniform(-0.5, 1.5, size=32)   # out-of-range muscles are clamped, torque is not
        ref = om.derivative_reference(s, a)
        assert np.allclose(om.derivative(s, a), ref, rtol=1e-12, atol=1e-14)


def test_internal_forces_obey_newtons_third_law():
    # at zero velocity under water (no drag, damping or weight) pressure and muscles
    # only exchange forces: they sum to zero over all 22 nodes, base pair included
    rng = np.random.default_rng(4)
    for s in _random_states(8, seed=5):
        s = s.copy()
        s[1] = 0.0
        s[4:42:4] = s[5:42:4] = s[44:82:4] = s[45:82:4] = 0.0
        pos, _ = om.nodes_from_state(s)
        if pos[:, 1].max() >= om.SURFACE:
            continue
        force, _ = om.node_forces_reference(s, rng.uniform(0, 1, size=32))
        assert np.abs(force.sum(axis=0)).max() <= 1e-12 * np.abs(force).max()


def test_pressure_pushes_towards_the_rest_area():
    # inflate compartment 9 (the tip): the pressure on its free corners points inward
    s = om.initial_state()
    s[38:40] += (0.3, 0.3)       # upper tip node outward
    s[78:80] += (0.3, -0.3)      # lower tip node outward
    force, _ = om.node_forces_reference(s, np.zeros(32))
    centre = 0.5 * (s[38:40] + s[78:80]) - (0.5, 0.0)
    for n, xy in ((10, s[38:40]), (21, s[78:80])):
        assert force[n] @ (centre - xy) > 0


@pytest.mark.parametrize("n", [20_000, pytest.param(100_000, marks=pytest.mark.slow)])
def test_random_steps_stay_finite_and_bounded(n):
    rng = np.random.default_rng(0)
    actions = rng.integers(8, size=n)
    env = OctopusArmEnv()
    s, _ = env.reset()
    worst_v = worst_r = 0.0
    touches = 0
    for t, a in enumerate(actions):
        s, _, term, trunc, _ = env.step(int(a))
        assert not trunc
        if term:                             # rare: random actions seldom touch
            touches += 1
            s, _ = env.reset()
        if t % 100 == 0:
            assert np.isfinite(s).all()
            worst_v = max(worst_v, np.abs(s[4:42:4]).max(), np.abs(s[5:42:4]).max(),
                          np.abs(s[44:82:4]).max(), np.abs(s[45:82:4]).max())
            worst_r = max(worst_r, np.hypot(s[2:42:4] - om.CENTRE[0], s[3:42:4] - om.CENTRE[1]).max())
            areas = env.compartment_areas()
            assert AREA_BAND[0] <= areas.min() and areas.max() <= AREA_BAND[1]
    assert np.isfinite(s).all() and worst_v < 1.0 and worst_r < 15.0
    assert touches < 20


@pytest.mark.parametrize("action", range(8))
def test_areas_stay_in_the_documented_band_under_each_constant_action(action):
    env = OctopusArmEnv()
    env.reset()
    lo, hi = np.inf, -np.inf
    for _ in range(1500):
        _, _, term, _, _ = env.step(action)
        areas = env.compartment_areas()
        lo, hi = min(lo, areas.min()), max(hi, areas.max())
        if term:
            break
    assert AREA_BAND[0] <= lo and hi <= AREA_BAND[1], (lo, hi)


def test_heuristic_touches_the_target_and_the_task_rewards():
    env = OctopusArmEnv()
    obs, _ = env.reset()
    for n in range(1, 1501):  # noqa: B007 (n, the steps taken, is read after the loop)
        a = octopus_heuristic(obs)
        obs, r, term, trunc, info = env.step(a)
        if term:
            break
        assert r == (-1.03125 if a < 2 else -1.15625)
    assert term and info["touched"] and n == 48      # steps to touch, as documented
    assert r == (19.96875 if a < 2 else 19.84375)
    assert om.contains_target(obs)
    # after the end: same observation, reward 0, terminal
    obs2, r2, term2, _, _ = env.step(0)
    assert np.array_equal(obs2, obs) and r2 == 0.0 and term2


def test_continuous_actions_time_limit_and_errors():
    env = OctopusArmEnv(continuous=True, max_steps=3)
    env.reset()
    a = np.zeros(32)
    a[0] = 2.0                   # torque is not clamped: twice action 0's turn
    outs = [env.step(a) for _ in range(3)]
    assert outs[0][1] == pytest.approx(-1.0 - 2.0 / 32)
    assert [o[3] for o in outs] == [False, False, True] and not any(o[2] for o in outs)
    d = OctopusArmEnv()
    d.reset()
    once = d.step(0)[0]
    assert outs[0][0][0] - math.pi / 2 > 1.5 * (once[0] - math.pi / 2) > 0
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(5))
    with pytest.raises(ValueError, match="Discrete"):
        d.step(8)
    for bad in (0, 2.5, True):
        with pytest.raises(ValueError, match="max_steps"):
            OctopusArmEnv(max_steps=bad)
    with pytest.raises(RuntimeError, match="reset"):
        OctopusArmEnv().step(0)
    for bad in (0, 2.5, True):
        with pytest.raises(ValueError, match="substeps"):
            OctopusArmEnv(substeps=bad)


def test_substeps_hold_the_action_for_that_many_rk4_steps():
    short, default = OctopusArmEnv(substeps=5), OctopusArmEnv()
    s0, _ = short.reset()
    default.reset()
    a = DISCRETE_ACTIONS[3]
    s1 = short.step(3)[0]
    assert np.array_equal(s1, om.integrate(s0, a, 5))
    assert np.array_equal(default.step(3)[0], om.integrate(s0, a))             # 25, the 2009 task
    for _ in range(4):
        s1 = short.step(3)[0]
    assert np.array_equal(s1, default.state)          # 5 short steps are one default step, bit for bit


def test_state_is_settable_and_angle_wraps_at_the_next_step():
    env = OctopusArmEnv()
    env.reset()
    s = om.initial_state()
    s[0] += 2 * math.pi                      # the same pose, one turn on
    env.unwrapped.state = s
    wrapped = env.step(3)[0]
    env.reset()
    plain = env.step(3)[0]
    assert np.allclose(wrapped, plain, atol=1e-12)


def test_render_shows_arm_target_and_water():
    env = OctopusArmEnv(render_mode="rgb_array")
    env.reset()
    img = env.render()
    assert img.shape == (360, 480, 3) and img.dtype == np.uint8
    colours = {tuple(c) for c in img.reshape(-1, 3)[::7]}
    assert (220, 30, 30) in colours and (30, 90, 200) in colours and (150, 60, 40) in colours


def test_the_presets_set_the_agents_refit_schedule_and_overrides_win():
    from ktdfb.runs.session import Session, SessionConfig

    assert {name: p.agent.bqlps_refit_labels for name, p in PRESETS.items()} == \
        {"pendulum": 0, "mountain-car": 0, "acrobot": 0, "octopus": 500}
    assert Session(SessionConfig("octopus", "bql-ps")).agent.config.bqlps_refit_labels == 500
    assert Session(SessionConfig("acrobot", "bql-ps")).agent.config.bqlps_refit_labels == 0
    sess = Session(SessionConfig("octopus", "bql-ps"), agent_overrides={"bqlps_refit_labels": 0, "gamma": 0.9})
    assert (sess.agent.config.bqlps_refit_labels, sess.agent.config.gamma) == (0, 0.9)


def test_the_octopus_preset_sets_a_coarser_lazy_grid_and_an_override_wins():
    from ktdfb.agents import AgentConfig
    from ktdfb.runs.session import Session, SessionConfig

    assert {name: p.agent.grid_prune for name, p in PRESETS.items()} == \
        {"pendulum": AgentConfig.grid_prune, "mountain-car": AgentConfig.grid_prune, "acrobot": AgentConfig.grid_prune,
         "octopus": 1e-9}
    assert AgentConfig.grid_prune == 1e-30
    # AgentConfig is every agent's: a KTD session shows what the unknown-accuracy agent gets
    assert Session(SessionConfig("octopus", "ktd")).agent.config.grid_prune == 1e-9
    assert Session(SessionConfig("acrobot", "ktd")).agent.config.grid_prune == 1e-30
    assert Session(SessionConfig("octopus", "ktd"), agent_overrides={"grid_prune": 0.0}).agent.config.grid_prune == 0.0


def test_features_332_per_action_normalised_and_periodic():
    p = PRESETS["octopus"]
    f = p.features()
    assert (f.n_features, f.dim, f.n_actions) == (332, 2656, 8)
    assert (p.agent.prior_mean, p.agent.prior_var, p.agent.sigma_r, p.episode_limit) == (-20.0, 1.0, math.sqrt(10.0), 1500)
    obs = _random_states(1, seed=7)[0]
    psi = f.state_features(obs)
    assert psi.shape == (332,) and psi.sum() == pytest.approx(1.0) and (psi > 0).all()
    turned = obs.copy()
    turned[0] += 2 * math.pi
    assert np.allclose(f.state_features(turned), psi)
    x = octopus_inputs(obs)
    tip = 0.5 * (obs[38:40] + obs[78:80])
    assert x[-1] == pytest.approx(math.hypot(tip[0] + 0.4, tip[1] - 3.2))
    Phi = f(obs)
    assert np.array_equal(Phi[3, 3 * 332:4 * 332], psi) and np.count_nonzero(Phi) == 8 * 332


def test_runner_restarts_an_episode_at_the_limit_as_a_failure(monkeypatch):
    from ktdfb.experiments import runner

    short = dataclasses.replace(PRESETS["octopus"], episode_limit=10)
    monkeypatch.setitem(PRESETS, "octopus", short)      # the registry the runner resolves domains in
    rec = runner.run_trial(runner.TrialConfig.of("octopus", "ktd", seed=0, steps=25))
    assert rec["restarts"] == [10, 20] and rec["finished"] == 0 and rec["episode_ends"] == []

