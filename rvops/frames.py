"""Frame conversions: RIC (internal), Posch's LVLH (I/O only), inertial, Keplerian elements.

RIC: x radial (outward), y in-track, z cross-track (orbit normal), origin at the target.
Posch's LVLH: x along V-bar (= RIC y), y along -H-bar (= -RIC z), z along -R-bar (= -RIC x).
All functions broadcast over leading axes; states are (..., 6) = position then velocity.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from rvops.errors import ConfigError, InputError

# Rows map RIC components to LVLH components: x_L = y_R, y_L = -z_R, z_L = -x_R (det = +1).
R_LVLH_FROM_RIC = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])
R_RIC_FROM_LVLH = R_LVLH_FROM_RIC.T


def _rotate(R: np.ndarray, v: ArrayLike) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if v.shape[-1] == 3:
        return v @ R.T
    if v.shape[-1] == 6:
        return np.concatenate([v[..., :3] @ R.T, v[..., 3:] @ R.T], axis=-1)
    raise InputError(
        f"frame rotation: expected a (..., 3) vector or a (..., 6) state, got shape {v.shape}"
    )


def _rotate_cov(R: np.ndarray, P: ArrayLike) -> np.ndarray:
    P = np.asarray(P, dtype=float)
    n = P.shape[-1]
    if n == 6:
        R = np.kron(np.eye(2), R)
    elif n != 3:
        raise InputError(
            f"frame rotation: expected a (..., 3, 3) or (..., 6, 6) covariance, got {P.shape}"
        )
    return R @ P @ R.T


def ric_to_lvlh(v: ArrayLike) -> np.ndarray:
    """A (..., 3) vector or (..., 6) state from RIC to Posch's LVLH."""
    return _rotate(R_LVLH_FROM_RIC, v)


def lvlh_to_ric(v: ArrayLike) -> np.ndarray:
    """A (..., 3) vector or (..., 6) state from Posch's LVLH to RIC."""
    return _rotate(R_RIC_FROM_LVLH, v)


def ric_to_lvlh_cov(P: ArrayLike) -> np.ndarray:
    """A (..., 3, 3) or (..., 6, 6) covariance from RIC to LVLH: R P R^T."""
    return _rotate_cov(R_LVLH_FROM_RIC, P)


def lvlh_to_ric_cov(P: ArrayLike) -> np.ndarray:
    """A (..., 3, 3) or (..., 6, 6) covariance from LVLH to RIC: R P R^T."""
    return _rotate_cov(R_RIC_FROM_LVLH, P)


def to_ric(v: ArrayLike, frame: str) -> np.ndarray:
    """Convert a vector/state given in ``frame`` ('RIC' or 'LVLH') to RIC."""
    frame = frame.upper()
    if frame == "RIC":
        return np.asarray(v, dtype=float)
    if frame == "LVLH":
        return lvlh_to_ric(v)
    raise ConfigError(f"unknown frame {frame!r}; expected 'RIC' or 'LVLH'")


