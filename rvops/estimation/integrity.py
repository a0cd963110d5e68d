"""Navigation integrity: is the filter's estimate at an epoch one the collision verdict can use?

From the innovation sequence alone (no truth), for every epoch k and from epochs <= k only
(causal, so a stream can be evaluated batch by batch with ``IntegrityCarry``):

- ``nis_window_mean``: mean NIS of the accepted fixes among the last ``window_fixes`` fixes
  since the last navigation event (re-acquisition, detected manoeuvre, covariance inflation:
  the NIS before it describe a state estimate that no longer exists), with ``nis_window_count``
  fixes in it. For a consistent filter the sum of m NIS is chi-square with 3 m degrees of
  freedom (Bar-Shalom, Li & Kirubarajan 2001, sec. 5.4.2); the test fails above
  ``nis_window_limit`` = chi2.isf(p, 3 m) / m, p = ``nis_false_alarm_probability``. Only the
  upper side degrades navigation: innovations larger than the covariance claims mean an
  overconfident covariance, which is what makes a Pc wrong without warning;
- ``rejected_run``: consecutive fixes rejected by the gate, ending at k;
- ``rejected_fraction``: rejected fixes among the last ``window_fixes`` gated fixes;
- ``time_since_accepted_s``: t_k minus the time of the last accepted fix;
- ``covariance_growth``: trace of the position covariance over its value at the last accepted
  fix (growth without updates).

An epoch is degraded when any test fails; ``reasons`` is a bit mask of ``REASONS``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from rvops.errors import ConfigError
from rvops.estimation.chi_square import chi2_isf

NIS_HIGH = 1
REJECTION_RUN = 2
REJECTION_FRACTION = 4
NO_ACCEPTED_FIX = 8
COVARIANCE_GROWTH = 16
REASONS = {
    NIS_HIGH: "windowed NIS above its chi-square limit",
    REJECTION_RUN: "consecutive fixes rejected",
    REJECTION_FRACTION: "rejected fraction of the recent fixes too high",
    NO_ACCEPTED_FIX: "no accepted fix for too long",
    COVARIANCE_GROWTH: "covariance grew without updates",
}
MEASUREMENT_DIM = 3


@dataclass(frozen=True)
class IntegrityConfig:
    """Thresholds of the integrity tests (docs/analysis-config.md, [navigation])."""

    window_fixes: int = 20
    nis_false_alarm_probability: float = 1e-4
    max_consecutive_rejections: int = 3
    max_rejected_fraction: float = 0.1
    max_time_since_accepted_s: float = 300.0
    max_covariance_growth: float = 4.0

    def __post_init__(self) -> None:
        if self.window_fixes < 1 or self.max_consecutive_rejections < 1:
            raise ConfigError(
                "navigation: window_fixes and max_consecutive_rejections must be >= 1"
            )
        if not 0.0 < self.nis_false_alarm_probability < 1.0:
            raise ConfigError("navigation: nis_false_alarm_probability must be in (0, 1)")


@lru_cache(maxsize=4096)
def window_limit(count: int, probability: float, dim: int = MEASUREMENT_DIM) -> float:
    """``nis_window_limit`` of one count >= 1 (cached: the filter loop asks at every fix)."""
    return float(chi2_isf(probability, dim * count) / count)


def nis_window_limit(
    count: ArrayLike, probability: float, dim: int = MEASUREMENT_DIM
) -> np.ndarray:
    """Upper limit of the mean of ``count`` NIS values (chi2.isf(p, dim count) / count);
    inf where count is 0. ``count`` broadcasts."""
    count = np.asarray(count, dtype=np.int64)
    flat = [
        np.inf if c <= 0 else window_limit(int(c), float(probability), dim) for c in count.ravel()
    ]
    return np.asarray(flat, dtype=float).reshape(count.shape)


def fix_residual_test(
    t_est_s: ArrayLike, x_est: ArrayLike, P_est: ArrayLike, t_fix_s: ArrayLike,
    z_fix_m: ArrayLike, R_fix_m2: ArrayLike, gate: float,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Estimates filtered elsewhere (onboard) against the fixes of their epochs: per estimate
    (N,), the NIS (z - r)^T (P_rr + R)^-1 (z - r) of the fix with the same time (the last one
    when several), and whether it is within ``gate``; NaN and True where no fix has that time.

    P_rr + R is the innovation's covariance where the estimate did not use the fix (rejected,
    or a locked-out filter): the test is then the filter's own gate test. Where it did, the
    residual's covariance R - P_rr is smaller and the NIS low: the test finds a filter that
    stopped following its fixes, not an overconfident one that still uses them.
    ``t_fix_s`` (K,) increasing; ``z_fix_m`` (K, 3), ``R_fix_m2`` (K, 3, 3) positions in RIC.
    """
    t_est = np.asarray(t_est_s, dtype=float)
    t_fix = np.asarray(t_fix_s, dtype=float)
    nis, accepted = np.full(t_est.size, np.nan), np.ones(t_est.size, bool)
    if t_fix.size == 0 or t_est.size == 0:
        return nis, accepted
    j = np.searchsorted(t_fix, t_est, side="right") - 1
    k = np.nonzero((j >= 0) & (t_fix[np.maximum(j, 0)] == t_est))[0]
    if k.size:
        x, P = np.asarray(x_est, dtype=float)[k], np.asarray(P_est, dtype=float)[k]
        nu = np.asarray(z_fix_m, dtype=float)[j[k]] - x[:, :3]
        S = P[:, :3, :3] + np.asarray(R_fix_m2, dtype=float)[j[k]]
        nis[k] = np.einsum("ni,ni->n", nu, np.linalg.solve(S, nu[..., None])[..., 0])
        accepted[k] = nis[k] <= gate
    return nis, accepted


