"""The in-memory result of one analysis: arrays over epochs, ready to log, tabulate or sweep.

``analyze_run`` fills an :class:`AnalysisResult`; ``tables`` turns it into the epoch table and the
summary, ``rerun_log`` into the recording. Nothing here does I/O. Times are float seconds since
the run epoch (``epoch_utc_ns``), positions in metres in RIC (x radial, y in-track, z cross-track).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from rvops.estimation.recovery import DetectedManeuver, NavigationEvent
    from rvops.safety.monitor import AbortRecommendation


def utc_iso(epoch_ns, unit: str = "ms") -> np.ndarray | str:
    """ISO-8601 UTC text ("2030-01-01T00:00:00.000Z") of integer ns since 1970, to ``unit``."""
    text = np.datetime_as_string(np.asarray(epoch_ns, dtype="int64").astype("datetime64[ns]"), unit)
    out = np.char.add(text, "Z")
    return str(out) if out.ndim == 0 else out


# model_validity of a result built without the model stages (e.g. in tests)
UNKNOWN_MODEL_VALIDITY = {
    "prediction_model": None,
    "requested": None,
    "chief_eccentricity": None,
    "circular_e_max": None,
    "warnings": [],
    "notes": [],
}


@dataclass
class NavigationSeries:
    """Per-epoch navigation integrity (``rvops.estimation.integrity``), arrays (N,)."""

    nis_window_mean: np.ndarray  # mean accepted NIS in the window (NaN: none)
    nis_window_count: np.ndarray  # accepted NIS in the window
    nis_window_limit: np.ndarray  # its chi-square limit (inf: no NIS in the window)
    rejected_run: np.ndarray  # consecutive rejected fixes ending here
    rejected_fraction: np.ndarray  # rejected share of the window's fixes
    time_since_accepted_s: np.ndarray
    covariance_growth: np.ndarray  # tr P_pos / tr P_pos at the last accepted fix
    reasons: np.ndarray  # int bit mask of integrity.REASONS (0 = healthy)
    event: np.ndarray  # str: "", "reacquired", "maneuver_detected", "covariance_inflated"

    @classmethod
    def healthy(cls, n: int) -> NavigationSeries:
        """No integrity information (e.g. onboard estimates): every epoch healthy."""
        z = np.zeros(n)
        return cls(
            np.full(n, np.nan), np.zeros(n, np.int64), np.full(n, np.inf),
            np.zeros(n, np.int64), z, z, np.ones(n),
            np.zeros(n, np.int64), np.full(n, "", dtype=object),
        )  # fmt: skip

    @property
    def degraded(self) -> np.ndarray:
        return self.reasons != 0


@dataclass
class EpochArrays:
    """Per-epoch series, all of length N (one entry per filter epoch)."""

    t_s: np.ndarray  # (N,) s since the run epoch
    x: np.ndarray  # (N, 6) estimated state, m and m/s, RIC
    P: np.ndarray  # (N, 6, 6) estimate covariance
    range_m: np.ndarray  # (N,) |x̂ position|
    pc_max: np.ndarray  # (N,) instantaneous maximum Pc over the horizon (accurate, sphere)
    pc_max_time_s: np.ndarray  # (N,) absolute time (s since run epoch) of that maximum
    pc_indicator: np.ndarray  # (N,) str, one of rvops.safety.indicators.INDICATOR_NAMES
    projection_distance_sigma: np.ndarray  # (N,) Goggin eq. 1 minimum, in 1-sigma units (-)
    mahalanobis_distance: np.ndarray  # (N,) Goggin eq. 2 minimum (dimensionless)
    pc_mad: np.ndarray  # (N,) Chan/MAD maximum (Goggin eq. 3-9)
    ellipsoid_distance_m: np.ndarray  # (N,) signed, minimum over the horizon (Posch §4.2)
    pc_box: np.ndarray  # (N,) Posch §4.3 box probability at the instant of max Pc
    horizon_pc: np.ndarray  # (N,) any-time-in-horizon probability, NaN where not computed
    state: np.ndarray  # (N,) str, one of rvops.safety.states.STATE_NAMES
    p_fault: np.ndarray  # (N,) fault probability assigned to the epoch
    in_risk_window: np.ndarray  # (N,) bool, epochs counted in the total probability
    p_ct: np.ndarray  # (N,) Goggin eq. 11 per-epoch collision probability (0 outside window)
    total_cumulative: np.ndarray  # (N,) Goggin eq. 12 running total
    nis: np.ndarray  # (N,) normalised innovation squared, NaN without a measurement
    accepted: np.ndarray  # (N,) bool, measurement accepted by the gate
    maneuver: np.ndarray  # (N,) bool, a manoeuvre was applied at this epoch
    truth_x: np.ndarray | None = None  # (N, 6) true state at the epochs, if the file has truth
    state_reason: np.ndarray | None = None  # (N,) str, why the epoch has its state
    armed: np.ndarray | None = None  # (N,) bool, the monitor may raise WARNING/ABORT
    in_corridor: np.ndarray | None = None  # (N,) bool, inside the planned capture corridor
    navigation: NavigationSeries | None = None  # integrity statistics and navigation events
    # Hall's horizon probability (None when [prediction] horizon_nc = false), docs/safety.md §4:
    nc_entries: np.ndarray | None = None  # (N,) expected entries into the sphere over the horizon
    nc_entries_err: np.ndarray | None = None  # (N,) its absolute error estimate (HorizonNc.nc_err)
    pc_inside_now: np.ndarray | None = None  # (N,) P(inside the sphere at the epoch itself)
    pc_horizon_nc: np.ndarray | None = None  # (N,) min(1, pc_inside_now + nc_entries)
    # the other predictor's peak Pc (NaN where not compared; None when the comparison is off)
    # and whether the two differ by more than the factor (docs/safety.md)
    pc_other_model: np.ndarray | None = None
    model_disagreement: np.ndarray | None = None  # (N,) bool

    def __post_init__(self) -> None:
        n = len(self)
        if self.state_reason is None:
            self.state_reason = np.full(n, "", dtype=object)
        if self.armed is None:
            self.armed = np.ones(n, bool)
        if self.in_corridor is None:
            self.in_corridor = np.zeros(n, bool)
        if self.navigation is None:
            self.navigation = NavigationSeries.healthy(n)

    def __len__(self) -> int:
        return int(self.t_s.shape[0])


@dataclass
class PredictedArcs:
    """Downsampled free-drift predictions for the recording (M epochs with an arc, M <= N)."""

    epoch_index: np.ndarray  # (M,) int indices into the epochs
    positions_m: np.ndarray  # (M, K, 3) float32 predicted mean positions along the arc
    pc_max_center_m: np.ndarray  # (M, 3) predicted mean at the instant of max Pc
    pc_max_cov_m2: np.ndarray  # (M, 3, 3) its position covariance
    along_center_m: np.ndarray  # (M, J, 3) a few predicted means along the arc
    along_cov_m2: np.ndarray  # (M, J, 3, 3) and their covariances

    @classmethod
    def empty(cls) -> PredictedArcs:
        return cls(
            np.zeros(0, np.int64), np.zeros((0, 0, 3), np.float32), np.zeros((0, 3)),
            np.zeros((0, 3, 3)), np.zeros((0, 0, 3)), np.zeros((0, 0, 3, 3)),
        )  # fmt: skip


@dataclass
class MeasurementSeries:
    """Measurements as replayed (RIC), with the gate's verdict."""

    t_s: np.ndarray  # (L,)
    position_m: np.ndarray  # (L, 3)
    accepted: np.ndarray  # (L,) bool
    nis: np.ndarray  # (L,)


