"""Truth and measurement generators for the filter tests, independent of the filters under test.

- CW truth: closed-form HCW transition (rvops.dynamics.cw.cw_stm) plus discrete process noise
  drawn from Q computed here by adaptive numerical quadrature (scipy quad_vec) of
  Phi(s) G q G^T Phi(s)^T, not by the filters' Van Loan routine.
- J2 truth: rvops.dynamics.orbit.propagate_relative (DOP853, rtol 1e-12), all runs stacked.
Runs are vectorised over M Monte Carlo samples; the loop is over epochs only.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.integrate import quad_vec

from rvops.dynamics.cw import cw_stm
from rvops.estimation.measurements import PositionMeasurement

# Goggin & Spencer 2018, Exhibit 4 baseline: Mars, 479 km circular, i = 0, hold at +50 m V-bar.
MARS_ALTITUDE_M = 479e3
HOLD_STATE = np.array([0.0, 50.0, 0.0, 0.0, 0.0, 0.0])
# Exhibit 4 prints "state observation noise variance per axis 0.1 m"; a variance in metres is
# dimensionally a standard deviation, so we read it as sigma = 0.1 m per axis.
SIGMA_M = 0.1
MEAS_DT_S = 5.0  # "a measurement every few seconds": we choose 5 s


@lru_cache(maxsize=64)
def quadrature_q(n: float, dt: float, q: float) -> np.ndarray:
    """Q(dt) = int_0^dt Phi(s) G q G^T Phi(s)^T ds by adaptive quadrature (independent of Van Loan)."""

    def integrand(s):
        B = cw_stm(n, s)[:, 3:]
        return q * B @ B.T

    Q, _ = quad_vec(integrand, 0.0, dt, epsabs=0.0, epsrel=1e-12)
    return 0.5 * (Q + Q.T)


def cw_truth(n, x0, t_grid, q, rng, burns=()):
    """CW truth states (M, N, 6) on t_grid (N,) from x0 (M, 6) at t_grid[0], with white-
    acceleration process noise of PSD q and impulsive burns [(t_b, dv (M, 3)), ...] applied
    between grid points (t_grid[k] < t_b <= t_grid[k+1] is applied at t_b exactly)."""
    x = np.array(x0, dtype=float)
    M = x.shape[0]
    out = np.empty((M, len(t_grid), 6))
    out[:, 0] = x
    burns = sorted(burns, key=lambda b: b[0])

    def advance(x, dt):
        if dt <= 0.0:
            return x
        x = x @ cw_stm(n, dt).T
        if q > 0.0:
            L = np.linalg.cholesky(quadrature_q(float(n), float(round(dt, 9)), q))
            x = x + rng.standard_normal((M, 6)) @ L.T
        return x

    for k in range(1, len(t_grid)):
        t_prev = t_grid[k - 1]
        for t_b, dv in burns:
            if t_grid[k - 1] < t_b <= t_grid[k]:
                x = advance(x, t_b - t_prev)
                x[:, 3:] += dv
                t_prev = t_b
        x = advance(x, t_grid[k] - t_prev)
        out[:, k] = x
    return out


def noisy_positions(truth, sigma, rng):
    """Truth positions (M, N, 3) plus N(0, sigma^2 I) noise."""
    return truth[..., :3] + sigma * rng.standard_normal(truth[..., :3].shape)


def make_measurements(t_grid, z, sigma, prefix="test"):
    """PositionMeasurements (RIC) for one run: z (N, 3), isotropic sigma."""
    R = sigma**2 * np.eye(3)
    return [
        PositionMeasurement(t, p, R, record=f"{prefix} #{k}")
        for k, (t, p) in enumerate(zip(t_grid, z))
    ]


def initial_truth(nominal, velocity_sigma, M, rng):
    """M initial truth states: nominal position, nominal velocity + N(0, velocity_sigma^2)."""
    x0 = np.tile(np.asarray(nominal, float), (M, 1))
    x0[:, 3:] += velocity_sigma * rng.standard_normal((M, 3))
    return x0


def three_sigma_fraction(err_pos, P):
    """Fraction of (run, epoch, axis) samples with |error| <= 3 sigma of that axis."""
    sig = np.sqrt(np.diagonal(P[..., :3, :3], axis1=-2, axis2=-1))
    return float(np.mean(np.abs(err_pos) <= 3.0 * sig))


def max_position_sigma(P):
    """Largest 1-sigma position uncertainty (sqrt of the largest eigenvalue) (...), m."""
    return np.sqrt(np.linalg.eigvalsh(P[..., :3, :3])[..., -1])


def run_monte_carlo(make_filter, t_grid, Z, sigma, maneuvers_per_run=None):
    """Run a fresh filter over each run's measurements Z (M, N, 3); returns stacked
    (x (M, N, 6), P (M, N, 6, 6), nis (M, N), histories)."""
    from rvops.estimation.filtering import run_filter

    M, N = Z.shape[:2]
    x = np.empty((M, N, 6))
    P = np.empty((M, N, 6, 6))
    nis = np.empty((M, N))
    histories = []
    for m in range(M):
        maneuvers = () if maneuvers_per_run is None else maneuvers_per_run[m]
        h = run_filter(make_filter(), make_measurements(t_grid, Z[m], sigma, f"run {m}"), maneuvers)
        x[m], P[m], nis[m] = h.x, h.P, h.nis
        histories.append(h)
    return x, P, nis, histories
