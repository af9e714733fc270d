"""KTD, the feedback update and the agents against exact oracles."""

import math

import numpy as np
import pytest

from ktdfb.maths import posterior as _posterior
from ktdfb.agents import kalman as ag
from ktdfb.maths.feedback import difference_matrix, feedback_update
from ktdfb.maths.ktd import ProcessNoise, ktd_update


class TableFeatures:
    """Action-blocked one-hot-ish features of a small continuous state (for tests)."""

    def __init__(self, n_actions=3, n_features=2, seed=0):
        self.n_actions = n_actions
        self.n_features = n_features
        self.dim = n_actions * n_features
        self.W = np.random.default_rng(seed).normal(size=(n_features, 2))

    def __call__(self, s):
        psi = np.tanh(self.W @ np.asarray(s, float)) + 0.5
        Phi = np.zeros((self.n_actions, self.dim))
        for a in range(self.n_actions):
            Phi[a, a * self.n_features:(a + 1) * self.n_features] = psi
        return Phi


def _rand_post(d, rng):
    G = rng.normal(size=(d, d))
    return rng.normal(size=d) * 0.5, G @ G.T / d + 0.2 * np.eye(d)


# ------------------------------------------------------------------------------ KTD
def test_ktd_without_process_noise_is_batch_bayesian_linear_regression():
    rng = np.random.default_rng(0)
    d, T, sigma_r = 5, 40, 0.5
    mu0, S0 = _rand_post(d, rng)
    H = rng.normal(size=(T, d))
    r = rng.normal(size=T)
    mu, S = mu0, S0
    for t in range(T):
        mu, S = ktd_update(mu, S, H[t], r[t], sigma_r)
    P0 = np.linalg.inv(S0)
    S_ref = np.linalg.inv(P0 + H.T @ H / sigma_r**2)
    mu_ref = S_ref @ (P0 @ mu0 + H.T @ r / sigma_r**2)
    assert np.abs(mu - mu_ref).max() < 1e-10
    assert np.abs(S - S_ref).max() < 1e-10


def test_process_noise_options():
    rng = np.random.default_rng(1)
    mu, S = _rand_post(4, rng)
    h = rng.normal(size=4)
    m1, S1 = ktd_update(mu, S, h, 0.3, 0.5, Sigma_w=0.1)
    m2, S2 = ktd_update(mu, S + 0.1 * np.eye(4), h, 0.3, 0.5)
    assert np.allclose(m1, m2, atol=1e-14) and np.allclose(S1, S2, atol=1e-14)
    m3, S3 = ktd_update(mu, S, h, 0.3, 0.5, Sigma_w=ProcessNoise("forgetting", 0.05))
    m4, S4 = ktd_update(mu, 1.05 * S, h, 0.3, 0.5)
    assert np.allclose(m3, m4, atol=1e-14) and np.allclose(S3, S4, atol=1e-14)
    with pytest.raises(ValueError, match="ProcessNoise kind"):
        ProcessNoise("drift", 1.0)
    with pytest.raises(ValueError, match="Sigma_w must be"):
        ktd_update(mu, S, h, 0.3, 0.5, Sigma_w="big")


@pytest.mark.parametrize("bad,match", [
    (dict(h=np.ones(3)), "h must have shape"),
    (dict(r=float("nan")), "r must be finite"),
    (dict(sigma_r=0.0), "sigma_r must be"),
    (dict(mu=np.ones((2, 2))), "mu must have shape"),
    (dict(Sigma=np.eye(3)), "Sigma must have shape"),
])
def test_ktd_update_errors(bad, match):
    args = dict(mu=np.zeros(4), Sigma=np.eye(4), h=np.ones(4), r=1.0, sigma_r=0.5)
    args.update(bad)
    with pytest.raises(ValueError, match=match):
        ktd_update(**args)


# ------------------------------------------------------------------------- feedback
def _exact_feedback_mc(mu, Sigma, Phi, a, good, rho_tp, rho_tn, n, seed):
    """Importance sampling from the prior: weights = label likelihood (Eq. 12)."""
    w = np.random.default_rng(seed).multivariate_normal(mu, Sigma, size=n)
    q = w @ Phi.T
    opt = (q[:, [a]] >= q).all(axis=1)
    lik = np.where(opt, rho_tp, 1 - rho_tn) if good else np.where(opt, 1 - rho_tp, rho_tn)
    wt = lik / lik.sum()
    m = wt @ w
    d = w - m
    C = (wt[:, None] * d).T @ d
    se_m = np.sqrt(wt @ (d**2) / n * n) / np.sqrt(n)  # s.d. of the weighted mean (approx.)
    return m, C, np.log(lik.mean()), se_m, w, wt


@pytest.mark.parametrize("M", [3, 4, 6])
@pytest.mark.parametrize("good", [True, False])
@pytest.mark.parametrize("rho", [(1.0, 1.0), (0.8, 0.7), (0.2, 0.3)])
def test_feedback_update_equals_exact_posterior_moments(M, good, rho):
    rng = np.random.default_rng(M * 10 + good)
    nf = 2
    d = M * nf
    mu, Sigma = _rand_post(d, rng)
    Phi = np.zeros((M, d))
    for a in range(M):
        Phi[a, a * nf:(a + 1) * nf] = rng.uniform(0.3, 1.0, size=nf)
    a = 1
    m, C, logZ = feedback_update(mu, Sigma, Phi, a, good, *rho)
    n = 400_000
    m_mc, C_mc, logZ_mc, se_m, w, wt = _exact_feedback_mc(mu, Sigma, Phi, a, good, *rho, n, seed=M)
    ess = 1.0 / np.sum(wt**2)
    sd = np.sqrt(np.diag(C_mc))
    assert np.all(np.abs(m - m_mc) <= 5 * sd / np.sqrt(ess))
    # covariance entries: s.e. of a weighted second moment ~ sd_i sd_j sqrt(2 / ess)
    assert np.all(np.abs(C - C_mc) <= 5 * np.outer(sd, sd) * np.sqrt(2.0 / ess))
    assert abs(logZ - logZ_mc) <= 5 * np.sqrt(np.var(np.where(wt > 0, wt * n, 0)) / n) + 1e-3
    assert np.array_equal(C, C.T) and np.linalg.eigvalsh(C).min() > 0


