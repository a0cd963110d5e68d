"""The closest approach of the predicted mean between two grid points.

The assessment samples the free drift at ``grid_points`` instants over the horizon (~5.7 s
apart on a LEO revolution at the default 1,000). A mean that crosses the hard-body sphere
faster than that can pass the target between two instants: measured on HCW collision
courses with 0.1 m sigmas, 1 m/s through a 0.5 m sphere or 3 m/s through a 2 m one gave a
grid maximum Pc of 0 (and no ellipsoid hit) where the Pc at the crossing is 1.

Over one step the mean moves nearly on the chord between its grid positions: the relative
acceleration bends it by its sag a dt^2 / 8, millimetres at metres per second but tens of
metres at km/s, where the Coriolis acceleration 2 n v reaches m/s^2. Where the chord dips
towards the target well below both ends and comes within reach of the covariance plus that
sag (estimated from the grid's second differences), the instant of its closest approach is a
candidate (``chord_candidates``). The model's own closest approach near it is then found by
Newton steps on rho . v = 0 (``closest_instants``), and the assessment evaluates the prediction
model at both instants exactly (``predict_at``), counting them like grid points.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rvops.bodies import ChiefOrbit
from rvops.safety.jit import compiled_on_first_call, helper

# A chord is followed where its closest approach is within the radius + REACH_SIGMAS sigmas
# (sqrt of the covariance trace, at least the largest sigma) of the target ...
REACH_SIGMAS = 8.0
# ... and below both of its ends by more than DIP_FRACTION of (radius + sigma): a resolved
# encounter (the step small against the crossing) dips less, and its grid maximum stands.
DIP_FRACTION = 0.05
# The sag allowance: the largest second difference at the chord's ends / 8, times this margin
# for the acceleration varying along the chord.
SAG_MARGIN = 2.0
# Newton steps on rho . v = 0 from the chord's closest approach (quadratic convergence: the
# chord's instant is within the sag / v of the model's).
NEWTON_STEPS = 3


@dataclass(frozen=True)
class BetweenPoints:
    """The chords' closest approaches of a batch of arcs (C,): the arc (row) each belongs to,
    its instant, the model's mean position (C, 3), covariance (C, 3, 3) and Pc there."""

    owner: np.ndarray
    tau_s: np.ndarray
    means: np.ndarray
    covs: np.ndarray
    pc: np.ndarray


def between_points(
    means: np.ndarray, cov6: np.ndarray, tau_s: np.ndarray, t0_s: np.ndarray, x: np.ndarray,
    P: np.ndarray, chief: ChiefOrbit, model: str, radius_m: float,
) -> BetweenPoints:  # fmt: skip
    """``chord_candidates`` of the arcs (means (B, G, 3), cov6 (B, 6, G) on tau_s (G,)) of the
    estimates x (B, 6), P (B, 6, 6) at t0_s (B,), evaluated by the model (``predict_at``) at each
    chord's closest approach and at the model's own near it (``closest_instants``)."""
    from rvops.safety.probability import pc_sphere

    owner, tau_c = chord_candidates(means, cov6, tau_s, radius_m)
    if owner.size == 0:
        return BetweenPoints(owner, tau_c, np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros(0))
    t0_c, x_c = t0_s[owner], x[owner]
    refined = closest_instants(
        lambda tau: _predict_states(t0_c, x_c, chief, tau, model), tau_c, tau_s
    )
    owner, tau_c = np.concatenate([owner, owner]), np.concatenate([tau_c, refined])
    m, c = predict_at(t0_s[owner], x[owner], P[owner], chief, tau_c, model)
    return BetweenPoints(owner, tau_c, m, c, pc_sphere(m, c, radius_m))


