"""Generate tests/data/complement_reference.json: complement moments at 1 - prob ~ 1e-12.

Run:  python tests/data/make_complement_reference.py   (needs mpmath)

The complement's moments follow from the untruncated ones (0, R) minus the truncated
part, a subtraction that is harmless at 40 significant digits (mpmath), not in doubles.
"""

import json
import pathlib

import mpmath as mp

from make_tmvn_reference import moments

mp.mp.dps = 40

CASES = [([0.0], [-7.034484]), ([0.7, 0.7], [-7.1, -7.2]), ([0.6, -0.5, 0.4], [-7.25, -7.3, -7.3])]


def main():
    out = []
    for lam, h in CASES:
        k = len(lam)
        P, m, c = moments(lam, h)
        R = [[(mp.mpf(1) if i == j else mp.mpf(lam[i]) * lam[j]) for j in range(k)] for i in range(k)]
        Pc = 1 - P
        # E[z; A] = P m, E[zz'; A] = P (c + m m'); the complement takes the rest of (0, R)
        mc = [-P * m[i] / Pc for i in range(k)]
        cc = [[(R[i][j] - P * (c[i][j] + m[i] * m[j])) / Pc - mc[i] * mc[j] for j in range(k)]
              for i in range(k)]
        out.append({
            "mean": [0.0] * k, "cov": [[float(R[i][j]) for j in range(k)] for i in range(k)],
            "lower": h, "log_prob": mp.nstr(mp.log(Pc), 25),
            "t_mean": [mp.nstr(v, 25) for v in mc],
            "t_cov": [[mp.nstr(v, 25) for v in row] for row in cc],
        })
        print(k, mp.nstr(Pc, 5), flush=True)
    pathlib.Path(__file__).with_name("complement_reference.json").write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