@pytest.mark.parametrize("k", [4, 7])
def test_complement_by_the_mixture_identity_equals_the_disjoint_decomposition(k):
    # k >= 4 with alpha <= 1/2: the bad-label posterior of y uses the orthant moments
    # and the mixture identity instead of k more QMC problems; compare with the
    # decomposition of tmvn.complement_moments (each side has QMC error ~3e-4)
    from ktdfb.maths import tmvn
    from ktdfb.maths.feedback import feedback_y_posterior

    rng = np.random.default_rng(k)
    for _ in range(3):
        B = rng.normal(size=(k, k))
        S = B @ B.T / k + 0.5 * np.eye(k)
        m = rng.normal(size=k) * 0.5
        alpha = tmvn.upper_orthant_prob(m, S, np.zeros(k))
        assert alpha <= 0.5
        Ey, Cy, logZ = feedback_y_posterior(m, S, False, 1.0, 1.0)
        ref = tmvn.complement_moments(m, S, np.zeros(k))
        assert logZ == pytest.approx(ref.log_prob, abs=1e-3)
        scale = np.sqrt(np.outer(np.diag(S), np.diag(S)))
        assert np.abs(Ey - ref.mean).max() <= 3e-3 * np.sqrt(np.diag(S)).max()
        assert np.abs(Cy - ref.cov).max() <= 3e-3 * scale.max()
        assert np.linalg.eigvalsh(Cy).min() > 0


def _mixture_reference(m, S, good, rho_tp, rho_tn):
    """feedback_y_posterior's (Ey, Cy, log Z) from the public engine at 10x its accuracy."""
    from ktdfb.maths import tmvn
    from ktdfb.maths.feedback import label_weights

    k = m.size
    opts = dict(rng=1, qmc_rtol=3e-5, qmc_max_points=2**17)
    w_in, w_out = label_weights(good, rho_tp, rho_tn)
    on = tmvn.truncated_moments(m, S, np.zeros(k), **opts)
    if w_in >= w_out:
        pieces = [(w_out, m, S), ((w_in - w_out) * np.exp(on.log_prob), on.mean, on.cov)]
    else:
        off = tmvn.complement_moments(m, S, np.zeros(k), **opts)
        pieces = [(w_in * np.exp(on.log_prob), on.mean, on.cov), (w_out * np.exp(off.log_prob), off.mean, off.cov)]
    Z = sum(w for w, _, _ in pieces)
    Ey = sum(w * mp for w, mp, _ in pieces) / Z
    Cy = sum(w * (Cp + np.outer(mp - Ey, mp - Ey)) for w, mp, Cp in pieces) / Z
    return Ey, Cy, np.log(Z)


@pytest.mark.parametrize("k", [4, pytest.param(7, marks=pytest.mark.slow)])   # k = 7: ~2 min in all
@pytest.mark.parametrize("shift", [1.5, 2.5, 6.0])
@pytest.mark.parametrize("good", [True, False])
@pytest.mark.parametrize("agrees", [True, False])
@pytest.mark.parametrize("rho", [(1.0, 1.0), (0.8, 0.7)])
def test_light_sides_keep_the_posterior_accuracy(k, shift, good, agrees, rho):
    # one side of the orthant light: alpha near 1 (shift > 0) or near 0, and the label agreeing
    # with the posterior (good at alpha ~ 1, bad at alpha ~ 0) or not; the feedback moments
    # then come from the light side at a looser tolerance, or, when even its largest possible
    # effect is below the tolerance (shift 6, a label that agrees), from the bound alone;
    # (Ey, Cy, log Z) must stay within the engine's accuracy (s.e. 3e-4 of y's standard
    # deviations; 5 s.e. allowed) of a reference at 10x that accuracy
    import warnings

    from ktdfb.maths.feedback import feedback_y_posterior

    rng = np.random.default_rng(k * 100 + int(10 * shift))
    for _ in range(2):
        B = rng.normal(size=(k, k))
        S = B @ B.T / k + 0.5 * np.eye(k)
        sd = np.sqrt(np.diag(S))
        m = (shift if good == agrees else -shift) * sd * rng.uniform(1.0, 1.5, size=k)
        if shift == 6.0 and not agrees and rho == (1.0, 1.0):
            continue   # a label of probability ~1e-9 against a perfect trainer: beyond the reference
        Ey, Cy, logZ = feedback_y_posterior(m, S, good, *rho)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            Ey_r, Cy_r, logZ_r = _mixture_reference(m, S, good, *rho)
        # 5 s.e. of the default tolerance; a good label on a far-tail orthant (alpha ~ 1e-5)
        # takes the direct QMC run, whose documented accuracy there is 1e-3 (docs/tmvn.md)
        tol = 2e-3 if good and not agrees else 5 * 3e-4
        assert np.abs(Ey - Ey_r).max() <= tol * sd.max()
        assert np.abs(Cy - Cy_r).max() <= tol * np.outer(sd, sd).max()
        assert logZ == pytest.approx(logZ_r, abs=tol)
        if shift == 6.0 and agrees:     # the bound alone: the label leaves y's Gaussian as it was
            assert np.allclose(Ey, m, rtol=1e-13, atol=0) and np.allclose(Cy, S, rtol=0, atol=1e-13 * np.abs(S).max())


