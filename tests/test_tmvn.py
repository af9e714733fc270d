"""ktdfb.maths.tmvn against independent oracles: mpmath quadrature, closed forms, exact
reductions, a one-factor quadrature, Monte Carlo, and the paper's B-matrix route."""

import json
import pathlib
import warnings

import numpy as np
import pytest
import scipy.linalg
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.stats import norm, truncnorm

from ktdfb.maths import tmvn
from oracles import one_factor_corr, random_one_factor_problems

DATA = pathlib.Path(__file__).parent / "data"


def _load(name):
    cases = json.loads((DATA / name).read_text())
    for c in cases:
        c["log_prob"] = float(c["log_prob"])
        c["t_mean"] = np.array(c["t_mean"], dtype=float)
        c["t_cov"] = np.array(c["t_cov"], dtype=float)
    return cases


REFERENCE = _load("tmvn_reference.json")
COMPLEMENT = _load("complement_reference.json")


def _assert_close(m, case, tol):
    """prob relative, mean and cov relative to the covariance scale (sd_i, sd_i sd_j)."""
    sd = np.sqrt(np.diag(np.asarray(case["cov"])))
    assert abs(m.log_prob - case["log_prob"]) <= tol
    assert np.all(np.abs(m.mean - case["t_mean"]) <= tol * sd)
    assert np.all(np.abs(m.cov - case["t_cov"]) <= tol * np.outer(sd, sd))


def _assert_psd(C, rtol=1e-12):
    assert np.all(np.isfinite(C))
    assert np.array_equal(C, np.swapaxes(C, -1, -2))
    ev = np.linalg.eigvalsh(C)
    assert ev.min() >= -rtol * max(ev.max(), 1e-300)


@pytest.mark.parametrize("case", [c for c in REFERENCE if len(c["mean"]) <= 2],
                         ids=lambda c: f"k{len(c['mean'])}-logp{c['log_prob']:.1f}")
def test_k1_k2_match_mpmath_to_1e9(case):
    m = tmvn.truncated_moments(case["mean"], case["cov"], case["lower"])
    _assert_close(m, case, 1e-9)
    _assert_psd(m.cov)


def test_reference_covers_the_required_range():
    lp = [c["log_prob"] for c in REFERENCE if len(c["mean"]) == 2]
    r = [c["cov"][0][1] / np.sqrt(c["cov"][0][0] * c["cov"][1][1]) for c in REFERENCE if len(c["mean"]) == 2]
    assert min(lp) < np.log(1e-30) and max(lp) > np.log(0.1)
    assert min(r) < -0.9 and max(r) > 0.9


@pytest.mark.parametrize("case", [c for c in REFERENCE if len(c["mean"]) == 3],
                         ids=lambda c: f"logp{c['log_prob']:.1f}")
def test_k3_matches_mpmath(case):
    m = tmvn.truncated_moments(case["mean"], case["cov"], case["lower"])
    tol = 1e-7 if case["log_prob"] >= np.log(1e-6) else 1e-4
    _assert_close(m, case, tol)
    _assert_psd(m.cov)


@pytest.mark.parametrize("h", [-4.0, -1.0, 0.0, 0.8, 2.5, 5.0])
def test_k1_matches_scipy_truncnorm_where_it_is_accurate(h):
    mean, sd = 0.4, 1.7
    m = tmvn.truncated_moments([mean], [[sd * sd]], [mean + h * sd])
    ref = truncnorm(h, np.inf, loc=mean, scale=sd)
    assert abs(m.mean[0] - ref.mean()) <= 1e-12 * sd
    assert abs(m.cov[0, 0] - ref.var()) <= 1e-10 * sd * sd
    assert abs(m.prob - norm.sf(h)) <= 1e-14 * norm.sf(h)


# k = 5 stops at the 2^15-point cap short of qmc_rtol = 1e-5 (the warning says so); 2e-4 is what is checked
@pytest.mark.filterwarnings("ignore::ktdfb.maths.tmvn.TmvnAccuracyWarning")
@pytest.mark.parametrize("k", [2, 3, 5])
def test_diagonal_covariance_factorises(k):
    rng = np.random.default_rng(k)
    mean = rng.normal(size=k)
    var = rng.uniform(0.3, 3.0, size=k)
    lower = mean + rng.normal(size=k) * np.sqrt(var)
    m = tmvn.truncated_moments(mean, np.diag(var), lower, qmc_rtol=1e-5, qmc_max_points=1 << 15)
    singles = [tmvn.truncated_moments(mean[i:i + 1], var[i:i + 1, None], lower[i:i + 1]) for i in range(k)]
    tol = 1e-12 if k <= 3 else 2e-4
    assert abs(m.log_prob - sum(s.log_prob for s in singles)) <= tol
    assert np.allclose(m.mean, [s.mean[0] for s in singles], atol=tol * np.sqrt(var.max()), rtol=0)
    assert np.allclose(m.cov, np.diag([s.cov[0, 0] for s in singles]), atol=tol * var.max(), rtol=0)


