"""What the filter loop does when its navigation fails: re-acquire, detect a manoeuvre, inflate.

Three actions, each logged as a ``NavigationEvent`` (docs/filters.md, "Integrity and recovery"):

- **re-acquisition** after ``reacquire_after_rejections`` consecutive rejected fixes (a
  lock-out: once the error and the covariance grow together the gate never re-opens): the
  filter restarts from a batch least-squares fit of the latest of them, at most
  ``REACQUIRE_MAX_FIXES`` (``batch.fit_window``, known burns included), when the fit itself is
  consistent (its cost below the chi-square quantile);
- **manoeuvre detection** (when the pass carries no manoeuvres): on a rejected fix or a failed
  windowed NIS test, a generalised likelihood ratio test of "an impulse happened in the last
  ``maneuver_window_fixes`` fixes" against "none" (Willsky & Jones 1976, in batch form: the
  prior is the filter's state before the window; every fix interval is a candidate with at
  least ``maneuver_min_fixes_after`` fixes after it, so that a single outlier cannot pass as a
  burn; each candidate's likelihood ratio compares the two fits on the same fixes). When the
  largest of the m ratios is above chi2.isf(p / m, 3), which a window without a burn passes
  with probability at most p (``maneuver_false_alarm_probability``, per window: the trigger
  only chooses which windows are tested), the filter restarts from the fit with the impulse,
  the fits of all candidate times merged by their likelihoods (the fixes give the burn time
  only to within a few fix intervals, and the covariance must say so), and the impulse (time,
  dv, covariance) is recorded;
- **absorption of a burn sequence**: within ``maneuver_window_fixes`` fixes after a detected
  manoeuvre (a burn sequence, e.g. a straight-line approach that burns at every fix), a fix
  the gate rejects is taken as the next unknown impulse: the process noise of the last fix
  interval is opened by the smallest impulse covariance s^2 I that brings the fix's NIS back
  to the gate, the fix is used (the velocity correction of that update is the impulse's
  estimate), and the process noise stays open at s^2 per fix interval while the sequence lasts;
- **covariance inflation** on a failed windowed NIS test not explained by a manoeuvre: P is
  scaled by the ratio of the windowed mean NIS to its expected value (at most
  ``max_inflation``), i.e. the covariance is made as large as the innovations say it is.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from rvops.dynamics.cw import cw_stm
from rvops.dynamics.maneuvers import ImpulsiveManeuver
from rvops.errors import ConfigError
from rvops.estimation.base import SequentialFilter
from rvops.estimation.batch import Prior, WindowFit, fit_window
from rvops.estimation.chi_square import chi2_isf
from rvops.estimation.integrity import MEASUREMENT_DIM, IntegrityConfig, window_limit
from rvops.estimation.measurements import Measurement
from rvops.estimation.process_noise import white_acceleration_q

# The re-acquisition fit's CW dynamics against the world's J2 (and drag): their error grows
# with the arc faster than the fit's uncertainty shrinks. Noise-free fixes at 0.1 Hz on the
# shipped orbits put the fitted state off by at most 0.13 of its sigma at 10 fixes, 0.76 at
# 20, 4.3 at 40 (LEO far range; Mars 0.01, 0.06, 0.36), while the fit's cost stays far below
# its test: only a short arc keeps the restart honest (tests/estimation/test_recovery_model_error.py).
REACQUIRE_MAX_FIXES = 10

REACQUIRED = 1
MANEUVER_DETECTED = 2
COVARIANCE_INFLATED = 3
MANEUVER_ABSORBED = 4
EVENT_NAMES = {
    0: "",
    REACQUIRED: "reacquired",
    MANEUVER_DETECTED: "maneuver_detected",
    COVARIANCE_INFLATED: "covariance_inflated",
    MANEUVER_ABSORBED: "maneuver_absorbed",
}


@dataclass(frozen=True)
class RecoveryConfig:
    """When and how the filter loop recovers (module doc; docs/analysis-config.md)."""

    integrity: IntegrityConfig = field(default_factory=IntegrityConfig)
    reacquire_after_rejections: int = 5
    reacquire_consistency_probability: float = 1e-3
    inflate_on_nis_failure: bool = True
    max_inflation: float = 100.0
    detect_maneuvers: bool = False
    maneuver_window_fixes: int = 20
    maneuver_false_alarm_probability: float = 1e-6
    maneuver_min_fixes_after: int = 2
    # the likelihood-ratio test runs when the windowed NIS test fails at this looser level
    maneuver_trigger_probability: float = 1e-2

    def __post_init__(self) -> None:
        if self.reacquire_after_rejections < 2:
            raise ConfigError("navigation: reacquire_after_rejections must be >= 2")
        if self.maneuver_window_fixes < self.maneuver_min_fixes_after + 1:
            raise ConfigError("navigation: maneuver_window_fixes is too short")
        if not self.max_inflation >= 1.0:
            raise ConfigError("navigation: max_inflation must be >= 1")


@dataclass(frozen=True)
class NavigationEvent:
    index: int  # epoch
    t_s: float
    kind: int  # REACQUIRED, MANEUVER_DETECTED or COVARIANCE_INFLATED
    text: str

    @property
    def name(self) -> str:
        return EVENT_NAMES[self.kind]


@dataclass(frozen=True)
class DetectedManeuver:
    """An impulse found in the innovations: when, how large (RIC, m/s), how well known."""

    t_s: float
    dv_ric_mps: np.ndarray
    dv_cov: np.ndarray
    detected_t_s: float
    statistic: float  # the largest candidate's likelihood ratio (each chi2(3) without a burn)


def fixes_arrays(
    measurements: Sequence[Measurement],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t (K,), z (K, 3), R (K, 3, 3)) of measurements, as position fixes in RIC."""
    pairs = [m.position_estimate() for m in measurements]
    t = np.array([m.t_s for m in measurements], dtype=float)
    return t, np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])


