"""Scrambled Sobol' points for the k >= 4 engine: direction numbers, linear matrix
scrambling, digital shifts."""

from __future__ import annotations

import numpy as np

from ..compiled import jit

__all__ = ["SOBOL_BITS", "SOBOL_LOG2_MAX", "scrambled_sobol", "sobol_directions", "sobol_scramble"]

SOBOL_BITS = 30

# points per replicate are at most 2**SOBOL_LOG2_MAX (direction numbers beyond unused)
SOBOL_LOG2_MAX = 20


def sobol_directions(dim: int) -> np.ndarray:
    """Sobol' direction numbers V[j, b] (dim, SOBOL_LOG2_MAX) as SOBOL_BITS-bit integers.

    Read off scipy's unscrambled generator: in its Gray-code order point n is
    x_n = x_(n-1) xor V[ctz(n)], so V[b] = x_(2^b) xor x_(2^b - 1).
    (tests/test_special_orthant.py regenerates scipy's points from them.)
    """
    from scipy.stats import qmc

    V = np.zeros((dim, SOBOL_LOG2_MAX), dtype=np.uint64)
    scale = float(1 << SOBOL_BITS)
    for b in range(SOBOL_LOG2_MAX):
        eng = qmc.Sobol(dim, scramble=False, bits=SOBOL_BITS)
        if b == 0:
            x = eng.random(2)
            V[:, 0] = (x[1] * scale).astype(np.uint64)
        else:
            eng.fast_forward((1 << b) - 1)
            x = eng.random(2)
            V[:, b] = (x[0] * scale).astype(np.uint64) ^ (x[1] * scale).astype(np.uint64)
    return V

@jit
def _parity(x):
    x ^= x >> np.uint64(32)
    x ^= x >> np.uint64(16)
    x ^= x >> np.uint64(8)
    x ^= x >> np.uint64(4)
    x ^= x >> np.uint64(2)
    x ^= x >> np.uint64(1)
    return x & np.uint64(1)

@jit
def sobol_scramble(V, masks, out):
    """Linear matrix scrambling of direction numbers: out[s, j, b] = L_sj V[j, b].

    masks[s, j, i] is row i of the random lower-triangular binary matrix L_sj (digit
    i of a number is its bit SOBOL_BITS - 1 - i), unit diagonal included.
    """
    ns, d, nb = out.shape
    for s in range(ns):
        for j in range(d):
            for b in range(nb):
                v = V[j, b]
                r = np.uint64(0)
                for i in range(SOBOL_BITS):
                    if _parity(masks[s, j, i] & v):
                        r |= np.uint64(1) << np.uint64(SOBOL_BITS - 1 - i)
                out[s, j, b] = r

def scrambled_sobol(dim: int, n_rep: int, rng: np.random.Generator):
    """(direction numbers (n_rep, dim, bits), digital shifts (n_rep, dim)) of n_rep
    independent linear-matrix-scrambled, digitally shifted Sobol' sequences."""
    V = _sobol_cache(dim)
    full = (1 << SOBOL_BITS) - 1
    masks = rng.integers(0, 1 << SOBOL_BITS, size=(n_rep, dim, SOBOL_BITS), dtype=np.uint64)
    for i in range(SOBOL_BITS):
        diag = 1 << (SOBOL_BITS - 1 - i)
        above = full ^ ((1 << (SOBOL_BITS - i)) - 1)  # digits j < i
        masks[:, :, i] = (masks[:, :, i] & np.uint64(above)) | np.uint64(diag)
    out = np.empty((n_rep, dim, SOBOL_LOG2_MAX), dtype=np.uint64)
    sobol_scramble(V, masks, out)
    shifts = rng.integers(0, 1 << SOBOL_BITS, size=(n_rep, dim), dtype=np.uint64)
    return out, shifts

_SOBOL_V: dict[int, np.ndarray] = {}

def _sobol_cache(dim: int) -> np.ndarray:
    for have, V in _SOBOL_V.items():
        if have >= dim:
            return np.ascontiguousarray(V[:dim])
    V = sobol_directions(max(dim, 16))
    _SOBOL_V.clear()
    _SOBOL_V[V.shape[0]] = V
    return np.ascontiguousarray(V[:dim])
