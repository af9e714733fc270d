"""The domains, features and simulated trainer against their sources."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.classic_control import AcrobotEnv as GymAcrobot
from gymnasium.envs.classic_control import MountainCarEnv as GymMountainCar
from gymnasium.utils.env_checker import check_env
from scipy.integrate import solve_ivp

import ktdfb  # noqa: F401  (registers the ids)
from ktdfb.domains.envs import AcrobotEnv, InvertedPendulumEnv, MountainCarEnv, pendulum_heuristic
from ktdfb.domains.envs.pendulum import pendulum_derivative
from ktdfb.agents.features import ActionBlockedRBF
from ktdfb.domains.presets import PRESETS
from ktdfb.domains.trainers import SimulatedTrainer

IDS = ["ktdfb/InvertedPendulum-v0", "ktdfb/MountainCar-v0", "ktdfb/Acrobot-v0"]


@pytest.mark.parametrize("env_id", IDS)
def test_check_env_and_registration(env_id):
    env = gym.make(env_id)
    assert env.spec.max_episode_steps is None
    check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("env_id", IDS)
def test_seeded_rollouts_are_identical(env_id):
    def rollout():
        env = gym.make(env_id)
        obs, _ = env.reset(seed=123)
        out = [obs]
        rng = np.random.default_rng(0)
        for _ in range(200):
            obs, r, term, trunc, _ = env.step(int(rng.integers(3)))
            out.append(np.append(obs, [r, term]))
            if term:
                obs, _ = env.reset()
                out.append(obs)
        return out

    a, b = rollout(), rollout()
    assert all(np.array_equal(x, y) for x, y in zip(a, b))


@pytest.mark.parametrize("env_id", IDS)
def test_render_gives_a_picture(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(2)
    img = env.render()
    assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8
    assert len(np.unique(img.reshape(-1, 3), axis=0)) >= 3  # background plus drawn parts


def test_mountain_car_equals_gymnasium():
    ours, ref = MountainCarEnv(), GymMountainCar()
    ours.reset(seed=0)
    ref.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(2000):
        s = np.array([rng.uniform(-1.2, 0.6), rng.uniform(-0.07, 0.07)])
        a = int(rng.integers(3))
        ours.state = s.copy()
        ref.state = tuple(s)
        o, r, t, _, _ = ours.step(a)
        _, r2, t2, _, _ = ref.step(a)
        assert np.abs(o - np.array(ref.state, dtype=float)).max() <= 1e-12
        assert r == r2 and t == t2


def test_acrobot_rk4_equals_gymnasium():
    ours, ref = AcrobotEnv(integrator="rk4"), GymAcrobot()
    ours.reset(seed=0)
    ref.reset(seed=0)
    rng = np.random.default_rng(2)
    for _ in range(1000):
        s = rng.uniform([-np.pi, -np.pi, -4 * np.pi, -9 * np.pi], [np.pi, np.pi, 4 * np.pi, 9 * np.pi])
        a = int(rng.integers(3))
        ours.state = s.copy()
        ref.state = s.copy()
        o, r, t, _, _ = ours.step(a)
        _, r2, t2, _, _ = ref.step(a)
        assert np.abs(o - ref.state).max() <= 1e-12
        assert r == r2 and t == t2


def test_acrobot_euler_is_the_books_four_steps():
    env = AcrobotEnv(integrator="euler", start="rest")
    s0, _ = env.reset(seed=0)
    assert np.array_equal(s0, np.zeros(4))
    from ktdfb.domains.envs.acrobot import _dsdt

    s = np.array([0.3, -0.2, 0.5, -1.0])
    env.state = s.copy()
    o, *_ = env.step(2)
    want = s.copy()
    for _ in range(4):
        want = want + 0.05 * _dsdt(want, 1.0)
    assert np.abs(o - want).max() < 1e-14


def test_noise_free_pendulum_step_matches_tight_ode_solution():
    env = InvertedPendulumEnv(noise=0.0)
    env.reset(seed=0)
    rng = np.random.default_rng(3)
    for _ in range(50):
        s = rng.uniform([-1.2, -3.0], [1.2, 3.0])
        a = int(rng.integers(3))
        env.state = s.copy()
        o, *_ = env.step(a)
        u = (-50.0, 0.0, 50.0)[a]
        sol = solve_ivp(lambda t, y: pendulum_derivative(y[0], y[1], u), (0, 0.1), s, rtol=1e-12, atol=1e-12)
        assert np.abs(o - sol.y[:, -1]).max() < 1e-7


def test_pendulum_failure_reward_and_noise():
    env = InvertedPendulumEnv()
    env.reset(seed=0)
    env.state = np.array([1.55, 3.0])
    o, r, term, trunc, _ = env.step(1)
    assert term and r == -1.0 and abs(o[0]) > math.pi / 2 and not trunc
    forces = []
    for _ in range(2000):
        env.state = np.array([0.0, 0.0])
        env.step(1)
        forces.append(env.last_force)
    forces = np.array(forces)
    assert forces.min() >= -10 and forces.max() <= 10 and abs(forces.std() - 20 / math.sqrt(12)) < 0.3


def test_pendulum_heuristic_balances_for_thousands_of_steps():
    env = InvertedPendulumEnv()
    obs, _ = env.reset(seed=1)
    failures = 0
    for _ in range(5000):
        obs, r, term, _, _ = env.step(pendulum_heuristic(obs))
        if term:
            failures += 1
            obs, _ = env.reset()
    assert failures <= 2


def test_mountain_car_start_distributions():
    env = MountainCarEnv()
    starts = np.array([env.reset(seed=i)[0] for i in range(2000)])
    assert starts[:, 0].min() >= -1.2 and starts[:, 0].max() < 0.5 and np.abs(starts[:, 1]).max() <= 0.07
    assert starts[:, 0].std() > 0.4
    g = MountainCarEnv(start="gymnasium")
    s = np.array([g.reset(seed=i)[0] for i in range(200)])
    assert s[:, 0].min() >= -0.6 and s[:, 0].max() <= -0.4 and np.all(s[:, 1] == 0)


@pytest.mark.parametrize("cls,kw,match", [
    (InvertedPendulumEnv, dict(noise=-1.0), "noise"),
    (MountainCarEnv, dict(start="2018"), "start"),
    (AcrobotEnv, dict(integrator="rk45"), "integrator"),
    (AcrobotEnv, dict(render_mode="window"), "render_mode"),
])
def test_env_arguments_are_checked(cls, kw, match):
    with pytest.raises(ValueError, match=match):
        cls(**kw)


def test_rbf_features_shape_periodicity_and_presets():
    f = ActionBlockedRBF([-np.pi, -1.0], [np.pi, 1.0], (4, 3), 3, periodic=(True, False))
    Phi = f([np.pi - 1e-9, 0.2])
    assert Phi.shape == (3, 36) and f.dim == 36
    assert np.allclose(f([-np.pi + 1e-9, 0.2]), Phi, atol=1e-6)  # theta = +-pi is one point
    assert np.array_equal(Phi[1, 12:24], Phi[0, :12]) and not Phi[1, :12].any()
    sizes = {k: (p.features().n_features, p.features().dim) for k, p in PRESETS.items()}
    assert sizes == {"pendulum": (25, 75), "mountain-car": (25, 75), "acrobot": (256, 768), "octopus": (332, 2656)}
    with pytest.raises(ValueError, match="high > low"):
        ActionBlockedRBF([0.0], [0.0], 3, 2)
    # the preset's rbf_width (a deviation variant) scales every RBF's width, nothing else
    import dataclasses
    wide = dataclasses.replace(PRESETS["acrobot"], rbf_width=2.0).features()
    base = PRESETS["acrobot"].features()
    assert np.allclose(wide.sigma, 2.0 * base.sigma) and wide.dim == base.dim
    assert np.array_equal(wide.centres, base.centres)


@pytest.mark.parametrize("rho_tp,rho_tn", [(1.0, 1.0), (0.8, 0.6), (0.2, 0.3), (0.5, 0.5)])
def test_trainer_rates_equal_rho(rho_tp, rho_tn):
    policy = lambda s: int(s[0] > 0)  # noqa: E731
    tr = SimulatedTrainer(policy, rho_tp, rho_tn, seed=4)
    rng = np.random.default_rng(5)
    n = 100_000
    states = rng.normal(size=(n, 1))
    actions = rng.integers(2, size=n)
    labels = np.array([tr(s, a) for s, a in zip(states, actions)])
    truth = actions == (states[:, 0] > 0)
    tp = labels[truth].mean()
    tn = (~labels[~truth]).mean()
    for rate, rho, m in ((tp, rho_tp, truth.sum()), (tn, rho_tn, (~truth).sum())):
        se = max(math.sqrt(rho * (1 - rho) / m), 1e-12)
        assert abs(rate - rho) <= 3 * se


def test_trainer_silence_logging_and_checks():
    tr = SimulatedTrainer(lambda s: 0, 0.9, 0.9, silence=0.3, seed=0, log=True)
    out = [tr([0.0], 0) for _ in range(20_000)]
    assert abs(sum(o is None for o in out) / 20_000 - 0.3) < 0.015
    assert len(tr.labels) == 20_000 and tr.labels[5].step == 5 and tr.labels[5].reference_action == 0
    with pytest.raises(ValueError, match="rho_tp"):
        SimulatedTrainer(lambda s: 0, 1.5, 0.9)
    with pytest.raises(ValueError, match="silence"):
        SimulatedTrainer(lambda s: 0, 0.9, 0.9, silence=1.0)


@pytest.mark.slow
def test_reference_quality_over_100_episodes():
    """The documented reference qualities (docs/environments.md), re-measured."""
    from ktdfb.domains.references import evaluate_policy, load_reference

    pend = evaluate_policy(pendulum_heuristic, "pendulum", episodes=100)
    steps = pend["mean_steps"] * 100
    failures = 100 - pend["capped"]
    assert failures / steps * 5000 < 1.0
    assert evaluate_policy(load_reference("mountain-car"), "mountain-car")["mean_steps"] <= 60
    # within 20% of the best linear policy found by cross-entropy search (80.55 steps)
    assert evaluate_policy(load_reference("acrobot"), "acrobot")["mean_steps"] <= 1.2 * 80.55


def test_evaluate_policy_checks_its_counts_and_gives_nan_se_for_one_episode():
    from ktdfb.domains.references import evaluate_policy

    one = evaluate_policy(pendulum_heuristic, "pendulum", episodes=1, cap=50)
    assert one["episodes"] == 1 and np.isnan(one["se"]) and one["mean_steps"] == one["max_steps"]
    two = evaluate_policy(pendulum_heuristic, "pendulum", episodes=2, cap=50)
    assert np.isfinite(two["se"])
    for kw in ({"episodes": 0}, {"cap": 0}, {"episodes": 2.5}, {"episodes": True}):
        with pytest.raises(ValueError, match=next(iter(kw))):
            evaluate_policy(pendulum_heuristic, "pendulum", **kw)
    with pytest.raises(ValueError, match="domain must be one of pendulum, .*got 'cartpole'"):
        evaluate_policy(pendulum_heuristic, "cartpole")


@pytest.mark.filterwarnings("error")
def test_acrobot_policy_search_runs_and_is_seeded():
    from ktdfb.domains.references import LinearStatePolicy, acrobot_policy_features, search_acrobot_policy

    assert acrobot_policy_features(np.zeros(4)).shape == (9,)
    a, ha = search_acrobot_policy(iterations=1, population=4, elite=2, episodes=1, seed=3, progress=False)
    b, hb = search_acrobot_policy(iterations=1, population=4, elite=2, episodes=1, seed=3, progress=False)
    assert isinstance(a, LinearStatePolicy) and np.array_equal(a.W, b.W) and ha == hb
    assert a(np.zeros(4)) in (0, 1, 2)
    for kw, match in (({"iterations": 0}, "iterations"), ({"population": 0}, "population"),
                      ({"population": 2, "elite": 3}, "elite must be at most population = 2"),
                      ({"episodes": -1}, "episodes")):
        with pytest.raises(ValueError, match=match):
            search_acrobot_policy(progress=False, **kw)