@dataclass
class IntegrityCarry:
    """What the next batch needs from the previous ones: the last ``window_fixes`` epochs
    and the last accepted fix (time, position-covariance trace) with the rejection run."""

    nis: np.ndarray = field(default_factory=lambda: np.zeros(0))
    accepted: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    restart: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    last_accepted_t_s: float = np.nan
    last_accepted_trace: float = np.nan
    run: int = 0


@dataclass(frozen=True)
class IntegrityStatus:
    """Per-epoch integrity statistics and verdict (module doc); arrays (N,)."""

    nis_window_mean: np.ndarray
    nis_window_count: np.ndarray
    nis_window_limit: np.ndarray
    rejected_run: np.ndarray
    rejected_fraction: np.ndarray
    time_since_accepted_s: np.ndarray
    covariance_growth: np.ndarray
    reasons: np.ndarray  # int bit mask of REASONS

    @property
    def degraded(self) -> np.ndarray:
        return self.reasons != 0


def _window_sum(values: np.ndarray, start: np.ndarray, width: int) -> np.ndarray:
    """sum(values[start_k .. k]) for every k (k - width < start_k <= k + 1), each over the
    ``width`` elements ending at k: the same bits whatever precedes the window (a pass in
    batches equals the whole pass; a running cumulative sum would not)."""
    n = values.size
    padded = np.concatenate([np.zeros(width - 1), np.asarray(values, dtype=float)])
    window = np.lib.stride_tricks.sliding_window_view(padded, width)  # values[k-width+1 .. k]
    index = np.arange(n)[:, None] - (width - 1) + np.arange(width)
    return np.where(index >= np.asarray(start)[:, None], window, 0.0).sum(axis=1)


