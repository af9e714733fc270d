"""One covariance pass: the fused update-and-product kernel against BLAS, side by side.

Run:  .venv/bin/python benchmarks/covariance.py

The unknown-accuracy agent applies each grid posterior's recorded update (rank r) and
computes its next product Sigma Phi' (M columns).  BLAS does that in an update pass
(dsyrk on the triangle) and one dsymv pass per column; ``maths.linalg.sym_update_prod_t``
does both in one pass.  Timed per triangle, in alternating blocks, for a triangle that
stays in L2 (the same one again) and for 36 distinct ones cycled (the grid; out of L2),
with np.copyto of one d x d matrix beside (the floor's unit).  BLAS on one thread.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.linalg import blas
from threadpoolctl import threadpool_limits

from ktdfb.maths.linalg import sym_update_prod_t


def blas_pass(L, Z, XT, out):
    blas.dsyrk(-1.0, Z, beta=1.0, c=L.T, trans=0, lower=0, overwrite_c=1)
    for j in range(XT.shape[0]):
        blas.dsymv(1.0, L.T, XT[j], lower=0, y=out[j], overwrite_y=1)


def fused_pass(L, ZT, XT, out):
    sym_update_prod_t(L, 1.0, -0.5, ZT, ZT, True, 0.0, XT, out)


def main():
    rng = np.random.default_rng(0)
    print("per-triangle time of update (rank r) + product (M columns), ms; median of rounds")
    for d, r, n, rounds in [(768, 3, 36, 7), (2656, 8, 4, 3)]:
        Ls = [np.ascontiguousarray(np.eye(d) + 1e-3 * rng.normal(size=(d, d))) for _ in range(n)]
        ZT = np.ascontiguousarray(1e-3 * rng.normal(size=(r, d)))
        Z = np.asfortranarray(ZT.T)
        XT = np.ascontiguousarray(rng.normal(size=(r, d)))
        out = np.empty((r, d))
        S, C = rng.normal(size=(d, d)), np.empty((d, d))
        res = {k: [] for k in ("fused, cycled", "blas, cycled", "fused, same", "blas, same", "copyto")}
        fused_pass(Ls[0], ZT, XT, out)   # compile
        for _ in range(rounds):
            for name, f, args in [("fused", fused_pass, (ZT, XT, out)), ("blas", blas_pass, (Z, XT, out))]:
                t0 = time.perf_counter()
                for L in Ls:
                    f(L, *args)
                res[f"{name}, cycled"].append((time.perf_counter() - t0) / n)
                t0 = time.perf_counter()
                for _ in range(n):
                    f(Ls[0], *args)
                res[f"{name}, same"].append((time.perf_counter() - t0) / n)
            t0 = time.perf_counter()
            for _ in range(n):
                np.copyto(C, S)
            res["copyto"].append((time.perf_counter() - t0) / n)
        m = {k: float(np.median(v)) * 1e3 for k, v in res.items()}
        print(f"\nd = {d}, rank {r}, {r} columns, {n} triangles ({n * d * d * 8 / 2**20:.0f} MB), "
              f"copyto {m['copyto']:.3f} ms")
        for where in ("cycled", "same"):
            f, b = m[f"fused, {where}"], m[f"blas, {where}"]
            print(f"  {where:7s} fused {f:8.3f}  blas {b:8.3f}  blas / fused {b / f:5.2f}  "
                  f"fused / copyto {f / m['copyto']:5.2f}")


if __name__ == "__main__":
    with threadpool_limits(limits=1, user_api="blas"):
        main()
