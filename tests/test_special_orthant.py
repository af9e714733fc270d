"""The compiled building blocks against independent references (mpmath, scipy, closed forms)."""


import mpmath as mp
import numpy as np
import pytest
from scipy.stats import multivariate_normal

from ktdfb.maths.tmvn import _exact, _quad, _sobol
from ktdfb.maths import _special as sp

mp.mp.dps = 60


def _q(x):
    return mp.erfc(mp.mpf(x) / mp.sqrt(2)) / 2


@pytest.mark.parametrize("x", [-1e4, -300.0, -40.0, -20.5, -19.5, -10.0, -3.0, -0.5, 0.0, 0.7, 3.0, 8.0])
def test_log_ndtr_matches_mpmath(x):
    ref = mp.log(1 - _q(x))
    got = sp.log_ndtr(x)
    # relative error of Pr(z <= x) itself: |d log p| (bounded by the argument's conditioning)
    assert abs(got - float(ref)) <= 1e-15 * max(1.0, abs(float(ref))) + 2e-16 * x * x * abs(float(ref))


@pytest.mark.parametrize("c", [-30.0, -5.0, 0.0, 1.0, 1.99, 2.01, 3.5, 7.0, 14.0, 16.0, 40.0, 1e3])
def test_trunc1_moments_match_mpmath(c):
    C = mp.mpf(c)
    lam = mp.npdf(C) / _q(C)
    var = 1 + C * lam - lam**2
    e, v = sp.trunc1_moments(c)
    # npdf(c) has relative condition number c^2: that much is the argument's rounding
    assert abs(e - float(lam)) <= (1e-14 + 2e-16 * c * c) * abs(float(lam))
    assert abs(v - float(var)) <= 1e-12 * float(var)


@pytest.mark.parametrize("lp", [-1e4, -700.0, -40.0, -3.0, -0.7, -0.69, -0.1, -1e-6, -1e-14])
def test_ndtri_exp_inverts_log_ndtr(lp):
    x = sp.ndtri_exp(lp)
    assert abs(sp.log_ndtr(x) - lp) <= 1e-14 * abs(lp)


@pytest.mark.parametrize("p", [1e-300, 1e-50, 1e-20, 1e-5, 0.01, 0.03, 0.3, 0.5, 0.8, 0.98, 0.999999])
def test_ndtri_fast_is_accurate_to_acklams_bound(p):
    x = sp.ndtri_fast(p)
    with mp.workdps(400):  # 2p - 1 must not round to -1
        ref = float(mp.sqrt(2) * mp.erfinv(2 * mp.mpf(p) - 1))
    assert abs(x - ref) <= 1.2e-9 * max(1.0, abs(ref))


def test_gauss_kronrod_constants_integrate_polynomials_exactly():
    # K15 is exact to degree 22, the embedded G7 to degree 13 (on [-1, 1])
    x = np.concatenate([_quad._XGK, -_quad._XGK[:-1]])
    wk = np.concatenate([_quad._WGK, _quad._WGK[:-1]])
    xg = np.concatenate([_quad._XGK[1::2], -_quad._XGK[1:-1:2]])
    wg = np.concatenate([_quad._WG7, _quad._WG7[:-1]])
    for deg in range(23):
        exact = 0.0 if deg % 2 else 2.0 / (deg + 1)
        assert abs(np.sum(wk * x**deg) - exact) < 1e-15
        if deg <= 13:
            assert abs(np.sum(wg * xg**deg) - exact) < 1e-15


def test_genz_bivariate_matches_scipy_absolutely():
    rng = np.random.default_rng(0)
    for _ in range(200):
        h = rng.normal(size=2) * 2
        r = rng.uniform(-0.999, 0.999)
        ref = multivariate_normal(mean=[0, 0], cov=[[1, r], [r, 1]]).cdf(-h)
        assert abs(_exact.bvn_upper_genz(h[0], h[1], r) - ref) < 1e-14


@pytest.mark.parametrize("h1,h2,r", [(8.0, 8.0, -0.5), (6.0, 7.0, -0.9), (20.0, 20.0, 0.3),
                                     (10.0, -3.0, 0.9), (6.0, 7.0, 0.99), (3.0, 3.0, 0.5)])
