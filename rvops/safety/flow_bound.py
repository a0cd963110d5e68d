"""A rigorous entry-rate bound for flows that leave the sphere where the density meets it.

``entry_rate``'s rate is R^2 \\oint N3(x) nu(x) dOmega with nu = E[(-u.v)^+ | r = x] the mean
inward speed, u = x / R. In its principal frame (``entry_rate.Blocks``) the conditional mean
of u.v is mu(x) = (x.b + x^T Q1 x) / R, b = mv - Q1 m, and its variance u^T Q2 u <= S^2,
S^2 = lambda_max(Q2). Where the surface density is not small (a chaser's tail through the
sphere) but the flow there is outward with little spread (mu / S in the hundreds behind the
target on a collision course), the rate is tiny while the density-and-speed bounds of
``entry_rate._local_bound`` are not, and the rules spend most of a pass's time integrating
zeros. This bound separates the two signs of mu:

- nu(mu, s) grows with s, and with f(k) = phi(k) - k Phi(-k) (nu = s f(mu / s)),
  f(k) = (-k)^+ + f(|k|) and f(|k|) <= phi(k) (Coppola 2012a eq. 37), so
  nu <= (-mu)^+ + S phi(mu / S): at most |mu|_max + S phi(0) where mu <= 0, and
  S phi(0) exp(beta^2 / 2 - beta mu / S) for any beta where mu >= 0 ((mu / S - beta)^2 >= 0).
- For gamma >= 0 and F = q + gamma mu (q the position's Mahalanobis^2), exp(-q / 2) <=
  exp(-F / 2) on {mu <= 0}, and exp(-q / 2 - beta mu / S) <= exp(-F / 2) on {mu >= 0} for
  beta = gamma S / 2. So, Z the Gaussian's normalisation and I(gamma) the integral of
  exp(-F / 2) over the sphere,

      Ndot <= Z [(|mu|_max + S phi(0)) min_g I + S phi(0) min_g exp((gamma S)^2 / 8) I].

- F is a quadratic: with H = Lambda^-1 + (gamma / R) sym(Q1) = U diag(h) U^T, shifted by
  tau I (|x|^2 = R^2 on the sphere) to be positive definite, it is the Mahalanobis
  distance^2 of a point to the sphere plus a constant. I is bounded by the sphere's area
  times exp(-min F / 2), the minimum bounded below by its Lagrange dual
  (``sphere_bounds.surface_dual``), or, through the dual's identity on the sphere
  (``sphere_bounds.dual_value``), by shells of the Gaussian about the dual's centre
  (``sphere_bounds.surface_gaussian_integral``); the smaller, less a margin for the
  rounding.

gamma runs over GAMMA_COARSE / S, then GAMMA_FINE / S where the bound is below a caller's
``give_up``: min F is concave in gamma, and on the measured approach passes the best rung
lies within 0.3-3 / S. Only cases whose flow at the density's peak on the sphere is outward
enough to matter are tried (``worth_trying``).
"""

from __future__ import annotations

import numpy as np

from rvops.safety.sphere_bounds import (
    dual_value,
    max_eig_sym3,
    surface_dual,
    surface_gaussian_integral,
)

# x 1 / S: the coarse rungs first; the fine ones only where the coarse bound is within reach
GAMMA_COARSE = np.array([0.25, 1.0, 4.0])
GAMMA_FINE = np.array([0.125, 0.5, 2.0, 8.0, 16.0])
_CHUNK = 512  # cases per call of the rungs (a chunk's temporaries ~10 MB)
_ROUNDING = 1e-9  # relative margin on G for the eigendecomposition's and the sums' rounding
_PHI0 = 1.0 / np.sqrt(2.0 * np.pi)


def _log_integral(
    lam: np.ndarray, m: np.ndarray, b: np.ndarray, sym: np.ndarray, r: np.ndarray,
    gamma: np.ndarray,
) -> np.ndarray:  # fmt: skip
    """(N,) an upper bound on log of the integral over |x| = R of exp(-F / 2), F = (x - m)^T
    Lambda^-1 (x - m) + gamma (x.b + x^T sym x) / R: the smaller of the sphere's area times
    exp(-min F / 2) and, with the dual multiplier t of the shifted problem, the identity
    F = g(t) + c + (y - y_t)^T D (y - y_t) on the sphere integrated over shells
    (``sphere_bounds.surface_gaussian_integral``)."""
    H = (gamma / r)[:, None, None] * sym
    H[:, [0, 1, 2], [0, 1, 2]] += 1.0 / lam
    c = -m / lam + 0.5 * (gamma / r)[:, None] * b
    k0 = np.sum(m * m / lam, 1)
    h, U = np.linalg.eigh(H)
    cp = np.einsum("nji,nj->ni", U, c)
    tau = np.maximum(0.0, -h[:, 0]) + 1e-3 * (h[:, 2] - h[:, 0]) + 1e-300
    hp = h + tau[:, None]
    # on the sphere: F = sum hp (y - m')^2 + k0 - tau R^2 - sum cp^2 / hp, m' = -cp / hp
    centre, inv_hp = -cp / hp, 1.0 / hp
    gap, t = surface_dual(centre, inv_hp, r)
    g = dual_value(t, centre, inv_hp, r)
    square = np.sum(cp * cp / hp, 1)
    rest = k0 - tau * r**2 - square
    margin = _ROUNDING * (np.abs(g) + k0 + tau * r**2 + square + np.abs(h).max(1) * r**2)
    y_t = centre / (1.0 + t[:, None] * inv_hp)
    shells = surface_gaussian_integral(y_t, hp + t[:, None], r)
    with np.errstate(divide="ignore"):
        whole = np.log(4.0 * np.pi * r**2) - 0.5 * (gap + rest - margin)
        local = np.log(shells) - 0.5 * (g + rest - margin)
    return np.minimum(whole, local)


