"""Scenario files: TOML → validated, immutable dataclasses (the format is docs/scenario-format.md).

``load_scenario(path, overrides)`` reads a file, applies dotted-key overrides (trade studies)
and validates everything; every problem is a ConfigError naming the file, the key and what
is wrong. Angles of the chief orbit are degrees in the file and radians here.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np

from rvops.bodies import (
    ELEMENT_NAMES,
    MAX_SEMI_MAJOR_AXIS_M,
    ChiefOrbit,
    chief_orbit_problems,
    get_body,
    mean_motion,
)
from rvops.config.limits import MAX_SEED
from rvops.config.table import TableReader, show
from rvops.config.toml_file import read_toml
from rvops.dynamics.maneuvers import (
    DEFAULT_MAGNITUDE_SIGMA_FRAC,
    DEFAULT_POINTING_SIGMA_RAD,
    ImpulsiveManeuver,
)
from rvops.dynamics.orbit import DragModel, drag_problem
from rvops.errors import ConfigError, RvopsError
from rvops.frames import to_ric
from rvops.guidance.approach import ei_orbit_state
from rvops.sim.overrides import apply_overrides
from rvops.sim.phases import DISTANCE, SPEED, EiSpiralPhase, Phase, duration, read_phases
from rvops.telemetry.bounds import (
    EARLIEST_UTC,
    LATEST_UTC,
    MAX_ACCEL_MPS2,
    MAX_ACCEL_PSD_M2_S3,
    MAX_AFTER_EPOCH_S,
    MAX_DISTANCE_M,
    MAX_DV_MPS,
    MAX_MAGNITUDE_SIGMA_FRAC,
    MAX_POINTING_SIGMA_RAD,
    MAX_SIGMA_M,
    MAX_SIGMA_MPS,
    MIN_SIGMA_M,
    MIN_VELOCITY_SIGMA_MPS,
    parse_utc_ns,
    sigma_ratio_problem,
    utc_problem,
)

DEFAULT_EPOCH_UTC = "2030-01-01T00:00:00Z"
# Truth models of the simulator: nonlinear two-body + J2 [+ drag], or closed-form HCW.
TruthModel = Literal["hifi", "cw"]
TRUTH_MODELS: tuple[TruthModel, ...] = get_args(TruthModel)
FRAMES = ("RIC", "LVLH")
FILTERS = ("kf", "ukf")


# ------------------------------------------------------------------------ dataclasses


@dataclass(frozen=True)
class RunConfig:
    name: str
    description: str
    seed: int
    model: TruthModel
    j2: bool
    epoch_utc: str
    duration_s: float | None  # None: end of the guidance sequence + one revolution
    end: str  # "capture" | "duration"
    capture_check_step_s: float


@dataclass(frozen=True)
class EiOrbit:
    """Drift-free e/i-separated relative orbit: sizes in m, phase (rad) at t = 0."""

    along_track_m: float
    radial_amplitude_m: float
    cross_track_amplitude_m: float
    phase_rad: float


@dataclass(frozen=True)
class SensorConfig:
    rate_hz: float
    start_s: float
    sigma_m: np.ndarray  # (3,) 1-sigma per axis in ``frame``
    frame: str
    sensor_id: str
    dropouts_s: tuple[tuple[float, float], ...]
    outlier_probability: float
    outlier_sigma_m: float
    bias_step_t_s: float | None = None  # a bias step from this time on (sensor fault)
    bias_step_m: np.ndarray | None = None  # (3,) the bias, m, in ``frame``


@dataclass(frozen=True)
class OnboardConfig:
    filter: str  # "kf" | "ukf"
    q_m2_s3: float | None  # None: from the acceleration budget (docs/filters.md)
    unmodelled_accel_mps2: tuple[float, float, float]  # RMS per RIC axis added to the budget
    gate_probability: float | None  # None: no gate
    initial_velocity_sigma_mps: float


@dataclass(frozen=True)
class ExecutionConfig:
    magnitude_sigma_frac: float
    pointing_sigma_rad: float


@dataclass(frozen=True)
class SafetyConfig:
    hardbody_radius_m: float
    box_half_extents_m: tuple[float, float, float]
    p_fault_per_observation: float
    p_fault_per_maneuver: float


@dataclass(frozen=True)
class FaultConfig:
    t_s: float | None  # deterministic loss of manoeuvring at t_s
    random: bool  # drawn from the safety fault probabilities


@dataclass(frozen=True)
class Scenario:
    source: str  # file name (for messages)
    run: RunConfig
    chief: ChiefOrbit
    chaser_state: np.ndarray  # (6,) true initial RIC state
    chaser_orbit: EiOrbit | None  # the e/i parametrisation, when the chaser was given so
    sensor: SensorConfig
    onboard: OnboardConfig
    execution: ExecutionConfig
    drag: DragModel | None
    safety: SafetyConfig
    fault: FaultConfig | None
    phases: tuple[Phase, ...]
    maneuvers: tuple[ImpulsiveManeuver, ...]
    document: dict = field(repr=False, default_factory=dict)  # the TOML after overrides
    label: str = ""  # the file as messages name it (its path as given; default: source)

    @property
    def mean_motion_rad_s(self) -> float:
        return self.chief.mean_motion_rad_s

    @property
    def period_s(self) -> float:
        return self.chief.period_s

    def with_seed(self, seed: int) -> Scenario:
        """The same scenario with another seed."""
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ConfigError(f"{self.label}: seed must be an integer >= 0, got {seed!r}")
        return dataclasses.replace(self, run=dataclasses.replace(self.run, seed=int(seed)))


# ------------------------------------------------------------------------ loading


def load_scenario(path, overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Read, override (dotted keys) and validate the scenario file at ``path``."""
    path = Path(path)
    doc = read_toml(path, "scenario")
    doc.setdefault("run", {})
    if isinstance(doc["run"], dict):
        doc["run"].setdefault("name", path.stem)
    return scenario_from_dict(doc, source=path.name, overrides=overrides, label=str(path))


