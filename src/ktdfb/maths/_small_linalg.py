"""Small dense linear algebra for the compiled engines: symmetrise, Cholesky, solve."""

from __future__ import annotations

import math


from .compiled import jit, jit_inline

__all__ = ["chol_solve", "cholesky", "copy_matrix", "copy_vector", "symmetrize"]


@jit_inline
def copy_vector(dst, src):
    """dst[:] = src, element by element (the same values; a slice assignment from an array
    would compile numba's shape-mismatch message, its string formatting, into every kernel
    that holds one)."""
    for i in range(src.shape[0]):
        dst[i] = src[i]


@jit_inline
def copy_matrix(dst, src):
    """dst[:, :] = src, element by element (see :func:`copy_vector`)."""
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[i, j] = src[i, j]


@jit
def symmetrize(C):
    """C <- (C + C') / 2 in place (small dense C)."""
    k = C.shape[0]
    for a in range(k):
        for b in range(a):
            v = 0.5 * (C[a, b] + C[b, a])
            C[a, b] = v
            C[b, a] = v


@jit
def cholesky(A, L):
    """L L' = A for a small dense SPD A; returns False if A is not positive definite."""
    n = A.shape[0]
    for i in range(n):
        for j in range(i + 1):
            s = A[i, j]
            for l in range(j):
                s -= L[i, l] * L[j, l]
            if i == j:
                if not (s > 0.0):
                    return False
                L[i, i] = math.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
        for j in range(i + 1, n):
            L[i, j] = 0.0
    return True


@jit
def chol_solve(L, B):
    """Solve (L L') X = B in place (B is (n, m))."""
    n = L.shape[0]
    for c in range(B.shape[1]):
        for i in range(n):
            s = B[i, c]
            for l in range(i):
                s -= L[i, l] * B[l, c]
            B[i, c] = s / L[i, i]
        for i in range(n - 1, -1, -1):
            s = B[i, c]
            for l in range(i + 1, n):
                s -= L[l, i] * B[l, c]
            B[i, c] = s / L[i, i]