def test_tail_factors_bound_the_tail_moments():
    # G and H against the half-space tail, where the conditional moments are known exactly
    from scipy.stats import norm, truncnorm

    from ktdfb.maths.feedback_kernels import tail_factors

    for p in (1e-8, 1e-5, 1e-3, 0.05, 0.25):
        t = norm.isf(p)
        lam = truncnorm.mean(t, np.inf)                     # E[z | z > t]
        t2 = norm.isf(p / 2)
        b2 = truncnorm.moment(2, t2, np.inf)                # E[z^2 | z > t2] = E[z^2 | |z| > t2]
        G, H = tail_factors(p)
        r = p / (1 - p)
        assert G == pytest.approx(r * (1 + 2 * lam / (1 - p)), rel=1e-9)
        assert H == pytest.approx(r * max(lam, 1 + b2 + lam**2 / (1 - p)), rel=1e-9)


def test_uninformative_trainer_leaves_the_posterior_unchanged():
    rng = np.random.default_rng(3)
    mu, Sigma = _rand_post(6, rng)
    Phi = np.kron(np.eye(3), rng.uniform(0.2, 1, size=(1, 2)))
    for good in (True, False):
        m, S, lz = feedback_update(mu, Sigma, Phi, 0, good, 0.5, 0.5)
        assert np.array_equal(m, mu) and np.array_equal(S, Sigma) and lz == math.log(0.5)


def test_adversarial_symmetry():
    rng = np.random.default_rng(4)
    mu, Sigma = _rand_post(8, rng)
    Phi = np.kron(np.eye(4), rng.uniform(0.2, 1, size=(1, 2)))
    for rho_tp, rho_tn in [(0.9, 0.8), (0.3, 0.6), (1.0, 0.2)]:
        for good in (True, False):
            a = feedback_update(mu, Sigma, Phi, 2, good, rho_tp, rho_tn)
            b = feedback_update(mu, Sigma, Phi, 2, not good, 1 - rho_tp, 1 - rho_tn)
            assert np.abs(a[0] - b[0]).max() < 1e-12
            assert np.abs(a[1] - b[1]).max() < 1e-12
            assert abs(a[2] - b[2]) < 1e-12


def test_consistent_good_feedback_with_perfect_trainer_makes_the_action_optimal():
    feats = TableFeatures(3, 2)
    agent = ag.KTDFBAgent(feats, rho_tp=1.0, rho_tn=1.0, seed=0)
    s = np.array([0.3, -0.2])
    p0 = agent.prob_optimal(s)[2]
    for _ in range(40):
        agent.observe(s, 2, 0.0, s, 2, True, feedback=True)
    p = agent.prob_optimal(s)
    assert p0 < 0.5 and p[2] > 0.999 and p[2] == p.max()


def test_difference_matrix():
    D = difference_matrix(4, 2)
    q = np.array([1.0, 2.0, 5.0, 3.0])
    assert np.array_equal(D @ q, [4.0, 3.0, 2.0])
    with pytest.raises(ValueError, match="action must be"):
        difference_matrix(3, 3)


@pytest.mark.parametrize("bad,match", [
    (dict(rho_tp=1.2), "rho_tp must be"),
    (dict(rho_tn=-0.1), "rho_tn must be"),
    (dict(action=3), "action must be"),
    (dict(good=1), "good must be a bool"),
    (dict(Phi_s=np.ones((3, 5))), "Phi_s must have shape"),
])
def test_feedback_update_errors(bad, match):
    args = dict(mu=np.zeros(6), Sigma=np.eye(6), Phi_s=np.kron(np.eye(3), np.ones((1, 2))), action=0,
                good=True, rho_tp=0.9, rho_tn=0.9)
    args.update(bad)
    with pytest.raises(ValueError, match=match):
        feedback_update(**args)


# --------------------------------------------------------------------------- agents
def _transitions(n, rng):
    for _ in range(n):
        s = rng.normal(size=2)
        s2 = rng.normal(size=2)
        yield s, int(rng.integers(3)), float(rng.normal()), s2, int(rng.integers(3)), bool(rng.random() < 0.1), \
            [None, True, False][int(rng.integers(3))]


@pytest.mark.parametrize("fused_pass", [False, True])
@pytest.mark.parametrize("noise", [("none", 0.0), ("isotropic", 0.01), ("forgetting", 0.02)])
def test_fused_agent_equals_pure_functions(noise, fused_pass, monkeypatch):
    # fused_pass: the covariance updated by the one-pass kernel used from FUSED_MIN_DIM on
    monkeypatch.setattr(_posterior, "FUSED_MIN_DIM", 0 if fused_pass else 10**9)
    feats = TableFeatures(3, 2)
    cfg = dict(gamma=0.9, sigma_r=0.5, noise_kind=noise[0], noise_value=noise[1], rho_tp=0.85, rho_tn=0.75)
    agent = ag.KTDFBAgent(feats, seed=0, **cfg)
    mu, Sigma = agent.mu, agent.Sigma
    Sw = ProcessNoise(*noise)
    for s, a, r, s2, a2, term, f in _transitions(60, np.random.default_rng(1)):
        agent.observe(s, a, r, s2, a2, term, f)
        h = feats(s)[a] - (0 if term else 0.9 * feats(s2)[a2])
        mu, Sigma = ktd_update(mu, Sigma, h, r, 0.5, Sigma_w=Sw)
        if f is not None:
            mu, Sigma, _ = feedback_update(mu, Sigma, feats(s), a, f, 0.85, 0.75)
        if a2 == 1:     # a product between updates, as act() makes one
            agent.q_posterior(s2)
    assert agent.post.fused is fused_pass
    assert np.abs(agent.mu - mu).max() < 1e-10
    assert np.abs(agent.Sigma - Sigma).max() < 1e-10


def test_unknown_rho_learns_the_trainers_accuracy():
    feats = TableFeatures(3, 2)
    agent = ag.UnknownRhoKTDFBAgent(feats, seed=0, rho_grid=(0.5, 0.75, 1.0))
    rng = np.random.default_rng(5)
    # the trainer's optimal action is 0 everywhere; it is right 75% of the time
    for _ in range(400):
        s = rng.normal(size=2)
        a = int(rng.integers(3))
        truth = a == 0
        good = truth if rng.random() < 0.75 else not truth
        agent.observe(s, a, 0.0, s, a, True, feedback=good)
    post = agent.rho_posterior()
    assert np.unravel_index(post.argmax(), post.shape) == (1, 1)