def to_ric_cov(P: ArrayLike, frame: str) -> np.ndarray:
    """Convert a covariance given in ``frame`` ('RIC' or 'LVLH') to RIC."""
    frame = frame.upper()
    if frame == "RIC":
        return np.asarray(P, dtype=float)
    if frame == "LVLH":
        return lvlh_to_ric_cov(P)
    raise ConfigError(f"unknown frame {frame!r}; expected 'RIC' or 'LVLH'")


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.cross of (..., 3) vectors (broadcast): the same products in the same order, so the
    same bits, without np.cross's axis handling (~15 us a call, most of a small frame change)."""
    if a.ndim == 1 and b.ndim == 1:
        return np.array(
            [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
        )
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def ric_basis(chief_state: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Rotation matrix C (..., 3, 3) whose rows are the RIC axes in inertial coordinates, and
    the frame's angular velocity magnitude h / r^2 (...) about its z axis (rad/s)."""
    chief_state = np.asarray(chief_state, dtype=float)
    r, v = chief_state[..., :3], chief_state[..., 3:]
    h = cross3(r, v)
    rn = np.linalg.norm(r, axis=-1, keepdims=True)
    x_hat = r / rn
    z_hat = h / np.linalg.norm(h, axis=-1, keepdims=True)
    y_hat = cross3(z_hat, x_hat)
    C = np.stack([x_hat, y_hat, z_hat], axis=-2)
    omega = np.linalg.norm(h, axis=-1) / rn[..., 0] ** 2
    return C, omega


def ric_angular_velocity(
    chief_state: ArrayLike, chief_accel: ArrayLike | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """C (..., 3, 3) as in ric_basis and the RIC frame's angular velocity (..., 3) in RIC
    components, rad/s: [r a_h / h, 0, h / r^2] (Schaub & Junkins, sec. 14.2). ``chief_accel``
    (..., 3) inertial, m/s^2, is the chief's perturbing or total acceleration; only its
    orbit-normal part a_h matters. Without it the frame turns about z only (Keplerian chief)."""
    C, omega_z = ric_basis(chief_state)
    w = np.zeros(C.shape[:-1])
    w[..., 2] = omega_z
    if chief_accel is not None:
        chief_state = np.asarray(chief_state, dtype=float)
        a_h = np.einsum("...j,...j->...", C[..., 2, :], np.asarray(chief_accel, dtype=float))
        rn = np.linalg.norm(chief_state[..., :3], axis=-1)
        h = np.linalg.norm(cross3(chief_state[..., :3], chief_state[..., 3:]), axis=-1)
        w[..., 0] = rn * a_h / h
    return C, w


def inertial_delta_to_ric(
    chief_state: ArrayLike, delta_state: ArrayLike, chief_accel: ArrayLike | None = None
) -> np.ndarray:
    """Relative RIC state (..., 6) from the inertial difference deputy - chief (..., 6).

    rho = C dr; rho_dot = C dv - omega x rho, the velocity seen in the rotating frame. Taking
    the difference directly (not two absolute states) keeps sub-millimetre precision.
    """
    C, w = ric_angular_velocity(chief_state, chief_accel)
    delta_state = np.asarray(delta_state, dtype=float)
    rho = np.einsum("...ij,...j->...i", C, delta_state[..., :3])
    rho_dot = np.einsum("...ij,...j->...i", C, delta_state[..., 3:]) - cross3(w, rho)
    return np.concatenate([rho, rho_dot], axis=-1)


def ric_to_inertial_delta(
    chief_state: ArrayLike, rel_state: ArrayLike, chief_accel: ArrayLike | None = None
) -> np.ndarray:
    """Inertial difference deputy - chief (..., 6) from the relative RIC state (..., 6)."""
    C, w = ric_angular_velocity(chief_state, chief_accel)
    rel_state = np.asarray(rel_state, dtype=float)
    rho, rho_dot = rel_state[..., :3], rel_state[..., 3:]
    Ct = np.swapaxes(C, -1, -2)
    dr = np.einsum("...ij,...j->...i", Ct, rho)
    dv = np.einsum("...ij,...j->...i", Ct, rho_dot + cross3(w, rho))
    return np.concatenate([dr, dv], axis=-1)


def inertial_to_ric(
    chief_state: ArrayLike, deputy_state: ArrayLike, chief_accel: ArrayLike | None = None
) -> np.ndarray:
    """Relative RIC state (..., 6) of the deputy with respect to the chief (inertial states).

    The velocity is the one seen in the rotating frame: C (v_d - v_c) - omega x rho, with the
    frame rate omega = [r a_h / h, 0, |r x v| / r^2]. Without ``chief_accel`` the radial part
    is zero, exact for a Keplerian chief of any eccentricity.
    """
    delta = np.asarray(deputy_state, dtype=float) - np.asarray(chief_state, dtype=float)
    return inertial_delta_to_ric(chief_state, delta, chief_accel)


def ric_to_inertial(
    chief_state: ArrayLike, rel_state: ArrayLike, chief_accel: ArrayLike | None = None
) -> np.ndarray:
    """Inertial state (..., 6) of a deputy given the chief's inertial state and the RIC state."""
    return np.asarray(chief_state, dtype=float) + ric_to_inertial_delta(
        chief_state, rel_state, chief_accel
    )


def _rot_z(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(c), np.ones_like(c)
    return np.stack(
        [np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2
    )


def _rot_x(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(c), np.ones_like(c)
    return np.stack(
        [np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2
    )


def kepler_to_inertial(
    mu: float,
    a: ArrayLike,
    e: ArrayLike,
    i: ArrayLike,
    raan: ArrayLike,
    argp: ArrayLike,
    nu: ArrayLike,
) -> np.ndarray:
    """Inertial state (..., 6) from classical elements (m, -, rad ...), broadcast over inputs."""
    a, e, i, raan, argp, nu = np.broadcast_arrays(
        *(np.asarray(x, float) for x in (a, e, i, raan, argp, nu))
    )
    p = a * (1.0 - e**2)
    r = p / (1.0 + e * np.cos(nu))
    r_pf = np.stack([r * np.cos(nu), r * np.sin(nu), np.zeros_like(r)], -1)
    k = np.sqrt(mu / p)
    v_pf = np.stack([-k * np.sin(nu), k * (e + np.cos(nu)), np.zeros_like(r)], -1)
    Q = _rot_z(raan) @ _rot_x(i) @ _rot_z(argp)  # perifocal -> inertial (3-1-3)
    r_i = np.einsum("...ij,...j->...i", Q, r_pf)
    v_i = np.einsum("...ij,...j->...i", Q, v_pf)
    return np.concatenate([r_i, v_i], axis=-1)


def inertial_to_kepler(mu: float, state: ArrayLike) -> dict[str, np.ndarray]:
    """Classical elements from an inertial state (..., 6).

    Singular cases follow the usual conventions: an equatorial orbit has raan = 0 (argp then
    measured from the x axis); a circular orbit has argp = 0 (nu is then the argument of
    latitude, or the true longitude if also equatorial).
    """
    state = np.asarray(state, dtype=float)
    r, v = state[..., :3], state[..., 3:]
    rn = np.linalg.norm(r, axis=-1)
    vn2 = np.sum(v * v, axis=-1)
    h = cross3(r, v)
    hn = np.linalg.norm(h, axis=-1)
    node = cross3(np.array([0.0, 0.0, 1.0]), h)
    nn = np.linalg.norm(node, axis=-1)
    e_vec = ((vn2 - mu / rn)[..., None] * r - np.sum(r * v, -1)[..., None] * v) / mu
    e = np.linalg.norm(e_vec, axis=-1)
    energy = vn2 / 2.0 - mu / rn
    a = -mu / (2.0 * energy)
    i = np.arccos(np.clip(h[..., 2] / hn, -1.0, 1.0))
    tiny = 1e-11
    equatorial = nn < tiny * hn
    circular = e < tiny
    raan = np.where(equatorial, 0.0, np.arctan2(node[..., 1], node[..., 0]) % (2 * np.pi))
    # Reference direction in the orbit plane: the node, or the inertial x axis if equatorial.
    n_hat = np.where(
        equatorial[..., None],
        np.array([1.0, 0.0, 0.0]),
        node / np.where(nn > 0, nn, 1.0)[..., None],
    )
    h_hat = h / hn[..., None]
    m_hat = cross3(h_hat, n_hat)

    def angle_in_plane(vec: np.ndarray) -> np.ndarray:
        return np.arctan2(np.sum(vec * m_hat, -1), np.sum(vec * n_hat, -1)) % (2 * np.pi)

    argp = np.where(circular, 0.0, angle_in_plane(e_vec))
    u = angle_in_plane(r)
    nu = (u - argp) % (2 * np.pi)
    return {"a": a, "e": e, "i": i, "raan": raan, "argp": argp, "nu": nu}


def true_to_mean_anomaly(nu: ArrayLike, e: ArrayLike) -> np.ndarray:
    """Mean anomaly (rad) from true anomaly nu (rad), eccentricity e < 1 (Vallado alg. 5)."""
    nu, e = np.asarray(nu, dtype=float), np.asarray(e, dtype=float)
    E = 2.0 * np.arctan2(np.sqrt(1.0 - e) * np.sin(nu / 2), np.sqrt(1.0 + e) * np.cos(nu / 2))
    return E - e * np.sin(E)


def mean_to_true_anomaly(M: ArrayLike, e: ArrayLike, iterations: int = 12) -> np.ndarray:
    """True anomaly (rad) from mean anomaly M (rad), e < 1: Newton on Kepler's equation
    E - e sin E = M (quadratic convergence; 12 steps reach machine precision for e < 0.9)."""
    M, e = np.broadcast_arrays(np.asarray(M, dtype=float), np.asarray(e, dtype=float))
    turns = np.floor(M / (2 * np.pi))
    M0 = M - 2 * np.pi * turns  # in [0, 2 pi): Danby's start converges for every e < 1
    E = M0 + 0.85 * e * np.sign(np.sin(M0))  # Danby 1988, eq. 6.6.7
    for _ in range(iterations):
        E = E - (E - e * np.sin(E) - M0) / (1.0 - e * np.cos(E))
    nu = 2.0 * np.arctan2(np.sqrt(1.0 + e) * np.sin(E / 2), np.sqrt(1.0 - e) * np.cos(E / 2))
    return nu + 2 * np.pi * turns