def propagate_prior(
    x0: ArrayLike,
    P0: ArrayLike,
    t0_s: float,
    t1_s: float,
    n_rad_s: float,
    q_m2_s3: float,
    burns: Sequence[ImpulsiveManeuver] = (),
) -> Prior:
    """(x, P) at t0 moved to t1 >= t0 by CW with white-acceleration noise and known burns."""
    x, P, t = np.array(x0, float), np.array(P0, float), float(t0_s)
    for b in sorted(burns, key=lambda b: b.t_s):
        if t0_s < b.t_s <= t1_s:
            Phi = cw_stm(n_rad_s, b.t_s - t)
            x = Phi @ x
            x[3:] += b.dv_ric_mps
            P = Phi @ P @ Phi.T + white_acceleration_q(n_rad_s, b.t_s - t, q_m2_s3)
            P += b.covariance_6x6()
            t = b.t_s
    Phi = cw_stm(n_rad_s, t1_s - t)
    P = Phi @ P @ Phi.T + white_acceleration_q(n_rad_s, t1_s - t, q_m2_s3)
    return Phi @ x, 0.5 * (P + P.T)


def reacquisition_fit(
    measurements: Sequence[Measurement],
    n_rad_s: float,
    burns: Sequence[ImpulsiveManeuver],
    gate: float,
    cfg: RecoveryConfig,
) -> WindowFit | None:
    """Batch fit of the locked-out fixes at the last one's time, None if not consistent."""
    t, z, R = fixes_arrays(measurements)
    fit = fit_window(float(t[-1]), t, z, R, n_rad_s, burns, outlier_nis=gate)
    if fit is None:
        return None
    if fit.dof > 0 and fit.cost > chi2_isf(cfg.reacquire_consistency_probability, fit.dof):
        return None
    return fit


