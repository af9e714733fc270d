"""The agent classes, their registry and their saved files.

One interface for every agent (SARSA order, ``docs/algorithms.md`` Sec. 2)::

    a = agent.act(s)                       # choose with the current posterior
    s2, r, terminal = env.step(a) ...      # the trainer may label (s, a)
    a2 = agent.act(s2)                     # a' chosen before the update
    agent.observe(s, a, r, s2, a2, terminal, feedback)   # feedback: True, False or None

========================  ==================================================
name                      agent
========================  ==================================================
``"ktd"``                 :class:`KTDAgent` (reward only, Alg. 1)
``"ktd-fb"``              :class:`KTDFBAgent` (known rho_tp, rho_tn, Alg. 1 + 2)
``"ktd-fb-unknown"``      :class:`UnknownRhoKTDFBAgent` (Sec. 4 grid filter)
``"bql-ps"``              :class:`BQLPSAgent` (KTD + policy shaping, Sec. 5)
========================  ==================================================

Hot path.  The maths is :func:`ktdfb.maths.ktd.ktd_terms` (Alg. 1) and
:func:`ktdfb.maths.feedback_kernels.fused_feedback` (Alg. 2 after it), which the pure
``ktd_update`` and ``feedback_update`` call too, on full matrices.  An agent keeps Sigma
as its lower triangle (C order; the ``Sigma`` property returns the full matrix) and pays
one symmetric product Sigma [h, A'] and one symmetric rank-(k+1) update of the triangle
per step: the reward and feedback updates are fused (Sigma_final = beta Sigma + W D W',
W = [Sigma_bar h, G]).  ``tests/test_agents.py`` holds the agents to independent oracles
(batch Bayesian regression, exact posterior moments) and to the pure functions.  Inputs are validated before anything is changed, so a bad call leaves
the agent as it was.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
from dataclasses import asdict

import numpy as np
import scipy.optimize

from ..maths import tmvn
from ..maths.linalg import mirror_lower
from ..maths.posterior import Posterior, PosteriorGrid, PostView
from .saved import read_saved
from .config import AgentConfig
from .exploration import EXPLORATION_RULES
from ..maths.feedback_kernels import difference_gram_min_eig, fused_feedback, fused_feedback_grid
from ..maths.feedback import difference_matrix, label_weights
from ..maths.ktd import ProcessNoise, ktd_terms

__all__ = [
    "KTDAgent",
    "KTDFBAgent",
    "UnknownRhoKTDFBAgent",
    "BQLPSAgent",
    "AGENTS",
    "DISPLAY_NAMES",
    "make_agent",
    "load_agent",
    "load_greedy",
    "GreedyPolicy",
]


def _fused_terms(post, noise, h, r, sigma_r, Phi_s, action, phi_next_cols):
    """The KTD part of one fused step (Alg. 1), without reading Sigma.

    Sigma h comes from the cached Sigma Phi_s' (column a) and ``phi_next_cols`` =
    gamma Sigma phi(s', a') (or None).  Returns (beta, diag_add, mu1, Ph, s) with
    Sigma_bar = beta Sigma + diag_add I, Ph = Sigma_bar h, Sigma_1 = Sigma_bar - Ph Ph' / s.
    The feedback part (Alg. 2) is ``feedback_kernels.fused_feedback``.
    """
    Cs = post.prod_phi(Phi_s)
    return _ktd_terms(post.mu, Cs[:, action], phi_next_cols, noise, h, r, sigma_r)


def _ktd_terms(mu, Sphi, phi_next_cols, noise, h, r, sigma_r):
    """:func:`ktdfb.maths.ktd.ktd_terms` with Sigma h = ``Sphi`` - ``phi_next_cols``
    (Sigma phi(s, a) and gamma Sigma phi(s', a'), or None): one posterior or a grid."""
    return ktd_terms(mu, Sphi if phi_next_cols is None else Sphi - phi_next_cols, noise, h, r, sigma_r)


# Jitter added to S = A Sigma A', relative to its rounding level |A|^2 max diag(Sigma), when a
# posterior has collapsed to that level (assumed-density filtering shrinks the
# variance geometrically under contradictory labels at the same boundary, e.g. a
# wrong-accuracy grid point) and rounding makes S indefinite.  The features' rank is
# checked separately, so this never hides bad input.
S_JITTER = 1e-13


def _check_q_finite(q_mean, q_cov, cfg):
    """The posterior overflowed: say so, instead of acting on NaN (forgetting, Sigma_w =
    eta Sigma, multiplies the variance of every direction the data do not reach by
    1 + eta per step)."""
    if not (np.isfinite(q_mean).all() and np.isfinite(q_cov).all()):
        raise FloatingPointError(
            "the posterior's Q-values are not finite (the covariance overflowed"
            + (f": forgetting with noise_value={cfg.noise_value} grows unobserved variances by "
               f"{1 + cfg.noise_value} per step)" if cfg.noise_kind == "forgetting" else ")"))


def _check_rank(Phi, action):
    lam_min, trace = difference_gram_min_eig(np.ascontiguousarray(Phi, dtype=float), int(action))
    if lam_min <= 1e-12 * trace:
        raise ValueError("features(state) must have full row rank across actions "
                         "(D_a Phi_s is numerically rank deficient)")


class KTDAgent:
    """KTD-SARSA (Alg. 1): learns from rewards only; feedback is ignored.

    Parameters
    ----------
    features : callable state -> Phi_s (M, d); if it has ``n_actions`` and ``dim``
        attributes they are used, else pass ``n_actions`` and ``dim``.
    config : :class:`AgentConfig` (or keyword overrides of its fields)
    seed : seed of the agent's rng (tie-breaks, Thompson draws, QMC shifts)
    """

    name = "ktd"
    display_name = "KTD"
    uses_feedback = False

    def __init__(self, features, *, n_actions=None, dim=None, config: AgentConfig | None = None,
                 seed=None, **overrides):
        self._configure(features, n_actions, dim, config, seed, overrides)
        self._init_state()

    def _configure(self, features, n_actions, dim, config, seed, overrides=None):
        """Everything but the posterior (which :meth:`_init_state` or a loaded file gives)."""
        cfg = AgentConfig() if config is None else config
        if not isinstance(cfg, AgentConfig):
            raise ValueError(f"config must be an AgentConfig, got {cfg!r}"[:200])
        cfg = self.config = cfg.changed(**overrides) if overrides else cfg     # checked when made
        if not callable(features):
            raise ValueError("features must be callable: state -> Phi_s of shape (n_actions, dim)")
        self.features = features
        self.n_actions = int(n_actions if n_actions is not None else features.n_actions)
        self.dim = int(dim if dim is not None else features.dim)
        if self.n_actions < 2 or self.dim < 1:
            raise ValueError(f"n_actions must be >= 2 and dim >= 1, got {self.n_actions}, {self.dim}")
        self.noise = ProcessNoise(cfg.noise_kind, cfg.noise_value)
        self.rng = np.random.default_rng(seed)
        self._rule = EXPLORATION_RULES[cfg.exploration]
        self._phi_cache: list = []
        self._rank_checked: list = []
        self._next = None

    # ------------------------------------------------------------------ state
    def _prior(self):
        return Posterior(np.full(self.dim, self.config.prior_mean), self.config.prior_var * np.eye(self.dim))

    def _init_state(self):
        self.post = self._prior()
        self.t = 0

    @property
    def mu(self) -> np.ndarray:
        """Posterior mean of w (a copy)."""
        return self.post.mu.copy()

    @property
    def Sigma(self) -> np.ndarray:
        """Posterior covariance of w (a full symmetric copy)."""
        return self.post.full()

    # -------------------------------------------------------------- interface
    def _phi(self, state) -> np.ndarray:
        """Phi_s, checked; the last two states' features are reused (act(s') then
        observe(..., s', ...) ask for the same state), keyed by an exact copy of it."""
        key = np.array(state, dtype=float, copy=True)
        for k_, v_ in self._phi_cache:
            if k_.shape == key.shape and np.array_equal(k_, key):
                return v_
        Phi = np.asarray(self.features(state), dtype=float)
        if Phi.shape != (self.n_actions, self.dim):
            raise ValueError(f"features(state) must have shape ({self.n_actions}, {self.dim}), got {Phi.shape}")
        if not np.isfinite(Phi).all():
            raise ValueError("features(state) must be finite")
        Phi.setflags(write=False)
        self._phi_cache = [(key, Phi)] + self._phi_cache[:1]
        return Phi

    def q_posterior(self, state):
        """(q_mean (M,), q_cov (M, M)) of the Q-values in ``state``."""
        Phi = self._phi(state)
        return self._q_of(self.post, Phi)

    @staticmethod
    def _q_of(post, Phi):
        C = post.prod_phi(Phi)
        q_cov = Phi @ C
        return Phi @ post.mu, 0.5 * (q_cov + q_cov.T)

    def act(self, state) -> int:
        """Action by the exploration rule (UCB with c = 2 by default)."""
        q_mean, q_cov = self.q_posterior(state)
        _check_q_finite(q_mean, q_cov, self.config)
        self._last_q = (np.array(state, dtype=float, copy=True), q_mean, q_cov)
        return self._rule(q_mean, q_cov, self.rng, self.config.ucb_c)

    def q_of_last_act(self, state):
        """(q_mean, q_cov) that the last :meth:`act` computed, if it was for ``state`` (a
        query rule scores the step from them at no further pass over Sigma); else
        :meth:`q_posterior` of ``state``."""
        last = getattr(self, "_last_q", None)
        if last is not None and last[0].shape == np.shape(state) and np.array_equal(last[0], state):
            return last[1], last[2]
        return self.q_posterior(state)

    def trainer_accuracy(self) -> tuple[float, float]:
        """(rho_tp, rho_tn) this agent takes the trainer to have (its settings)."""
        return self.config.rho_tp, self.config.rho_tn

    def greedy(self, state) -> int:
        """argmax_a of the posterior mean (no exploration): the means alone, no pass over Sigma."""
        return int(np.argmax(self._q_mean(self._phi(state))))

    def _q_mean(self, Phi) -> np.ndarray:
        return Phi @ self.post.mu

    def _check_transition(self, action, reward, next_action, terminal, feedback):
        def check_action(name, a, allow_none=False):
            if a is None and allow_none:
                return
            if isinstance(a, bool) or not isinstance(a, (int, np.integer)) or not 0 <= a < self.n_actions:
                raise ValueError(f"{name} must be an int in [0, {self.n_actions}), got {a!r}")

        check_action("action", action)
        check_action("next_action", next_action, allow_none=bool(terminal))
        if not isinstance(reward, (int, float, np.integer, np.floating)) or not math.isfinite(reward):
            raise ValueError(f"reward must be a finite number, got {reward!r}")
        if feedback is not None and not isinstance(feedback, (bool, np.bool_)):
            raise ValueError(f"feedback must be True (good), False (bad) or None, got {feedback!r}")

    def _td(self, state, action, next_state, next_action, terminal):
        """(Phi_s, h, Phi_s' or None)."""
        Phi = self._phi(state)
        phi_sa = Phi[action]
        if terminal:
            return Phi, phi_sa.copy(), None
        Phi_next = self._phi(next_state)
        return Phi, phi_sa - self.config.gamma * Phi_next[next_action], Phi_next

    def observe(self, state, action, reward, next_state, next_action, terminal, feedback=None):
        """Absorb (s, a, r, s', a') and the optional label about (s, a).

        ``terminal``: failure or goal (h = phi(s, a), no bootstrap); a forced restart
        (time limit) is not terminal.  ``next_action`` may be None when terminal.
        """
        self._check_transition(action, reward, next_action, terminal, feedback)
        Phi, h, Phi_next = self._td(state, action, next_state, next_action, terminal)
        self._next = None if Phi_next is None else (Phi_next, int(next_action))
        self._update(Phi, int(action), float(reward), h, feedback)
        self.t += 1

    def _check_rank_once(self, Phi, action):
        """The full-row-rank check of D_a Phi_s, once per features array (the rank of
        the differences does not depend on a)."""
        if not any(P is Phi for P in self._rank_checked):
            _check_rank(Phi, action)
            self._rank_checked = [Phi] + self._rank_checked[:1]

    def _next_cols(self, post):
        """gamma Sigma phi(s', a') from the cached product of act(s'), or None if terminal."""
        if self._next is None:
            return None
        Phi_next, a2 = self._next
        return self.config.gamma * post.prod_phi(Phi_next)[:, a2]

    def _update(self, Phi, action, reward, h, feedback):
        beta, diag_add, mu1, Ph, s = _fused_terms(self.post, self.noise, h, reward, self.config.sigma_r,
                                                  Phi, action, self._next_cols(self.post))
        self.post.mu = mu1
        # Sigma = Sigma_bar - Ph Ph' / s
        self.post.update_rank1(beta, -1.0 / s, Ph, diag_add)

    # ---------------------------------------------------------------- save/load
    def _arrays(self) -> dict:
        return {"mu": self.post.mu, "Sigma": self.post.full()}

    def _saved_arrays(self) -> dict:
        """What :meth:`save` writes: Sigma as its packed lower triangle (half the bytes)."""
        return {"mu": self.post.mu, "Sigma_tril": tril_pack(self.post.L)}

    def _set_arrays(self, arrays) -> None:
        Sigma = arrays["Sigma"] if "Sigma" in arrays else tril_unpack(arrays["Sigma_tril"], self.dim)
        self.post = Posterior(arrays["mu"], Sigma)

    def save(self, path, *, domain: str | None = None, means_only: bool = False,
             max_bytes: int | None = None) -> str:
        """Write the posterior and settings to a numpy ``.npz`` file (a path or a binary
        file): Sigma as its packed lower triangle, and with unknown accuracy only the grid
        points still alive; ``domain``: the preset it learned on, recorded for
        :func:`ktdfb.runs.evaluation.load_trained`.  ``means_only`` (or a posterior of more than
        ``max_bytes``): write what greedy acting needs (the means, and the grid's weights)
        and no covariance: such a file loads as a :class:`GreedyPolicy`
        (:func:`load_greedy`), not as an agent.  Returns :meth:`posterior_digest` (of the
        whole posterior, either way)."""
        meta = {"agent": self.name, "config": asdict(self.config), "n_actions": self.n_actions,
                "dim": self.dim, "t": self.t}
        if domain is not None:
            meta["domain"] = domain
        arrays = self._saved_arrays()
        digest = _digest(arrays)
        if means_only or (max_bytes is not None and sum(a.nbytes for a in arrays.values()) > max_bytes):
            meta["means_only"] = True
            arrays = {k: v for k, v in arrays.items() if not k.startswith("Sigma")}
        np.savez(path, meta=np.array(json.dumps(meta)), **arrays)
        return digest

    def posterior_digest(self) -> str:
        """SHA-256 of the posterior as :meth:`save` writes it (names, shapes, dtypes and
        bytes): equal digests are equal posteriors bit for bit."""
        return _digest(self._saved_arrays())

    @classmethod
    def load(cls, path, features, *, seed=None):
        """An agent of this class restored from :meth:`save` (features supplied again;
        ``path`` a path, bytes or a binary file).  The file is data: its members, array
        shapes and settings are checked against ``features`` before anything it describes
        is allocated (:mod:`ktdfb.agents.saved`); ValueError, one line, if it does not fit."""
        meta, arrays = _read_agent_file(path, features)
        if meta["agent"] != cls.name:
            raise ValueError(f"{path} holds a {meta['agent']!r} agent, not {cls.name!r}")
        return cls._restore(meta, arrays, features, seed)

    @classmethod
    def _restore(cls, meta, arrays, features, seed):
        agent = cls.__new__(cls)
        agent._configure(features, meta["n_actions"], meta["dim"], meta["config"], seed)
        agent._set_arrays(arrays)
        agent.t = meta["t"]
        return agent

    @classmethod
    def _saved_shapes(cls, meta, headers, features) -> dict:
        """The arrays :meth:`save` writes, ``{name: (shape, dtype kind, required)}``
        (a file written before triangles were packed holds the full ``Sigma``)."""
        d = meta["dim"]
        if "Sigma" in headers:
            return {"mu": ((d,), "f", True), "Sigma": ((d, d), "f", True)}
        return {"mu": ((d,), "f", True), "Sigma_tril": ((d * (d + 1) // 2,), "f", True)}

    @classmethod
    def _check_saved(cls, meta, arrays) -> None:
        """Values of a loaded file's arrays that its shapes do not settle (ValueError)."""


class KTDFBAgent(KTDAgent):
    """KTD+FB with known trainer accuracy (Alg. 1 then Alg. 2, fused)."""

    name = "ktd-fb"
    display_name = "KTD+FB"
    uses_feedback = True

    def _update(self, Phi, action, reward, h, feedback):
        if feedback is None:
            return super()._update(Phi, action, reward, h, feedback)
        cfg = self.config
        w_in, w_out = label_weights(bool(feedback), cfg.rho_tp, cfg.rho_tn)
        self._check_rank_once(Phi, action)
        beta, diag_add, mu1, Ph, s = _fused_terms(self.post, self.noise, h, reward, cfg.sigma_r,
                                                     Phi, action, self._next_cols(self.post))
        if w_in == w_out:  # an uninformative label
            self.post.mu = mu1
            self.post.update_rank1(beta, -1.0 / s, Ph, diag_add)
            return
        # Alg. 2 on top of Alg. 1, compiled (feedback_kernels.fused_feedback): one pass over
        # (d, M) data, then one rank-(M) update of Sigma's triangle
        d, k = self.dim, self.n_actions - 1
        W = np.empty((d, k + 1), order="F")
        U = np.empty((d, k + 1), order="F")
        Z = np.empty((d, k + 1), order="F")
        mu2 = np.empty(d)
        sob_v, sob_s = tmvn.qmc_points(k, self.rng)
        st, _, has_z = fused_feedback(np.asfortranarray(self.post.prod_phi(Phi)), Phi, action, h, Ph, s, mu1,
                                       beta, diag_add, self.post.L, w_in, w_out, sob_v, sob_s,
                                       tmvn.DEFAULT_QMC_RTOL, tmvn.DEFAULT_QMC_MAX_POINTS, S_JITTER, W, U, Z, mu2)
        if st == 1:
            raise ValueError("the posterior covariance has lost positive definiteness beyond rounding")
        if st == 2:
            raise ValueError(f"the label has zero probability under rho_tp={cfg.rho_tp}, rho_tn={cfg.rho_tn} "
                             f"(good={bool(feedback)})")
        self.post.mu = mu2
        self.post.update(beta, U, W, diag_add, Z if has_z else None)

    def prob_optimal(self, state) -> np.ndarray:
        """Pr(a is optimal) for every action a (the alpha of Alg. 2), shape (M,)."""
        q_mean, q_cov = self.q_posterior(state)
        return _prob_optimal(q_mean, q_cov, self.rng)


def _row_max(z):
    """The maximum of each row of a (T, M) array, column by column: z.max(axis=1), which
    reduces along the short axis several times slower."""
    m = z[:, 0].copy()
    for j in range(1, z.shape[1]):
        np.maximum(m, z[:, j], out=m)
    return m


def _row_sum(e):
    """The sum of each row of a (T, M) array, bit for bit e.sum(axis=1): numpy's pairwise
    summation adds fewer than 8 terms left to right onto 0.0, so for M < 8 the columns are
    added in that order (several times faster than the reduction along the short axis)."""
    if e.shape[1] >= 8:
        return e.sum(axis=1)
    s = e[:, 0] + 0.0              # 0.0 + x: -0.0 becomes 0.0, as in numpy's sum
    for j in range(1, e.shape[1]):
        s += e[:, j]
    return s


def _prob_optimal(q_mean, q_cov, rng, rtol=tmvn.DEFAULT_QMC_RTOL, max_points=tmvn.DEFAULT_QMC_MAX_POINTS):
    """Pr(a is optimal) for each action under Q ~ N(q_mean, q_cov): M orthant probabilities
    of the differences, each to relative standard error ``rtol``."""
    M = q_mean.size
    Ds = np.stack([difference_matrix(M, a) for a in range(M)])
    means = Ds @ q_mean
    covs = Ds @ q_cov @ np.swapaxes(Ds, 1, 2)
    covs = 0.5 * (covs + np.swapaxes(covs, 1, 2))
    return tmvn.upper_orthant_prob(means, covs, np.zeros(M - 1), rng=rng, qmc_rtol=rtol, qmc_max_points=max_points)


# exp(-x) is exactly 0.0 in double precision from x = 745.14 on (below the smallest subnormal)
_UNDERFLOW_GAP = 745.2
# exp(-x) < 2**-53 from x = 36.74 on: a weight that cannot change the sum of the weights (the
# largest is 1 before normalisation) by one rounding unit
_NEGLIGIBLE_GAP = 36.8


class UnknownRhoKTDFBAgent(KTDAgent):
    """KTD+FB with unknown trainer accuracy: the N x N grid filter of Sec. 4.

    One posterior per grid point (rho_tp_i, rho_tn_i); after each label the grid
    weights are multiplied by the evidences Z_i and renormalised.  To act, the agent
    uses the moment-matched mixture of the grid posteriors (mean sum omega_i mu_i,
    covariance sum omega_i (Sigma_i + mu_i mu_i') - mu mu'): the paper does not say
    how it acts; this is the principled default of ``docs/algorithms.md`` Sec. 5.

    The N*N posteriors are a :class:`ktdfb.maths.posterior.PosteriorGrid` (one triangle per
    grid point), updated by one compiled feedback call for the whole grid and one fused
    update-and-product pass per triangle.
    """

    name = "ktd-fb-unknown"
    display_name = "KTD+FB (unknown rho)"
    uses_feedback = True

    def _init_state(self):
        g = np.asarray(self.config.rho_grid, dtype=float)
        self.rho_tp_grid, self.rho_tn_grid = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
        n = self.rho_tp_grid.size
        mus = np.full((n, self.dim), self.config.prior_mean)
        Sigmas = np.broadcast_to(self.config.prior_var * np.eye(self.dim), (n, self.dim, self.dim))
        self._grid = PosteriorGrid(mus, Sigmas)
        self.log_weights = np.full(n, -math.log(n))
        self.alive = np.arange(n)
        """indices into the full grid of the points still in the mixture"""
        self.t = 0

    def _prune(self):
        """Drop the grid points whose weight is below grid_prune x the largest, for good;
        the surviving posteriors are untouched (their arrays are only subset).

        With grid_prune = 0 (the exact filter) a point goes only when its weight relative
        to the largest underflows to zero in double precision (log-weight gap >
        ``_UNDERFLOW_GAP``): it then adds exactly nothing to any mixture, and its posterior,
        truncated again and again by labels it deems impossible (rho_tp or rho_tn = 1
        against a trainer who errs), would go on to overflow or lose positive definiteness.
        A point whose update fails that way earlier goes too if its weight is below 2**-53 of
        the largest (``_NEGLIGIBLE_GAP``; :meth:`_update`): it cannot change the mixture.
        """
        eps = self.config.grid_prune
        lw = self.log_weights
        gap = -math.log(eps) if eps > 0.0 else _UNDERFLOW_GAP
        keep = np.flatnonzero(lw >= lw.max() - gap)
        if keep.size < lw.size:
            self._keep(keep)

    def _keep(self, keep):
        """Keep only the grid points ``keep`` (indices into the current grid), renormalised."""
        self.alive, self.rho_tp_grid, self.rho_tn_grid = self.alive[keep], self.rho_tp_grid[keep], \
            self.rho_tn_grid[keep]
        lw = self.log_weights[keep]
        self.log_weights = lw - np.logaddexp.reduce(lw)
        self._grid.keep(keep)

    @property
    def posts(self):
        """The grid posteriors (objects with ``mu`` and ``full()``), aligned with the grid."""
        g = self._grid
        return [PostView(lambda i=i: g.mus[i], lambda i=i: g.full(i)) for i in range(g.mus.shape[0])]

    @property
    def weights(self) -> np.ndarray:
        """Pr(rho_i | data) over the grid, shape (N*N,), aligned with rho_tp_grid, rho_tn_grid."""
        return np.exp(self.log_weights)

    def trainer_accuracy(self) -> tuple[float, float]:
        """The posterior means of rho_tp and rho_tn over the grid."""
        w = self.weights
        return float(w @ self.rho_tp_grid), float(w @ self.rho_tn_grid)

    def rho_posterior(self) -> np.ndarray:
        """The grid weights as an (N, N) array [rho_tp index, rho_tn index] (0 where a
        point was pruned)."""
        n = len(self.config.rho_grid)
        full = np.zeros(n * n)
        full[self.alive] = self.weights
        return full.reshape(n, n)

    def _all_moments(self):
        g = self._grid
        return g.mus, np.stack([g.full(i) for i in range(g.mus.shape[0])])

    @property
    def mu(self):
        return self.weights @ self._all_moments()[0]

    @property
    def Sigma(self):
        w = self.weights
        mus, Sigmas = self._all_moments()
        m = w @ mus
        S = np.einsum("n,nij->ij", w, Sigmas) + (mus.T * w) @ mus - np.outer(m, m)
        return 0.5 * (S + S.T)

    def _q_mean(self, Phi) -> np.ndarray:
        return self.weights @ (self._grid.mus @ Phi.T)      # as q_posterior's mean

    def q_posterior(self, state):
        Phi = self._phi(state)
        w = self.weights
        qm = self._grid.mus @ Phi.T
        qc = self._grid.prod_phi(Phi) @ Phi.T                        # (Phi Sigma_i Phi')'
        qc = 0.5 * (qc + np.swapaxes(qc, 1, 2))
        q_mean = w @ qm
        q_cov = np.einsum("n,nij->ij", w, qc) + (qm.T * w) @ qm - np.outer(q_mean, q_mean)
        return q_mean, 0.5 * (q_cov + q_cov.T)

    def _update(self, Phi, action, reward, h, feedback):
        if feedback is not None:
            self._check_rank_once(Phi, action)
        cfg, g = self.config, self._grid
        next_cols = None
        if self._next is not None:
            Phi_next, a2 = self._next
            next_cols = cfg.gamma * g.prod_phi(Phi_next)[:, a2, :]
        CT = g.prod_phi(Phi)
        beta, diag_add, mu1, Ph, s = _ktd_terms(g.mus, CT[:, action, :], next_cols, self.noise, h, reward, cfg.sigma_r)
        if feedback is None:
            g.mus = mu1
            g.update_rank1(beta, -1.0 / s, Ph, diag_add)
            return
        # the compiled Alg. 2 step for every grid point in one call
        # (feedback_kernels.fused_feedback_grid), one QMC point set for all; nothing is written
        # until every grid point has succeeded
        d, k = self.dim, self.n_actions - 1
        sob_v, sob_s = tmvn.qmc_points(k, self.rng)
        g.apply_all()   # a no-op after act(); the kernel may read the diagonals
        while True:
            n = g.mus.shape[0]
            w_in = np.where(feedback, self.rho_tp_grid, 1.0 - self.rho_tp_grid)
            w_out = np.where(feedback, 1.0 - self.rho_tn_grid, self.rho_tn_grid)
            WT, UT, ZT = (np.empty((n, k + 1, d)) for _ in range(3))
            mu2, logZ, has_z = np.empty((n, d)), np.empty(n), np.zeros(n, dtype=bool)
            st, i = fused_feedback_grid(CT, Phi, action, h, Ph, s, mu1, beta, diag_add, g.Ls, w_in, w_out,
                                         sob_v, sob_s, tmvn.DEFAULT_QMC_RTOL, tmvn.DEFAULT_QMC_MAX_POINTS,
                                         S_JITTER, WT, UT, ZT, mu2, logZ, has_z)
            if st == 0:
                break
            if self.log_weights.max() - self.log_weights[i] <= _NEGLIGIBLE_GAP:
                if st == 1:
                    raise ValueError("the posterior covariance has lost positive definiteness beyond rounding")
                raise ValueError("the label has zero probability under rho_tp, rho_tn "
                                 f"(good={bool(feedback)}, rho_tp={self.rho_tp_grid[i]}, "
                                 f"rho_tn={self.rho_tn_grid[i]})")
            # a grid point whose weight cannot change the mixture (below 2**-53 of the largest)
            # and whose posterior has collapsed under labels it deems (nearly) impossible
            # leaves the grid, as an underflowed one does; the step is redone without it
            keep = np.delete(np.arange(n), i)
            self._keep(keep)
            CT, Ph, s, mu1 = CT[keep], Ph[keep], s[keep], mu1[keep]
        g.mus = mu2
        g.update(beta, UT, WT, ZT, has_z, diag_add)
        lw = self.log_weights + logZ
        self.log_weights = lw - np.logaddexp.reduce(lw)
        self._prune()

    def _arrays(self):
        mus, Sigmas = self._all_moments()
        out = {"mus": mus, "Sigmas": Sigmas, "log_weights": self.log_weights}
        if self.alive.size < len(self.config.rho_grid) ** 2:   # pruned: which points survive
            out["alive"] = self.alive
        return out

    def _saved_arrays(self):
        # each distinct triangle once: until the first label every grid point holds the same
        # posterior (reward-only updates do not depend on rho), and a point's index says which
        g = self._grid
        rows, index, seen = [], np.empty(g.mus.shape[0], dtype=np.int64), {}
        for i in range(g.mus.shape[0]):
            packed = tril_pack(g.L(i))
            key = hashlib.sha256(memoryview(packed).cast("B")).digest()
            if key not in seen or not np.array_equal(rows[seen[key]], packed):
                seen[key] = len(rows)
                rows.append(packed)
            index[i] = seen[key]
        out = {"mus": g.mus, "Sigmas_tril": np.stack(rows), "log_weights": self.log_weights}
        if len(rows) < g.mus.shape[0]:
            out["Sigmas_index"] = index
        if self.alive.size < len(self.config.rho_grid) ** 2:   # only the points still alive
            out["alive"] = self.alive
        return out

    def _set_arrays(self, arrays):
        g = np.asarray(self.config.rho_grid, dtype=float)
        tp, tn = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
        # a pruned grid names its surviving points; else every point survives
        self.alive = np.array(arrays["alive"], dtype=np.int64) if "alive" in arrays else np.arange(tp.size)
        self.rho_tp_grid, self.rho_tn_grid = tp[self.alive], tn[self.alive]
        if "Sigmas" in arrays:
            Sigmas = arrays["Sigmas"]
        else:
            packed = arrays["Sigmas_tril"]
            index = arrays.get("Sigmas_index", np.arange(packed.shape[0]))
            Sigmas = np.empty((index.size, self.dim, self.dim))
            for i, j in enumerate(index.tolist()):
                tril_unpack(packed[j], self.dim, out=Sigmas[i])
        self._grid = PosteriorGrid(arrays["mus"], Sigmas)
        self.log_weights = np.array(arrays["log_weights"], dtype=float)

    @classmethod
    def _saved_shapes(cls, meta, headers, features) -> dict:
        n, d = len(meta["config"].rho_grid) ** 2, meta["dim"]
        m = headers.get("log_weights", (n,))[:1] or (n,)
        m = m[0]
        if not 1 <= m <= n:
            raise ValueError(f"a saved unknown-accuracy agent holds 1 to {n} grid points, not {m}")
        u = (headers.get("Sigmas_tril") or (m,))[0] if "Sigmas_index" in headers else m
        if not 1 <= u <= m:
            raise ValueError(f"a saved unknown-accuracy agent holds 1 to {m} distinct covariances, not {u}")
        cov = ({"Sigmas": ((m, d, d), "f", True)} if "Sigmas" in headers
               else {"Sigmas_tril": ((u, d * (d + 1) // 2), "f", True), "Sigmas_index": ((m,), "i", u < m)})
        return {"mus": ((m, d), "f", True), **cov, "log_weights": ((m,), "f", True), "alive": ((m,), "i", m < n)}

    @classmethod
    def _check_saved(cls, meta, arrays) -> None:
        n = len(meta["config"].rho_grid) ** 2
        alive = arrays.get("alive")
        if alive is not None and (alive.min() < 0 or alive.max() >= n or (np.diff(alive) <= 0).any()):
            raise ValueError(f"alive must be increasing grid indices in [0, {n})")
        index = arrays.get("Sigmas_index")
        if index is not None and (index.min() < 0 or index.max() >= arrays["Sigmas_tril"].shape[0]):
            raise ValueError("Sigmas_index must name rows of Sigmas_tril")
        lw = arrays["log_weights"]
        if np.isnan(lw).any() or (lw == np.inf).any() or not np.isfinite(lw).any():
            raise ValueError("log_weights must be log-probabilities (no NaN or +inf, one finite at least)")


class BQLPSAgent(KTDAgent):
    """BQL+PS baseline (Sec. 5; ``docs/algorithms.md`` Sec. 6).

    KTD for the rewards, plus a softmax feedback policy pi_v(s, a) = softmax_a(phi(s, a)' v)
    refitted after every label by L-BFGS (warm-started, ``bqlps_maxiter`` iterations) to
    maximise sum_t log Pr(label_t | v) - lambda ||v||^2 with
    Pr(good) = rho_tp pi + (1 - rho_tn)(1 - pi).  Policy shaping: the action is
    *sampled* from the normalised product of pi_R (the probability that each action is
    optimal under the KTD posterior) and pi_v.  lambda defaults to 1e-3 (the paper does
    not give it).  With action-blocked features (an object with ``state_features`` and
    ``n_features``, e.g. :class:`ktdfb.agents.features.ActionBlockedRBF`) only psi(s) of each
    labelled state is stored; otherwise the whole Phi_s.
    """

    name = "bql-ps"
    display_name = "BQL+PS"
    uses_feedback = True

    def _init_state(self):
        super()._init_state()
        self.v = np.zeros(self.dim)
        self._init_state_history()

    def _init_state_history(self):
        # the label history in arrays of doubling capacity: rows [:n_labels] are the labels
        shape = (self.dim // self.n_actions,) if self._blocked() else (self.n_actions, self.dim)
        self._hist_phi = np.empty((16, *shape))
        self._hist_a = np.empty(16, dtype=np.int64)
        self._hist_f = np.empty(16, dtype=bool)
        self.n_labels = 0
        self._fitted_at = 0       # n_labels at the last refit

    def _push_label(self, x, action, good):
        n = self.n_labels
        if n == self._hist_a.shape[0]:
            grow = lambda a: np.concatenate([a, np.empty_like(a)])   # noqa: E731
            self._hist_phi, self._hist_a, self._hist_f = grow(self._hist_phi), grow(self._hist_a), grow(self._hist_f)
        self._hist_phi[n], self._hist_a[n], self._hist_f[n] = x, action, good
        self.n_labels = n + 1

    def _refit_due(self) -> bool:
        """After every label (``bqlps_refit_labels`` = 0), or up to R = bqlps_refit_labels
        labels and then once per n_labels / R new labels."""
        R = self.config.bqlps_refit_labels
        n = self.n_labels
        return R == 0 or n <= R or n - self._fitted_at >= n / R

    def feedback_policy(self, Phi) -> np.ndarray:
        z = Phi @ self.v
        z = np.exp(z - z.max())
        return z / z.sum()

    def act(self, state) -> int:
        Phi = self._phi(state)
        q_mean, q_cov = self._q_of(self.post, Phi)
        _check_q_finite(q_mean, q_cov, self.config)
        self._last_q = (np.array(state, dtype=float, copy=True), q_mean, q_cov)
        pi_r = _prob_optimal(q_mean, q_cov, self.rng)
        pi = pi_r * self.feedback_policy(Phi)
        tot = pi.sum()
        pi = pi / tot if tot > 0 and np.isfinite(tot) else np.full(self.n_actions, 1.0 / self.n_actions)
        return int(self.rng.choice(self.n_actions, p=pi))

    def _label_terms(self, acts, good):
        """What the objective needs of the labels alone, computed once per refit: c0 and c1
        of Pr(label_t | v) = c0_t + c1_t pi_t, and the taken actions as one-hot rows."""
        cfg = self.config
        c0 = np.where(good, 1.0 - cfg.rho_tn, cfg.rho_tn)
        c1 = np.where(good, cfg.rho_tp - (1.0 - cfg.rho_tn), (1.0 - cfg.rho_tp) - cfg.rho_tn)
        idx = np.arange(len(acts))
        onehot = np.zeros((len(acts), self.n_actions))
        onehot[idx, acts] = 1.0
        return c0, c1, idx, onehot

    def _objective(self, v, Phis, acts, good, terms=None):
        """Negative penalised log-likelihood of the labels and its gradient in v.

        Phis: (T, M, d) features of the labelled states, or (T, n_features) state
        features when the features are action-blocked (``state_features``): then
        phi(s, a)' v = psi(s)' v_a and everything is a (T, n) x (n, M) product.
        ``terms``: :meth:`_label_terms` of (acts, good), when the caller has them.
        """
        cfg = self.config
        M = self.n_actions
        c0, c1, idx, onehot = self._label_terms(acts, good) if terms is None else terms
        if Phis.ndim == 2:
            V = v.reshape(M, -1).T                           # (n, M)
            z = Phis @ V
        else:
            z = np.einsum("tmd,d->tm", Phis, v)
        z = z - _row_max(z)[:, None]
        e = np.exp(z)
        pol = e / _row_sum(e)[:, None]
        pi = pol[idx, acts]
        lik = np.maximum(c0 + c1 * pi, 1e-300)
        f = -np.log(lik).sum() + cfg.bqlps_lambda * v @ v
        # d pi_t / d v = pi_t (phi(s_t, a_t) - sum_b pol_tb phi(s_t, b))
        coef = -(c1 / lik) * pi                           # (T,)
        wts = coef[:, None] * (onehot - pol)              # (T, M)
        if Phis.ndim == 2:
            grad = (Phis.T @ wts).T.ravel()
        else:
            grad = np.einsum("tm,tmd->d", wts, Phis)
        return f, grad + 2.0 * cfg.bqlps_lambda * v

    def _blocked(self):
        return _action_blocked(self.features, self.n_actions, self.dim)

    def _update(self, Phi, action, reward, h, feedback):
        super()._update(Phi, action, reward, h, None)
        if feedback is None:
            return
        nf = self.dim // self.n_actions
        # action-blocked features: keep psi(s) (the block of the taken action) only
        self._absorb_label(Phi[action, action * nf:(action + 1) * nf] if self._blocked() else Phi, action,
                           bool(feedback))

    def _absorb_label(self, x, action, good):
        """Store a label (x: psi(s) or Phi_s) and refit v when the schedule says so."""
        self._push_label(x, action, good)
        if not self._refit_due():
            return
        n = self.n_labels
        res = self._refit(self._hist_phi[:n], self._hist_a[:n], self._hist_f[:n])
        self._fitted_at = n
        if np.isfinite(res.x).all():
            self.v = res.x

    def _refit(self, Phis, acts, good):
        """L-BFGS on the whole label history from the current v (warm start): each of its
        ~maxiter evaluations reads the history once, so a refit costs O(labels so far);
        ``_refit_due`` spaces the refits so that a label costs O(bqlps_refit_labels)
        (docs/performance.md, benchmarks/bqlps.py)."""
        return scipy.optimize.minimize(self._objective, self.v, jac=True, method="L-BFGS-B",
                                       args=(Phis, acts, good, self._label_terms(acts, good)),
                                       options={"maxiter": self.config.bqlps_maxiter})

    def _arrays(self):
        return {**super()._arrays(), **self._label_arrays()}

    def _saved_arrays(self):
        return {**super()._saved_arrays(), **self._label_arrays()}

    def _label_arrays(self):
        out = {}
        n = self.n_labels
        out["v"] = self.v
        out["hist_phi"] = self._hist_phi[:n].copy()
        out["hist_a"] = self._hist_a[:n].copy()
        out["hist_f"] = self._hist_f[:n].copy()
        out["fitted_at"] = np.array(self._fitted_at)
        return out

    def _set_arrays(self, arrays):
        super()._set_arrays(arrays)
        self.v = np.array(arrays["v"], dtype=float)
        self._init_state_history()
        for x, a, f in zip(arrays["hist_phi"], arrays["hist_a"], arrays["hist_f"]):
            self._push_label(x, int(a), bool(f))
        # a file written before refits were spaced out was refitted at its last label
        self._fitted_at = int(arrays["fitted_at"]) if "fitted_at" in arrays else self.n_labels

    @classmethod
    def _saved_shapes(cls, meta, headers, features) -> dict:
        d, M = meta["dim"], meta["n_actions"]
        L = (headers.get("hist_a") or (0,))[0]
        if not 0 <= L <= meta["t"]:
            raise ValueError(f"a BQL+PS agent of {meta['t']} steps holds at most {meta['t']} labels, not {L}")
        row = (d // M,) if _action_blocked(features, M, d) else (M, d)
        return {**super()._saved_shapes(meta, headers, features), "v": ((d,), "f", True),
                "hist_phi": ((L, *row), "f", True), "hist_a": ((L,), "i", True), "hist_f": ((L,), "b", True),
                "fitted_at": ((), "i", False)}

    @classmethod
    def _check_saved(cls, meta, arrays) -> None:
        a, M = arrays["hist_a"], meta["n_actions"]
        if a.size and (a.min() < 0 or a.max() >= M):
            raise ValueError(f"hist_a must hold actions in [0, {M})")
        if "fitted_at" in arrays and not 0 <= int(arrays["fitted_at"]) <= a.size:
            raise ValueError(f"fitted_at must be in [0, {a.size}]")


AGENTS = {cls.name: cls for cls in (KTDAgent, KTDFBAgent, UnknownRhoKTDFBAgent, BQLPSAgent)}
DISPLAY_NAMES = {name: cls.display_name for name, cls in AGENTS.items()}
"""each agent's name in tables, figures and the live page"""


def make_agent(name: str, features, **kwargs):
    """An agent by name: 'ktd', 'ktd-fb', 'ktd-fb-unknown' or 'bql-ps'."""
    if name not in AGENTS:
        raise ValueError(f"agent must be one of {sorted(AGENTS)}, got {name!r}")
    return AGENTS[name](features, **kwargs)


def load_agent(path, features, *, seed=None):
    """Restore any agent saved with ``agent.save(path)`` (a path, bytes or a binary file),
    checked against ``features`` before anything it describes is allocated
    (:meth:`KTDAgent.load`)."""
    meta, arrays = _read_agent_file(path, features)
    return AGENTS[meta["agent"]]._restore(meta, arrays, features, seed)


class GreedyPolicy:
    """What acting greedily needs of a saved agent, and no more: its posterior means (the
    grid's means and weights with unknown accuracy), not its covariances.  ``greedy``
    gives the action the full agent's :meth:`KTDAgent.greedy` gives."""

    def __init__(self, name, features, mus, log_weights=None):
        self.name, self.features = name, features
        self.mus = np.atleast_2d(mus)
        self.weights = None if log_weights is None else np.exp(log_weights - np.logaddexp.reduce(log_weights))
        self.t = None

    def greedy(self, state) -> int:
        Phi = np.asarray(self.features(state), dtype=float)
        if self.weights is None:
            return int(np.argmax(Phi @ self.mus[0]))
        return int(np.argmax(self.weights @ (self.mus @ Phi.T)))


def load_greedy(path, features) -> GreedyPolicy:
    """The :class:`GreedyPolicy` of a saved agent: the file checked as :func:`load_agent`
    checks it, but only its means (and grid weights) read."""
    meta, arrays = _read_agent_file(path, features, only=("mu", "mus", "log_weights"))
    if "mus" in arrays:
        return GreedyPolicy(meta["agent"], features, arrays["mus"], arrays["log_weights"])
    return GreedyPolicy(meta["agent"], features, arrays["mu"])


def _digest(arrays: dict) -> str:
    h = hashlib.sha256()
    for name, a in sorted(arrays.items()):
        a = np.ascontiguousarray(a)
        h.update(f"{name}:{a.dtype.str}:{a.shape};".encode())
        h.update(a.data.cast("B"))
    return h.hexdigest()


@functools.lru_cache(maxsize=4)
def _tril_index(d: int):
    return np.tril_indices(d)


def tril_pack(L: np.ndarray) -> np.ndarray:
    """The lower triangle of the square ``L`` as a vector, row by row."""
    return L[_tril_index(L.shape[0])]


def tril_unpack(packed: np.ndarray, d: int, out: np.ndarray | None = None) -> np.ndarray:
    """The symmetric (d, d) matrix whose lower triangle, row by row, is ``packed``."""
    S = np.empty((d, d)) if out is None else out
    S[_tril_index(d)] = packed
    mirror_lower(S)
    return S


def _action_blocked(features, n_actions, dim) -> bool:
    """``features`` are action-blocked: psi(s) per action (BQL+PS then keeps psi(s) only)."""
    return (hasattr(features, "state_features") and getattr(features, "n_features", None) is not None
            and features.n_features * n_actions == dim)


def _read_agent_file(path, features, only=None):
    """(meta with its config an AgentConfig, arrays) of a saved agent, checked
    (:func:`ktdfb.agents.saved.read_saved`): the agent's name, its settings, every array's shape
    against ``features`` and the values its class checks.  ValueError, one line."""
    where = path if isinstance(path, (str, os.PathLike)) else "the saved agent"
    try:
        n_actions, dim = int(features.n_actions), int(features.dim)
    except AttributeError:
        raise ValueError("features must have n_actions and dim to load a saved agent into") from None

    def shapes(meta, headers):
        if meta["agent"] not in AGENTS:
            raise ValueError(f"unknown agent {meta['agent']!r}"[:120])
        cfg = dict(meta["config"])
        if isinstance(cfg.get("rho_grid"), list):
            cfg["rho_grid"] = tuple(cfg["rho_grid"])
        try:
            meta["config"] = AgentConfig(**cfg)
        except (TypeError, ValueError) as e:
            raise ValueError(f"settings that are not an agent's ({e})"[:300]) from None
        if len(meta["config"].rho_grid) > MAX_RHO_GRID:
            raise ValueError(f"rho_grid of {len(meta['config'].rho_grid)} values (at most {MAX_RHO_GRID})")
        want = AGENTS[meta["agent"]]._saved_shapes(meta, headers, features)
        if meta.get("means_only"):
            if only is None:
                raise ValueError(MEANS_ONLY)
            want = {k: v for k, v in want.items() if not k.startswith("Sigma")}
        return want

    try:
        meta, arrays = read_saved(path, n_actions=n_actions, dim=dim, shapes=shapes, only=only)
        if only is None:
            AGENTS[meta["agent"]]._check_saved(meta, arrays)
        elif "log_weights" in arrays:
            UnknownRhoKTDFBAgent._check_saved(meta, arrays)
    except ValueError as e:
        msg = str(e)
        raise ValueError(msg if msg.startswith(str(where)) else f"{where}: {msg}") from None
    return meta, arrays


MEANS_ONLY = ("holds the means only (what greedy acting needs), not the covariances: load it with "
              "load_greedy, or rebuild the whole agent by replaying its session (ktdfb replay ID --store "
              "STORE --save-agent PATH)")

MAX_RHO_GRID = 21
"""the longest ``rho_grid`` a saved agent may have (21 values: a grid of step 0.05 over
[0, 1]); the default has 6"""
