"""Dense kernels on a d x d covariance close to one pass over it (private, unchecked).

The floor for a covariance update is one pass over Sigma (DEVELOPERS.md).  The
symmetric BLAS routines (dsymv, dsyr, dsyr2k) read and write one triangle only, i.e.
half a pass; :func:`mirror_lower` then copies that triangle over the other in cache
tiles, so a returned covariance is exactly symmetric.  Measured ratios against one
``np.copyto`` of Sigma are in ``docs/performance.md``.

Convention: arrays are C-ordered; a C-ordered symmetric S is passed to the
(column-major) BLAS as ``S.T``, whose "upper" triangle is S's lower triangle.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import blas

from ._special import jit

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
    is the plane-truncation update G (C_y - S_y) G' (``algorithms.md`` Sec. 3).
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