def scenario_from_dict(
    doc: Mapping[str, Any],
    source: str = "<scenario>",
    overrides: Mapping[str, Any] | None = None,
    label: str | None = None,
) -> Scenario:
    """Validate a parsed TOML document (after applying ``overrides``) into a Scenario.

    ``source`` is the scenario's name in its run metadata, ``label`` (default ``source``) the
    file as error messages name it."""
    doc = apply_overrides(doc, overrides or {}, label or source)
    top = TableReader(doc, label or source)
    run_reader = top.child("run", {})
    model = run_reader.string("model", "hifi", TRUTH_MODELS)
    chief = _chief(top.child("chief"), model)
    run = _run(run_reader, model, chief.period_s)
    state, orbit = _chaser(top.child("chaser"), chief)
    _above_the_surface(top.child("chaser"), chief, state)
    sensor = _sensor(top.child("sensor"))
    onboard = _onboard(top.child("onboard", {}), run.model)
    execution = _execution(top.child("execution", {}))
    drag_table, fault_table = top.optional_child("drag"), top.optional_child("fault")
    drag = None if drag_table is None else _drag(drag_table, chief)
    safety = _safety(top.child("safety"))
    fault = None if fault_table is None else _fault(fault_table)
    phases = read_phases(top, chief.period_s)
    maneuvers = _maneuvers(top, execution)
    top.finish()
    if not phases and not maneuvers and run.duration_s is None:
        top.fail("[run]", "with no [[phase]] and no [[maneuver]], give run.duration_s")
    if any(isinstance(p, EiSpiralPhase) for p in phases) and orbit is None:
        top.fail(
            "[[phase]]",
            "an ei_spiral phase needs chaser.type = 'ei_separation' or "
            "'safety_circle' (its start orbit)",
        )
    return Scenario(
        source,
        run,
        chief,
        state,
        orbit,
        sensor,
        onboard,
        execution,
        drag,
        safety,
        fault,
        phases,
        maneuvers,
        document=doc,
        label=label or source,
    )


# ------------------------------------------------------------------------ tables


