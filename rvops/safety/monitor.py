"""Per-epoch safety state machine and the recommended abort manoeuvre.

States (``rvops.safety.states.SafetyState``), in increasing priority (each epoch takes the
highest that applies):

- NOMINAL: the 3-sigma ellipsoid never contains the target over the horizon;
- CAUTION: the ellipsoid test hits but Pc < threshold (Posch sec. 5.3, "ellipsoid warning,
  probability ok");
- WARNING: Pc >= threshold (Posch sec. 4.3: 1e-5 by default);
- ABORT: the n-th and later consecutive WARNING epochs (Posch sec. 4.3: "if a warning is
  triggered n consecutive times in a row the vehicle management commands a critical abort");
- CAPTURED: the estimated range is below the combined hard-body radius, or inside the
  capture corridor the range less its uncertainty is, while the navigation filter is healthy
  (``corridor.capture_flags``). Terminal: every later epoch stays CAPTURED. Goggin's counted
  sequence ends there (``risk.goggin_window``).

With every transition into ABORT, ``recommend_abort`` searches a small family of impulsive
manoeuvres (radial +-, in-track +-, fixed radial+cross-track combinations, over a geometric
ladder of magnitudes, plus e/i-separating impulses designed from the epoch's own relative
e/i vectors, ``ei_separating_dv``) and returns the smallest Delta-v whose own predicted max Pc
over the horizon (with the manoeuvre's execution-error covariance added, Goggin Exhibit 4)
is below the threshold. All candidates of several abort epochs are predicted in one batch;
deciding "max Pc < threshold" needs pc_sphere only where a rigorous bound reaches the
threshold (and stops at the first grid point at or above it); only the chosen magnitude's
safe candidates get their exact max Pc (``indicators.grid_max_pc``).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from rvops.bodies import ChiefOrbit
from rvops.dynamics.maneuvers import execution_covariance_6x6
from rvops.errors import InputError
from rvops.safety.assess import AssessmentConfig, EpochAssessment
from rvops.safety.between_points import between_points
from rvops.safety.corridor import capture_flags, in_corridor
from rvops.safety.indicators import PC_FLOOR, Arc, evaluate_arc, grid_bounds, grid_max_pc
from rvops.safety.predictor import predict, prediction_grid, single_threaded_blas
from rvops.safety.states import STATE_NAMES, SafetyState

_S = np.sqrt(0.5)
ABORT_DIRECTIONS = {
    "radial+": (1.0, 0.0, 0.0),
    "radial-": (-1.0, 0.0, 0.0),
    "in-track+": (0.0, 1.0, 0.0),
    "in-track-": (0.0, -1.0, 0.0),
    "ei+r+c": (_S, 0.0, _S),
    "ei+r-c": (_S, 0.0, -_S),
    "ei-r+c": (-_S, 0.0, _S),
    "ei-r-c": (-_S, 0.0, -_S),
}
ABORT_MAGNITUDES_MPS = tuple(np.geomspace(1e-3, 1.0, 16))
# e/i-separating candidates: fractions of the largest radial/cross-track separation one
# impulse can give at this epoch, each with both senses of the R-N ellipse.
EI_SEPARATION_FRACTIONS = (0.5, 1.0)
EI_NAMES = tuple(f"ei-parallel{sign}{f:g}" for f in EI_SEPARATION_FRACTIONS for sign in "+-")


@dataclass(frozen=True)
class Transition:
    index: int
    t_s: float
    from_state: SafetyState
    to_state: SafetyState


@dataclass(frozen=True)
class AbortRecommendation:
    """The smallest safe candidate at epoch ``index``; ``found`` False if none is safe
    (then ``dv_ric_mps`` is the candidate with the lowest predicted Pc)."""

    index: int
    t_s: float
    found: bool
    candidate: str
    dv_ric_mps: np.ndarray
    dv_mps: float
    predicted_pc_max: float


@dataclass
class MonitorResult:
    states: np.ndarray  # (N,) int8 codes of SafetyState
    transitions: list[Transition]
    aborts: list[AbortRecommendation]
    in_corridor: np.ndarray | None = None  # (N,) bool, inside the planned capture corridor

    @property
    def state_names(self) -> np.ndarray:
        return np.asarray(STATE_NAMES)[self.states]


def classify_states(
    max_pc: ArrayLike,
    ellipsoid_hit: ArrayLike,
    range_m: ArrayLike,
    hardbody_radius_m: float,
    threshold: float,
    n_consecutive: int,
    armed: ArrayLike | None = None,
    nav_degraded: ArrayLike | None = None,
    corridor: ArrayLike | None = None,
    capture: ArrayLike | None = None,
    warning_run0: int = 0,
    captured0: bool = False,
) -> np.ndarray:
    """Pure state machine over N epochs -> states (N,) int8 (see the module docstring).

    ``armed`` (N,) bool, default all True: epochs where the monitor may raise WARNING/ABORT.
    While the navigation filter is still converging from its prior (Goggin Exhibit 6: within
    ~0.05 rev) its covariance is the prior's, not the vehicle's; an alarm-level Pc there is
    shown as CAUTION instead of starting a WARNING/ABORT sequence.
    ``nav_degraded`` (N,) bool: the navigation integrity monitor's verdict (NAV_DEGRADED
    replaces NOMINAL, CAUTION and FINAL_APPROACH). ``corridor`` (N,) bool: inside the planned
    capture corridor (FINAL_APPROACH instead of CAUTION/WARNING/ABORT; the warning count
    restarts when the corridor is left). ``capture`` (N,) bool: the capture test
    (``corridor.capture_flags``; default: estimated range < R); CAPTURED is terminal.
    ``warning_run0`` / ``captured0``: the consecutive warnings ending at, and the capture
    before, the first epoch (a pass in batches, ``MonitorCarry``).
    """
    pc = np.asarray(max_pc, dtype=float)
    none = np.zeros(pc.shape, bool)
    armed = ~none if armed is None else np.asarray(armed, bool)
    nav_degraded = none if nav_degraded is None else np.asarray(nav_degraded, bool)
    corridor = none if corridor is None else np.asarray(corridor, bool)
    alarm = pc >= threshold
    warn = alarm & armed & ~corridor
    # length of the run of consecutive warnings ending at each epoch
    idx = np.arange(pc.size)
    last_ok = np.maximum.accumulate(np.where(~warn, idx, -1 - warning_run0))
    run = idx - last_ok
    caution = np.asarray(ellipsoid_hit, bool) | (alarm & ~armed)
    states = np.where(caution, SafetyState.CAUTION, SafetyState.NOMINAL)
    states = np.where(corridor, SafetyState.FINAL_APPROACH, states)
    states = np.where(nav_degraded, SafetyState.NAV_DEGRADED, states)
    states = np.where(warn, SafetyState.WARNING, states)
    states = np.where(warn & (run >= n_consecutive), SafetyState.ABORT, states)
    if capture is None:
        capture = np.asarray(range_m, dtype=float) < hardbody_radius_m
    captured = latched(capture, captured0)
    return np.where(captured, SafetyState.CAPTURED, states).astype(np.int8)


def transitions_of(
    t_s: np.ndarray, states: np.ndarray, previous: int = SafetyState.NOMINAL, offset: int = 0
) -> list[Transition]:
    """Every change of state (the first epoch counts as a change from ``previous``, NOMINAL
    at the start of a pass, if it differs); indices count from ``offset``."""
    prev = np.concatenate([[previous], states[:-1]])
    changed = np.nonzero(states != prev)[0]
    return [
        Transition(
            int(i) + offset,
            float(t_s[i]),
            SafetyState(int(prev[i])),
            SafetyState(int(states[i])),
        )
        for i in changed
    ]


def abort_candidates(
    magnitudes: Iterable[float] = ABORT_MAGNITUDES_MPS,
) -> tuple[list[str], np.ndarray]:
    """Candidate names and Delta-v (K, 3) m/s in RIC, sorted by magnitude."""
    names, dvs = [], []
    for m in magnitudes:
        for name, u in ABORT_DIRECTIONS.items():
            names.append(name)
            dvs.append(m * np.asarray(u))
    return names, np.asarray(dvs)


def ei_separating_dv(
    x: ArrayLike, mean_motion_rad_s: float, fractions: Iterable[float] = EI_SEPARATION_FRACTIONS
) -> np.ndarray:
    """Radial + cross-track impulses (E, 2 F, 3) m/s that make the e/i vectors parallel.

    Linear (HCW) relative motion: the radial oscillation is x_osc = E_c cos nt + E_s sin nt
    and the cross-track one z = I_c cos nt + I_s sin nt, with (E_c, I_c) = (-(3 x + 2 vy / n),
    z) and (E_s, I_s) = (vx, vz) / n (the relative eccentricity and inclination vectors, a de
    and a di, in the epoch's phase). The radial/cross-track separation over a revolution is
    M (cos nt, sin nt) with M = [[E_c, E_s], [I_c, I_s]]; its minimum is the smallest singular
    value of M. An impulse (dvx, 0, dvz) moves only the second column (it keeps the position,
    i.e. the first column, and the drift). Parallel e/i (Montenbruck et al. 2004; the "safe e/i
    separation" Posch sec. 4.3 aborts to) = orthogonal columns: target second column
    +- f J (E_c, I_c), J the 90-degree rotation, giving min separation f |(E_c, I_c)|, f <= 1.
    Names in ``EI_NAMES`` order (fraction-major, + then -).
    """
    n = mean_motion_rad_s
    x = np.asarray(x, dtype=float).reshape(-1, 6)
    c1 = np.stack([-(3.0 * x[:, 0] + 2.0 * x[:, 4] / n), x[:, 2]], -1)  # (E_c, I_c)
    c2 = np.stack([x[:, 3], x[:, 5]], -1) / n  # (E_s, I_s)
    j_c1 = np.stack([-c1[:, 1], c1[:, 0]], -1)
    out = []
    for f in fractions:
        for sign in (1.0, -1.0):
            d = (sign * f * j_c1 - c2) * n
            out.append(np.stack([d[:, 0], np.zeros(len(x)), d[:, 1]], -1))
    return np.stack(out, 1)


def _candidate_rows(x: np.ndarray, P: np.ndarray, dv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Post-impulse states (E K, 6) and covariances (E K, 6, 6) for E epochs x K candidates
    (dv (E, K, 3) m/s, per epoch)."""
    E, K = dv.shape[:2]
    dv6 = np.concatenate([np.zeros_like(dv), dv], -1)
    xs = (x[:, None, :] + dv6).reshape(E * K, 6)
    Ps = (P[:, None] + execution_covariance_6x6(dv)).reshape(E * K, 6, 6)  # Exhibit 4
    return xs, Ps


def _sub(arc: Arc, rows: np.ndarray) -> Arc:
    return Arc(arc.means[rows], arc.cov6[rows])


def _exact_max_pc(
    arc: Arc, rows: np.ndarray, pc0: np.ndarray, idx0: np.ndarray, R: float
) -> np.ndarray:
    """Exact grid max Pc (down to PC_FLOOR) of the given rows, from their running maxima."""
    if rows.size == 0:
        return np.empty(0)
    return grid_max_pc(_sub(arc, rows), R, pc0[rows], idx0[rows], PC_FLOOR)[0]


def _ladder_search(
    arc: Arc,
    R: float,
    thr: float,
    best_pc: np.ndarray,
    best_idx: np.ndarray,
    level_of: np.ndarray,
    n_levels: int,
    mag: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Candidate chosen per epoch (E,) (-1: none is safe) and the exact max Pc per row (E K,)
    (inf where not needed), searching the magnitude ladder upwards (``recommend_aborts``).
    ``best_pc`` / ``best_idx`` (E K,) are the rows' running maxima, updated in place."""
    E, K = mag.shape
    bound = grid_bounds(arc, R, np.full(E * K, thr))
    chosen = np.full(E, -1)
    pc_rows = np.full(E * K, np.inf)
    open_epochs = np.ones(E, bool)
    flat_mag = mag.ravel()
    for level in range(n_levels):  # ascending magnitudes; vectorised over epochs, directions
        if not open_epochs.any():
            break
        rows = np.nonzero((open_epochs[:, None] & (level_of == level)).ravel())[0]
        if rows.size == 0:
            continue
        undecided = rows[best_pc[rows] < thr]
        if undecided.size:
            # decision only: is some grid point's Pc >= thr? Points whose bound is below the
            # threshold cannot be; stop at the first point found at or above it.
            pc_u, idx_u, _, _ = grid_max_pc(
                _sub(arc, undecided), R, best_pc[undecided], best_idx[undecided],
                floor=thr * (1 - 1e-12), stop=np.full(undecided.size, thr),
                bound=bound[undecided],
            )  # fmt: skip
            best_pc[undecided], best_idx[undecided] = pc_u, idx_u
        safe = rows[best_pc[rows] < thr]
        pc_rows[safe] = _exact_max_pc(arc, safe, best_pc, best_idx, R)
        for e in np.unique(safe // K):
            r = safe[safe // K == e]
            r = r[flat_mag[r] <= flat_mag[r].min() * (1.0 + 1e-9)]  # smallest Delta-v first
            chosen[e] = r[np.argmin(pc_rows[r])] % K  # then the lowest Pc
            open_epochs[e] = False
    if open_epochs.any():  # no safe candidate: the lowest exact max Pc of all of them
        rows = (np.nonzero(open_epochs)[0][:, None] * K + np.arange(K)).ravel()
        pc_rows[rows] = _exact_max_pc(arc, rows, best_pc, best_idx, R)
    return chosen, pc_rows


def _recommend_chunk(
    t_s: np.ndarray,
    x: np.ndarray,
    P: np.ndarray,
    idx: np.ndarray,
    chief: ChiefOrbit,
    cfg: AssessmentConfig,
    names: list[str],
    fixed_dv: np.ndarray,
) -> list[AbortRecommendation]:
    """Recommendations for E epochs at once (see ``recommend_aborts``)."""
    E = x.shape[0]
    ladder = np.unique(np.linalg.norm(fixed_dv, axis=1))
    ei = ei_separating_dv(x, chief.mean_motion_rad_s)
    dv = np.concatenate([np.broadcast_to(fixed_dv, (E,) + fixed_dv.shape), ei], 1)  # (E, K, 3)
    K = dv.shape[1]
    mag = np.linalg.norm(dv, axis=-1)  # (E, K)
    # each candidate is searched with the smallest ladder level >= its magnitude
    level_of = np.searchsorted(ladder, mag * (1.0 - 1e-12))
    R, thr = cfg.hardbody_radius_m, cfg.warning_threshold
    grid = prediction_grid(chief, cfg.horizon_revs, cfg.grid_points)
    xs, Ps = _candidate_rows(x, P, dv)
    means, cov6 = predict(np.repeat(t_s, K), xs, Ps, chief, grid, cfg.model, arc_layout=True)
    arc = Arc(means, cov6)
    # running maxima from the three indicator instants (one pc_sphere call for all rows)
    ind = evaluate_arc(arc, R, neighbours=0, grid_check=False)
    best_pc, best_idx = ind.pc_max.copy(), ind.pc_max_idx.copy()
    # a candidate whose drift passes the target between grid points is not safe
    found = between_points(means, cov6, grid.tau_s, np.repeat(t_s, K), xs, Ps, chief,
                           cfg.model, R)  # fmt: skip
    np.maximum.at(best_pc, found.owner, found.pc)
    chosen, pc_rows = _ladder_search(arc, R, thr, best_pc, best_idx, level_of, ladder.size, mag)
    out = []
    for e in range(E):
        found = chosen[e] >= 0
        k = int(chosen[e]) if found else int(np.argmin(pc_rows[e * K : (e + 1) * K]))
        out.append(
            AbortRecommendation(
                int(idx[e]), float(t_s[e]), bool(found), names[k], dv[e, k], float(mag[e, k]),
                float(pc_rows[e * K + k]),
            )
        )  # fmt: skip
    return out


def recommend_aborts(
    t_s: ArrayLike,
    x: ArrayLike,
    P: ArrayLike,
    chief: ChiefOrbit,
    cfg: AssessmentConfig,
    indices: ArrayLike | None = None,
) -> list[AbortRecommendation]:
    """Smallest safe candidate Delta-v for each of E epochs: t_s (E,), x (E, 6), P (E, 6, 6).

    For each epoch: the smallest magnitude with a candidate whose exact predicted max Pc
    (whole grid) is < threshold, and among those the lowest Pc; ``found`` False and the
    lowest-Pc candidate of all when none is safe. Epochs are processed a few at a time
    (bounded memory: about 4 ``batch_points`` grid points per chunk).
    """
    t_s = np.atleast_1d(np.asarray(t_s, dtype=float))
    x = np.asarray(x, dtype=float).reshape(-1, 6)
    P = np.asarray(P, dtype=float).reshape(-1, 6, 6)
    idx = np.full(t_s.size, -1) if indices is None else np.asarray(indices)
    names, dv = abort_candidates()
    names = names + list(EI_NAMES)
    per_chunk = max(1, 4 * cfg.batch_points // (len(names) * cfg.grid_points))
    out = []
    with single_threaded_blas(len(names), cfg.grid_points):
        for s in range(0, t_s.size, per_chunk):
            rows = slice(s, s + per_chunk)
            out += _recommend_chunk(t_s[rows], x[rows], P[rows], idx[rows], chief, cfg, names, dv)
    return out


def recommend_abort(
    t_s: float,
    x: ArrayLike,
    P: ArrayLike,
    chief: ChiefOrbit,
    cfg: AssessmentConfig,
    index: int = -1,
) -> AbortRecommendation:
    """Smallest candidate Delta-v at (x (6,), P (6, 6)) whose predicted max Pc < threshold."""
    return recommend_aborts([t_s], x, P, chief, cfg, [index])[0]


@dataclass(frozen=True)
class MonitorCarry:
    """What the monitor carries from a pass's earlier batches to the next one."""

    epochs: int = 0  # epochs monitored so far (the next batch's first index)
    t_first_s: float | None = None  # the pass's first epoch (arming)
    t_last_s: float | None = None  # the previous epoch (the capture test's interval)
    warning_run: int = 0  # consecutive WARNING/ABORT-level epochs ending at the previous one
    captured: bool = False
    state: int = SafetyState.NOMINAL  # the previous epoch's state


def run_monitor(
    t_s: ArrayLike,
    x: ArrayLike,
    P: ArrayLike,
    assessment: EpochAssessment,
    chief: ChiefOrbit,
    cfg: AssessmentConfig,
    recommend: bool = True,
    nav_degraded: ArrayLike | None = None,
) -> MonitorResult:
    """States, transitions and abort recommendations over N epochs.

    ``assessment`` is the EpochAssessment of (t_s, x, P); the estimated range is |x[:3]|.
    ``nav_degraded`` (N,) bool from the navigation integrity monitor (default: healthy);
    ``cfg.corridor`` the planned capture corridor (``rvops.safety.corridor``) or None.
    A whole pass is one batch of ``monitor_batch``.
    """
    result, _ = monitor_batch(t_s, x, P, assessment, chief, cfg, recommend, nav_degraded)
    return result


def monitor_batch(
    t_s: ArrayLike,
    x: ArrayLike,
    P: ArrayLike,
    assessment: EpochAssessment,
    chief: ChiefOrbit,
    cfg: AssessmentConfig,
    recommend: bool = True,
    nav_degraded: ArrayLike | None = None,
    carry: MonitorCarry | None = None,
) -> tuple[MonitorResult, MonitorCarry]:
    """``run_monitor`` of the next batch of a pass after ``carry`` (``MonitorCarry()`` at the
    start); transition and abort indices count from the pass's first epoch. Batch by batch
    equals the whole pass."""
    c = carry or MonitorCarry()
    t_s = np.atleast_1d(np.asarray(t_s, dtype=float))
    x = np.asarray(x, dtype=float)
    if x.shape != (t_s.size, 6) or assessment.pc_max.shape != t_s.shape:
        raise InputError(
            f"run_monitor: expected x ({t_s.size}, 6) and an assessment of {t_s.size} epochs"
        )
    P = np.asarray(P, dtype=float)
    if t_s.size == 0:
        return MonitorResult(np.zeros(0, np.int8), [], [], np.zeros(0, bool)), c
    t_first = float(t_s[0]) if c.t_first_s is None else c.t_first_s
    range_m = np.linalg.norm(x[:, :3], axis=1)
    degraded = np.zeros(t_s.size, bool) if nav_degraded is None else np.asarray(nav_degraded)
    inside, capture = capture_test(t_s, x, P, cfg, degraded, c.t_last_s)
    armed = armed_epochs(t_s, cfg.arm_after_s, t_first)
    states = classify_states(
        assessment.pc_max,
        assessment.ellipsoid_hit,
        range_m,
        cfg.hardbody_radius_m,
        cfg.warning_threshold,
        cfg.consecutive_warnings,
        armed=armed,
        nav_degraded=degraded,
        corridor=inside,
        capture=capture,
        warning_run0=c.warning_run,
        captured0=c.captured,
    )
    transitions = transitions_of(t_s, states, c.state, c.epochs)
    aborts = _recommend(transitions, c.epochs, t_s, x, P, chief, cfg) if recommend else []
    warn = (np.asarray(assessment.pc_max, float) >= cfg.warning_threshold) & armed & ~inside
    new_carry = MonitorCarry(
        c.epochs + t_s.size,
        t_first,
        float(t_s[-1]),
        _trailing_run(warn, c.warning_run),
        bool(states[-1] == SafetyState.CAPTURED),
        int(states[-1]),
    )
    return MonitorResult(states, transitions, aborts, inside), new_carry


def capture_test(
    t_s: np.ndarray, x: np.ndarray, P: np.ndarray, cfg: AssessmentConfig, nav_degraded: np.ndarray,
    t_previous_s: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(N,) bool each: inside the planned capture corridor, and the capture test
    (``corridor.in_corridor``, ``corridor.capture_flags``); ``t_previous_s`` the epoch before
    t_s[0] in a pass read in batches."""
    inside = in_corridor(t_s, x[:, :3], cfg.corridor, cfg.hardbody_radius_m)
    capture = capture_flags(
        t_s, x, P, cfg.hardbody_radius_m, inside, ~np.asarray(nav_degraded, bool),
        cfg.capture_sigma, t_previous_s,
    )  # fmt: skip
    return inside, capture


def captured_epochs(
    t_s: ArrayLike, x: ArrayLike, P: ArrayLike, cfg: AssessmentConfig,
    nav_degraded: ArrayLike | None = None,
) -> np.ndarray:  # fmt: skip
    """(N,) bool: the whole pass's CAPTURED epochs, as ``run_monitor`` finds them (CAPTURED
    outranks every other state and depends on the estimates and the navigation's health
    alone, not on the Pc)."""
    t_s = np.atleast_1d(np.asarray(t_s, dtype=float))
    x, P = np.asarray(x, dtype=float), np.asarray(P, dtype=float)
    degraded = np.zeros(t_s.size, bool) if nav_degraded is None else np.asarray(nav_degraded)
    if t_s.size == 0:
        return np.zeros(0, bool)
    return latched(capture_test(t_s, x, P, cfg, degraded)[1])


def latched(capture: ArrayLike, captured0: bool = False) -> np.ndarray:
    """(N,) bool: CAPTURED at each epoch, from the capture test's flags (terminal: from the
    first flag on; ``captured0``: the pass was captured before the first epoch)."""
    return np.maximum.accumulate(np.asarray(capture, bool)) | captured0


def _recommend(
    transitions: list[Transition],
    first_index: int,
    t_s: np.ndarray,
    x: np.ndarray,
    P: np.ndarray,
    chief: ChiefOrbit,
    cfg: AssessmentConfig,
) -> list[AbortRecommendation]:
    """Abort recommendations at the batch's transitions to ABORT (pass-wide indices)."""
    i = np.array([tr.index for tr in transitions if tr.to_state == SafetyState.ABORT], int)
    if not i.size:
        return []
    j = i - first_index
    return recommend_aborts(t_s[j], x[j], P[j], chief, cfg, i)


def _trailing_run(flags: np.ndarray, run0: int) -> int:
    """Length of the run of True ending at the last element (``run0`` before the first)."""
    false = np.flatnonzero(~flags)
    return int(flags.size - 1 - false[-1]) if false.size else run0 + int(flags.size)


def armed_epochs(t_s: ArrayLike, arm_after_s: float, t_first_s: float | None = None) -> np.ndarray:
    """(N,) bool: the monitor may raise WARNING/ABORT (``arm_after_s`` after the pass's first
    epoch ``t_first_s``, default t_s[0])."""
    t = np.atleast_1d(np.asarray(t_s, dtype=float))
    if t.size == 0:
        return np.zeros(0, bool)
    return t >= (t[0] if t_first_s is None else t_first_s) + arm_after_s