@pytest.mark.parametrize("n", [20_000, pytest.param(100_000, marks=pytest.mark.slow)])
def test_sigma_stays_symmetric_psd_over_many_random_updates(n):
    feats = TableFeatures(3, 2, seed=3)
    agent = ag.KTDFBAgent(feats, seed=0, rho_tp=0.9, rho_tn=0.8, gamma=0.95)
    rng = np.random.default_rng(6)
    S_in = rng.normal(size=(n, 2)) * 2
    A = rng.integers(3, size=n)
    R = rng.normal(size=n)
    F = rng.integers(3, size=n)
    for t in range(n):
        f = None if F[t] == 2 else bool(F[t])
        agent.observe(S_in[t], int(A[t]), float(R[t]), S_in[(t + 1) % n], int(A[(t + 1) % n]), False, f)
        if t % 5_000 == 0 or t == n - 1:
            S = agent.Sigma
            assert np.array_equal(S, S.T) and np.isfinite(S).all()
            ev = np.linalg.eigvalsh(S)
            # PSD up to rounding: random labels are contradictory, and assumed-density
            # filtering then shrinks Sigma towards 0 along the constrained directions
            assert ev.min() >= -1e-12 * ev.max()


@pytest.mark.parametrize("name", sorted(ag.AGENTS))
def test_bad_input_raises_and_leaves_the_agent_unchanged(name):
    feats = TableFeatures(3, 2)
    agent = ag.make_agent(name, feats, seed=0, rho_tp=0.9, rho_tn=0.9)
    s = np.array([0.1, 0.2])
    agent.observe(s, 0, 1.0, s, 1, False, True)
    before = (agent.mu, agent.Sigma)
    for kwargs, match in [
        (dict(action=3), "action must be"),
        (dict(action=True), "action must be"),
        (dict(reward=float("nan")), "reward must be a finite"),
        (dict(next_action=-1), "next_action must be"),
        (dict(feedback="good"), "feedback must be"),
        (dict(state=np.array([np.nan, 0.0])), r"features\(state\) must be finite"),
    ]:
        args = dict(state=s, action=0, reward=1.0, next_state=s, next_action=1, terminal=False, feedback=True)
        args.update(kwargs)
        with pytest.raises(ValueError, match=match):
            agent.observe(**args)
        assert np.array_equal(agent.mu, before[0]) and np.array_equal(agent.Sigma, before[1])


def test_agent_settings_are_validated():
    feats = TableFeatures(3, 2)
    with pytest.raises(ValueError, match="rho_tp must be"):
        ag.KTDFBAgent(feats, rho_tp=1.5)
    with pytest.raises(ValueError, match="unknown agent setting"):
        ag.KTDAgent(feats, learning_rate=0.1)
    with pytest.raises(ValueError, match="exploration must be"):
        ag.KTDAgent(feats, exploration="egreedy")
    with pytest.raises(ValueError, match="agent must be one of"):
        ag.make_agent("dqn", feats)
    for kw, match in [({"bqlps_maxiter": True}, "bqlps_maxiter must be a positive integer"),
                      ({"bqlps_maxiter": 0}, "bqlps_maxiter"), ({"bqlps_refit_labels": True}, "bqlps_refit_labels"),
                      ({"bqlps_refit_labels": -1}, "bqlps_refit_labels"), ({"bqlps_refit_labels": 2.0}, "bqlps_refit_labels"),
                      ({"grid_prune": 1.0}, "grid_prune")]:
        with pytest.raises(ValueError, match=match):
            ag.make_agent("bql-ps", feats, **kw)
    with pytest.raises(ValueError, match=r"features\(state\) must have shape"):
        ag.KTDAgent(feats, n_actions=4, dim=6).act(np.zeros(2))


@pytest.mark.parametrize("name", sorted(ag.AGENTS))
def test_save_and_load_roundtrip(name, tmp_path):
    feats = TableFeatures(3, 2)
    agent = ag.make_agent(name, feats, seed=0, rho_tp=0.9, rho_tn=0.8, rho_grid=(0.5, 1.0))
    for s, a, r, s2, a2, term, f in _transitions(15, np.random.default_rng(7)):
        agent.observe(s, a, r, s2, a2, term, f)
    path = tmp_path / "agent.npz"
    agent.save(path)
    back = ag.load_agent(path, feats, seed=0)
    assert type(back) is type(agent) and back.config == agent.config and back.t == agent.t
    assert np.array_equal(back.mu, agent.mu) and np.array_equal(back.Sigma, agent.Sigma)
    s = np.array([0.4, -0.3])
    assert np.allclose(back.q_posterior(s)[0], agent.q_posterior(s)[0])
    with pytest.raises(ValueError, match="holds a"):
        (ag.KTDAgent if name != "ktd" else ag.KTDFBAgent).load(path, feats)


def test_exploration_rules():
    from ktdfb.agents.exploration import thompson, ucb, vpi

    rng = np.random.default_rng(0)
    q = np.array([1.0, 0.5, 0.9])
    C = np.diag([0.01, 1.0, 0.01])
    assert ucb(q, C, rng, 2.0) == 1 and ucb(q, C, rng, 0.0) == 0
    # Thompson picks each action with its probability of being the max
    picks = np.bincount([thompson(q, C, rng) for _ in range(4000)], minlength=3) / 4000
    draws = rng.multivariate_normal(q, C, size=200_000).argmax(axis=1)
    assert np.abs(picks - np.bincount(draws, minlength=3) / 200_000).max() < 0.03
    assert vpi(q, np.diag([1e-6, 1e-6, 1e-6]), rng) == 0
    assert vpi(np.array([1.0, 0.99]), np.diag([1e-6, 4.0]), rng) == 1
    # ties are broken at random
    assert len({ucb(np.zeros(3), np.eye(3), np.random.default_rng(i)) for i in range(30)}) == 3


