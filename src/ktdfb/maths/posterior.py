"""Covariance storage of the agents (private): a posterior N(mu, Sigma) kept as Sigma's
lower triangle, with its update recorded and applied at the next read, its products with
the features cached and carried across one update, and the unknown-accuracy agent's grid
of such posteriors updated in lockstep.

The agents (:mod:`ktdfb.agents`) hold one :class:`Posterior` (or one
:class:`PosteriorGrid`) and never touch the triangle themselves.  The passes over it are
BLAS (``dsyr``, ``dsyrk``, ``dsyr2k``, ``dsymv``) below ``FUSED_MIN_DIM`` and the compiled
one-pass kernel of :mod:`ktdfb.maths.linalg` from there on and for the grid.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import blas

from .linalg import mirror_lower, sym_update_prod_t

__all__: list[str] = []  # private module


# Up to this many right-hand sides, Sigma X is a loop of dsymv (level 2): OpenBLAS's
# dsymm costs about one full pass over Sigma even for one column (benchmarks/agents.py
# and docs/performance.md give the measurements behind this choice).
SYMV_MAX_COLUMNS = 8


def cached_product(post, Phi, carry, compute):
    """A posterior's product with Phi (``post``: a :class:`Posterior` or
    :class:`PosteriorGrid`): cached for the last two feature arrays, carried across one
    recorded update by ``carry(C, Phi, post.last)``, else ``compute()``."""
    for i, (P, C, ver) in enumerate(post.cache):
        if P is Phi:
            if ver == post.version:
                return C
            if ver == post.version - 1 and post.last is not None:
                C = carry(C, Phi, post.last)
                post.cache[i] = (P, C, post.version)
                return C
    C = compute()
    post.cache = [(Phi, C, post.version)] + [e for e in post.cache if e[0] is not Phi][:1]
    return C


def carry_product(C, Phi, last):
    """Sigma_new Phi' from C = Sigma Phi' across one recorded update (beta, q, U, W):
    Sigma_new = beta Sigma + q I + (U W' + W U') / 2."""
    beta, q, U, W = last
    C = beta * C + (U @ (W.T @ Phi.T) + W @ (U.T @ Phi.T)) * 0.5
    if q:
        C += q * Phi.T
    return C


def carry_product_t(CT, Phi, last):
    """(Sigma_new Phi')' from CT = (Sigma Phi')' across one recorded update last = (beta,
    q, U, W) with Sigma_new = beta Sigma + q I + (U W' + W U') / 2; U, W (d, r), or
    stacked (n, d, r) with CT (n, M, d)."""
    beta, q, U, W = last
    UT, WT = np.swapaxes(U, -1, -2), np.swapaxes(W, -1, -2)
    C = beta * CT + ((Phi @ W) @ UT + (Phi @ U) @ WT) * 0.5
    if q:
        C += q * Phi
    return C


# From this dimension on, a posterior's recorded update and its next product are one
# compiled pass over the triangle (``linalg.sym_update_prod_t``) instead of BLAS's
# update pass and one dsymv pass per action: the triangle no longer fits in cache, so
# each BLAS pass reads it from memory again (docs/performance.md, "Real trials").  The
# classic domains (d <= 768) stay on the BLAS path, which their stored results used.
FUSED_MIN_DIM = 1024


def no_update(d):
    """The identity update in ``sym_update_prod_t``'s form (a product-only pass)."""
    none = np.empty((0, d))
    return (1.0, 0.0, none, none, True, 0.0)


class Posterior:
    """N(mu, Sigma) with Sigma's lower triangle (C order) authoritative.

    Sigma Phi_s' products are cached per features object for the last two states and
    carried across one update by its low-rank factors (Sigma_new Phi' = beta Sigma Phi'
    + q Phi' + (U W' + W U') Phi' / 2), so in the SARSA loop the only pass that reads
    Sigma is act()'s; observe() reuses it.

    An update of Sigma is recorded at once (version, factors) but applied to the
    triangle at its next read (``L``), i.e. in the next act(), right before that act's
    products: the write and the read of Sigma then follow each other.  At d >=
    ``FUSED_MIN_DIM`` the two are one pass (``linalg.sym_update_prod_t``); below it, the
    BLAS update (dsyr, dsyrk or dsyr2k) and then one dsymv per column.
    """

    __slots__ = ("mu", "_L", "version", "last", "cache", "_pending", "fused")

    def __init__(self, mu, Sigma):
        self.mu = np.array(mu, dtype=float)
        self._L = np.array(Sigma, dtype=float, order="C")
        self.version = 0
        self.last = None
        self.cache: list = []
        self._pending = None
        self.fused = self._L.shape[0] >= FUSED_MIN_DIM

    @property
    def L(self) -> np.ndarray:
        """The current lower triangle (any recorded update applied first)."""
        if self._pending is not None:
            self._apply()
        return self._L

    def _apply(self):
        kind, beta, c, U, W, diag_add = self._pending
        self._pending = None
        if self.fused:
            none = np.empty((0, self._L.shape[0]))
            sym_update_prod_t(self._L, *fused_form(kind, beta, c, U, W, diag_add), none, none)
            return
        if kind == "syr":      # beta = 1, Sigma + c u u'
            blas.dsyr(c, U, a=self._L.T, lower=0, overwrite_a=1)
        elif kind == "syrk":   # beta Sigma + c Z Z' (Z = U)
            blas.dsyrk(c, U, beta=beta, c=self._L.T, trans=0, lower=0, overwrite_c=1)
        else:                  # beta Sigma + (U W' + W U') / 2
            blas.dsyr2k(0.5, U, W, beta=beta, c=self._L.T, trans=0, lower=0, overwrite_c=1)
        if diag_add:
            self._L[np.diag_indices_from(self._L)] += diag_add

    def prod(self, X):
        """Sigma @ X for X (d, c), reading one triangle (one fused pass, dsymv per column,
        or dsymm)."""
        if self.fused:
            XT = np.ascontiguousarray(X.T)
            outT = np.empty(XT.shape)
            pending, self._pending = self._pending, None
            upd = no_update(XT.shape[1]) if pending is None else fused_form(*pending)
            sym_update_prod_t(self._L, *upd, XT, outT)
            return outT.T
        L = self.L
        if X.shape[1] <= SYMV_MAX_COLUMNS:
            out = np.empty(X.shape, order="F")
            for j in range(X.shape[1]):
                out[:, j] = blas.dsymv(1.0, L.T, X[:, j], lower=0)
            return out
        return blas.dsymm(1.0, L.T, np.asfortranarray(X), side=0, lower=0)

    def prod_phi(self, Phi):
        """Sigma Phi' (d, M) at the current version, from the cache when possible."""
        return cached_product(self, Phi, carry_product, lambda: self.prod(Phi.T))

    def full(self):
        S = self.L.copy()
        mirror_lower(S)
        return S

    def _record(self, pending, beta, q, U, W):
        if self._pending is not None:
            self._apply()
        self._pending = pending
        self.version += 1
        self.last = (beta, q, U, W)

    def update_rank1(self, beta, c, w, diag_add):
        """Sigma <- beta Sigma + c w w' (+ diag_add I): one dsyr when beta = 1."""
        if beta != 1.0:
            return self.update(beta, c * w[:, None], w[:, None], diag_add)
        self._record(("syr", 1.0, c, w, None, diag_add), 1.0, diag_add, c * w[:, None], w[:, None])

    def update(self, beta, U, W, diag_add, Z=None):
        """Sigma <- beta Sigma + (U W' + W U') / 2 (+ diag_add I), on the triangle (``dsyr2k``),
        or, when the feedback kernel found the update negative semidefinite and wrote its
        factor ``Z`` (= the same update as -Z Z'), one ``dsyrk``: half the flops (measured
        0.18 against 0.35 ms at d = 768, rank 3)."""
        Uf, Wf = np.asfortranarray(U), np.asfortranarray(W)
        if Z is not None:
            pending = ("syrk", beta, -1.0, Z, None, diag_add)
        else:
            pending = ("syr2k", beta, 0.0, Uf, Wf, diag_add)
        self._record(pending, beta, diag_add, Uf, Wf)


def fused_form(kind, beta, c, U, W, diag_add):
    """A recorded update of :class:`Posterior` as ``sym_update_prod_t``'s (beta, c, F, G,
    same, diag_add), whose update is beta L + c (F' G + G' F) + diag_add I."""
    if kind == "syr":       # Sigma + c u u' = Sigma + (c / 2) (u u' + u u')
        F = U.reshape(1, -1)
        return (1.0, 0.5 * c, F, F, True, diag_add)
    if kind == "syrk":      # beta Sigma + c Z Z'
        F = np.ascontiguousarray(U.T)
        return (beta, 0.5 * c, F, F, True, diag_add)
    return (beta, 0.5, np.ascontiguousarray(U.T), np.ascontiguousarray(W.T), False, diag_add)


def _compact(arr: np.ndarray, idx) -> np.ndarray:
    """``arr[idx]`` (rows along the first axis) in ``arr``'s own memory: the kept rows move
    down in order and a leading view is returned, so dropping grid points allocates
    nothing (a copy would hold the old and the new grid at once: 4 GB for the octopus'
    36 points).  ``idx`` must be increasing (as pruning gives); otherwise a copy."""
    idx = np.asarray(idx, dtype=np.int64)
    if idx.size and (np.diff(idx) <= 0).any():
        return np.ascontiguousarray(arr[idx])
    for j, i in enumerate(idx.tolist()):
        if i != j:
            arr[j] = arr[i]
    return arr[: idx.size]


class PosteriorGrid:
    """n posteriors N(mu_i, Sigma_i) updated in lockstep: the unknown-accuracy agent's grid.

    The scheme of :class:`Posterior` (triangles authoritative, an update recorded at once
    and applied at the next read, Sigma_i Phi' carried across one update by its factors),
    with two differences measured in docs/performance.md:

    * everything that is not a pass over a triangle is done for all grid points at once:
      means (n, d), cached products (n, M, d) = (Sigma_i Phi')', factors (n, r, d), one
      compiled feedback call (``feedback_kernels.fused_feedback_grid``); the Python and numpy
      overhead per step no longer grows with n (it was ~5 ms of a 44 ms step at d = 768);
    * the recorded update and the next product are one compiled pass over each triangle
      (``linalg.sym_update_prod_t``), not BLAS's update pass and one dsymv pass per
      action: the n triangles do not fit in L2, so each is read and written once per step.
      Every application of an update (``L``, ``full``, the product) goes through that
      kernel, so a posterior does not depend on which read applied it.
    """

    __slots__ = ("mus", "Ls", "version", "last", "cache", "pending")

    def __init__(self, mus, Sigmas):
        self.mus = np.array(mus, dtype=float)
        self.Ls = np.array(Sigmas, dtype=float, order="C")     # (n, d, d), lower triangles
        self.version = 0
        self.last = None
        self.cache: list = []
        self.pending: list = [None] * self.mus.shape[0]

    def L(self, i) -> np.ndarray:
        """Grid point i's current triangle (its recorded update applied first)."""
        if self.pending[i] is not None:
            none = np.empty((0, self.Ls.shape[1]))
            sym_update_prod_t(self.Ls[i], *self.pending[i], none, none)
            self.pending[i] = None
        return self.Ls[i]

    def apply_all(self):
        for i in range(len(self.pending)):
            self.L(i)

    def keep(self, idx):
        """Only the grid points ``idx`` from now on: every per-point array subset, the
        recorded updates and cached products included (nothing recomputed)."""
        self.mus = self.mus[idx]
        self.Ls = _compact(self.Ls, idx)
        self.pending = [self.pending[i] for i in idx]
        self.cache = [(P, C[idx], ver) for P, C, ver in self.cache]
        if self.last is not None:
            beta, q, U, W = self.last
            self.last = (beta, q, U[idx], W[idx])

    def full(self, i):
        S = self.L(i).copy()
        mirror_lower(S)
        return S

    def prod_phi(self, Phi):
        """(Sigma_i Phi')' for every grid point, (n, M, d), at the current version."""
        return cached_product(self, Phi, carry_product_t, lambda: self._products(Phi))

    def _products(self, Phi):
        n, (M, d) = self.mus.shape[0], Phi.shape
        CT = np.empty((n, M, d))
        identity = no_update(d)
        for i in range(n):   # the recorded update and the product in one pass over the triangle
            upd = self.pending[i] or identity
            sym_update_prod_t(self.Ls[i], *upd, Phi, CT[i])
            self.pending[i] = None
        return CT

    def _record(self, pendings, last):
        self.apply_all()   # a step without a read in between
        self.pending = pendings
        self.version += 1
        self.last = last

    def update_rank1(self, beta, c, Ph, diag_add):
        """Sigma_i <- beta Sigma_i + c_i Ph_i Ph_i' (+ diag_add I) for all i (c (n,), Ph (n, d))."""
        pend = [(beta, 0.5 * float(c[i]), Ph[i:i + 1], Ph[i:i + 1], True, diag_add) for i in range(len(c))]
        self._record(pend, (beta, diag_add, (c[:, None] * Ph)[:, :, None], Ph[:, :, None]))

    def update(self, beta, UT, WT, ZT, has_z, diag_add):
        """Sigma_i <- beta Sigma_i + (U_i W_i' + W_i U_i') / 2 (+ diag_add I), or - Z_i Z_i'
        where has_z[i]; factors given transposed, (n, r, d)."""
        pend = [(beta, -0.5, ZT[i], ZT[i], True, diag_add) if has_z[i]
                else (beta, 0.5, UT[i], WT[i], False, diag_add) for i in range(UT.shape[0])]
        self._record(pend, (beta, diag_add, np.swapaxes(UT, 1, 2), np.swapaxes(WT, 1, 2)))


class PostView:
    """Read-only view of one grid posterior of the unknown-rho agent (tests, inspection):
    ``mu`` and ``full()`` read the agent's current state through the two callables."""

    def __init__(self, mu_of, full_of):
        self._mu_of, self._full_of = mu_of, full_of

    @property
    def mu(self):
        return self._mu_of()

    def full(self):
        return self._full_of()