def detect_maneuver(
    measurements: Sequence[Measurement],
    prior: Prior,
    n_rad_s: float,
    burns: Sequence[ImpulsiveManeuver],
    gate: float,
    cfg: RecoveryConfig,
) -> tuple[DetectedManeuver, WindowFit] | None:
    """GLR test for one impulse among ``measurements`` given ``prior`` = (x, P) at the last
    fix's time, propagated from before the first (module doc); None when not significant."""
    t, z, R = fixes_arrays(measurements)
    t_ref = float(t[-1])
    base = fit_window(t_ref, t, z, R, n_rad_s, burns, prior=prior, outlier_nis=gate)
    if base is None:
        return None
    fits: list[WindowFit] = []
    ratios: list[float] = []
    base_costs: dict[bytes, float | None] = {}
    for j in range(0, t.size - cfg.maneuver_min_fixes_after + 1):
        t_burn = 0.5 * (t[j - 1] + t[j]) if j > 0 else t[0] - 0.5 * (t[1] - t[0])
        fit = fit_window(
            t_ref, t, z, R, n_rad_s, burns, prior=prior, burn_t_s=t_burn, outlier_nis=gate
        )
        if fit is None:
            continue
        fits.append(fit)
        ratio = _likelihood_ratio(
            t, z, R, n_rad_s, burns, prior, base, fit, t_burn, base_costs, cfg
        )
        if ratio is not None:
            ratios.append(ratio)
    if not ratios:
        return None
    statistic = max(ratios)
    if not statistic > maneuver_threshold(cfg.maneuver_false_alarm_probability, len(ratios)):
        return None
    merged, burn_t_s, dv, dv_cov = merge_burn_times(fits)
    return DetectedManeuver(burn_t_s, dv, dv_cov, t_ref, float(statistic)), merged


# A re-acquired position this far (chi2(3) at this probability) from the dynamics' prediction
# without a known burn is a fix bias or an unknown manoeuvre: the event says so.
UNEXPLAINED_JUMP_PROBABILITY = 1e-6


def position_jump(x_prior: np.ndarray, P_prior: np.ndarray, fit: WindowFit) -> tuple[float, float]:
    """(metres, squared Mahalanobis distance in the summed position covariances) between the
    filter's prediction and a re-acquisition fit at the same instant."""
    d = fit.x[:3] - x_prior[:3]
    S = P_prior[:3, :3] + fit.P[:3, :3]
    return float(np.linalg.norm(d)), float(d @ np.linalg.solve(S, d))


def unexplained_jump_text(jump: tuple[float, float]) -> str:
    """The re-acquisition event's words on a jump no known burn explains ('' for none)."""
    metres, d2 = jump
    if not d2 > chi2_isf(UNEXPLAINED_JUMP_PROBABILITY, MEASUREMENT_DIM):
        return ""
    return (
        f"; the fit is {metres:.3g} m ({math.sqrt(d2):.1f} sigma) off the prediction with no "
        "burn known: a fix bias or an unknown manoeuvre (the fixes cannot tell which; if a "
        "bias, the estimate is off by it)"
    )


def maneuver_threshold(probability: float, candidates: int) -> float:
    """The GLR threshold: the largest of ``candidates`` likelihood ratios, each chi2(3)
    without a burn, exceeds it with probability at most ``probability`` (Bonferroni: their
    strong correlation makes the bound loose, never wrong)."""
    return float(chi2_isf(probability / max(candidates, 1), MEASUREMENT_DIM))


def _likelihood_ratio(
    t: np.ndarray,
    z: np.ndarray,
    R: np.ndarray,
    n_rad_s: float,
    burns: Sequence[ImpulsiveManeuver],
    prior: Prior,
    base: WindowFit,
    fit: WindowFit,
    t_burn: float,
    base_costs: dict[bytes, float | None],
    cfg: RecoveryConfig,
) -> float | None:
    """Cost without the impulse minus cost with it on the same fixes: those neither fit
    dropped as an outlier (a fix dropped by one side only would count its own residual as
    evidence for, or against, a burn). None when fewer than ``maneuver_min_fixes_after``
    of them follow the burn."""
    used = base.used & fit.used
    if np.count_nonzero(t[used] > t_burn) < cfg.maneuver_min_fixes_after:
        return None
    t_ref, key = float(t[-1]), used.tobytes()
    if key not in base_costs:
        same = base if np.array_equal(used, base.used) else fit_window(
            t_ref, t[used], z[used], R[used], n_rad_s, burns, prior=prior
        )  # fmt: skip
        base_costs[key] = None if same is None else same.cost
    base_cost = base_costs[key]
    if base_cost is None:
        return None
    if np.array_equal(used, fit.used):
        cost = fit.cost
    else:
        refit = fit_window(
            t_ref, t[used], z[used], R[used], n_rad_s, burns, prior=prior, burn_t_s=t_burn
        )
        if refit is None:
            return None
        cost = refit.cost
    return base_cost - cost


