"""Analysis configuration: the ``--config CFG.toml`` file of ``rvops analyze``.

Every key is optional; a missing key keeps the default below, and a value of ``None`` for the
run-level overrides (fault probabilities, hard-body radius, box) means "take it from the run's
``rvops.run`` metadata". The file format is documented in ``docs/analysis-config.md``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, fields
from functools import partial
from pathlib import Path
from typing import Any

from rvops.config.limits import (
    MAX_ARC_ELLIPSOIDS,
    MAX_ARC_POINTS,
    MAX_ARCS,
    MAX_CONSECUTIVE_WARNINGS,
    MAX_GRID_POINTS,
    MAX_HORIZON_MC_SAMPLES,
    MAX_HORIZON_REVS,
    MAX_NAV_WINDOW_FIXES,
    MAX_SEED,
)
from rvops.config.table import (
    Problem,
    TableReader,
    expect_bool,
    expect_integer,
    expect_number,
    expect_string,
    expect_vector,
    show,
)
from rvops.config.toml_file import read_toml
from rvops.dynamics.relative_models import MODEL_REQUESTS
from rvops.errors import ConfigError
from rvops.safety.corridor import DEFAULT_CAPTURE_SIGMA, MAX_CAPTURE_SIGMA, corridor_problems
from rvops.safety.ellipsoid import K_3SIGMA_3D, MAX_ELLIPSOID_K
from rvops.telemetry import bounds

# detect_maneuvers: "auto" = on when the pass carries no manoeuvres (a ROS 2 bag without a
# manoeuvre topic or --maneuvers file), "on", "off".
DETECT_MANEUVERS = ("auto", "on", "off")
# rvops.estimation.process_noise.MODEL_COMPENSATIONS (written out: see the navigation defaults)
MODEL_COMPENSATIONS = ("white", "gauss_markov")
# rvops.estimation.navigation.TIME_UPDATES (written out, as above)
TIME_UPDATES = ("model", "world")


@dataclass(frozen=True)
class AnalysisConfig:
    """Knobs of one analysis. Units are in the names; probabilities are plain fractions."""

    horizon_revs: float = 1.0  # prediction horizon in chief revolutions (Goggin: 1, Posch: 8)
    grid_points: int = 1000  # time-grid points over the horizon
    warning_threshold: float = 1e-5  # Pc above which an epoch warns (Posch §4.3)
    consecutive_warnings: int = 3  # warnings in a row that make an ABORT (Posch §4.3)
    # WARNING/ABORT are raised only from this many revolutions after the first fix: the filter
    # converges from its prior within ~0.05 rev (Goggin Exhibit 6); before, alarm-level Pc is
    # shown as CAUTION. 0 arms the monitor at the first fix.
    arm_after_revs: float = 0.05
    ellipsoid_k: float = K_3SIGMA_3D  # squared Mahalanobis radius of the error ellipsoid
    collision_trajectory_pc: float = (
        0.5  # Pc at or above which an epoch counts as "on a collision trajectory"
    )
    p_fault_per_observation: float | None = None  # None: from the run metadata
    p_fault_per_maneuver: float | None = None  # None: from the run metadata
    hardbody_radius_m: float | None = None  # None: from the run metadata
    box_half_extents_m: tuple[float, float, float] | None = None  # None: from the run metadata
    gate_probability: float | None = 0.999  # filter's chi2(3) NIS gate probability (None: no gate)
    # filter's white-acceleration PSD per axis, m^2/s^3; None: derived at every time update from
    # the pass's unmodelled-acceleration budget (docs/filters.md, "Process noise")
    q_m2_s3: float | None = None
    # RMS per RIC axis, m/s^2, of accelerations the pass's dynamics do not describe (solar
    # radiation pressure, drag of a real pass, thruster leaks): added to the budget
    unmodelled_accel_mps2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # how the filter carries that budget: white acceleration noise, or gauss_markov: three
    # estimated first-order Gauss-Markov acceleration states (docs/filters.md, "Process noise")
    model_compensation: str = "white"
    # the filter's time update: "world" (the pass's world dynamics; docs/filters.md, "World
    # time update") or "model" (its own dynamics: CW, two-body + J2); None: "world", or "model"
    # with gauss_markov compensation (navigation.default_time_update, written out as above)
    time_update: str | None = None
    # filter's velocity prior (1 sigma per axis) at the first fix: diffuse by default, so the
    # velocity comes from the first fixes (docs/filters.md, "Initialisation")
    initial_velocity_sigma_mps: float = 1.0
    horizon_mc_samples: int = (
        0  # Monte Carlo samples for the any-time horizon probability (0 = off)
    )
    ut_reevaluation: bool | None = None  # Goggin's unscented re-evaluation; None: on for hifi only
    # the deterministic horizon probability (Hall's expected entries, docs/safety.md) per epoch
    horizon_nc: bool = True
    # free-drift model: auto = the analysis model's (cw / roe) on a circular chief, the
    # two-body STM (kepler) above rvops.dynamics.relative_models.CIRCULAR_E_MAX
    prediction_model: str = "auto"
    # the other predictor (cw <-> roe + UT) beside the one in use where its peak Pc >= floor;
    # a ratio above factor is a model disagreement (rvops.safety.model_disagreement)
    model_disagreement: bool = True
    model_disagreement_factor: float = 3.0
    model_disagreement_floor: float = 1e-7
    seed: int = 0  # seed of the horizon Monte Carlo
    arc_points: int = 64  # points per predicted arc in the recording (downsampled from the grid)
    max_arcs: int = 10_000  # at most this many arcs in the recording (size budget, see docs)
    arc_ellipsoids: int = 4  # ellipsoids drawn along each arc, besides the one at max Pc
    topic: str | None = None  # ROS 2 measurement topic (same as --topic)
    frame: str | None = None  # ROS 2 frame override, RIC or LVLH (same as --frame)
    point_sigma_m: tuple[float, float, float] | None = None  # ROS 2 measurement 1-sigma per axis
    maneuver_topic: str | None = None  # ROS 2 topic of Vector3Stamped delta-v (docs/mcap-schema.md)
    maneuver_magnitude_sigma_frac: float = 0.015  # their execution errors (Goggin Exhibit 4)
    maneuver_pointing_sigma_rad: float = 0.015
    # navigation integrity and recovery: the defaults of rvops.estimation.integrity.
    # IntegrityConfig and recovery.RecoveryConfig (written out here: importing the estimation
    # package would load scipy.stats into every command's start-up; a test keeps them equal)
    nis_window_fixes: int = 20
    nis_false_alarm_probability: float = 1e-4
    max_consecutive_rejections: int = 3
    max_rejected_fraction: float = 0.1
    max_time_since_accepted_s: float = 300.0
    max_covariance_growth: float = 4.0
    reacquire_after_rejections: int = 5
    inflate_on_nis_failure: bool = True
    detect_maneuvers: str = "auto"  # auto: on for input without manoeuvres (ROS 2 bags)
    maneuver_window_fixes: int = 20
    maneuver_false_alarm_probability: float = 1e-6
    capture_sigma: float = DEFAULT_CAPTURE_SIGMA  # sigmas of the capture test
    capture_corridor: dict[str, Any] | None = None  # None: from the run metadata, if any
    run: dict[str, Any] = field(default_factory=dict)  # rvops.run keys for files without it

    def __post_init__(self) -> None:
        if self.time_update is None:
            default = "model" if self.model_compensation == "gauss_markov" else "world"
            object.__setattr__(self, "time_update", default)
        for name, (_, check) in _KEYS.items():
            try:
                object.__setattr__(self, name, check(getattr(self, name)))
            except Problem as exc:
                raise ConfigError(f"{name}: {exc}") from None
        if self.model_compensation != "white" and self.q_m2_s3 is not None:
            raise ConfigError(
                f"model_compensation: {self.model_compensation!r} estimates the acceleration "
                "budget's accelerations; it cannot be used with a fixed q_m2_s3"
            )
        if self.model_compensation != "white" and self.time_update == "world":
            raise ConfigError(
                f"model_compensation: {self.model_compensation!r} cannot be combined with "
                "time_update = 'world' (the world's budget against itself is zero)"
            )

    def as_dict(self) -> dict[str, Any]:
        """The configuration as plain JSON-able values (for summary.json and properties)."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        if out["capture_corridor"] is not None:
            out["capture_corridor"] = dict(out["capture_corridor"])
        for key in ("box_half_extents_m", "point_sigma_m", "unmodelled_accel_mps2"):
            if out[key] is not None:
                out[key] = list(out[key])
        return out