def _run(r: TableReader, model: str, period_s: float) -> RunConfig:
    epoch = r.raw("epoch_utc", DEFAULT_EPOCH_UTC)
    if isinstance(epoch, _dt.datetime):
        if epoch.tzinfo is None or epoch.utcoffset() != _dt.timedelta(0):
            r.fail("epoch_utc", f"expected a UTC date-time (ending in Z), got {epoch.isoformat()}")
        epoch = epoch.replace(tzinfo=None).isoformat() + "Z"
    elif not isinstance(epoch, str):
        r.fail("epoch_utc", f"expected an ISO-8601 UTC date-time, got {show(epoch)}")
    _check_epoch(r, epoch)
    cfg = RunConfig(
        name=r.string("name", "scenario"),
        description=r.string("description", ""),
        seed=r.integer("seed", 0, min_value=0, max_value=MAX_SEED),
        model=model,
        j2=r.boolean("j2", True),
        epoch_utc=epoch,
        duration_s=duration(r, "duration_s", "duration_revs", period_s, required=False),
        end=r.string("end", "capture", ("capture", "duration")),
        capture_check_step_s=r.number("capture_check_step_s", 1.0, positive=True),
    )
    r.finish()
    return cfg


def _check_epoch(r: TableReader, epoch: str) -> None:
    try:
        problem = utc_problem(parse_utc_ns(epoch))
    except ValueError:
        problem = "not ISO-8601 UTC"
    if problem:
        r.fail(
            "epoch_utc",
            f"expected ISO-8601 UTC like '2030-01-01T00:00:00Z' from {EARLIEST_UTC} to "
            f"{LATEST_UTC}, got {show(epoch)} ({problem})",
        )


def _chief(r: TableReader, model: str) -> ChiefOrbit:
    body = get_body_checked(r)
    key = r.one_of(("altitude_m", "a_m", "mean_motion_rad_s"))
    if key == "mean_motion_rad_s":  # bounded so that a = (mu / n^2)^(1/3) is too
        value = r.number(key, min_value=float(mean_motion(body.mu_m3_s2, MAX_SEMI_MAJOR_AXIS_M)))
    else:
        value = r.number(key, positive=True, max_value=MAX_SEMI_MAJOR_AXIS_M)
    if key == "altitude_m":
        a_m = body.radius_m + value
    elif key == "a_m":
        a_m = value
    else:
        a_m = float((body.mu_m3_s2 / value**2) ** (1.0 / 3.0))  # n = sqrt(mu / a^3)
    e = r.number("e", 0.0, min_value=0.0, max_value=0.99)
    if model == "cw" and e != 0.0:
        r.fail("e", f"the cw model needs a circular chief (e = 0), got {e}")
    # an inclination is in [0, 180]; the other angles within a turn either way (a typo such
    # as 720 or 1e300 would otherwise be read as some other orbit)
    i = float(np.radians(r.number("i_deg", 0.0, min_value=0.0, max_value=180.0)))
    raan, argp, u0 = (
        float(np.radians(r.number(k, 0.0, min_value=-360.0, max_value=360.0)))
        for k in ("raan_deg", "argp_deg", "u0_deg")
    )
    r.finish()
    chief = ChiefOrbit(body, a_m, e, i, raan, argp, u0 - argp)
    for element, problem in chief_orbit_problems(
        body, {k: getattr(chief, k) for k in ELEMENT_NAMES}
    ):
        r.fail(key if element == "a_m" else element, problem)
    return chief


def get_body_checked(r: TableReader):
    name = r.string("body")
    try:
        return get_body(name)
    except RvopsError as exc:
        r.fail("body", str(exc))


def _above_the_surface(r: TableReader, chief: ChiefOrbit, state: np.ndarray) -> None:
    """The chaser's initial position (RIC ``state``) must be outside the central body."""
    radius = chief.a_m * (1.0 - chief.e**2) / (1.0 + chief.e * math.cos(chief.nu0_rad))
    x, y, z = (float(v) for v in state[:3])
    distance = math.sqrt((radius + x) ** 2 + y**2 + z**2)
    if not distance > chief.body.radius_m:
        r.fail(
            None,
            f"the chaser starts {distance:.6g} m from the centre of {chief.body.name}, inside "
            f"it (radius {chief.body.radius_m:.6g} m)",
        )