def chord_candidates(
    means: np.ndarray, cov6: np.ndarray, tau_s: np.ndarray, radius_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """(epoch index (C,), tau (C,) s) of the chords that pass the target between grid points.

    means (B, G, 3) m and cov6 (B, 6, G) m^2 (``indicators.Arc``), tau_s (G,) the grid."""
    B, G = means.shape[:2]
    fraction = np.empty((B, max(G - 1, 0)))
    _chord_fractions(means, cov6, float(radius_m), REACH_SIGMAS, DIP_FRACTION, SAG_MARGIN, fraction)
    b, g = np.nonzero(fraction >= 0.0)
    return b, tau_s[g] + fraction[b, g] * (tau_s[g + 1] - tau_s[g])


def closest_instants(
    states_at: Callable[[np.ndarray], np.ndarray], tau_s: np.ndarray, grid_s: np.ndarray
) -> np.ndarray:
    """The model's closest approach of each candidate's mean near its tau_s (C,), where
    ``states_at(tau)`` gives the candidates' mean states (C, 6) at tau (C,): Newton steps on
    rho . v = 0 (the r . a term left out: small beside v . v at a crossing), each limited to
    one grid step of ``grid_s`` and to the horizon."""
    tau = np.asarray(tau_s, dtype=float).copy()
    step = float(np.max(np.diff(grid_s))) if grid_s.size > 1 else 0.0
    lo = np.maximum(tau - step, grid_s[0])
    hi = np.minimum(tau + step, grid_s[-1])
    for _ in range(NEWTON_STEPS):
        state = states_at(tau)
        r, v = state[:, :3], state[:, 3:]
        vv = np.einsum("ci,ci->c", v, v)
        with np.errstate(divide="ignore", invalid="ignore"):
            delta = -np.einsum("ci,ci->c", r, v) / vv
        tau = np.clip(tau + np.where(vv > 0.0, delta, 0.0), lo, hi)
    return tau


@helper
def _second_difference(means: np.ndarray, b: int, g: int) -> float:
    """|m[g + 1] - 2 m[g] + m[g - 1]| of row b (0 at the row's ends)."""
    if g < 1 or g + 1 >= means.shape[1]:
        return 0.0
    total = 0.0
    for i in range(3):
        d2 = means[b, g + 1, i] - 2.0 * means[b, g, i] + means[b, g - 1, i]
        total += d2 * d2
    return math.sqrt(total)


@compiled_on_first_call(
    "void(float64[:, :, :], float64[:, :, :], float64, float64, float64, float64, float64[:, ::1])"
)
def _chord_fractions(
    means: np.ndarray, cov6: np.ndarray, radius_m: float, reach_sigmas: float,
    dip_fraction: float, sag_margin: float, out: np.ndarray,
) -> None:  # fmt: skip
    """out (B, G - 1): where chord g of epoch b is followed, the fraction s in (0, 1) along it
    of its closest approach to the target; elsewhere -1. Sigma: sqrt of the larger end's
    covariance trace (at least the largest principal sigma); the reach also allows for the
    chord's sag (the larger second difference at its ends / 8, times ``sag_margin``)."""
    for b in range(means.shape[0]):
        ax, ay, az = means[b, 0, 0], means[b, 0, 1], means[b, 0, 2]
        ra2 = ax * ax + ay * ay + az * az
        for g in range(means.shape[1] - 1):
            bx, by, bz = means[b, g + 1, 0], means[b, g + 1, 1], means[b, g + 1, 2]
            rb2 = bx * bx + by * by + bz * bz
            out[b, g] = -1.0
            dx, dy, dz = bx - ax, by - ay, bz - az
            length2 = dx * dx + dy * dy + dz * dz
            along = -(ax * dx + ay * dy + az * dz)
            # interior closest approaches only (0 < s < 1): at the range's local minima
            if length2 > 0.0 and 0.0 < along < length2:
                s = along / length2
                cx, cy, cz = ax + s * dx, ay + s * dy, az + s * dz
                closest = math.sqrt(cx * cx + cy * cy + cz * cz)
                ta = cov6[b, 0, g] + cov6[b, 3, g] + cov6[b, 5, g]
                tb = cov6[b, 0, g + 1] + cov6[b, 3, g + 1] + cov6[b, 5, g + 1]
                sigma = math.sqrt(max(ta, tb, 0.0))
                dip = closest + dip_fraction * (radius_m + sigma)
                if min(ra2, rb2) > dip * dip:
                    sag = max(_second_difference(means, b, g), _second_difference(means, b, g + 1))
                    reach = radius_m + reach_sigmas * sigma + sag_margin * sag / 8.0
                    if closest <= reach:
                        out[b, g] = s
            ax, ay, az, ra2 = bx, by, bz, rb2


def predict_at(
    t0_s: np.ndarray, x: np.ndarray, P: np.ndarray, chief: ChiefOrbit, tau_s: np.ndarray,
    model: str,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The free drift of each row's estimate (x (C, 6), P (C, 6, 6) at t0_s (C,)) to its own
    tau_s (C,) by the prediction model: mean positions (C, 3), position covariances (C, 3, 3)."""
    if model == "roe":
        out = _roe_rows(t0_s, x, P, chief, tau_s)
        means = np.array([m[0, :3] for m, _ in out]).reshape(-1, 3)
        covs = np.array([c[0] for _, c in out]).reshape(-1, 3, 3)
        return means, covs
    phi_r = _stm(t0_s, chief, tau_s, model)[:, :3, :]
    covs = phi_r @ P @ np.swapaxes(phi_r, -1, -2)
    return np.einsum("cij,cj->ci", phi_r, x), 0.5 * (covs + np.swapaxes(covs, -1, -2))


def _predict_states(
    t0_s: np.ndarray, x: np.ndarray, chief: ChiefOrbit, tau_s: np.ndarray, model: str
) -> np.ndarray:
    """The mean states (C, 6) of ``predict_at`` (positions and velocities)."""
    if model == "roe":
        out = _roe_rows(t0_s, x, np.zeros((x.shape[0], 6, 6)), chief, tau_s)
        return np.array([m[0] for m, _ in out]).reshape(-1, 6)
    return np.einsum("cij,cj->ci", _stm(t0_s, chief, tau_s, model), x)


def _roe_rows(
    t0_s: np.ndarray, x: np.ndarray, P: np.ndarray, chief: ChiefOrbit, tau_s: np.ndarray
) -> list:
    from rvops.dynamics.roe import roe_predict

    return [
        roe_predict(x[c], P[c], chief, t0_s[c] + tau_s[c : c + 1], t0_s[c], position_block=True)
        for c in range(tau_s.size)
    ]


def _stm(t0_s: np.ndarray, chief: ChiefOrbit, tau_s: np.ndarray, model: str) -> np.ndarray:
    """The state transition (C, 6, 6) of the cw or kepler model from t0_s (C,) over tau_s (C,)."""
    if model == "kepler":
        from rvops.dynamics.kepler import chief_two_body_state, kepler_relative_stm

        chief_states = chief_two_body_state(chief, t0_s)
        return kepler_relative_stm(chief.body.mu_m3_s2, chief_states, tau_s)
    from rvops.dynamics.cw import cw_stm

    return cw_stm(chief.mean_motion_rad_s, tau_s)