def _optional(check: Callable[[Any], Any]) -> Callable[[Any], Any]:
    return lambda value: None if value is None else check(value)


def _table(value) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise Problem(f"expected a table, got {show(value)}")
    return dict(value)


def _box(value) -> tuple[float, float, float]:
    return expect_vector(value, 3, low=0.0, low_open=True, high=bounds.MAX_DISTANCE_M)


def _accelerations(value) -> tuple[float, float, float]:
    return expect_vector(value, 3, scalar_ok=True, low=0.0, high=bounds.MAX_ACCEL_MPS2)


def _point_sigma(value) -> tuple[float, float, float]:
    sigma = expect_vector(
        value, 3, scalar_ok=True, low=bounds.MIN_SIGMA_M, low_open=True, high=bounds.MAX_SIGMA_M
    )
    problem = bounds.sigma_ratio_problem(sigma)
    if problem:
        raise Problem(problem)
    return sigma


def _corridor_table(reader: TableReader) -> dict[str, Any]:
    """The [capture_corridor] table; every problem in one line naming the table."""
    problem = _corridor_problem(reader.data)
    if problem:
        reader.fail(None, problem)
    return _corridor(reader.data)


def _corridor_problem(table: dict[str, Any]) -> str:
    return "; ".join(f"{key}: {problem}" for key, problem in corridor_problems(table))


