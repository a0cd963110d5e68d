"""Per-epoch safety state machine and the recommended abort manoeuvre.

States, in increasing priority (each epoch takes the highest that applies):

- NOMINAL: the 3-sigma ellipsoid never contains the target over the horizon;
- CAUTION: the ellipsoid test hits but Pc < threshold (Posch sec. 5.3, "ellipsoid warning,
  probability ok");
- WARNING: Pc >= threshold (Posch sec. 4.3: 1e-5 by default);
- ABORT: the n-th and later consecutive WARNING epochs (Posch sec. 4.3: "if a warning is
  triggered n consecutive times in a row the vehicle management commands a critical abort");
- CAPTURED: the estimated range is below the combined hard-body radius (Goggin: the end of
  the counted sequence). Terminal: every later epoch stays CAPTURED.

With every transition into ABORT, ``recommend_abort`` searches a small family of impulsive
manoeuvres (radial +-, in-track +-, e/i-separating radial+cross-track combinations) over a
geometric ladder of magnitudes, evaluates all candidates in one batched prediction (with the
manoeuvre's execution-error covariance added, Goggin Exhibit 4) and returns the smallest
Delta-v whose own predicted max Pc over the horizon is below the threshold.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from rvops.bodies import ChiefOrbit
from rvops.dynamics.maneuvers import execution_covariance_6x6
from rvops.errors import InputError
from rvops.safety.assess import AssessmentConfig
from rvops.safety.indicators import evaluate_indicators
from rvops.safety.predictor import predict, prediction_grid


class SafetyState(IntEnum):
    NOMINAL = 0
    CAUTION = 1
    WARNING = 2
    ABORT = 3
    CAPTURED = 4


STATE_NAMES = tuple(s.name for s in SafetyState)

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
    predicted_max_pc: float


@dataclass
class MonitorResult:
    states: np.ndarray  # (N,) int8 codes of SafetyState
    transitions: list[Transition]
    aborts: list[AbortRecommendation]

    @property
    def state_names(self) -> np.ndarray:
        return np.asarray(STATE_NAMES)[self.states]


def classify_states(max_pc, ellipsoid_hit, range_m, hardbody_radius_m, threshold, n_consecutive):
    """Pure state machine over N epochs -> states (N,) int8 (see the module docstring)."""
    pc = np.asarray(max_pc, dtype=float)
    warn = pc >= threshold
    # length of the run of consecutive warnings ending at each epoch
    idx = np.arange(pc.size)
    last_ok = np.maximum.accumulate(np.where(~warn, idx, -1))
    run = idx - last_ok
    states = np.where(np.asarray(ellipsoid_hit, bool), SafetyState.CAUTION, SafetyState.NOMINAL)
    states = np.where(warn, SafetyState.WARNING, states)
    states = np.where(warn & (run >= n_consecutive), SafetyState.ABORT, states)
    captured = np.maximum.accumulate(np.asarray(range_m, dtype=float) < hardbody_radius_m)
    return np.where(captured, SafetyState.CAPTURED, states).astype(np.int8)


def transitions_of(t_s, states) -> list[Transition]:
    """Every change of state (the first epoch counts as a change from NOMINAL if it differs)."""
    prev = np.concatenate([[SafetyState.NOMINAL], states[:-1]])
    changed = np.nonzero(states != prev)[0]
    return [
        Transition(int(i), float(t_s[i]), SafetyState(int(prev[i])), SafetyState(int(states[i])))
        for i in changed
    ]


def abort_candidates(magnitudes=ABORT_MAGNITUDES_MPS) -> tuple[list[str], np.ndarray]:
    """Candidate names and Delta-v (K, 3) m/s in RIC, sorted by magnitude."""
    names, dvs = [], []
    for m in magnitudes:
        for name, u in ABORT_DIRECTIONS.items():
            names.append(name)
            dvs.append(m * np.asarray(u))
    return names, np.asarray(dvs)


def _candidate_max_pc(t_s, x, P, dv, chief, cfg) -> np.ndarray:
    """Predicted max Pc over the horizon (K,) of (x, P) after each impulse dv (K, 3)."""
    xs = np.asarray(x, dtype=float) + np.concatenate([np.zeros_like(dv), dv], 1)
    Ps = np.asarray(P, dtype=float) + execution_covariance_6x6(dv)  # Goggin Exhibit 4 errors
    grid = prediction_grid(chief, cfg.horizon_revs, cfg.grid_points)
    means, covs = predict(np.full(len(dv), t_s), xs, Ps, chief, grid, cfg.model)
    return evaluate_indicators(means[..., :3], covs, cfg.hardbody_radius_m, cfg.neighbours).max_pc


def recommend_abort(t_s: float, x, P, chief: ChiefOrbit, cfg: AssessmentConfig, index=-1):
    """Smallest candidate Delta-v at (x (6,), P (6, 6)) whose predicted max Pc < threshold.

    Candidates are evaluated a few magnitudes at a time (all directions of those magnitudes
    in one batch), stopping at the first magnitude that has a safe candidate.
    """
    names, dv = abort_candidates()
    mag = np.linalg.norm(dv, axis=1)
    per_chunk = 4 * len(ABORT_DIRECTIONS)
    pc = np.full(len(names), np.inf)
    for start in range(0, len(names), per_chunk):
        sl = slice(start, start + per_chunk)
        pc[sl] = _candidate_max_pc(t_s, x, P, dv[sl], chief, cfg)
        if np.any(pc[sl] < cfg.warning_threshold):
            break
    safe = np.nonzero(pc < cfg.warning_threshold)[0]
    k = safe[np.lexsort((pc[safe], mag[safe]))[0]] if safe.size else int(np.argmin(pc))
    return AbortRecommendation(
        int(index), float(t_s), bool(safe.size), names[k], dv[k], float(mag[k]), float(pc[k])
    )


def run_monitor(t_s, x, P, assessment, chief: ChiefOrbit, cfg: AssessmentConfig, recommend=True):
    """States, transitions and abort recommendations over N epochs.

    ``assessment`` is the EpochAssessment of (t_s, x, P); the estimated range is |x[:3]|.
    """
    t_s = np.atleast_1d(np.asarray(t_s, dtype=float))
    x = np.asarray(x, dtype=float)
    if x.shape != (t_s.size, 6) or assessment.max_pc.shape != t_s.shape:
        raise InputError(
            f"run_monitor: expected x ({t_s.size}, 6) and an assessment of {t_s.size} epochs"
        )
    range_m = np.linalg.norm(x[:, :3], axis=1)
    states = classify_states(
        assessment.max_pc,
        assessment.ellipsoid_hit,
        range_m,
        cfg.hardbody_radius_m,
        cfg.warning_threshold,
        cfg.consecutive_warnings,
    )
    transitions = transitions_of(t_s, states)
    aborts = []
    if recommend:
        for tr in transitions:
            if tr.to_state == SafetyState.ABORT:
                i = tr.index
                aborts.append(recommend_abort(t_s[i], x[i], P[i], chief, cfg, index=i))
    return MonitorResult(states, transitions, aborts)