def integrity_status(
    t_s: ArrayLike,
    nis: ArrayLike,
    accepted: ArrayLike,
    position_trace_m2: ArrayLike,
    restart: ArrayLike | None = None,
    cfg: IntegrityConfig | None = None,
    carry: IntegrityCarry | None = None,
) -> tuple[IntegrityStatus, IntegrityCarry]:
    """Integrity statistics of N epochs (module doc) and the carry for the next batch.

    ``nis`` (N,) NaN where no gate test was made (first fix, an onboard estimate without a fix);
    ``accepted`` (N,) the fix was used; ``position_trace_m2`` (N,) trace of P[:3, :3];
    ``restart`` (N,) a navigation event at the epoch (the NIS window restarts after it).
    """
    cfg = cfg or IntegrityConfig()
    carry = carry or IntegrityCarry()
    t = np.asarray(t_s, dtype=float)
    rst = np.zeros(t.size, bool) if restart is None else np.asarray(restart, bool)
    nis_all = np.concatenate([carry.nis, np.asarray(nis, dtype=float)])
    acc_all = np.concatenate([carry.accepted, np.asarray(accepted, bool)])
    rst_all = np.concatenate([carry.restart, rst])
    h, idx = carry.nis.size, np.arange(nis_all.size)
    W = cfg.window_fixes
    gated = np.isfinite(nis_all)
    nis_ok = acc_all & gated
    # the NIS window: the last W epochs, after the last restart
    last_restart = np.maximum.accumulate(np.where(rst_all, idx, -1))
    start = np.maximum(idx - W + 1, np.maximum(last_restart + 1, 0))
    start = np.minimum(start, idx + 1)
    count = _window_sum(nis_ok.astype(float), start, W).round().astype(np.int64)
    total = _window_sum(np.where(nis_ok, nis_all, 0.0), start, W)
    start_w = np.maximum(idx - W + 1, 0)
    n_gated = _window_sum(gated.astype(float), start_w, W)
    n_rejected = _window_sum((gated & ~acc_all).astype(float), start_w, W)
    sl = slice(h, None)
    count, total = count[sl], total[sl]
    mean = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    limit = nis_window_limit(count, cfg.nis_false_alarm_probability)
    fraction = np.where(n_gated[sl] > 0, n_rejected[sl] / np.maximum(n_gated[sl], 1), 0.0)
    run, t_since, growth, new_carry = _since_accepted(t, accepted, position_trace_m2, carry)
    reasons = (
        np.where(count > 0, mean > limit, False) * NIS_HIGH
        | (run >= cfg.max_consecutive_rejections) * REJECTION_RUN
        | (fraction > cfg.max_rejected_fraction) * REJECTION_FRACTION
        | (t_since > cfg.max_time_since_accepted_s) * NO_ACCEPTED_FIX
        | (growth > cfg.max_covariance_growth) * COVARIANCE_GROWTH
    ).astype(np.int64)
    keep = slice(max(nis_all.size - W, 0), None)
    new_carry.nis, new_carry.accepted, new_carry.restart = (
        nis_all[keep],
        acc_all[keep],
        rst_all[keep],
    )
    status = IntegrityStatus(mean, count, limit, run, fraction, t_since, growth, reasons)
    return status, new_carry


def _since_accepted(
    t_s: np.ndarray, accepted: ArrayLike, trace_m2: ArrayLike, carry: IntegrityCarry
) -> tuple[np.ndarray, np.ndarray, np.ndarray, IntegrityCarry]:
    """Rejection run, time since the last accepted fix and covariance growth (N,) each."""
    acc = np.asarray(accepted, bool)
    trace = np.asarray(trace_m2, dtype=float)
    idx = np.arange(t_s.size)
    last = np.maximum.accumulate(np.where(acc, idx, -1))
    have = last >= 0
    j = np.maximum(last, 0)
    run = np.where(have, idx - last, carry.run + idx + 1)
    ref_t = np.where(have, t_s[j], carry.last_accepted_t_s)
    ref_trace = np.where(have, trace[j], carry.last_accepted_trace)
    t_since = np.where(np.isfinite(ref_t), t_s - ref_t, 0.0)
    growth = np.where(np.isfinite(ref_trace) & (ref_trace > 0), trace / ref_trace, 1.0)
    new = IntegrityCarry(run=int(run[-1]) if run.size else carry.run)
    new.last_accepted_t_s = float(ref_t[-1]) if run.size else carry.last_accepted_t_s
    new.last_accepted_trace = float(ref_trace[-1]) if run.size else carry.last_accepted_trace
    return run, t_since, growth, new


def describe(status: IntegrityStatus | Any, k: int, window_fixes: int) -> str:
    """The failed tests of epoch k with their values, one phrase ("" when healthy).

    ``status``: an IntegrityStatus or anything with its fields (the result's NavigationSeries).
    """
    mask = int(status.reasons[k])
    parts = {
        NIS_HIGH: f"windowed NIS {status.nis_window_mean[k]:.2f} above its limit "
        f"{status.nis_window_limit[k]:.2f} ({int(status.nis_window_count[k])} fixes)",
        REJECTION_RUN: f"{int(status.rejected_run[k])} consecutive fixes rejected",
        REJECTION_FRACTION: f"{status.rejected_fraction[k]:.0%} of the last {window_fixes} "
        "fixes rejected",
        NO_ACCEPTED_FIX: f"no accepted fix for {status.time_since_accepted_s[k]:.0f} s",
        COVARIANCE_GROWTH: f"position covariance x{status.covariance_growth[k]:.1f} "
        "without an update",
    }
    return "; ".join(text for bit, text in parts.items() if mask & bit)