@pytest.mark.parametrize("k", [4, 5, 6, 7])
def test_qmc_within_1e3_of_one_factor_oracle(k):
    for lam, h, p, _lp, ref_m, ref_c in random_one_factor_problems(k, 4, np.random.default_rng(100 + k)):
        m = tmvn.truncated_moments(np.zeros(k), one_factor_corr(lam), h)
        assert abs(m.prob - p) <= 1e-3 * p
        assert np.abs(m.mean - ref_m).max() <= 1e-3
        assert np.abs(m.cov - ref_c).max() <= 1e-3
        _assert_psd(m.cov)


def _mc(mean, cov, lower, n, seed):
    x = np.random.default_rng(seed).multivariate_normal(mean, cov, size=n)
    keep = (x >= lower).all(axis=1)
    return keep, x


@pytest.mark.parametrize("k", [2, 3, 4])
def test_monte_carlo_agreement_for_general_correlation(k):
    rng = np.random.default_rng(7 + k)
    B = rng.normal(size=(k, k))
    cov = B @ B.T / k + 0.3 * np.eye(k)
    mean = rng.normal(size=k) * 0.5
    lower = mean + rng.normal(size=k) * 0.5 * np.sqrt(np.diag(cov))
    n = 400_000
    keep, x = _mc(mean, cov, lower, n, seed=k)
    m = tmvn.truncated_moments(mean, cov, lower)
    p = keep.mean()
    assert abs(m.prob - p) <= 4 * np.sqrt(p * (1 - p) / n)
    xs = x[keep]
    se_mean = xs.std(axis=0) / np.sqrt(len(xs))
    assert np.all(np.abs(m.mean - xs.mean(axis=0)) <= 4 * se_mean)
    # the s.e. of a sample covariance entry, from the fourth moments of the sample
    d = xs - xs.mean(axis=0)
    prod = d[:, :, None] * d[:, None, :]
    se_cov = prod.std(axis=0) / np.sqrt(len(xs))
    assert np.all(np.abs(m.cov - np.cov(xs.T)) <= 4 * se_cov + 1e-12)
    # the complement against the rejected samples
    c = tmvn.complement_moments(mean, cov, lower)
    assert abs(c.prob - (1 - p)) <= 4 * np.sqrt(p * (1 - p) / n)
    xr = x[~keep]
    assert np.all(np.abs(c.mean - xr.mean(axis=0)) <= 4 * xr.std(axis=0) / np.sqrt(len(xr)))
    d = xr - xr.mean(axis=0)
    se_cov = (d[:, :, None] * d[:, None, :]).std(axis=0) / np.sqrt(len(xr))
    assert np.all(np.abs(c.cov - np.cov(xr.T)) <= 4 * se_cov + 1e-12)


@pytest.mark.parametrize("case", COMPLEMENT, ids=lambda c: f"k{len(c['mean'])}")
def test_complement_when_one_minus_prob_is_1e12(case):
    c = tmvn.complement_moments(case["mean"], case["cov"], case["lower"])
    assert np.exp(case["log_prob"]) < 2e-12
    _assert_close(c, case, 1e-6)
    _assert_psd(c.cov)


def test_complement_and_truncation_partition_the_gaussian():
    mean = np.array([0.2, -0.1, 0.4])
    cov = np.array([[1.0, 0.3, -0.2], [0.3, 2.0, 0.5], [-0.2, 0.5, 1.5]])
    lower = np.array([0.1, -0.5, 0.3])
    t = tmvn.truncated_moments(mean, cov, lower)
    c = tmvn.complement_moments(mean, cov, lower)
    assert abs(t.prob + c.prob - 1) < 1e-12
    m = t.prob * t.mean + c.prob * c.mean
    assert np.allclose(m, mean, atol=1e-11)
    second = t.prob * (t.cov + np.outer(t.mean, t.mean)) + c.prob * (c.cov + np.outer(c.mean, c.mean))
    assert np.allclose(second - np.outer(mean, mean), cov, atol=1e-10)