def _corridor(value) -> dict[str, Any]:
    table = _table(value)
    problem = _corridor_problem(table)
    if problem:
        raise Problem(problem)
    if "axis_ric" in table:
        table["axis_ric"] = [float(v) for v in table["axis_ric"]]
    if "planned_arc" in table:
        table["planned_arc"] = [[float(v) for v in row] for row in table["planned_arc"]]
    return table


_PROBABILITY = partial(expect_number, low=0.0, high=1.0)
_OPEN_PROBABILITY = partial(expect_number, low=0.0, high=1.0, low_open=True)
_POSITIVE = partial(expect_number, low=0.0, low_open=True)

# key -> (TOML table that groups it in a config file, check): the one list of keys and bounds.
_KEYS: dict[str, tuple[str, Callable[[Any], Any]]] = {
    "horizon_revs": ("prediction", partial(_POSITIVE, high=MAX_HORIZON_REVS)),
    "grid_points": ("prediction", partial(expect_integer, low=2, high=MAX_GRID_POINTS)),
    "horizon_mc_samples": (
        "prediction",
        partial(expect_integer, low=0, high=MAX_HORIZON_MC_SAMPLES),
    ),
    "ut_reevaluation": ("prediction", _optional(expect_bool)),
    "horizon_nc": ("prediction", expect_bool),
    "prediction_model": ("prediction", partial(expect_string, choices=MODEL_REQUESTS)),
    "model_disagreement": ("prediction", expect_bool),
    "model_disagreement_factor": ("prediction", partial(expect_number, low=1.0)),
    "model_disagreement_floor": ("prediction", _OPEN_PROBABILITY),
    "seed": ("prediction", partial(expect_integer, low=0, high=MAX_SEED)),
    "warning_threshold": ("monitor", _OPEN_PROBABILITY),
    "consecutive_warnings": (
        "monitor",
        partial(expect_integer, low=1, high=MAX_CONSECUTIVE_WARNINGS),
    ),
    "arm_after_revs": ("monitor", partial(expect_number, low=0.0)),
    "ellipsoid_k": ("monitor", partial(_POSITIVE, high=MAX_ELLIPSOID_K)),
    "collision_trajectory_pc": ("monitor", _OPEN_PROBABILITY),
    "p_fault_per_observation": ("risk", _optional(_PROBABILITY)),
    "p_fault_per_maneuver": ("risk", _optional(_PROBABILITY)),
    "hardbody_radius_m": ("target", _optional(partial(_POSITIVE, high=bounds.MAX_DISTANCE_M))),
    "box_half_extents_m": ("target", _optional(_box)),
    "gate_probability": (
        "filter",
        _optional(partial(expect_number, low=0.0, high=1.0, low_open=True, high_open=True)),
    ),
    "q_m2_s3": (
        "filter",
        _optional(partial(expect_number, low=0.0, high=bounds.MAX_ACCEL_PSD_M2_S3)),
    ),
    "unmodelled_accel_mps2": ("filter", _accelerations),
    "model_compensation": ("filter", partial(expect_string, choices=MODEL_COMPENSATIONS)),
    "time_update": ("filter", partial(expect_string, choices=TIME_UPDATES)),
    "initial_velocity_sigma_mps": (
        "filter",
        partial(expect_number, low=bounds.MIN_VELOCITY_SIGMA_MPS, high=bounds.MAX_SIGMA_MPS),
    ),
    "topic": ("ros2", _optional(partial(expect_string, nonempty=True))),
    "frame": ("ros2", _optional(partial(expect_string, choices=("RIC", "LVLH")))),
    "point_sigma_m": ("ros2", _optional(_point_sigma)),
    "maneuver_topic": ("ros2", _optional(partial(expect_string, nonempty=True))),
    "maneuver_magnitude_sigma_frac": (
        "ros2",
        partial(expect_number, low=0.0, high=bounds.MAX_MAGNITUDE_SIGMA_FRAC),
    ),
    "maneuver_pointing_sigma_rad": (
        "ros2",
        partial(expect_number, low=0.0, high=bounds.MAX_POINTING_SIGMA_RAD),
    ),
    "nis_window_fixes": ("navigation", partial(expect_integer, low=1, high=MAX_NAV_WINDOW_FIXES)),
    "nis_false_alarm_probability": (
        "navigation",
        partial(expect_number, low=0.0, high=1.0, low_open=True, high_open=True),
    ),
    "max_consecutive_rejections": (
        "navigation",
        partial(expect_integer, low=1, high=MAX_NAV_WINDOW_FIXES),
    ),
    "max_rejected_fraction": ("navigation", partial(expect_number, low=0.0, high=1.0)),
    "max_time_since_accepted_s": ("navigation", _POSITIVE),
    "max_covariance_growth": ("navigation", partial(expect_number, low=1.0)),
    "reacquire_after_rejections": (
        "navigation",
        partial(expect_integer, low=2, high=MAX_NAV_WINDOW_FIXES),
    ),
    "inflate_on_nis_failure": ("navigation", expect_bool),
    "detect_maneuvers": ("navigation", partial(expect_string, choices=DETECT_MANEUVERS)),
    "maneuver_window_fixes": (
        "navigation",
        partial(expect_integer, low=3, high=MAX_NAV_WINDOW_FIXES),
    ),
    "maneuver_false_alarm_probability": (
        "navigation",
        partial(expect_number, low=0.0, high=1.0, low_open=True, high_open=True),
    ),
    "capture_sigma": ("monitor", partial(expect_number, low=0.0, high=MAX_CAPTURE_SIGMA)),
    "capture_corridor": ("capture_corridor", _optional(_corridor)),
    "arc_points": ("recording", partial(expect_integer, low=2, high=MAX_ARC_POINTS)),
    "max_arcs": ("recording", partial(expect_integer, low=0, high=MAX_ARCS)),
    "arc_ellipsoids": ("recording", partial(expect_integer, low=0, high=MAX_ARC_ELLIPSOIDS)),
    "run": ("run", _table),
}
TABLES = tuple(dict.fromkeys(table for table, _ in _KEYS.values()))
_ABSENT = object()