def _chaser(r: TableReader, chief: ChiefOrbit) -> tuple[np.ndarray, EiOrbit | None]:
    kind = r.string("type", "ric", ("ric", "safety_circle", "ei_separation"))
    n = chief.mean_motion_rad_s
    if kind == "ric":
        frame = r.string("frame", "RIC", FRAMES)
        pos = r.vector("position_m", 3, **DISTANCE)
        vel = r.vector("velocity_mps", 3, [0.0, 0.0, 0.0], **SPEED)
        r.finish()
        return to_ric(np.concatenate([pos, vel]), frame), None
    if kind == "safety_circle":
        radius = r.number("radius_m", positive=True, max_value=MAX_DISTANCE_M)
        orbit = EiOrbit(
            r.number("along_track_m", 0.0, **DISTANCE),
            radius,
            radius,
            float(np.radians(r.number("phase_deg", 0.0))),
        )
    else:
        orbit = EiOrbit(
            r.number("along_track_m", **DISTANCE),
            r.number("radial_amplitude_m", min_value=0.0, max_value=MAX_DISTANCE_M),
            r.number("cross_track_amplitude_m", min_value=0.0, max_value=MAX_DISTANCE_M),
            float(np.radians(r.number("phase_deg", 0.0))),
        )
    r.finish()
    state = ei_orbit_state(
        orbit.along_track_m,
        orbit.radial_amplitude_m,
        orbit.cross_track_amplitude_m,
        orbit.phase_rad,
        n,
    )
    return state, orbit


def _sensor(r: TableReader) -> SensorConfig:
    rate = r.number("rate_hz", positive=True)
    sigma = r.vector("sigma_m", 3, scalar_ok=True, positive=True, max_value=MAX_SIGMA_M)
    if np.any(sigma <= MIN_SIGMA_M):  # the readers' floor of a fix's sigma (telemetry.bounds)
        r.fail("sigma_m", f"expected sigmas above {MIN_SIGMA_M:g} m, got {show(r.raw('sigma_m'))}")
    if problem := sigma_ratio_problem([float(v) for v in sigma]):
        r.fail("sigma_m", problem)
    windows = r.raw("dropouts_s", [])
    if not isinstance(windows, list):
        r.fail("dropouts_s", f"expected a list of [t_start, t_end] pairs, got {show(windows)}")
    dropouts = []
    for k, w in enumerate(windows):
        ok = (
            isinstance(w, list)
            and len(w) == 2
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in w)
        )
        if not ok or not (np.isfinite(w[0]) and np.isfinite(w[1]) and w[1] > w[0]):
            r.fail(
                f"dropouts_s[{k}]", f"expected [t_start, t_end] with t_end > t_start, got {show(w)}"
            )
        dropouts.append((float(w[0]), float(w[1])))
    p_out = r.number("outlier_probability", 0.0, min_value=0.0, max_value=1.0)
    s_out = r.number("outlier_sigma_m", 0.0, min_value=0.0, max_value=MAX_SIGMA_M)
    if p_out > 0.0 and s_out <= 0.0:
        r.fail("outlier_sigma_m", "expected a number > 0 when outlier_probability > 0, got 0")
    bias_t = r.number("bias_step_t_s", None, min_value=0.0)
    bias = r.vector("bias_step_m", 3, None, **DISTANCE) if r.has("bias_step_m") else None
    if (bias_t is None) != (bias is None):
        r.fail("bias_step_t_s" if bias_t is None else "bias_step_m",
               "give both bias_step_t_s and bias_step_m")  # fmt: skip
    cfg = SensorConfig(
        rate,
        r.number("start_s", 0.0, min_value=0.0),
        sigma,
        r.string("frame", "RIC", FRAMES),
        r.string("sensor_id", "rel_pos"),
        tuple(dropouts),
        p_out,
        s_out,
        bias_t,
        bias,
    )
    r.finish()
    return cfg


