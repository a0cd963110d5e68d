"""The compiled right-hand side of ``orbit.propagate_relative_epochs``: E stacked systems of
a chief and K deputy - chief differences under two-body + J2 gravity.

The same arithmetic as ``orbit.acceleration`` (two-body, J2 after Vallado 2013 eq. 8-30),
which stays the reference (tests/dynamics/test_epochs_rhs.py): one call costs ~7 us for the
UT's 32 epochs x 14 bodies, where numpy's per-call overhead on those small arrays takes ~80.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from rvops.bodies import Body
from rvops.safety.jit import compiled_on_first_call


def epochs_rhs(body: Body, E: int, K: int, j2: bool) -> Callable[[float, np.ndarray], np.ndarray]:
    """d/dt of y = [E chief states (6 E), E x K deputy - chief differences (6 E K)]."""
    mu = float(body.mu_m3_s2)
    k_j2 = -1.5 * body.j2 * body.mu_m3_s2 * body.radius_m**2  # Vallado 2013 eq. 8-30

    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        out = np.empty(y.size)
        _rhs(np.ascontiguousarray(y, dtype=float), E, K, mu, k_j2, bool(j2), out)
        return out

    return rhs


@compiled_on_first_call("void(float64[:], int64, int64, float64, float64, boolean, float64[:])")
def _rhs(y: np.ndarray, E: int, K: int, mu: float, k_j2: float, j2: bool, out: np.ndarray) -> None:
    chiefs = 6 * E
    for e in range(E):
        c = 6 * e
        ac0 = ac1 = ac2 = 0.0
        for b in range(K + 1):  # b = 0: the chief, then its K deputies
            o = c if b == 0 else chiefs + 6 * (e * K + b - 1)
            p0, p1, p2 = y[c], y[c + 1], y[c + 2]
            if b > 0:
                p0, p1, p2 = p0 + y[o], p1 + y[o + 1], p2 + y[o + 2]
            rn2 = (p0 * p0 + p2 * p2) + p1 * p1  # numpy.einsum's order of this sum
            rn = math.sqrt(rn2)
            den = rn2 * rn
            a0, a1, a2 = (-mu * p0) / den, (-mu * p1) / den, (-mu * p2) / den
            if j2:
                k = k_j2 / (rn2 * rn2 * rn)
                kf = k * (1.0 - 5.0 * (p2 * p2) / rn2)
                a0, a1, a2 = a0 + kf * p0, a1 + kf * p1, a2 + (kf * p2 + 2.0 * k * p2)
            out[o], out[o + 1], out[o + 2] = y[o + 3], y[o + 4], y[o + 5]
            if b == 0:
                ac0, ac1, ac2 = a0, a1, a2
                out[o + 3], out[o + 4], out[o + 5] = a0, a1, a2
            else:
                out[o + 3], out[o + 4], out[o + 5] = a0 - ac0, a1 - ac1, a2 - ac2