def test_bqlps_gradient_and_learned_feedback_policy():
    feats = TableFeatures(3, 2)
    agent = ag.BQLPSAgent(feats, seed=0, rho_tp=0.9, rho_tn=0.8)
    rng = np.random.default_rng(8)
    Phis = np.stack([feats(rng.normal(size=2)) for _ in range(20)])
    acts = rng.integers(3, size=20)
    good = rng.random(20) < 0.5
    v = rng.normal(size=feats.dim)
    f, g = agent._objective(v, Phis, acts, good)
    eps = 1e-6
    num = np.array([(agent._objective(v + eps * e, Phis, acts, good)[0]
                     - agent._objective(v - eps * e, Phis, acts, good)[0]) / (2 * eps) for e in np.eye(feats.dim)])
    assert np.abs(num - g).max() < 1e-6
    # the action-blocked form (psi only) gives the same objective and gradient
    psis = Phis[:, 0, :2]
    f2, g2 = agent._objective(v, psis, acts, good)
    assert abs(f2 - f) < 1e-12 and np.abs(g2 - g).max() < 1e-12
    s = np.array([0.2, 0.1])
    for _ in range(30):
        a = agent.act(s)
        agent.observe(s, a, 0.0, s, a, True, feedback=(a == 2))
    assert agent.feedback_policy(feats(s)).argmax() == 2


@pytest.mark.parametrize("M", range(1, 13))
def test_bqlps_row_reductions_are_numpys_bit_for_bit(M):
    # the objective's row max and row sum, column by column, against numpy's reductions
    # along the short axis: values over 24 orders of magnitude, signed zeros, inf and nan
    rng = np.random.default_rng(M)
    z = rng.normal(size=(4000, M)) * 10.0 ** rng.integers(-12, 12, size=(4000, M))
    special = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 1e308, -1e308, 5e-324])
    z[:500] = rng.choice(special, size=(500, M))
    def same_bits(a, b):   # every bit, signed zeros included; a nan is a nan whatever its payload
        return np.array_equal(np.isnan(a), np.isnan(b)) and np.array_equal(
            a[~np.isnan(a)].view(np.int64), b[~np.isnan(b)].view(np.int64))

    with np.errstate(invalid="ignore", over="ignore"):      # inf - inf, 1e308 + 1e308
        assert same_bits(ag._row_max(z), z.max(axis=1))
        assert same_bits(ag._row_sum(z), z.sum(axis=1))
        assert same_bits(ag._row_sum(np.abs(z)), np.abs(z).sum(axis=1))


def test_bqlps_label_terms_once_per_refit_give_the_objective_computed_from_the_labels():
    feats = TableFeatures(3, 2)
    agent = ag.BQLPSAgent(feats, seed=0, rho_tp=0.9, rho_tn=0.7)
    rng = np.random.default_rng(2)
    Phis = np.stack([feats(rng.normal(size=2)) for _ in range(30)])
    acts, good = rng.integers(3, size=30), rng.random(30) < 0.5
    v = rng.normal(size=feats.dim)
    f, g = agent._objective(v, Phis, acts, good)
    f2, g2 = agent._objective(v, Phis, acts, good, agent._label_terms(acts, good))
    assert f2 == f and np.array_equal(g2, g)
    # the likelihood written out: Pr(good) = rho_tp pi + (1 - rho_tn)(1 - pi)
    z = np.einsum("tmd,d->tm", Phis, v)
    pol = np.exp(z - z.max(axis=1, keepdims=True))
    pol /= pol.sum(axis=1, keepdims=True)
    pi = pol[np.arange(30), acts]
    pg = 0.9 * pi + 0.3 * (1 - pi)
    assert f == pytest.approx(-np.log(np.where(good, pg, 1 - pg)).sum() + 1e-3 * v @ v, rel=1e-12)


def test_bqlps_refits_are_spaced_out_and_each_refit_sees_the_whole_history(tmp_path):
    feats = TableFeatures(3, 2)
    R = 4
    agent = ag.BQLPSAgent(feats, seed=0, rho_tp=0.9, rho_tn=0.8, bqlps_refit_labels=R)
    fits = []
    refit = agent._refit
    agent._refit = lambda Phis, acts, good: (fits.append((len(acts), Phis.copy(), acts.copy(), good.copy())),
                                             refit(Phis, acts, good))[1]
    rng = np.random.default_rng(3)
    seen = []
    for _ in range(60):
        s = rng.normal(size=2)
        a, f = int(rng.integers(3)), bool(rng.random() < 0.5)
        agent.observe(s, a, 0.0, s, a, True, feedback=f)
        seen.append((feats(s), a, f))     # TableFeatures have no state_features: Phi_s is kept
    # the schedule, written out: every label up to R, then a gap of at least n / R labels
    expected, last = [], 0
    for n in range(1, 61):
        if n <= R or n - last >= n / R:
            expected.append(n)
            last = n
    assert [n for n, *_ in fits] == expected and expected[-1] < 60
    for n, Phis, acts, good in fits:     # every refit read all n labels, in order
        assert np.array_equal(Phis, np.stack([x for x, _, _ in seen[:n]]))
        assert np.array_equal(acts, [a for _, a, _ in seen[:n]]) and np.array_equal(good, [f for *_, f in seen[:n]])
    # saved and loaded mid-gap, the agent refits at the same label as without the round trip
    path = tmp_path / "b.npz"
    agent.save(path)
    back = ag.load_agent(path, feats, seed=0)
    assert back.n_labels == 60 and back._fitted_at == agent._fitted_at
    for x in (agent, back):
        for _ in range(20):
            x.observe(np.zeros(2), 1, 0.0, np.zeros(2), 1, True, feedback=True)
    assert back._fitted_at == agent._fitted_at and np.array_equal(back.v, agent.v)
    # 0: a refit after every label
    every = ag.BQLPSAgent(feats, seed=0, bqlps_refit_labels=0)
    every._refit = lambda Phis, acts, good: (fits.append(len(acts)), refit(Phis, acts, good))[1]
    fits.clear()
    for _ in range(12):
        every.observe(np.zeros(2), 0, 0.0, np.zeros(2), 0, True, feedback=False)
    assert fits == list(range(1, 13))