def _onboard(r: TableReader, model: str) -> OnboardConfig:
    kind = r.string("filter", "kf", FILTERS)
    if kind == "ukf" and model != "hifi":
        r.fail("filter", "the ukf onboard filter needs run.model = 'hifi'")
    gate = r.number("gate_probability", 0.999, positive=True, max_value=1.0)
    cfg = OnboardConfig(
        kind,
        r.number("q_m2_s3", None, min_value=0.0, max_value=MAX_ACCEL_PSD_M2_S3),
        tuple(
            r.vector(
                "unmodelled_accel_mps2",
                3,
                [0.0] * 3,
                scalar_ok=True,
                min_value=0.0,
                max_value=MAX_ACCEL_MPS2,
            )
        ),
        None if gate >= 1.0 else gate,
        r.number(
            "initial_velocity_sigma_mps",
            0.01,
            min_value=MIN_VELOCITY_SIGMA_MPS,
            max_value=MAX_SIGMA_MPS,
        ),
    )
    r.finish()
    return cfg


def _execution(r: TableReader) -> ExecutionConfig:
    cfg = ExecutionConfig(
        r.number(
            "magnitude_sigma_frac",
            DEFAULT_MAGNITUDE_SIGMA_FRAC,
            min_value=0.0,
            max_value=MAX_MAGNITUDE_SIGMA_FRAC,
        ),
        r.number(
            "pointing_sigma_rad",
            DEFAULT_POINTING_SIGMA_RAD,
            min_value=0.0,
            max_value=MAX_POINTING_SIGMA_RAD,
        ),
    )
    r.finish()
    return cfg


def _drag(r: TableReader, chief: ChiefOrbit) -> DragModel:
    values = {k: r.number(k, positive=True) for k in ("rho0_kg_m3", "scale_height_m")}
    values["h0_m"] = r.number("h0_m", min_value=0.0)
    for k in ("ballistic_coeff_chief_m2_kg", "ballistic_coeff_deputy_m2_kg"):
        values[k] = r.number(k, min_value=0.0)
    r.finish()
    try:
        drag = DragModel(**values)
    except RvopsError as exc:
        r.fail(None, str(exc))
    problem = drag_problem(drag, chief)
    if problem:
        r.fail(None, problem)
    return drag


def _safety(r: TableReader) -> SafetyConfig:
    radius = r.number("hardbody_radius_m", positive=True, max_value=MAX_DISTANCE_M)
    box = r.vector(
        "box_half_extents_m", 3, [radius] * 3, scalar_ok=True, positive=True,
        max_value=MAX_DISTANCE_M,
    )  # fmt: skip
    p_obs = r.number("p_fault_per_observation", 0.0, min_value=0.0, max_value=1.0)
    p_man = r.number("p_fault_per_maneuver", p_obs, min_value=0.0, max_value=1.0)
    r.finish()
    return SafetyConfig(radius, tuple(float(v) for v in box), p_obs, p_man)


def _fault(r: TableReader) -> FaultConfig:
    t_s = r.number("t_s", None, min_value=0.0)
    random = r.boolean("random", False)
    r.finish()
    if (t_s is None) == (not random):
        r.fail(None, "give either t_s (a deterministic fault) or random = true, not both")
    return FaultConfig(t_s, random)


def _maneuvers(top: TableReader, execution: ExecutionConfig) -> tuple[ImpulsiveManeuver, ...]:
    out = []
    for r in top.elements("maneuver"):
        t_s = r.number("t_s", min_value=0.0, max_value=MAX_AFTER_EPOCH_S)
        dv = r.vector("dv_ric_mps", 3, min_value=-MAX_DV_MPS, max_value=MAX_DV_MPS)
        r.finish()
        out.append(
            ImpulsiveManeuver(t_s, dv, execution.magnitude_sigma_frac, execution.pointing_sigma_rad)
        )
    return tuple(sorted(out, key=lambda m: m.t_s))
