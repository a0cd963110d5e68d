"""Compiled tensor Gauss-Hermite expectation of the transverse branch of ``pc_sphere``.

E[D1(sqrt(r^2 - x0^2 - x1^2))] over independent x0 ~ N(m0, s0^2), x1 ~ N(m1, s1^2), with
D1(h) = P(|x2| <= h), x2 ~ N(m2, s2^2), in closed form from erfc (tail-accurate); tested
equal to its numpy form in tests/safety/test_arc_scan.py. Written as one loop so that each of the ~200 nodes of a case
costs two erfc and a square root, without numpy's whole-array temporaries.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_INV_SQRT2 = 1.0 / math.sqrt(2.0)


def hermite_expectation(
    m: np.ndarray, s: np.ndarray, r: np.ndarray, z: np.ndarray, w: np.ndarray
) -> np.ndarray:
    """m, s (n, 3) principal-frame means and sigmas, r (n,), rule nodes z and weights w (sum 1)."""
    out = np.empty(len(r))
    if len(r):
        _expectation(
            np.ascontiguousarray(m, dtype=float), np.ascontiguousarray(s, dtype=float),
            np.ascontiguousarray(r, dtype=float), np.asarray(z, float), np.asarray(w, float), out,
        )  # fmt: skip
    return out


@numba.njit(inline="always")
def _interval_mass(m: float, s: float, h: float) -> float:
    """P(|X| <= h), X ~ N(m, s^2) (``pc.quadrature.interval_mass`` for scalars)."""
    if not s > 0.0:
        return 1.0 if abs(m) <= h else 0.0
    if not h > 0.0:
        return 0.0
    m = abs(m)
    a = (m - h) / s
    b = (m + h) / s
    qa = 0.5 * math.erfc(abs(a) * _INV_SQRT2)
    qb = 0.5 * math.erfc(b * _INV_SQRT2)
    return qa - qb if a >= 0.0 else 1.0 - qa - qb


@numba.njit(cache=True, error_model="numpy")
def _expectation(
    m: np.ndarray, s: np.ndarray, r: np.ndarray, z: np.ndarray, w: np.ndarray, out: np.ndarray
) -> None:
    n_nodes = z.size
    for c in range(r.size):
        r2 = r[c] * r[c]
        total = 0.0
        for i in range(n_nodes):
            x0 = m[c, 0] + s[c, 0] * z[i]
            inner = 0.0
            for j in range(n_nodes):
                x1 = m[c, 1] + s[c, 1] * z[j]
                h = np.sqrt(max(r2 - x0 * x0 - x1 * x1, 0.0))
                inner += w[j] * _interval_mass(m[c, 2], s[c, 2], h)
            total += w[i] * inner
        out[c] = total