def load_config(path: str | Path | None) -> AnalysisConfig:
    """Read an analysis TOML file (see docs/analysis-config.md); ``None`` gives the defaults."""
    if path is None:
        return AnalysisConfig()
    return config_from_dict(read_toml(path, "analysis config"), source=str(path))


def config_from_dict(raw: dict[str, Any], source: str = "config", path: str = "") -> AnalysisConfig:
    """Build an AnalysisConfig from the parsed TOML tables (found at dotted ``path`` of the
    file ``source``, e.g. ``analysis`` in a nightly file), naming file and key in errors."""
    top = TableReader(raw, source, path)
    values: dict[str, Any] = {}
    for table in TABLES:
        reader = top.child(table, {})
        if table == "run":
            values["run"] = dict(reader.data)
            continue
        if table == "capture_corridor":
            if table in top.data:
                values["capture_corridor"] = _corridor_table(reader)
            continue
        values |= read_keys(reader, [k for k, (t, _) in _KEYS.items() if t == table])
        reader.finish()
    for key in top.data:
        if key in _KEYS and key not in TABLES:
            top.fail(key, f"belongs in the table [{_KEYS[key][0]}] (docs/analysis-config.md)")
    top.finish()
    return AnalysisConfig(**values)


def read_keys(reader: TableReader, names) -> dict[str, Any]:
    """The checked values of the config keys ``names`` present in ``reader``'s table (a flat
    table such as a trade's [analysis]); absent keys keep their defaults."""
    out = {}
    for name in names:
        value = reader.get(name, _KEYS[name][1], _ABSENT)
        if value is not _ABSENT:
            out[name] = value
    return out