def _b_matrix_route(mu, Sigma, A, lower):
    """The paper's Eq. (7)-(9): u = B x with B = [A; C], A C' = 0, truncate u_1..k."""
    k, d = A.shape
    C = scipy.linalg.null_space(A).T
    B = np.vstack([A, C])
    mu_u = B @ mu
    S_u = B @ Sigma @ B.T
    y = tmvn.truncated_moments(mu_u[:k], S_u[:k, :k], lower)
    # the remaining d - k coordinates are Gaussian given the first k
    K = np.linalg.solve(S_u[:k, :k], S_u[:k, k:]).T
    Eu = np.concatenate([y.mean, mu_u[k:] + K @ (y.mean - mu_u[:k])])
    Cu = np.empty((d, d))
    Cu[:k, :k] = y.cov
    Cu[k:, :k] = K @ y.cov
    Cu[:k, k:] = Cu[k:, :k].T
    Cu[k:, k:] = S_u[k:, k:] - K @ S_u[:k, k:] + K @ y.cov @ K.T
    Binv = np.linalg.inv(B)
    return Binv @ Eu, Binv @ Cu @ Binv.T, y.prob


@pytest.mark.parametrize("k", [1, 2, 3])
def test_plane_truncation_equals_b_matrix_route(k):
    rng = np.random.default_rng(k)
    d = 12
    G = rng.normal(size=(d, d))
    Sigma = G @ G.T / d + 0.1 * np.eye(d)
    mu = rng.normal(size=d)
    A = rng.normal(size=(k, d))
    lower = A @ mu + rng.normal(size=k)
    m = tmvn.plane_truncated_moments(mu, Sigma, A, lower)
    Em, Cm, p = _b_matrix_route(mu, Sigma, A, lower)
    assert abs(m.prob - p) <= 1e-12
    assert np.abs(m.mean - Em).max() <= 1e-10 * np.sqrt(np.diag(Sigma)).max()
    assert np.abs(m.cov - Cm).max() <= 1e-10 * np.abs(Sigma).max()


def test_free_coordinates_equal_plane_truncation_with_a_selection():
    rng = np.random.default_rng(4)
    G = rng.normal(size=(4, 4))
    cov = G @ G.T + np.eye(4)
    mean = rng.normal(size=4)
    lower = np.array([-np.inf, 0.3, -np.inf, -0.2])
    m = tmvn.truncated_moments(mean, cov, lower)
    sel = np.eye(4)[[1, 3]]
    p = tmvn.plane_truncated_moments(mean, cov, sel, lower[[1, 3]])
    assert abs(m.log_prob - p.log_prob) < 1e-13
    assert np.allclose(m.mean, p.mean, atol=1e-12)
    assert np.allclose(m.cov, p.cov, atol=1e-11)


def test_batched_call_equals_single_calls_and_prob_functions_agree():
    rng = np.random.default_rng(5)
    n, k = 6, 3
    means = rng.normal(size=(n, k))
    G = rng.normal(size=(n, k, k))
    covs = G @ np.swapaxes(G, 1, 2) + np.eye(k)
    lower = rng.normal(size=k)
    b = tmvn.truncated_moments(means, covs, lower)
    assert b.mean.shape == (n, k) and b.cov.shape == (n, k, k) and b.prob.shape == (n,)
    for i in range(n):
        s = tmvn.truncated_moments(means[i], covs[i], lower)
        assert s.log_prob == b.log_prob[i]
        assert np.array_equal(s.mean, b.mean[i]) and np.array_equal(s.cov, b.cov[i])
        assert abs(tmvn.log_upper_orthant_prob(means[i], covs[i], lower) - s.log_prob) < 1e-12
    assert np.allclose(tmvn.upper_orthant_prob(means, covs, lower), b.prob, rtol=1e-12, atol=0)


def test_qmc_results_are_deterministic_given_rng():
    k = 5
    R = one_factor_corr(np.linspace(-0.5, 0.7, k))
    h = np.full(k, 0.3)
    a = tmvn.truncated_moments(np.zeros(k), R, h)
    b = tmvn.truncated_moments(np.zeros(k), R, h)
    c = tmvn.truncated_moments(np.zeros(k), R, h, rng=np.random.default_rng(1))
    d = tmvn.truncated_moments(np.zeros(k), R, h, rng=1)
    assert a.log_prob == b.log_prob and np.array_equal(a.cov, b.cov)
    assert c.log_prob == d.log_prob and np.array_equal(c.mean, d.mean)
    assert c.log_prob != a.log_prob  # another randomisation, same estimand
    assert abs(c.prob - a.prob) < 1e-3 * a.prob


