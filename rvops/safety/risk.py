"""Total collision probability of a pass from its per-epoch instantaneous Pc.

A fault (loss of manoeuvrability) can happen after any observation j; the chaser then drifts
and collides with probability Pc_j (the epoch's instantaneous Pc). With a fault probability
P_F_j per observation interval (larger at manoeuvre epochs, Goggin Exhibit 7: 1x and 10x) the
probability that the *first* fault happens at j and leads to a collision is

    P_ct^j = P_F_j Pc_j prod_{i<j} (1 - P_F_i)            (Goggin eq. 11; Breger eq. 21 with
                                                          per-epoch f_i)

Goggin eq. 12 then combines them as P_T = 1 - prod_j (1 - P_ct^j) (the paper prints
"P_T = 1 = prod ..."; the intended 1 - prod is implemented). Breger eq. 20 sums them,
P_col = sum_j P_ct^j, which is exact when the first fault ends manoeuvring: the events
"first fault at j" are mutually exclusive. Goggin's product treats them as independent,
so 1 - prod(1 - p_j) = sum p_j - sum_{i<j} p_i p_j + ... <= sum p_j: the two agree to first
order and differ at second order in P_F (relative gap ~ P_T / 2 when many epochs contribute).
They only differ noticeably when P_T itself is not small (tens of percent).
Breger's overbound eq. 22 replaces Pc_j by 1 on every epoch that is not guaranteed safe
(here: Pc_j > ``safe_pc``); it bounds P_col from above when ``safe_pc`` = 0.

Which epochs count: Goggin sums from the first manoeuvre of the rendezvous sequence until
the capture (his: the estimated range drops below the combined hard-body radius; here the
monitor's CAPTURED, which also needs healthy navigation, ``corridor.capture_flags``); pass
``start``/``end`` indices or a boolean ``mask`` to select that window.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from rvops.errors import ConfigError, InputError


@dataclass
class TotalRisk:
    """Totals (floats) and per-epoch series (N,) over the counted epochs (zeros elsewhere)."""

    goggin_total: float  # eq. 12, 1 - prod(1 - P_ct^j)
    breger_exact: float  # eq. 20-21, sum P_ct^j
    breger_overbound: float  # eq. 22
    p_ct: np.ndarray  # eq. 11 per epoch
    p_fault: np.ndarray  # P_F_j used per epoch
    cumulative_goggin: np.ndarray
    cumulative_breger: np.ndarray
    counted: np.ndarray  # bool mask of the epochs in the window
    carry: RiskCarry | None = None  # what the next batch of the pass continues from


@dataclass(frozen=True)
class RiskCarry:
    """The running products and sums of a pass's earlier batches (``total_collision_probability``
    batch by batch equals the whole pass, bit for bit: every running value is accumulated in
    epoch order)."""

    survive: float = 1.0  # prod (1 - P_F_i) over the counted epochs so far (Breger eq. 21)
    log_no_collision: float = 0.0  # sum log(1 - P_ct^j) (Goggin eq. 12)
    breger: float = 0.0  # sum P_ct^j (Breger eq. 20)
    overbound: float = 0.0  # Breger eq. 22 so far


@dataclass(frozen=True)
class WindowCarry:
    """Goggin's window over a pass's earlier batches: opened (a manoeuvre epoch was seen, or
    the pass has none) and closed (the capture was seen)."""

    opened: bool = False
    closed: bool = False


def counting_window(
    n_epochs: int,
    start: int | None = None,
    end: int | None = None,
    mask: ArrayLike | None = None,
) -> np.ndarray:
    """Boolean mask (n_epochs,) of counted epochs: [start, end) intersected with ``mask``."""
    window = np.zeros(n_epochs, bool)
    window[slice(start, end)] = True
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (n_epochs,):
            raise InputError(
                f"total collision probability: mask must have shape ({n_epochs},), got {mask.shape}"
            )
        window &= mask
    return window


def goggin_window(captured: ArrayLike, first_maneuver_index: int | None) -> np.ndarray:
    """Goggin's window: from the first manoeuvre until the capture.

    ``captured`` (N,) bool: the epoch is CAPTURED (the monitor's terminal state). The capture
    epoch is not counted; a capture before the first manoeuvre leaves nothing to count.
    """
    captured = np.asarray(captured, dtype=bool)
    n = captured.size
    start = 0 if first_maneuver_index is None else int(first_maneuver_index)
    at = np.flatnonzero(captured)
    return counting_window(n, start, int(at[0]) if at.size else n)


def goggin_window_batch(
    captured: ArrayLike,
    maneuver: ArrayLike,
    pass_has_maneuvers: bool,
    carry: WindowCarry | None = None,
) -> tuple[np.ndarray, WindowCarry]:
    """``goggin_window`` of one batch of a pass and the carry for the next: ``maneuver`` (N,)
    bool the batch's manoeuvre epochs; without any in the whole pass the window opens at the
    first epoch. Batch by batch equals ``goggin_window`` of the whole pass."""
    captured = np.asarray(captured, dtype=bool)
    c = carry or WindowCarry(opened=not pass_has_maneuvers)
    n = captured.size
    if c.closed:
        return np.zeros(n, bool), c
    flags = np.asarray(maneuver, bool)
    start = 0 if c.opened else (int(np.argmax(flags)) if flags.any() else n)
    window = goggin_window(captured, start) if start < n else np.zeros(n, bool)
    return window, WindowCarry(opened=c.opened or start < n, closed=bool(captured.any()))


def _fault_probabilities(
    n: int,
    p_fault: ArrayLike,
    is_maneuver_epoch: ArrayLike | None,
    p_fault_per_maneuver: float | None,
) -> np.ndarray:
    pf = np.broadcast_to(np.asarray(p_fault, dtype=float), (n,)).copy()
    if is_maneuver_epoch is not None:
        if p_fault_per_maneuver is None:
            raise ConfigError(
                "total collision probability: is_maneuver_epoch given without p_fault_per_maneuver"
            )
        man = np.asarray(is_maneuver_epoch, dtype=bool)
        if man.shape != (n,):
            raise InputError(
                f"total collision probability: is_maneuver_epoch must have shape ({n},), got {man.shape}"
            )
        pf[man] = p_fault_per_maneuver
    if not np.all((pf >= 0) & (pf <= 1)):
        raise ConfigError("total collision probability: fault probabilities must lie in [0, 1]")
    return pf


def first_fault_probabilities(
    p_fault: ArrayLike, counted: ArrayLike, survive0: float = 1.0
) -> np.ndarray:
    """P(first fault at epoch j) over the counted epochs, zero outside them (N,):
    P_F_j prod_{i<j} (1 - P_F_i) (Breger eq. 21 with per-epoch f_i; the fault factor of
    Goggin eq. 11). p_fault (N,) per observation interval, counted (N,) bool; ``survive0``
    the product over earlier epochs (a pass in batches)."""
    pf = np.where(counted, p_fault, 0.0)
    survive = np.cumprod(np.concatenate([[survive0], 1.0 - pf]))[:-1]  # prod_{i<j} (1 - P_F_i)
    return pf * survive


def total_collision_probability(
    pc: ArrayLike,
    p_fault: ArrayLike,
    is_maneuver_epoch: ArrayLike | None = None,
    p_fault_per_maneuver: float | None = None,
    start: int | None = None,
    end: int | None = None,
    mask: ArrayLike | None = None,
    safe_pc: float = 0.0,
    carry: RiskCarry | None = None,
) -> TotalRisk:
    """Goggin eq. 11-12 and Breger eq. 20-22 over the counted epochs of a pass.

    pc (N,) instantaneous Pc per observation; p_fault: P_F per observation interval (scalar
    or (N,)); at epochs flagged by ``is_maneuver_epoch`` (N,) bool, ``p_fault_per_maneuver``
    replaces it. ``start``/``end``/``mask`` select the counted epochs (see module docstring).
    ``carry``: the pass's earlier batches (``RiskCarry``); the totals are then the pass's so
    far and ``TotalRisk.carry`` continues with the next batch.
    """
    pc = np.atleast_1d(np.asarray(pc, dtype=float))
    if pc.ndim != 1 or not np.all(np.isfinite(pc) & (pc >= 0) & (pc <= 1)):
        raise InputError(
            "total collision probability: pc must be a 1-D array of probabilities in [0, 1]"
        )
    n = pc.size
    c = carry or RiskCarry()
    counted = counting_window(n, start, end, mask)
    p_fault_all = _fault_probabilities(n, p_fault, is_maneuver_epoch, p_fault_per_maneuver)
    pf = np.where(counted, p_fault_all, 0.0)
    first_fault = first_fault_probabilities(p_fault_all, counted, c.survive)  # Breger eq. 21
    p_ct = first_fault * pc  # Goggin eq. 11
    with np.errstate(divide="ignore"):  # p_ct = 1 gives log 0 = -inf, and P_T = 1
        log_no = _running_sum(c.log_no_collision, np.log1p(-p_ct))
    cum_goggin = 0.0 - np.expm1(log_no)  # eq. 12, 1 - prod(1 - P_ct^j) (0, not -0, at 0)
    cum_breger = _running_sum(c.breger, p_ct)  # Breger eq. 20
    over = _running_sum(c.overbound, np.where(counted & (pc > safe_pc), first_fault, 0.0))
    overbound = float(over[-1]) if n else c.overbound  # Breger eq. 22
    survive = float(np.cumprod(np.concatenate([[c.survive], 1.0 - pf]))[-1])
    return TotalRisk(
        goggin_total=float(cum_goggin[-1]) if n else float(0.0 - np.expm1(c.log_no_collision)),
        breger_exact=float(cum_breger[-1]) if n else c.breger,
        breger_overbound=overbound,
        p_ct=p_ct,
        p_fault=pf,
        cumulative_goggin=cum_goggin,
        cumulative_breger=cum_breger,
        counted=counted,
        carry=RiskCarry(
            survive,
            float(log_no[-1]) if n else c.log_no_collision,
            float(cum_breger[-1]) if n else c.breger,
            overbound,
        ),
    )


def _running_sum(start: float, values: np.ndarray) -> np.ndarray:
    """start + values[0] + ... + values[k] for every k, added in order (so that a pass in
    batches gives the same bits as the whole pass)."""
    return np.cumsum(np.concatenate([[start], values]))[1:]