@pytest.mark.parametrize("with_act", [False, True])
@pytest.mark.parametrize("noise", [("none", 0.0), ("isotropic", 0.01), ("forgetting", 0.02)])
def test_unknown_rho_grid_equals_direct_posteriors_under_process_noise(noise, with_act):
    # every grid point's posterior, weight and the mixture's q-posterior against Alg. 1 and
    # Alg. 2 applied point by point (ktd_update, feedback_update); act() between steps
    # exercises the grid's cached products and the updates applied inside its product pass
    from ktdfb.maths.ktd import ProcessNoise

    feats = TableFeatures(3, 2)
    grid = [(tp, tn) for tp in (0.5, 0.8, 1.0) for tn in (0.5, 0.8, 1.0)]
    agent = ag.UnknownRhoKTDFBAgent(feats, seed=0, rho_grid=(0.5, 0.8, 1.0), gamma=0.9,
                                    noise_kind=noise[0], noise_value=noise[1])
    posts = [(agent.posts[0].mu.copy(), agent.posts[0].full()) for _ in grid]
    logZ = np.zeros(len(grid))
    for s, a, r, s2, a2, term, f in _transitions(40, np.random.default_rng(9)):
        if with_act:
            agent.act(s2)
        agent.observe(s, a, r, s2, a2, term, f)
        h = feats(s)[a] - (0 if term else 0.9 * feats(s2)[a2])
        for i, (tp, tn) in enumerate(grid):
            m, S = ktd_update(*posts[i], h, r, 0.5, ProcessNoise(*noise))
            if f is not None:
                m, S, lz = feedback_update(m, S, feats(s), a, f, tp, tn)
                logZ[i] += lz
            posts[i] = (m, S)
    w = np.exp(logZ - logZ.max())
    w /= w.sum()
    assert np.abs(agent.weights - w).max() < 1e-10
    for p, (m, S) in zip(agent.posts, posts):
        assert np.abs(p.mu - m).max() < 1e-10 and np.abs(p.full() - S).max() < 1e-10
    assert agent.rho_posterior().shape == (3, 3)
    mus, Sigmas = np.array([m for m, _ in posts]), np.array([S for _, S in posts])
    m = w @ mus
    Sig = np.einsum("n,nij->ij", w, Sigmas) + (mus.T * w) @ mus - np.outer(m, m)
    assert np.abs(agent.mu - m).max() < 1e-10 and np.abs(agent.Sigma - Sig).max() < 1e-10
    Phi = feats(np.array([0.3, 0.1]))
    q_mean, q_cov = agent.q_posterior(np.array([0.3, 0.1]))
    assert np.abs(q_mean - Phi @ m).max() < 1e-10 and np.abs(q_cov - Phi @ Sig @ Phi.T).max() < 1e-10


@pytest.mark.parametrize("same", [True, False])
def test_fused_update_and_product_kernel_against_dense_algebra(same):
    # every size around the 4-row blocks, with and without forgetting and diagonal noise,
    # 0 to 9 right-hand sides; the upper triangle is never touched
    from ktdfb.maths.linalg import sym_update_prod_t

    rng = np.random.default_rng(3)
    for d in (1, 2, 3, 4, 5, 7, 9, 64, 101):
        for beta, diag_add in ((1.0, 0.0), (1.01, 0.3)):
            for m in (0, 1, 3, 9):
                A = rng.normal(size=(d, d))
                S = A @ A.T
                F = rng.normal(size=(3, d))
                G = F if same else rng.normal(size=(3, d))
                XT = rng.normal(size=(m, d))
                L, out = S.copy(), np.empty((m, d))
                sym_update_prod_t(L, beta, -0.3, F, G, same, diag_add, XT, out)
                new = beta * S - 0.3 * (F.T @ G + G.T @ F) + diag_add * np.eye(d)
                assert np.abs(np.tril(L) - np.tril(new)).max() < 1e-12 * np.abs(new).max()
                assert np.array_equal(np.triu(L, 1), np.triu(S, 1))
                if m:
                    assert np.abs(out - (new @ XT.T).T).max() < 1e-12 * np.abs(new).max() * np.abs(XT).max() * d


@pytest.mark.parametrize("same", [True, False])
def test_the_fused_kernel_applies_grouped_terms_with_the_rounding_of_one_term_at_a_time(same):
    # the kernel applies the update's terms four (same) or two at a time while the rows are in
    # registers; that must round as r calls with one term each (the last one adding diag_add
    # and taking the product), bit for bit, or stored trials would change
    from ktdfb.maths.linalg import sym_update_prod_t

    rng = np.random.default_rng(5)
    for d in (5, 64, 101, 1030):
        for r in (2, 4, 5, 8, 9):
            for beta, diag_add in ((1.0, 0.0), (0.98, 0.3)):
                A = rng.normal(size=(d, d)) / d
                S = A @ A.T + np.eye(d)
                F = rng.normal(size=(r, d)) * 0.1
                G = F if same else rng.normal(size=(r, d)) * 0.1
                XT = rng.normal(size=(3, d)) * (rng.random((3, d)) < 0.5)
                L, out = S.copy(), np.empty((3, d))
                sym_update_prod_t(L, beta, -0.3, F, G, same, diag_add, XT, out)
                L1, out1, none = S.copy(), np.empty((3, d)), np.empty((0, d))
                for t in range(r):
                    last = t == r - 1
                    sym_update_prod_t(L1, beta if t == 0 else 1.0, -0.3, F[t:t + 1], G[t:t + 1], same,
                                      diag_add if last else 0.0, XT if last else none, out1 if last else none)
                assert np.array_equal(L, L1) and np.array_equal(out, out1), (d, r, beta)


