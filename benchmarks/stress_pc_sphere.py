"""Stress run of pc_sphere over the specified range against the adaptive oracles, by hand.

Not a suite of ``rvops bench`` and not collected by pytest: the oracles take seconds to over a
minute per case. Run it after changing a branch of pc_sphere, from the root of the checkout
(so that the oracles of tests/_support/ import):

    python -m benchmarks.stress_pc_sphere --seed 1 --cases 150

Random covariances with sigma_max 1e-3..1e3 R, condition numbers up to 1e8 (every sigma
>= 1e-3 R), random orientation, means from the centre to ~12 sigma beyond the surface; only
cases that reach quadrature (1e-12 < P < 1 - 2e-7) are kept. Each is compared with the
closest of the three adaptive oracles of tests/_support/oracles.py (polar, needle, nested:
each is accurate in its own regime and can be off by ~1e-6..1e-4 outside it), and the worst
cases printed.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from rvops.safety.pc.exits import CERTAIN_BOUND
from rvops.safety.pc.quadrature import principal
from rvops.safety.probability import pc_sphere
from tests._support.oracles import needle_quad_pc, nested_quad_pc, polar_quad_pc


def random_case(rng):
    s_max = 10 ** rng.uniform(-3, 3)
    s_mid = s_max / 10 ** rng.uniform(0, 4)
    s_min = max(s_mid / 10 ** rng.uniform(0, 4 - np.log10(s_max / s_mid)), s_max * 1e-4)
    sig = np.maximum([s_max, s_mid, s_min], 1e-3)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    cov = q @ np.diag(sig**2) @ q.T
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    su = np.sqrt(u @ cov @ u)
    return u * (rng.uniform(0, 1.5) + rng.uniform(0, 12) * su * (rng.random() < 0.6)), cov


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--cases", type=int, default=150)
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    rng = np.random.default_rng(args.seed)
    rows, t0 = [], time.perf_counter()
    while len(rows) < args.cases:
        mean, cov = random_case(rng)
        p = float(pc_sphere(mean, cov, 1.0))
        if not 1e-12 < p < 1.0 - CERTAIN_BOUND:
            continue
        refs = {
            f.__name__: f(mean, cov, 1.0) for f in (polar_quad_pc, needle_quad_pc, nested_quad_pc)
        }
        name, ref = min(refs.items(), key=lambda kv: abs(p - kv[1]))
        sig = np.sqrt(principal(mean[None], cov[None])[1][0])
        rows.append((abs(p - ref) / ref, name, sig, p, ref))
    errs = np.array([r[0] for r in rows])
    print(f"{len(rows)} cases in {time.perf_counter() - t0:.0f} s: max rel {errs.max():.2e}, "
          f"{(errs > 1e-6).sum()} above 1e-6, {(errs > 1e-7).sum()} above 1e-7")  # fmt: skip
    for err, name, sig, p, ref in sorted(rows, key=lambda r: -r[0])[:5]:
        print(
            f"  {err:.1e} vs {name}: sigma/R {np.array2string(sig, precision=4)} P {p:.6e} ref {ref:.6e}"
        )


if __name__ == "__main__":
    main()