@dataclass
class ManeuverSeries:
    """The executed impulsive burns of the pass (RIC)."""

    t_s: np.ndarray  # (M,) s since the run epoch
    dv_ric_mps: np.ndarray  # (M, 3) delta-v in RIC, m/s

    @classmethod
    def empty(cls) -> ManeuverSeries:
        return cls(np.zeros(0), np.zeros((0, 3)))

    def __len__(self) -> int:
        return int(self.t_s.shape[0])


@dataclass
class Event:
    t_s: float
    level: str  # "INFO", "WARN" or "ERROR" (Rerun TextLog levels)
    text: str


@dataclass
class AnalysisResult:
    input_path: Path
    input_sha256: str
    run_id: str
    scenario: str
    model: str  # "simplified" or "hifi"
    estimates: str  # "reprocess" or "onboard"
    epoch_utc_ns: int  # absolute UTC of t = 0, integer ns since 1970
    period_s: float  # chief orbital period
    hardbody_radius_m: float
    box_half_extents_m: np.ndarray  # (3,)
    p_fault_per_observation: float
    p_fault_per_maneuver: float
    config: dict  # AnalysisConfig.as_dict()
    epochs: EpochArrays
    measurements: MeasurementSeries
    arcs: PredictedArcs
    totals: dict[str, float]  # formula name -> total collision probability for the pass
    aborts: list[AbortRecommendation] = field(default_factory=list)  # the monitor's
    nav_events: list[NavigationEvent] = field(default_factory=list)  # the filter loop's
    detected_maneuvers: list[DetectedManeuver] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    skipped: dict[str, int] = field(default_factory=dict)  # reason -> records skipped
    recovered: str | None = None  # what --recover salvaged/lost, or None
    lost_messages: int | None = 0  # messages of a damaged input not read (None: unknown)
    input_warnings: dict[str, int] = field(default_factory=dict)  # odd records: kind -> count
    input_warning_lines: list[str] = field(default_factory=list)  # one line per kind
    rvops_version: str = ""
    # the free-drift model used and every model used outside its validity (warnings)
    model_validity: dict = field(default_factory=lambda: dict(UNKNOWN_MODEL_VALIDITY))
    # pass-level horizon figures from pc_horizon_nc (None when the horizon Nc is off)
    horizon: dict | None = None
    # where the two predictors disagree on the peak Pc (None when the comparison is off)
    model_disagreement: dict | None = None
    central_body: str = ""  # rvops.bodies name of the chief's central body
    # The chief's osculating elements at the run epoch (rvops.bodies.ChiefOrbit fields):
    # a_m, e, i_rad, raan_rad, argp_rad, nu0_rad.
    chief_elements: dict[str, float] = field(default_factory=dict)
    maneuvers: ManeuverSeries = field(default_factory=ManeuverSeries.empty)

    @property
    def rejected_count(self) -> int:
        return int(np.count_nonzero(~self.measurements.accepted))