_FRESH_OR_CACHED = """
import hashlib, numpy as np
from ktdfb.maths.linalg import sym_update_prod_t
rng, h = np.random.default_rng(3), hashlib.sha1()
for d in (5, 6, 7, 75, 130):
    for r in range(1, 10):
        for same in (True, False):
            A = rng.normal(size=(d, d)) / d
            L = A @ A.T + np.eye(d)
            F, G = rng.normal(size=(r, d)), rng.normal(size=(r, d))
            XT, out = rng.normal(size=(3, d)), np.empty((3, d))
            sym_update_prod_t(L, 0.98, -0.3, F, F if same else G, same, 0.1, XT, out)
            h.update(np.tril(L).tobytes() + out.tobytes())
st = sym_update_prod_t.stats
print(h.hexdigest(), sum(st.cache_hits.values()), sum(st.cache_misses.values()))
"""


def test_a_fresh_compilation_and_the_cache_give_the_same_bits(tmp_path):
    # a trial must not depend on whether its process compiled the kernels or loaded them
    # from numba's cache (a clean install compiles; every later run loads).  A call that
    # LLVM leaves as a call runs different code in the two cases, which reassociation can
    # round differently: the fused pass's last d % 4 rows call their helpers inlined by numba
    import os
    import pathlib
    import subprocess
    import sys

    import ktdfb

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"),
           "PYTHONPATH": str(pathlib.Path(ktdfb.__file__).resolve().parents[1])}
    runs = [subprocess.run([sys.executable, "-c", _FRESH_OR_CACHED], env=env, capture_output=True, text=True,
                           check=True, timeout=600).stdout.split() for _ in range(2)]
    (fresh, hits0, misses0), (cached, hits1, misses1) = runs
    assert (hits0, misses0) == ("0", "1") and (hits1, misses1) == ("1", "0"), runs   # compiled, then loaded
    assert fresh == cached


def test_rank_check_matches_the_gram_eigenvalues():
    # the compiled check equals numpy's eigenvalues of (D_a Phi)(D_a Phi)' and their trace
    from ktdfb.maths.feedback_kernels import difference_gram_min_eig
    from ktdfb.maths.feedback import difference_matrix

    rng = np.random.default_rng(11)
    for M in (2, 3, 8):
        Phi = rng.normal(size=(M, 40))
        Phi[1] = Phi[0] if M > 2 else Phi[1]   # two equal action rows: rank deficient for M > 2
        for a in range(M):
            A = difference_matrix(M, a) @ Phi
            lam, tr = difference_gram_min_eig(Phi, a)
            ev = np.linalg.eigvalsh(A @ A.T)
            assert lam == pytest.approx(ev.min(), abs=1e-9 * ev.max()) and tr == pytest.approx(np.trace(A @ A.T))
            assert (lam <= 1e-12 * tr) == (M > 2)


class _SharedRowFeatures(TableFeatures):
    """Actions 1 and 2 share one feature row: D_a Phi_s loses rank for every a."""

    def __call__(self, s):
        Phi = super().__call__(s)
        Phi[2] = Phi[1]
        return Phi


@pytest.mark.parametrize("name", ["ktd-fb", "ktd-fb-unknown"])
def test_rank_deficient_features_raise_and_leave_the_agent_unchanged(name):
    agent = ag.make_agent(name, _SharedRowFeatures(3, 2), seed=0, rho_tp=0.9, rho_tn=0.9)
    s = np.array([0.1, 0.2])
    before = (agent.mu, agent.Sigma)
    with pytest.raises(ValueError, match="full row rank"):
        agent.observe(s, 0, 1.0, s, 1, False, True)
    assert np.array_equal(agent.mu, before[0]) and np.array_equal(agent.Sigma, before[1])
    agent.observe(s, 0, 1.0, s, 1, False, None)   # without a label the rank does not matter


def test_act_on_an_overflowed_posterior_raises_a_clear_error():
    # forgetting (Sigma_w = eta Sigma) can overflow unobserved variances; act() says so
    feats = TableFeatures(3, 2)
    for name in ("ktd", "bql-ps"):
        agent = ag.make_agent(name, feats, seed=0, noise_kind="forgetting", noise_value=0.01)
        agent.act(np.array([0.1, 0.2]))
        agent.post.mu[:] = np.nan
        with pytest.raises(FloatingPointError, match="forgetting with noise_value=0.01"):
            agent.act(np.array([0.1, 0.2]))


@pytest.mark.parametrize("domain", ["pendulum", "acrobot"])   # d = 75 and d = 768
def test_grid_pruning_drops_light_points_and_leaves_the_survivors_exact(domain):
    from ktdfb.agents import make_agent
    from ktdfb.domains.references import reference_policy
    from ktdfb.runs.session import Session, SessionConfig
    from ktdfb.domains.trainers import SimulatedTrainer

    history = []
    sess = Session(SessionConfig(domain, "ktd-fb-unknown", 1.0, 1.0, seed=2), on_close=history.append)
    trainer = SimulatedTrainer(reference_policy(domain), 1.0, 1.0, seed=sess.trainer_seed)
    for _ in range(80):
        sess.step(trainer)
    p = sess.preset
    agents = [make_agent("ktd-fb-unknown", p.features(), config=p.agent, grid_prune=eps, seed=0)
              for eps in (0.0, 1e-3)]
    a, b = agents
    lowest = np.ones(36)       # each point's lowest weight relative to the largest, in the exact filter
    for agent in agents:
        agent.act(history[0].state)
    for r in history:          # the same transitions and labels into both, in the SARSA order
        for agent in agents:
            if r.next_action is not None:
                agent.act(r.next_state)
            agent.observe(r.state, r.action, r.reward, r.next_state, r.next_action, r.terminal, r.label)
        lowest = np.minimum(lowest, a.weights / a.weights.max())
    assert b.alive.size < a.alive.size == 36
    # every survivor's posterior is the exact filter's to rounding; the weights renormalise
    for j, i in enumerate(b.alive):
        assert np.abs(b.posts[j].mu - a.posts[i].mu).max() < 1e-12
        assert np.abs(b.posts[j].full() - a.posts[i].full()).max() < 1e-12
    w = a.weights[b.alive]
    assert np.allclose(b.weights, w / w.sum(), rtol=1e-9)
    dropped = np.setdiff1d(np.arange(36), b.alive)
    assert lowest[dropped].max() < 1e-3      # a point leaves when it falls below eps, for good
    assert b.rho_posterior().shape == (6, 6) and abs(b.rho_posterior().sum() - 1) < 1e-12
    assert (b.rho_posterior().ravel()[dropped] == 0).all()
    # the exact filter (grid_prune = 0) drops no point here and saves no list of survivors
    assert "alive" not in a._arrays() and "alive" in b._arrays()


