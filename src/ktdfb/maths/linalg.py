"""Dense kernels on a d x d covariance close to one pass over it (private, unchecked).

The floor for a covariance update is one pass over Sigma (docs/performance.md).  The
symmetric BLAS routines (dsymv, dsyr, dsyr2k) read and write one triangle only, i.e.
half a pass; :func:`mirror_lower` then copies that triangle over the other in cache
tiles, so a returned covariance is exactly symmetric.  Measured ratios against one
``np.copyto`` of Sigma are in ``docs/performance.md``.

Convention: arrays are C-ordered; a C-ordered symmetric S is passed to the
(column-major) BLAS as ``S.T``, whose "upper" triangle is S's lower triangle.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from scipy.linalg import blas

from .compiled import jit

__all__: list[str] = []  # private module

_TILE = 64


@jit
def mirror_lower(S):
    """Copy the lower triangle of the C-ordered square S over its upper triangle."""
    d = S.shape[0]
    tile = _TILE
    buf = np.empty((tile, tile))
    for i0 in range(0, d, tile):
        ni = min(tile, d - i0)
        for j0 in range(i0, d, tile):
            nj = min(tile, d - j0)
            # lower tile: rows j0.., columns i0.. (read row-contiguous)
            for b in range(nj):
                for a in range(ni):
                    buf[b, a] = S[j0 + b, i0 + a]
            for a in range(ni):
                bstart = a + 1 if j0 == i0 else 0
                for b in range(bstart, nj):
                    S[i0 + a, j0 + b] = buf[b, a]


def sym_update(S, U, V, out):
    """out = S + (U V' + V U') / 2 for symmetric S (d, d), U, V (d, k); out may be S.

    One dsyr2k on a triangle and one tiled mirror: with U = G (C_y - S_y), V = G it
    is the plane-truncation update G (C_y - S_y) G' (``docs/algorithms.md`` Sec. 3).
    """
    if out is not S:
        np.copyto(out, S)
    Uf = np.asfortranarray(U)
    Vf = np.asfortranarray(V)
    blas.dsyr2k(0.5, Uf, Vf, beta=1.0, c=out.T, trans=0, lower=0, overwrite_c=1)
    mirror_lower(out)
    return out


@jit
def is_symmetric_finite(S, rtol):
    """(all finite, max |S - S'| if it exceeds rtol * max |S| else 0) in tiles."""
    d = S.shape[0]
    big = 0.0
    worst = 0.0
    bad = 0.0
    tile = _TILE
    buf = np.empty((tile, tile))
    for i0 in range(0, d, tile):
        ni = min(tile, d - i0)
        for j0 in range(i0, d, tile):
            nj = min(tile, d - j0)
            for b in range(nj):
                for a in range(ni):
                    buf[a, b] = S[j0 + b, i0 + a]
            # branch-free: (x - y) * 0 is NaN exactly when x or y is not finite
            for a in range(ni):
                for b in range(nj):
                    x = S[i0 + a, j0 + b]
                    e = x - buf[a, b]
                    bad += e * 0.0
                    big = max(big, abs(x))
                    worst = max(worst, abs(e))
        if bad != 0.0:  # NaN: stop at the first tile row with a non-finite entry
            return False, math.inf
    return True, (worst if worst > rtol * big else 0.0)


# reassociation and contraction only (no nnan/ninf): the dot products of the fused pass
# below are vectorised; NaN and infinity propagate as without the flags
_REASSOC = {"fastmath": {"reassoc", "contract"}, "error_model": "numpy", "boundscheck": False}
_jit_reassoc = nb.njit(cache=True, **_REASSOC)


# The update adds the r terms of each entry in order t = 0 .. r-1, each rounded, as r
# passes over a block's rows would, but four (``same``) or two at a time while the rows are
# in registers (``_rows_update4``, ``_rows_update2``): the rows are loaded and stored once
# per group instead of once per term (r = k + 1 = 8 on the octopus).  The rounding is that
# of one term at a time; tests/test_agents.py checks it against the ungrouped loop.
@_jit_reassoc
def sym_update_prod_t(L, beta, c, F, G, same, diag_add, XT, outT):
    """One pass over the lower triangle of the C-ordered L: update, then product.

    L <- beta L + c (F' G + G' F) + diag_add I on the lower triangle (F, G (r, d): the
    factors transposed; ``same``: G is F, computed as 2 c F' F), and, with each block of
    4 rows' new values in cache, outT <- (Sigma X)' for XT = X' (m, d) (m = 0: the update
    only).  Sigma is read and written once; BLAS needs an update pass and one dsymv per
    column of X.  Used by every posterior from d = FUSED_MIN_DIM on and by the whole
    unknown-accuracy grid (docs/performance.md); rounding differs from BLAS's in the last bits.
    """
    d, r, m = L.shape[0], F.shape[0], XT.shape[0]
    for q in range(m):
        for j in range(d):
            outT[q, j] = 0.0
    cf = 2.0 * c if same else c
    i0 = 0
    while i0 + 4 <= d:
        # rows i0 .. i0 + 3, columns j < i0 (taken from L here: LLVM then vectorises the loops)
        R0, R1, R2, R3 = L[i0], L[i0 + 1], L[i0 + 2], L[i0 + 3]
        if beta != 1.0:
            for j in range(i0):
                R0[j] *= beta
                R1[j] *= beta
                R2[j] *= beta
                R3[j] *= beta
        t0 = 0   # the factors four (same) or two at a time: one load and store of the rows per group
        if same:
            while t0 + 4 <= r:
                _rows_update4(R0, R1, R2, R3, F, t0, i0, cf)
                t0 += 4
        else:
            while t0 + 2 <= r:
                _rows_update2(R0, R1, R2, R3, F, G, t0, i0, c)
                t0 += 2
        for t in range(t0, r):
            Ft, Gt = F[t], G[t]
            f0, f1, f2, f3 = cf * Ft[i0], cf * Ft[i0 + 1], cf * Ft[i0 + 2], cf * Ft[i0 + 3]
            if same:
                for j in range(i0):
                    f = Ft[j]
                    R0[j] += f0 * f
                    R1[j] += f1 * f
                    R2[j] += f2 * f
                    R3[j] += f3 * f
            else:
                g0, g1, g2, g3 = c * Gt[i0], c * Gt[i0 + 1], c * Gt[i0 + 2], c * Gt[i0 + 3]
                for j in range(i0):
                    f, g = Ft[j], Gt[j]
                    R0[j] += f0 * g + g0 * f
                    R1[j] += f1 * g + g1 * f
                    R2[j] += f2 * g + g2 * f
                    R3[j] += f3 * g + g3 * f
        for b in range(4):   # the block's own lower triangle
            _row_update(L[i0 + b], i0, i0 + b, beta, cf, c, F, G, same, diag_add)
        for q in range(m):
            xq, oq = XT[q], outT[q]
            x0, x1, x2, x3 = xq[i0], xq[i0 + 1], xq[i0 + 2], xq[i0 + 3]
            s0 = 0.0
            s1 = 0.0
            s2 = 0.0
            s3 = 0.0
            for j in range(i0):
                xj = xq[j]
                v0, v1, v2, v3 = R0[j], R1[j], R2[j], R3[j]
                s0 += v0 * xj
                s1 += v1 * xj
                s2 += v2 * xj
                s3 += v3 * xj
                oq[j] += (v0 * x0 + v1 * x1) + (v2 * x2 + v3 * x3)
            oq[i0] += s0
            oq[i0 + 1] += s1
            oq[i0 + 2] += s2
            oq[i0 + 3] += s3
            for b in range(4):
                _row_prod(L[i0 + b], i0, i0 + b, xq, oq)
        i0 += 4
    for i in range(i0, d):   # the last d % 4 rows, one at a time
        _row_update_inlined(L[i], 0, i, beta, cf, c, F, G, same, diag_add)
        for q in range(m):
            _row_prod_inlined(L[i], 0, i, XT[q], outT[q])


@_jit_reassoc
def _rows_update4(R0, R1, R2, R3, F, t, i0, cf):
    """Rows i0 .. i0 + 3, columns j < i0: the terms t .. t + 3 of the ``same`` update, in order."""
    Fa, Fb, Fc, Fd = F[t], F[t + 1], F[t + 2], F[t + 3]
    a0, a1, a2, a3 = cf * Fa[i0], cf * Fa[i0 + 1], cf * Fa[i0 + 2], cf * Fa[i0 + 3]
    b0, b1, b2, b3 = cf * Fb[i0], cf * Fb[i0 + 1], cf * Fb[i0 + 2], cf * Fb[i0 + 3]
    c0, c1, c2, c3 = cf * Fc[i0], cf * Fc[i0 + 1], cf * Fc[i0 + 2], cf * Fc[i0 + 3]
    e0, e1, e2, e3 = cf * Fd[i0], cf * Fd[i0 + 1], cf * Fd[i0 + 2], cf * Fd[i0 + 3]
    for j in range(i0):
        fa, fb, fc, fd = Fa[j], Fb[j], Fc[j], Fd[j]
        v = R0[j]
        v += a0 * fa
        v += b0 * fb
        v += c0 * fc
        v += e0 * fd
        R0[j] = v
        v = R1[j]
        v += a1 * fa
        v += b1 * fb
        v += c1 * fc
        v += e1 * fd
        R1[j] = v
        v = R2[j]
        v += a2 * fa
        v += b2 * fb
        v += c2 * fc
        v += e2 * fd
        R2[j] = v
        v = R3[j]
        v += a3 * fa
        v += b3 * fb
        v += c3 * fc
        v += e3 * fd
        R3[j] = v


@_jit_reassoc
def _rows_update2(R0, R1, R2, R3, F, G, t, i0, c):
    """Rows i0 .. i0 + 3, columns j < i0: the terms t, t + 1 of the two-factor update, in order."""
    Fa, Fb, Ga, Gb = F[t], F[t + 1], G[t], G[t + 1]
    fa0, fa1, fa2, fa3 = c * Fa[i0], c * Fa[i0 + 1], c * Fa[i0 + 2], c * Fa[i0 + 3]
    fb0, fb1, fb2, fb3 = c * Fb[i0], c * Fb[i0 + 1], c * Fb[i0 + 2], c * Fb[i0 + 3]
    ga0, ga1, ga2, ga3 = c * Ga[i0], c * Ga[i0 + 1], c * Ga[i0 + 2], c * Ga[i0 + 3]
    gb0, gb1, gb2, gb3 = c * Gb[i0], c * Gb[i0 + 1], c * Gb[i0 + 2], c * Gb[i0 + 3]
    for j in range(i0):
        f, g, h, k = Fa[j], Ga[j], Fb[j], Gb[j]
        v = R0[j]
        v += fa0 * g + ga0 * f
        v += fb0 * k + gb0 * h
        R0[j] = v
        v = R1[j]
        v += fa1 * g + ga1 * f
        v += fb1 * k + gb1 * h
        R1[j] = v
        v = R2[j]
        v += fa2 * g + ga2 * f
        v += fb2 * k + gb2 * h
        R2[j] = v
        v = R3[j]
        v += fa3 * g + ga3 * f
        v += fb3 * k + gb3 * h
        R3[j] = v


@_jit_reassoc
def _row_update(Ri, j0, i, beta, cf, c, F, G, same, diag_add):
    """Row i of the triangle, columns j0 .. i: the update of sym_update_prod_t."""
    for j in range(j0, i + 1):
        v = beta * Ri[j]
        for t in range(F.shape[0]):
            if same:
                v += cf * F[t, i] * F[t, j]
            else:
                v += c * (F[t, i] * G[t, j] + G[t, i] * F[t, j])
        Ri[j] = v
    Ri[i] += diag_add


@_jit_reassoc
def _row_prod(Ri, j0, i, xq, oq):
    """Row i's entries j0 .. i (and their mirror images) in (Sigma x)'s entries."""
    xi = xq[i]
    s = Ri[i] * xi
    for j in range(j0, i):
        s += Ri[j] * xq[j]
        oq[j] += Ri[j] * xi
    oq[i] += s


# The last rows' calls are inlined by numba (in its IR), not left to LLVM.  A call that
# LLVM keeps as a call runs the callee's own compiled code in the process that compiled it
# and the copy linked into the caller's cached code in a process that loads the cache:
# with reassociation the two can round differently, and a trial's last bits would depend on
# whether its process compiled the kernels.  Inlined, both run the same code, which rounds
# as the callee's own compiled code does.  tests/test_agents.py checks a fresh compilation
# against the cache, bit for bit.
_jit_inlined = nb.njit(cache=False, inline="always", **_REASSOC)   # the same flags as the pass itself
_row_update_inlined = _jit_inlined(_row_update.py_func)
_row_prod_inlined = _jit_inlined(_row_prod.py_func)
