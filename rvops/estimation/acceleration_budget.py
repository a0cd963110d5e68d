"""The unmodelled-acceleration budget of a navigation filter: how far its dynamics model is from
the world's, per RIC axis, at the current relative state (docs/filters.md, "Process noise").

Relative motion in the chief's rotating RIC frame (Schaub & Junkins 2018, sec. 14.2; the
frame turns with angular velocity w = [r a_h / h, 0, h / r^2], rvops.frames) obeys

    rho_dd = Gamma rho - w_d x rho - w x (w x rho) - 2 w x rho_d + a_2(rho) + da_p    (1)

to first order in rho, with Gamma = C grad(g)(r_c) C^T the gravity gradient (two-body [+ J2])
at the chief, rotated into RIC by C; a_2 the second-order two-body term and da_p the
differential non-gravitational acceleration (drag). Linear HCW (Clohessy & Wiltshire 1960)
is (1) for a Keplerian circular chief: w = n z, Gamma = n^2 diag(2, -1, -1), no a_2, no da_p.
Writing (1) as rho_dd = L(t) x + ..., x = (rho, rho_d), two models differ by the 3 x 6
operator D(t) = L_world(t) - L_model(t). Over one chief revolution the mean square of the
mismatch on axis i at a relative state x is

    sigma_i(x)^2 = x^T S_i x + a2_i(x)^2 + b_i^2,   S_i = <D_i(t)^T D_i(t)>_t           (2)

(or, over a window of orbit phase, the mean of (D_i(t') x(t'))^2 along the state's past
x(t') = Phi_HCW(t' - t) x, the mismatch the filter has met within its memory)

with a2_i the second-order term when exactly one of the two models is linear,

    a_2 = (n^2 / a) [1.5 (y^2 + z^2) - 3 x^2,  3 x y,  3 x z]                          (3)

(the Taylor expansion of -mu r / |r|^3 about the chief), and b_i the RMS over the orbit of
the state-independent terms: differential drag -1/2 (B_d - B_c) rho_atm |v_r| v_r when the
world has drag and the model has not, plus a configured per-axis term (e.g. solar radiation
pressure). Everything comes from the chief orbit, the relative state and the drag model: no
tuned constant. What this budget captures, per model pair:

- CW KF in a two-body + J2 world: the chief's eccentricity (its own, and the one an
  osculating-circular start acquires under J2, ~ 3/2 J2 (R/a)^2), the J2 gravity gradient and
  frame rate, the rectilinear-coordinates nonlinearity (3); differential drag where present.
- J2 UKF in a two-body + J2 world: differential drag (the UKF models no drag); nothing else.
- Either filter in a CW world (a simulated HCW truth): the same terms with the roles swapped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from rvops.bodies import ChiefOrbit
from rvops.dynamics.cw import cw_stm
from rvops.dynamics.orbit import DragModel, acceleration, chief_state_at
from rvops.errors import ConfigError
from rvops.frames import ric_angular_velocity

ORBIT_SAMPLES = 360  # chief phases over one revolution for the averages in (2)
GRADIENT_STEP_M = 10.0  # central-difference step of the gravity gradient (error ~1e-20 /s^2)

DynamicsKind = Literal["cw", "nonlinear"]


@dataclass(frozen=True)
class Dynamics:
    """A relative-motion model: ``cw`` (linear HCW about a circular chief of the chief's mean
    motion) or ``nonlinear`` (two-body [+ J2] [+ drag] about the propagated chief)."""

    kind: DynamicsKind = "nonlinear"
    j2: bool = True
    drag: DragModel | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("cw", "nonlinear"):
            raise ConfigError(f"dynamics: kind must be 'cw' or 'nonlinear', got {self.kind!r}")
        if self.kind == "cw" and (self.j2 or self.drag is not None):
            object.__setattr__(self, "j2", False)
            object.__setattr__(self, "drag", None)


CW = Dynamics("cw", j2=False)  # the CW Kalman filter's model (and a simulated HCW world)


@dataclass(frozen=True, eq=False)
class AccelerationBudget:
    """Per-axis RMS unmodelled acceleration of a filter as a function of the relative state and
    of the chief's orbit phase (eq. 2, over the whole orbit or over a window of it)."""

    period_s: float  # the chief's period; phase = t mod period
    operator: np.ndarray  # (K, 3, 6) D(t_k) at K phases t_k = k period / K
    backward_stm: np.ndarray  # (K, 6, 6) HCW Phi(-k period / K): the state k samples ago
    second_order_m_inv_s2: float  # n^2 / a when (3) is unmodelled, else 0
    bias_mps2: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) b_i of (2)
    rate_gram: np.ndarray = field(init=False)  # (3, 6, 6) S_i = <D_i^T D_i> over the orbit
    _past: dict = field(init=False, default_factory=dict, repr=False)  # phase -> (3K, 6)
    # eq. (2) is b alone (no linear or second-order mismatch: a model in its own world), the
    # same sigma at every state and phase
    state_independent: bool = field(init=False)

    def __post_init__(self) -> None:
        D = self.operator
        gram = np.einsum("kij,kil->ijl", D, D) / D.shape[0]
        gram.setflags(write=False)
        object.__setattr__(self, "rate_gram", gram)
        constant = not self.second_order_m_inv_s2 and not D.any()
        object.__setattr__(self, "state_independent", constant)

    @property
    def samples(self) -> int:
        return self.operator.shape[0]

    def linear_rms(self, x: np.ndarray, t_s: float, window_s: ArrayLike) -> np.ndarray:
        """(3,) RMS of D_i(t') x(t') over the ``window_s`` (a number, or 3 per axis) of orbit
        phase ending at ``t_s``, x(t') the state ``x`` at t_s taken back along HCW: the
        mismatch the filter met over that window (at least one sample, at most one orbit;
        lengths rounded to steps of 2^(1/4), as the filter's memory is only known that well)."""
        K = self.samples
        dt = self.period_s / K
        now = int((float(t_s) % self.period_s) // dt) % K
        widths = np.broadcast_to(np.asarray(window_s, dtype=float), (3,)).tolist()
        w = [_window_samples(width / dt, K) for width in widths]
        n = max(w)
        y = (self._past_operator(now)[: 3 * n] @ x).reshape(n, 3)  # D_i(t_k - j dt) x(t - j dt)
        sq = y * y
        out = [float(sq[: w[i], i].sum()) / w[i] for i in range(3)]
        return np.sqrt(np.maximum(out, 0.0))

    def _past_operator(self, k: int) -> np.ndarray:
        """(3K, 6): rows 3j + i are D_i(t_k - j dt) Phi(-j dt), which map the state at phase k
        to the mismatch j samples earlier along its HCW past (built once per phase)."""
        rows = self._past.get(k)
        if rows is None:
            K = self.samples
            D = np.roll(self.operator[::-1], k + 1, axis=0)  # D(t_k - j dt), j = 0 .. K-1
            rows = np.matmul(D, self.backward_stm).reshape(3 * K, 6)
            rows.setflags(write=False)
            self._past[k] = rows
        return rows

    def sigma_mps2(
        self, x: ArrayLike, t_s: float | None = None, window_s: ArrayLike | None = None
    ) -> np.ndarray:
        """sigma_i(x) (3,) m/s^2 at the relative RIC state x (6,) (module doc, eq. 2): the
        linear term over the whole orbit at x, or over the window of orbit phase ending at
        ``t_s`` along x's past (``linear_rms``)."""
        if self.state_independent:
            return self.bias_mps2.copy()  # sqrt(b^2) = b exactly in IEEE arithmetic
        x = np.asarray(x, dtype=float)
        if t_s is None or window_s is None:
            var = (self.rate_gram @ x) @ x
        else:
            var = self.linear_rms(x, t_s, window_s) ** 2
        var = var + self.bias_mps2**2
        k = self.second_order_m_inv_s2
        if k:
            r, i, c = x[:3].tolist()
            # eq. (3), in Python floats (this runs at every time update)
            a2 = (
                k * (1.5 * (i * i + c * c) - 3.0 * r * r),
                k * 3.0 * r * i,
                k * 3.0 * r * c,
            )
            var = var + np.square(a2)
        return np.sqrt(np.maximum(var, 0.0))


def _window_samples(width_samples: float, K: int) -> int:
    """A window length in samples, rounded to the nearest power of 2^(1/4), within [1, K]."""
    if not math.isfinite(width_samples) or width_samples >= K:
        return K
    if width_samples <= 1.0:
        return 1
    return int(min(K, round(2.0 ** (round(4.0 * math.log2(width_samples)) / 4.0))))


def acceleration_budget(
    chief: ChiefOrbit,
    world: Dynamics,
    model: Dynamics,
    extra_sigma_mps2: ArrayLike = (0.0, 0.0, 0.0),
) -> AccelerationBudget:
    """The budget of a filter with dynamics ``model`` in a world with dynamics ``world`` about
    ``chief``; ``extra_sigma_mps2`` (3,) adds a configured RMS per RIC axis (module doc)."""
    extra = np.asarray(extra_sigma_mps2, dtype=float)
    if extra.shape != (3,) or not np.all(np.isfinite(extra) & (extra >= 0.0)):
        raise ConfigError(f"acceleration budget: extra sigma must be 3 numbers >= 0, got {extra}")
    D = _linear_operator(chief, world) - _linear_operator(chief, model)  # (K, 3, 6)
    D.setflags(write=False)
    linear = (world.kind == "cw") != (model.kind == "cw")
    second = chief.mean_motion_rad_s**2 / chief.a_m if linear else 0.0
    bias2 = extra**2
    if world.drag is not None and model.drag is None:
        bias2 = bias2 + np.mean(_differential_drag_ric(chief, world) ** 2, axis=0)
    backward = _backward_stm(chief.mean_motion_rad_s, chief.period_s)
    return AccelerationBudget(chief.period_s, D, backward, float(second), np.sqrt(bias2))


@lru_cache(maxsize=32)
def _backward_stm(mean_motion_rad_s: float, period_s: float) -> np.ndarray:
    Phi = cw_stm(mean_motion_rad_s, -np.arange(ORBIT_SAMPLES) * (period_s / ORBIT_SAMPLES))
    Phi.setflags(write=False)
    return Phi


def _orbit_times(chief: ChiefOrbit) -> np.ndarray:
    return np.arange(ORBIT_SAMPLES) * (chief.period_s / ORBIT_SAMPLES)


def _linear_operator(chief: ChiefOrbit, dyn: Dynamics) -> np.ndarray:
    """L(t) (K, 3, 6) of eq. (1) at K chief phases over the first revolution."""
    return _cached_operator(chief, dyn.kind, dyn.j2, dyn.drag)


@lru_cache(maxsize=32)
def _cached_operator(chief: ChiefOrbit, kind: str, j2: bool, drag: DragModel | None) -> np.ndarray:
    K = ORBIT_SAMPLES
    L = np.zeros((K, 3, 6))
    n = chief.mean_motion_rad_s
    if kind == "cw":
        # HCW: x_dd = 3 n^2 x + 2 n y_d, y_dd = -2 n x_d, z_dd = -n^2 z (Clohessy & Wiltshire 1960)
        L[:, 0, 0], L[:, 0, 4], L[:, 1, 3], L[:, 2, 2] = 3 * n * n, 2 * n, -2 * n, -n * n
        return L
    t = _orbit_times(chief)
    states = chief_state_at(chief, t, j2, drag)
    r, v = states[:, :3], states[:, 3:]
    body = chief.body
    bc = None if drag is None else np.full(K, drag.ballistic_coeff_chief_m2_kg)
    pert = acceleration(body, r, v, j2, drag, bc) - acceleration(body, r, v, False)
    C, w = ric_angular_velocity(states, pert)
    w_dot = np.gradient(w, t, axis=0)
    grad = _gravity_gradient(chief, r, v, j2, drag, bc)
    gamma = C @ grad @ np.swapaxes(C, -1, -2)  # Gamma = C grad(g) C^T
    W, W_dot = _skew(w), _skew(w_dot)
    L[:, :, :3] = gamma - W_dot - W @ W  # eq. (1): Gamma rho - w_d x rho - w x (w x rho)
    L[:, :, 3:] = -2.0 * W  # eq. (1): -2 w x rho_d
    return L


def _gravity_gradient(
    chief: ChiefOrbit,
    r: np.ndarray,
    v: np.ndarray,
    j2: bool,
    drag: DragModel | None,
    bc: np.ndarray | None,
) -> np.ndarray:
    """d(acceleration)/d(position) (K, 3, 3), inertial, by central differences (with drag:
    the chief's ballistic coefficient ``bc``; its velocity dependence is left out, ~1e-10 /s)."""
    h = GRADIENT_STEP_M
    cols = []
    for j in range(3):
        step = np.zeros(3)
        step[j] = h
        plus = acceleration(chief.body, r + step, v, j2, drag, bc)
        minus = acceleration(chief.body, r - step, v, j2, drag, bc)
        cols.append((plus - minus) / (2.0 * h))
    return np.stack(cols, axis=-1)


def _skew(w: np.ndarray) -> np.ndarray:
    """(..., 3, 3) with skew(w) u = w x u."""
    z = np.zeros(w.shape[:-1])
    return np.stack(
        [
            np.stack([z, -w[..., 2], w[..., 1]], -1),
            np.stack([w[..., 2], z, -w[..., 0]], -1),
            np.stack([-w[..., 1], w[..., 0], z], -1),
        ],
        -2,
    )


def _differential_drag_ric(chief: ChiefOrbit, world: Dynamics) -> np.ndarray:
    """(K, 3) RIC drag of a deputy minus the chief's, at the chief's state over one rev."""
    d = world.drag
    if d is None:
        return np.zeros((ORBIT_SAMPLES, 3))
    states = chief_state_at(chief, _orbit_times(chief), world.j2, d)
    r, v = states[:, :3], states[:, 3:]
    ones = np.ones(len(r))
    deputy = acceleration(chief.body, r, v, False, d, d.ballistic_coeff_deputy_m2_kg * ones)
    own = acceleration(chief.body, r, v, False, d, d.ballistic_coeff_chief_m2_kg * ones)
    C, _ = ric_angular_velocity(states)
    return np.einsum("kij,kj->ki", C, deputy - own)