def test_the_exact_filter_drops_only_points_whose_weight_underflows():
    feats = TableFeatures(3, 2)
    agent = ag.UnknownRhoKTDFBAgent(feats, seed=0, rho_grid=(0.5, 0.8, 1.0), grid_prune=0.0)
    lw = np.log(np.full(9, 1 / 9))
    lw[[2, 5]] -= [700.0, 745.3]        # exp(-700) > 0; exp(-745.3) == 0.0 (below the smallest subnormal)
    assert np.exp(lw[2] - lw.max()) > 0 and np.exp(lw[5] - lw.max()) == 0
    agent.log_weights = lw
    agent._prune()
    assert list(agent.alive) == [0, 1, 2, 3, 4, 6, 7, 8] and agent.rho_posterior().ravel()[5] == 0
    before = agent.posts[3].full()
    agent.observe(np.zeros(2), 0, 0.0, np.zeros(2), 1, False, feedback=True)    # the survivors go on
    assert len(agent.posts) == 8 and not np.array_equal(agent.posts[3].full(), before)


def test_a_perfect_accuracy_grid_point_under_an_erring_trainer_does_not_break_the_filter():
    # pendulum at rho = (0.8, 0.7), seed 1: the rho = (1, 1) point's weight underflows (a
    # log-weight gap of ~1e10 by step ~1400) and its covariance, truncated by labels it
    # deems impossible, then lost positive definiteness at step 1587 and stopped the trial
    from ktdfb.domains.references import reference_policy
    from ktdfb.runs.session import Session, SessionConfig
    from ktdfb.domains.trainers import SimulatedTrainer

    sess = Session(SessionConfig("pendulum", "ktd-fb-unknown", 0.8, 0.7, seed=1), agent_overrides={"grid_prune": 0.0})
    trainer = SimulatedTrainer(reference_policy("pendulum"), 0.8, 0.7, seed=sess.trainer_seed)
    for _ in range(1700):
        sess.step(trainer)
    assert sess.agent.alive.size < 36 and 35 not in sess.agent.alive      # (1, 1) is the last grid point
    assert np.isfinite(sess.agent.q_posterior(sess._state)[1]).all()


def test_grid_prune_is_checked():
    from ktdfb.agents import AgentConfig

    for bad in (-0.1, 1.0, float("nan"), True):
        with pytest.raises(ValueError, match="grid_prune"):
            AgentConfig(grid_prune=bad).validate()


def test_a_collapsed_grid_point_of_negligible_weight_leaves_the_grid(monkeypatch):
    # a grid point whose feedback step fails (S indefinite beyond the jitter ladder) leaves
    # the grid when its weight is below 2**-53 of the largest, and the step is redone
    # without it; with a weight that could matter the failure is an error
    feats = TableFeatures(3, 2)
    real = ag.fused_feedback_grid
    for gap, survives in ((40.0, True), (30.0, False)):
        agent = ag.UnknownRhoKTDFBAgent(feats, seed=0, rho_grid=(0.5, 0.8, 1.0))
        lw = np.log(np.full(9, 1 / 9))
        lw[4] -= gap
        agent.log_weights = lw - np.logaddexp.reduce(lw)
        calls = []

        def failing_once(*args):
            calls.append(args[0].shape[0])
            if len(calls) == 1:
                return 1, 4
            return real(*args)

        monkeypatch.setattr(ag, "fused_feedback_grid", failing_once)
        if survives:
            agent.observe(np.zeros(2), 0, 0.0, np.zeros(2), 1, False, feedback=True)
            assert calls == [9, 8] and list(agent.alive) == [0, 1, 2, 3, 5, 6, 7, 8]
            assert abs(agent.weights.sum() - 1) < 1e-12 and agent.rho_posterior().ravel()[4] == 0
        else:
            with pytest.raises(ValueError, match="lost positive definiteness"):
                agent.observe(np.zeros(2), 0, 0.0, np.zeros(2), 1, False, feedback=True)
            assert calls == [9] and agent.alive.size == 9


@pytest.mark.parametrize("name", ["ktd", "ktd-fb", "ktd-fb-unknown", "bql-ps"])
def test_the_greedy_policy_of_a_saved_agent_acts_as_the_agent_does(tmp_path, name):
    import io

    from ktdfb.experiments.runner import TrialConfig
    from ktdfb.domains.presets import PRESETS
    from ktdfb.runs.session import Session

    sess = Session(TrialConfig.of("acrobot", name, 0.8, 0.7, seed=1).session)
    from ktdfb.domains.references import reference_policy
    from ktdfb.domains.trainers import SimulatedTrainer

    trainer = SimulatedTrainer(reference_policy("acrobot"), 0.8, 0.7, seed=sess.trainer_seed)
    for _ in range(120):
        sess.step(trainer)
    buf = io.BytesIO()
    sess.agent.save(buf, domain="acrobot")
    feats = PRESETS["acrobot"].features()
    full, greedy = ag.load_agent(buf.getvalue(), feats), ag.load_greedy(buf.getvalue(), feats)
    rng = np.random.default_rng(0)
    states = rng.uniform(-3, 3, size=(200, 4))
    assert [greedy.greedy(s) for s in states] == [full.greedy(s) for s in states] == \
        [sess.agent.greedy(s) for s in states]
    assert greedy.name == name