def test_qmc_warns_when_the_point_cap_stops_it_early():
    k = 6
    R = one_factor_corr(np.full(k, 0.6))
    with pytest.warns(tmvn.TmvnAccuracyWarning, match="qmc_max_points"):
        tmvn.truncated_moments(np.zeros(k), R, np.full(k, 1.0), qmc_rtol=1e-9, qmc_max_points=256)


def test_results_are_immutable():
    m = tmvn.truncated_moments([0.0, 0.0], np.eye(2), [0.0, 0.0])
    with pytest.raises(ValueError):
        m.mean[0] = 1.0
    with pytest.raises(AttributeError):
        m.prob = 0.5


def test_extreme_tail_stays_finite_in_log_space():
    m = tmvn.truncated_moments([0.0, 0.0], [[1.0, -0.5], [-0.5, 1.0]], [40.0, 40.0])
    assert m.prob == 0.0 and np.isfinite(m.log_prob) and m.log_prob < -2000
    assert np.all(m.mean >= 40.0) and np.all(np.isfinite(m.cov))
    _assert_psd(m.cov)


@st.composite
def _problems(draw):
    k = draw(st.integers(1, 4))
    vals = st.floats(-3, 3, allow_nan=False)
    G = np.array(draw(st.lists(vals, min_size=k * k, max_size=k * k))).reshape(k, k)
    jitter = draw(st.floats(1e-3, 2.0))
    cov = G @ G.T + jitter * np.eye(k)
    mean = np.array(draw(st.lists(st.floats(-5, 5), min_size=k, max_size=k)))
    lower = np.array(draw(st.lists(st.one_of(st.floats(-8, 8), st.just(-np.inf)), min_size=k, max_size=k)))
    return mean, cov, lower


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_problems())
def test_property_outputs_are_finite_symmetric_psd(problem):
    mean, cov, lower = problem
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", tmvn.TmvnAccuracyWarning)
        m = tmvn.truncated_moments(mean, cov, lower)
        assert np.isfinite(m.log_prob) and 0.0 <= m.prob <= 1.0
        assert np.all(np.isfinite(m.mean))
        _assert_psd(m.cov, rtol=1e-9)
        fin = np.isfinite(lower)
        assert np.all(m.mean[fin] >= lower[fin] - 1e-9 * np.sqrt(np.diag(cov))[fin])
        if fin.any():
            c = tmvn.complement_moments(mean, cov, lower)
            assert np.all(np.isfinite(c.mean)) and np.isfinite(c.log_prob)
            _assert_psd(c.cov, rtol=1e-9)


# ---------------------------------------------------------------------------- errors
GOOD = (np.zeros(2), np.eye(2), np.zeros(2))


@pytest.mark.parametrize("args,match", [
    ((np.zeros((2, 2, 2)), np.eye(2), np.zeros(2)), "mean must have shape"),
    ((np.zeros(0), np.eye(2), np.zeros(2)), "mean must have shape"),
    ((np.zeros(2), np.eye(3), np.zeros(2)), r"cov must have shape \(2, 2\)"),
    ((np.zeros(2), np.eye(2), np.zeros(3)), r"lower must have shape \(2,\)"),
    ((np.array([0.0, np.nan]), np.eye(2), np.zeros(2)), "mean must be finite"),
    ((np.zeros(2), np.array([[1.0, np.inf], [np.inf, 1.0]]), np.zeros(2)), "cov must be finite"),
    ((np.zeros(2), np.eye(2), np.array([0.0, np.nan])), "lower must not contain NaN"),
    ((np.zeros(2), np.eye(2), np.array([0.0, np.inf])), r"lower must not contain \+inf"),
    ((np.zeros(2), np.array([[1.0, 0.5], [0.4, 1.0]]), np.zeros(2)), "cov must be symmetric"),
    ((np.zeros(2), np.array([[1.0, 2.0], [2.0, 1.0]]), np.zeros(2)), "cov must be positive definite"),
])
@pytest.mark.parametrize("fn", [tmvn.truncated_moments, tmvn.complement_moments, tmvn.log_upper_orthant_prob])
def test_bad_input_names_the_argument(fn, args, match):
    with pytest.raises(ValueError, match=match):
        fn(*args)


