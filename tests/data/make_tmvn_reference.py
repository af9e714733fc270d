"""Generate tests/data/tmvn_reference.json: high-precision truncated-MVN moments.

Run:  python tests/data/make_tmvn_reference.py   (needs mpmath; ~2 minutes)

Every case is a one-factor correlation z_i = lam_i u + s_i e_i, so that, given u, the
coordinates are independent and probability and moments are 1-D integrals over u of
closed-form univariate truncated moments.  Each integral is done by mpmath at 40
significant digits with the range split around the integrand's peak.  Any 2 x 2
correlation is one-factor (lam = sqrt|r| * (1, sign r)).  The stored problem is in
original units: mean, cov = D R D with scales D, lower = mean + D h.
"""

import json
import pathlib

import mpmath as mp

mp.mp.dps = 40


def Q(x):
    return mp.erfc(x / mp.sqrt(2)) / 2


def moments(lam, h):
    k = len(lam)
    lam = [mp.mpf(v) for v in lam]
    h = [mp.mpf(v) for v in h]
    s = [mp.sqrt(1 - v * v) for v in lam]

    def parts(u):
        out = []
        for i in range(k):
            mu = lam[i] * u
            c = (h[i] - mu) / s[i]
            q = Q(c)
            pdf = mp.npdf(c)
            a = mu * q + s[i] * pdf
            b = mu * mu * q + 2 * mu * s[i] * pdf + s[i] ** 2 * (q + c * pdf)
            out.append((q, a, b))
        return out

    def integrand(u, i=None, j=None):
        p = parts(u)
        val = mp.npdf(u)
        for t in range(k):
            q, a, b = p[t]
            if i is not None and j is not None and i == j and t == i:
                val *= b
            elif t == i or t == j:
                val *= a
            else:
                val *= q
        return val

    # locate the peak of the probability integrand in log space
    grid = [mp.mpf(x) / 4 for x in range(-80, 81)]
    logs = [mp.log(integrand(u)) if integrand(u) > 0 else -mp.inf for u in grid]
    u0 = grid[max(range(len(grid)), key=lambda t: logs[t])]
    pts = [u0 + mp.mpf(t) / 5 for t in range(-75, 76)]

    def quad(f):
        return mp.quad(f, [-mp.inf] + pts + [mp.inf])

    P = quad(lambda u: integrand(u))
    mean = [quad(lambda u, i=i: integrand(u, i)) / P for i in range(k)]
    cov = [[None] * k for _ in range(k)]
    for i in range(k):
        for j in range(i, k):
            m2 = quad(lambda u, i=i, j=j: integrand(u, i, j)) / P
            cov[i][j] = cov[j][i] = m2 - mean[i] * mean[j]
    return P, mean, cov


CASES = [
    # (lam, h, scales, mean) -- k = 2: r = lam1 * lam2
    ([0.0], [0.5], [2.0], [0.3]),
    ([0.0], [-3.0], [0.5], [-1.0]),
    ([0.0], [6.0], [1.5], [0.0]),
    ([0.0], [11.4], [1.0], [2.0]),
    ([0.6, 0.6], [0.2, -0.4], [1.0, 2.0], [0.1, -0.2]),
    ([0.8, -0.8], [0.5, 0.5], [1.0, 0.5], [0.0, 1.0]),
    ([0.7, -0.7], [3.0, 2.0], [2.0, 1.0], [0.5, 0.0]),
    ([0.95, 0.95], [4.0, 4.5], [1.0, 1.0], [0.0, 0.0]),
    ([0.995, 0.995], [6.0, 7.0], [1.0, 3.0], [-1.0, 1.0]),
    ([0.9, -0.9], [3.0, 3.5], [1.0, 1.0], [0.0, 0.0]),
    ([0.5, 0.5], [8.0, 8.0], [1.0, 1.0], [0.0, 0.0]),
    ([0.3, -0.3], [7.5, 7.5], [0.7, 1.3], [0.0, 0.0]),
    ([0.99, -0.99], [1.0, -2.0], [1.0, 1.0], [0.0, 0.0]),
    ([0.2, 0.9], [-1.0, 10.0], [1.0, 1.0], [0.0, 0.0]),
    ([0.5, 0.5], [9.0, 9.0], [1.0, 2.0], [0.5, -0.5]),
    ([0.7, -0.7], [6.0, 6.0], [1.0, 1.0], [0.0, 0.0]),
    # k = 3
    ([0.5, 0.5, 0.5], [0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]),
    ([0.7, -0.6, 0.4], [0.5, -0.5, 1.0], [1.0, 2.0, 0.5], [0.2, -0.1, 0.0]),
    ([0.8, 0.8, -0.5], [2.0, 2.0, 1.5], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]),
    ([0.6, 0.3, 0.6], [3.0, 2.5, 3.0], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]),
    ([0.9, -0.9, 0.9], [2.0, 1.0, 2.0], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]),
    ([0.5, 0.5, 0.5], [4.0, 4.0, 4.0], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]),
    ([0.7, 0.6, -0.3], [5.0, 4.0, 3.0], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]),
    ([0.3, 0.3, 0.3], [5.0, 5.0, 5.0], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]),
]


def main():
    path = pathlib.Path(__file__).with_name("tmvn_reference.json")
    # cases already in the file are kept (each one costs up to two minutes)
    done = {json.dumps(e["case"]): e for e in json.loads(path.read_text())} if path.exists() else {}
    out = []
    for lam, h, sc, mean in CASES:
        key = json.dumps([lam, h, sc, mean])
        if key in done:
            out.append(done[key])
            continue
        k = len(lam)
        P, m, c = moments(lam, h)
        R = [[(1.0 if i == j else lam[i] * lam[j]) for j in range(k)] for i in range(k)]
        cov = [[R[i][j] * sc[i] * sc[j] for j in range(k)] for i in range(k)]
        lower = [mean[i] + sc[i] * h[i] for i in range(k)]
        out.append({
            "case": [lam, h, sc, mean],
            "mean": mean, "cov": cov, "lower": lower,
            "log_prob": mp.nstr(mp.log(P), 25),
            "t_mean": [mp.nstr(mean[i] + sc[i] * m[i], 25) for i in range(k)],
            "t_cov": [[mp.nstr(sc[i] * sc[j] * c[i][j], 25) for j in range(k)] for i in range(k)],
        })
        print(k, lam, h, mp.nstr(P, 5), flush=True)
    path.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