def test_log_bvn_upper_relative_accuracy_in_tails(h1, h2, r):
    s = mp.sqrt(1 - mp.mpf(r) ** 2)
    lo = max(h1, h2)
    other = min(h1, h2)
    f = lambda x: mp.npdf(x) * _q((other - r * x) / s)  # noqa: E731
    # composite Gauss-Legendre in mpmath (its default tanh-sinh struggles on these)
    pts = mp.linspace(lo, lo + 1, 200) + mp.linspace(lo + 1, lo + 12, 100)[1:]
    ref = mp.quad(f, pts, method="gauss-legendre")
    assert abs(_exact.log_bvn_upper(h1, h2, r) - float(mp.log(ref))) < 1e-12


def test_trivariate_factorises_and_matches_bivariate_limit():
    # R block-diagonal: Pr = Pr_1 * Pr_2 exactly
    R = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, -0.6], [0.0, -0.6, 1.0]])
    h = np.array([1.5, 2.0, 0.5])
    got = _exact.log_tvn_upper(h, R)
    want = sp.log_q(1.5) + _exact.log_bvn_upper(2.0, 0.5, -0.6)
    assert abs(got - want) < 1e-12
    # a coordinate far below its bound is free: reduces to the bivariate
    R = np.array([[1.0, 0.3, 0.2], [0.3, 1.0, 0.5], [0.2, 0.5, 1.0]])
    h = np.array([-40.0, 1.0, 0.5])
    assert abs(_exact.log_tvn_upper(h, R) - _exact.log_bvn_upper(1.0, 0.5, 0.5)) < 1e-12


def test_sobol_directions_regenerate_scipys_points():
    from scipy.stats import qmc

    d = 6
    V = _sobol.sobol_directions(d)
    want = (qmc.Sobol(d, scramble=False, bits=_sobol.SOBOL_BITS).random(1024) * 2**_sobol.SOBOL_BITS).astype(np.uint64)
    x = np.zeros(d, dtype=np.uint64)
    got = [x.copy()]
    for n in range(1, 1024):
        x = x ^ V[:, (n & -n).bit_length() - 1]
        got.append(x.copy())
    assert np.array_equal(np.array(got), want)


def test_scrambled_sobol_keeps_the_net_property():
    # every 1-D projection of the first 2^m points of a scrambled Sobol' net has
    # exactly one point in each interval [j / 2^m, (j + 1) / 2^m)
    sv, sd = _sobol.scrambled_sobol(5, 3, np.random.default_rng(0))
    m = 9
    for rep in range(3):
        x = np.zeros(5, dtype=np.uint64)
        pts = [x ^ sd[rep]]
        for n in range(1, 2**m):
            x = x ^ sv[rep, :, (n & -n).bit_length() - 1]
            pts.append(x ^ sd[rep])
        u = (np.array(pts, dtype=np.float64) + 0.5) / 2**_sobol.SOBOL_BITS
        assert u.min() > 0 and u.max() < 1
        for j in range(5):
            assert np.array_equal(np.sort(np.floor(u[:, j] * 2**m)), np.arange(2**m))


def test_sym_update_and_mirror():
    from ktdfb.maths import linalg

    rng = np.random.default_rng(0)
    d, k = 150, 3
    G = rng.normal(size=(d, d))
    S = G @ G.T
    U = rng.normal(size=(d, k))
    V = rng.normal(size=(d, k))
    out = np.empty_like(S)
    linalg.sym_update(S, U, V, out)
    assert np.array_equal(out, out.T)
    assert np.abs(out - (S + (U @ V.T + V @ U.T) / 2)).max() < 1e-12 * np.abs(S).max()
    ok, asym = linalg.is_symmetric_finite(out, 1e-12)
    assert ok and asym == 0.0
    bad = out.copy()
    bad[3, 7] += 1.0
    assert linalg.is_symmetric_finite(bad, 1e-12)[1] > 0.5
    bad[2, 2] = np.nan
    assert not linalg.is_symmetric_finite(bad, 1e-12)[0]