def merge_burn_times(
    fits: Sequence[WindowFit],
) -> tuple[WindowFit, float, np.ndarray, np.ndarray]:
    """One fit from the fits of every candidate burn time, weighted by their likelihoods
    exp(-cost / 2) (a Gaussian-mixture collapse: the covariance includes the spread of the
    candidates, since the fixes tell the burn time only to within a few fix intervals).
    Returns (fit, burn time s, dv (3,) m/s, dv covariance (3, 3))."""
    cost = np.array([f.cost for f in fits])
    w = np.exp(-0.5 * (cost - cost.min()))
    w /= w.sum()
    parts = [_burn_of(f) for f in fits]
    theta = np.array([np.concatenate([f.x, dv]) for f, (_, dv, _) in zip(fits, parts, strict=True)])
    mean = w @ theta
    d = theta - mean
    cov = np.zeros((9, 9))
    for wk, f, (_, _, dv_cov), dk in zip(w, fits, parts, d, strict=True):
        block = np.zeros((9, 9))
        block[:6, :6], block[6:, 6:] = f.P, dv_cov
        cov += wk * (block + np.outer(dk, dk))
    best = fits[int(np.argmin(cost))]
    t_burn = float(w @ np.array([t for t, _, _ in parts]))
    P = 0.5 * (cov[:6, :6] + cov[:6, :6].T)
    merged = WindowFit(best.t_ref_s, mean[:6], P, best.cost, best.dof, best.used)
    return merged, t_burn, mean[6:], cov[6:, 6:]


def _burn_of(fit: WindowFit) -> tuple[float, np.ndarray, np.ndarray]:
    if fit.burn_t_s is None or fit.dv_mps is None or fit.dv_cov is None:
        raise ValueError("merge_burn_times: a fit without an estimated impulse")
    return fit.burn_t_s, fit.dv_mps, fit.dv_cov


def absorbing_impulse_variance(
    nu: ArrayLike, S: ArrayLike, G_r: ArrayLike, target: float = MEASUREMENT_DIM
) -> float:
    """Impulse variance s^2 (m^2/s^2) with nu^T (S + s^2 G_r G_r^T)^-1 nu = target, 0 if the
    NIS is already at or below it: ``G_r`` (3, 3) maps an impulse at the previous fix to the
    position at this one (the position rows of Phi(dt) B)."""
    v, S0 = np.asarray(nu, float), np.asarray(S, float)
    G = np.asarray(G_r, float)
    GG = G @ G.T

    def nis(s2: float) -> float:
        return float(v @ np.linalg.solve(S0 + s2 * GG, v))

    if nis(0.0) <= target:
        return 0.0
    lo, hi = 0.0, float(v @ v) / max(float(np.linalg.eigvalsh(GG)[0]), 1e-300)
    for _ in range(60):  # NIS is decreasing in s^2: bisection to 1e-18 of the bracket
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if nis(mid) > target else (lo, mid)
    return hi


def inflation_factor(nis_window_mean: float, cfg: RecoveryConfig) -> float:
    """Covariance scale that makes the windowed mean NIS its expected value (the dimension)."""
    return float(np.clip(nis_window_mean / MEASUREMENT_DIM, 1.0, cfg.max_inflation))


_NO_STATE = np.full(6, np.nan)
_NO_COVARIANCE = np.full((6, 6), np.nan)
_NO_STATE.flags.writeable = _NO_COVARIANCE.flags.writeable = False


class FixHistory:
    """The recent fixes of the filter loop and the estimates after them, by epoch index: what
    the navigator looks back at (a detection window, a rejected run). Bounded: entries older
    than ``keep`` epochs before the newest one are dropped unless the current rejected run
    still needs them, so a pass of any length holds a few dozen fixes."""

    def __init__(self, keep: int) -> None:
        self.keep = keep
        self.first = 0  # epoch index of self.meas[0]
        self.meas: deque[Measurement] = deque()
        self.x: deque[np.ndarray] = deque()
        self.P: deque[np.ndarray] = deque()

    def append(self, m: Measurement, needed_from: int) -> None:
        """Add the next fix; keep entries from min(newest - keep, needed_from) on."""
        self.meas.append(m)
        self.x.append(_NO_STATE)  # until set_estimate
        self.P.append(_NO_COVARIANCE)
        newest = self.first + len(self.meas) - 1
        oldest = max(min(newest - self.keep, needed_from), 0)
        while self.first < oldest:
            self.meas.popleft()
            self.x.popleft()
            self.P.popleft()
            self.first += 1

    def set_estimate(self, k: int, x: np.ndarray, P: np.ndarray) -> None:
        self.x[k - self.first], self.P[k - self.first] = x.copy(), P.copy()

    def fixes(self, start: int, stop: int) -> list[Measurement]:
        """The fixes of epochs start..stop-1."""
        return [self.meas[i - self.first] for i in range(start, stop)]

    def fix(self, k: int) -> Measurement:
        return self.meas[k - self.first]