def test_bad_batch_item_is_named():
    covs = np.stack([np.eye(2), np.array([[1.0, 2.0], [2.0, 1.0]])])
    with pytest.raises(ValueError, match="item 1 of the batch"):
        tmvn.truncated_moments(np.zeros((2, 2)), covs, np.zeros(2))


def test_bad_rng_and_options():
    with pytest.raises(ValueError, match="rng must be"):
        tmvn.truncated_moments(*GOOD, rng="seed")
    with pytest.raises(ValueError, match="qmc_rtol"):
        tmvn.truncated_moments(*GOOD, qmc_rtol=0)
    with pytest.raises(ValueError, match="qmc_max_points"):
        tmvn.truncated_moments(*GOOD, qmc_max_points=3)


def test_plane_errors_name_the_argument():
    mu, S = np.zeros(4), np.eye(4)
    with pytest.raises(ValueError, match=r"A must have shape \(k, 4\)"):
        tmvn.plane_truncated_moments(mu, S, np.ones((2, 3)), np.zeros(2))
    with pytest.raises(ValueError, match="full row rank"):
        tmvn.plane_truncated_moments(mu, S, np.ones((2, 4)), np.zeros(2))
    with pytest.raises(ValueError, match="A must be finite"):
        tmvn.plane_truncated_moments(mu, S, np.full((1, 4), np.nan), np.zeros(1))
    with pytest.raises(ValueError, match="lower must have shape"):
        tmvn.plane_truncated_moments(mu, S, np.eye(4)[:2], np.zeros(3))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("where", [(0, 0), (3, 70), (70, 3), (129, 129)])
def test_plane_cov_checks_find_any_nonfinite_entry(bad, where):
    # d = 130 spans several 64 x 64 tiles of the branch-free check, diagonal and off-diagonal
    d = 130
    S = np.eye(d)
    S[where] = bad
    with pytest.raises(ValueError, match="cov must be finite"):
        tmvn.plane_truncated_moments(np.zeros(d), S, np.eye(d)[:2], np.zeros(2))


def test_plane_cov_check_finds_asymmetry():
    d = 130
    S = np.eye(d)
    S[100, 5] = 1e-3
    with pytest.raises(ValueError, match="cov must be symmetric"):
        tmvn.plane_truncated_moments(np.zeros(d), S, np.eye(d)[:2], np.zeros(2))
    S[5, 100] = 1e-3  # symmetric again: accepted
    assert np.isfinite(tmvn.plane_truncated_moments(np.zeros(d), S, np.eye(d)[:2], np.zeros(2)).log_prob)


def test_lean_kernels_for_k_at_most_2_compute_what_the_general_ones_do():
    """k <= SMALL_K runs kernels compiled without the QMC and trivariate engines (sob_v None,
    and a probability-only batch without the moments engines); the general kernels, given
    dummy Sobol' points, must give the same numbers bit for bit, tails and free coordinates
    included."""
    from ktdfb.maths.tmvn import _NO_SOBOL
    from ktdfb.maths.tmvn import items as _items

    rng = np.random.default_rng(11)
    for k in (1, 2):
        n = 60
        A = rng.normal(size=(n, k, k))
        covs = A @ A.transpose(0, 2, 1) + 0.1 * np.eye(k)
        means = rng.normal(size=(n, k)) * rng.choice([0.5, 3.0, 9.0], size=(n, 1))
        lowers = rng.normal(size=(n, k))
        if k == 2:
            lowers[::4, 0] = -np.inf
        for want in (True, False):
            outs = []
            for kernel, sob in ((_items.batch, _NO_SOBOL), (_items.batch, (None, None)),
                                (_items.batch_prob_small, (None, None))):
                if kernel is _items.batch_prob_small and want:
                    continue
                m, c, lp, se = np.empty((n, k)), np.empty((n, k, k)), np.empty(n), np.zeros(n)
                st, _, _ = kernel(means, covs, lowers, *sob, 1e-3, 4096, want, m, c, lp, se)
                assert st == 0
                outs.append((lp, m, c) if want else (lp,))
            for other in outs[1:]:
                for x, y in zip(outs[0], other):
                    np.testing.assert_array_equal(x, y)
    assert tmvn.qmc_points(2, None) == (None, None)
    assert tmvn.qmc_points(3, None) is _NO_SOBOL