def _mean_radial_speed(x: np.ndarray, b: np.ndarray, Q1: np.ndarray, r: np.ndarray) -> np.ndarray:
    return (np.sum(x * b, 1) + np.einsum("ni,nij,nj->n", x, Q1, x)) / r


def worth_trying(
    lam: np.ndarray, m: np.ndarray, mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray,
    r: np.ndarray, t: np.ndarray, bound: np.ndarray, floor_rate: float,
) -> np.ndarray:  # fmt: skip
    """(N,) bool, a selection for the cost only (the bound is valid wherever it is
    computed): the flow at the density's peak on the sphere x_t = m / (1 + t lam) is outward
    by k0 = mu / S conditional sigmas, enough that exp(-k0^2 / 2) times the speed bound's
    ratio could take ``bound`` below ``floor_rate`` (with a margin of e^5); and the density is
    not too broad for it. Where mu < 0 somewhere on the sphere (|b| > R |Q1|, at -R b / |b|),
    q there is within dq = 4 R^2 / lam_min + 4 R |Lambda^-1 (x_t - m)| (its range over the
    sphere) of the gap, and where exp(-dq / 2) is not far below floor_rate / ``bound`` the
    inflow term, which integrates exp(-q / 2) there, is not expected to get below the floor
    (blobs much larger than R: conjunctions)."""
    S = np.sqrt(np.maximum(max_eig_sym3(Q2), 0.0))
    b = mv - np.einsum("nij,nj->ni", Q1, m)
    x_t = m / (1.0 + t[:, None] * lam)
    k0 = _mean_radial_speed(x_t, b, Q1, r) / np.where(S > 0, S, 1.0)
    q1 = np.sqrt(np.maximum(max_eig_sym3(np.swapaxes(Q1, -1, -2) @ Q1), 0.0))
    nu_max = np.linalg.norm(mv, axis=1) + q1 * (np.linalg.norm(m, axis=1) + r) + S
    dq = 4.0 * r**2 / lam.min(1) + 4.0 * r * np.linalg.norm((x_t - m) / lam, axis=1)
    inflow_somewhere = np.linalg.norm(b, axis=1) > r * q1
    with np.errstate(divide="ignore", invalid="ignore"):
        gain = 0.5 * k0**2 + np.log(nu_max / S) + 5.0
        need = np.log(bound / floor_rate)
    broad = inflow_somewhere & (0.5 * dq + 5.0 < need)
    return (S > 0) & (k0 > 0) & (gain > need) & ~broad


def flow_bound(
    lam: np.ndarray, m: np.ndarray, mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray,
    r: np.ndarray, give_up: float = np.inf,
) -> np.ndarray:  # fmt: skip
    """(N,) a rigorous upper bound on the entry rate (module docstring) for N cases in the
    principal frame of A (``entry_rate.Blocks``); inf where the velocity is exactly
    determined by the position (S = 0). Cases whose bound on the coarse rungs is above
    ``give_up`` keep it (valid, not the ladder's best). In chunks of _CHUNK cases: the
    rungs and shells multiply a batch's temporaries by ~100."""
    parts = []
    for s in range(0, r.size, _CHUNK):
        c = slice(s, s + _CHUNK)
        parts.append(_flow_bound(lam[c], m[c], mv[c], Q1[c], Q2[c], r[c], give_up))
    return np.concatenate(parts) if parts else np.zeros(0)


def _flow_bound(
    lam: np.ndarray, m: np.ndarray, mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray,
    r: np.ndarray, give_up: float,
) -> np.ndarray:  # fmt: skip
    S = np.sqrt(np.maximum(max_eig_sym3(Q2), 0.0))
    ok = S > 0
    b = mv - np.einsum("nij,nj->ni", Q1, m)
    sym = 0.5 * (Q1 + np.swapaxes(Q1, -1, -2))
    q1 = np.sqrt(np.maximum(max_eig_sym3(np.swapaxes(Q1, -1, -2) @ Q1), 0.0))
    mu_max = np.linalg.norm(b, axis=1) + q1 * r  # |mu| on the sphere
    log_z = -0.5 * np.log((2.0 * np.pi) ** 3 * lam.prod(1))
    inflow_log = np.full(r.size, np.inf)  # min over gamma of log I(gamma)
    outflow_log = np.full(r.size, np.inf)  # min over gamma of (gamma S)^2 / 8 + log I(gamma)
    inv_s = 1.0 / np.where(ok, S, 1.0)
    idx = np.arange(r.size)
    bound = np.full(r.size, np.inf)
    for rungs in (GAMMA_COARSE, GAMMA_FINE):
        if idx.size == 0:
            break
        # every rung of every case in one call: its cost is mostly per call on small batches
        rep, g = np.tile(idx, rungs.size), np.repeat(rungs, idx.size)
        L = _log_integral(lam[rep], m[rep], b[rep], sym[rep], r[rep], g * inv_s[rep])
        L = L.reshape(rungs.size, idx.size)
        inflow_log[idx] = np.minimum(inflow_log[idx], L.min(0))
        outflow_log[idx] = np.minimum(outflow_log[idx], (rungs[:, None] ** 2 / 8 + L).min(0))
        with np.errstate(over="ignore", invalid="ignore"):
            inflow = (mu_max + _PHI0 * S) * np.exp(np.minimum(log_z + inflow_log, 700.0))
            outflow = _PHI0 * S * np.exp(np.minimum(log_z + outflow_log, 700.0))
            bound = (inflow + outflow) * (1.0 + 1e-9)
        idx = idx[bound[idx] < give_up]
    return np.where(ok & np.isfinite(bound), bound, np.inf)