class Navigator:
    """The filter loop's recovery state (module doc): rejection run, NIS window, burn
    sequence, the recent fixes (``FixHistory``). It acts on the filter; the loop
    (``filtering.FilterLoop``) calls ``add_fix`` / ``before_update`` / ``after_update`` at every
    fix and ``set_estimate`` after it, and reads ``accepted`` / ``code`` of the current fix.
    ``burns`` is the loop's list of known burns (it may grow as a stream is read)."""

    def __init__(
        self,
        filt: SequentialFilter,
        burns: Sequence[ImpulsiveManeuver],
        cfg: RecoveryConfig,
    ) -> None:
        self.filt, self.burns, self.cfg = filt, burns, cfg
        self.history = FixHistory(cfg.maneuver_window_fixes + 1)
        self.window: deque[float] = deque(maxlen=cfg.integrity.window_fixes)
        self.run = 0
        self.last_event = 0
        self.sequence_until = -1  # a burn sequence is being followed until this epoch
        self.accepted = True  # the current fix was used
        self.code = 0  # the current fix's event (EVENT_NAMES)
        self.events: list[NavigationEvent] = []
        self.detected: list[DetectedManeuver] = []

    def add_fix(self, k: int, m: Measurement) -> None:
        """Fix ``k`` arrives (before its update)."""
        self.history.append(m, needed_from=k - self.run - 1)
        self.accepted, self.code = True, 0

    def set_estimate(self, k: int, x: np.ndarray, P: np.ndarray) -> None:
        self.history.set_estimate(k, x, P)

    def window_failing(self, probability: float) -> tuple[bool, float]:
        """Does the windowed NIS test at false-alarm ``probability`` fail? (and the mean)"""
        # plain floats: numpy's per-call overhead would be most of the filter loop's time
        values = [v for v in self.window if math.isfinite(v)]
        if not values:
            return False, np.nan
        mean = sum(values) / len(values)
        return mean > window_limit(len(values), probability), mean

    def before_update(self, k: int) -> None:
        """The process noise returns to its nominal value when a burn sequence is over."""
        if k == self.sequence_until + 1:
            self.filt.sequence_q_m2_s3 = 0.0

    def after_update(self, k: int, ok: bool, nis: float) -> None:
        if not ok and k <= self.sequence_until and self._absorb(k):
            return
        self.run = 0 if ok else self.run + 1
        self.window.append(nis if ok else np.nan)
        failing, mean = self.window_failing(self.cfg.integrity.nis_false_alarm_probability)
        gate = self.filt.gate
        if self.cfg.detect_maneuvers:
            suspect, _ = self.window_failing(self.cfg.maneuver_trigger_probability)
            if (not ok or suspect) and self._detect(k, gate):
                return
        if self.run >= self.cfg.reacquire_after_rejections and self._reacquire(k, gate):
            return
        if failing and self.cfg.inflate_on_nis_failure:
            factor = inflation_factor(mean, self.cfg)
            self.filt.P = self.filt.P * factor
            self._event(k, COVARIANCE_INFLATED, f"covariance inflated x{factor:.3g}: "
                        f"windowed mean NIS {mean:.2f} above its limit")  # fmt: skip

    def _event(self, k: int, kind: int, text: str) -> None:
        self.code = kind
        self.events.append(NavigationEvent(k, float(self.history.fix(k).t_s), kind, text))
        self.window.clear()
        self.run = 0
        self.last_event = k

    def _restart(self, k: int, fit: WindowFit) -> None:
        m = self.history.fix(k)
        self.filt.initialize(m.t_s, fit.x, fit.P, m.record)
        self.accepted = bool(fit.used[-1])

    def _detect(self, k: int, gate: float) -> bool:
        i0 = max(k - self.cfg.maneuver_window_fixes, self.last_event, 0)
        if k - i0 < self.cfg.maneuver_min_fixes_after + 1:
            return False
        h = self.history
        t0, t1 = float(h.fix(i0).t_s), float(h.fix(k).t_s)
        n, q = self.filt.mean_motion_rad_s, self.filt.q_m2_s3
        x0, P0 = h.x[i0 - h.first], h.P[i0 - h.first]
        prior = propagate_prior(x0, P0, t0, t1, n, q, self.burns)
        found = detect_maneuver(h.fixes(i0 + 1, k + 1), prior, n, self.burns, gate, self.cfg)
        if found is None:
            return False
        burn, fit = found
        self._restart(k, fit)
        self.detected.append(burn)
        self.sequence_until = k + self.cfg.maneuver_window_fixes
        dv, sd = burn.dv_ric_mps, np.sqrt(np.diag(burn.dv_cov))
        self._event(k, MANEUVER_DETECTED, (
            f"manoeuvre detected at t ~ {burn.t_s:.1f} s: dv = [{dv[0]:+.4f}, {dv[1]:+.4f}, "
            f"{dv[2]:+.4f}] +- [{sd[0]:.4f}, {sd[1]:.4f}, {sd[2]:.4f}] m/s RIC "
            f"(likelihood ratio {burn.statistic:.1f})"
        ))  # fmt: skip
        return True

    def _absorb(self, k: int) -> bool:
        """A rejected fix during a burn sequence: open the last interval's process noise by
        the impulse that explains it, and use the fix (module doc of recovery)."""
        m, f = self.history.fix(k), self.filt
        if not m.is_position or k == 0:
            return False
        x_prior, P_prior = f.x.copy(), f.P.copy()  # a rejected update left the prior
        dt = float(m.t_s - self.history.fix(k - 1).t_s)
        G = cw_stm(f.mean_motion_rad_s, dt)[:, 3:]
        nu, S = m.z - x_prior[:3], P_prior[:3, :3] + m.R
        s2 = absorbing_impulse_variance(nu, S, G[:3], f.gate * (1.0 - 1e-9))
        f.x, f.P = x_prior.copy(), P_prior + s2 * (G @ G.T)
        ok, _ = f.update(m)
        if not ok:
            return False
        self.accepted = True
        self.sequence_until = k + self.cfg.maneuver_window_fixes
        # the sequence goes on: the next intervals get impulses of the size this one needed
        f.sequence_q_m2_s3 = max(f.sequence_q_m2_s3, s2 / dt)
        dv = f.x[3:] - x_prior[3:]
        self._event(k, MANEUVER_ABSORBED, (
            f"burn sequence: fix used with the process noise opened by {np.sqrt(s2):.4f} m/s "
            f"(velocity change [{dv[0]:+.4f}, {dv[1]:+.4f}, {dv[2]:+.4f}] m/s RIC)"
        ))  # fmt: skip
        return True

    def _reacquire(self, k: int, gate: float) -> bool:
        first = k - min(self.run, REACQUIRE_MAX_FIXES) + 1
        n = self.filt.mean_motion_rad_s
        fixes = self.history.fixes(first, k + 1)
        fit = reacquisition_fit(fixes, n, self.burns, gate, self.cfg)
        if fit is None:
            return False
        jump = position_jump(self.filt.x, self.filt.P, fit)  # the rejected update left the prior
        self._restart(k, fit)
        sd = np.sqrt(np.diag(fit.P))
        self._event(k, REACQUIRED, (
            f"navigation re-acquired after {self.run} rejected fixes: batch fit of "
            f"t = {fixes[0].t_s:.1f}-{fixes[-1].t_s:.1f} s, position 1-sigma "
            f"{np.linalg.norm(sd[:3]):.3g} m, velocity 1-sigma {np.linalg.norm(sd[3:]):.3g} m/s"
            + unexplained_jump_text(jump)
        ))  # fmt: skip
        return True
