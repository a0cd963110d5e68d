"""Typed, immutable records of an rvops run (what the MCAP messages mean, in SI units).

Arrays are read-only numpy float64 arrays. ``index`` (position among the topic's records in
log-time order) and ``record`` (a label such as ``"run.mcap /rvops/truth #12"`` for error
messages) are bookkeeping and do not take part in equality.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field

import numpy as np

from rvops.bodies import ELEMENT_NAMES, ChiefOrbit, chief_orbit_problems, get_body
from rvops.errors import ConfigError, SchemaError
from rvops.telemetry.bounds import MAX_DISTANCE_M, parse_utc_ns, utc_problem
from rvops.telemetry.schema import SCHEMA_VERSION, check_version


def _frozen_array(values, shape: tuple[int, ...]) -> np.ndarray:
    a = np.array(values, dtype=float).reshape(shape)
    a.setflags(write=False)
    return a


class _Record:
    """Equality that compares arrays by value and ignores fields declared ``compare=False``."""

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        for f in dataclasses.fields(self):
            if not f.compare:
                continue
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
                if a is None or b is None or not np.array_equal(a, b):
                    return False
            elif a != b:
                return False
        return True

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True, eq=False)
class MeasurementRecord(_Record):
    """Relative position of the chaser w.r.t. the target at ``t_s`` (s since the run epoch)."""

    t_s: float
    position_m: np.ndarray  # (3,), m, in ``frame``
    covariance_m2: np.ndarray  # (3, 3), m^2, in ``frame``
    frame: str = "RIC"
    sensor_id: str = ""
    index: int = field(default=-1, compare=False)
    record: str = field(default="", compare=False)

    def __post_init__(self):
        object.__setattr__(self, "position_m", _frozen_array(self.position_m, (3,)))
        object.__setattr__(self, "covariance_m2", _frozen_array(self.covariance_m2, (3, 3)))


@dataclass(frozen=True, eq=False)
class ManeuverRecord(_Record):
    """A commanded impulsive manoeuvre at ``t_s`` with its execution-error model."""

    t_s: float
    dv_mps: np.ndarray  # (3,), commanded delta-v, m/s, in ``frame``
    frame: str = "RIC"
    magnitude_sigma_frac: float = 0.0
    pointing_sigma_rad: float = 0.0
    kind: str = "other"
    executed: bool = True
    executed_dv_mps: np.ndarray | None = None  # (3,), simulation only
    index: int = field(default=-1, compare=False)
    record: str = field(default="", compare=False)

    def __post_init__(self):
        object.__setattr__(self, "dv_mps", _frozen_array(self.dv_mps, (3,)))
        if self.executed_dv_mps is not None:
            object.__setattr__(self, "executed_dv_mps", _frozen_array(self.executed_dv_mps, (3,)))


@dataclass(frozen=True, eq=False)
class TruthRecord(_Record):
    """True relative state [m, m/s] at ``t_s`` (simulation only)."""

    t_s: float
    state: np.ndarray  # (6,)
    frame: str = "RIC"
    index: int = field(default=-1, compare=False)
    record: str = field(default="", compare=False)

    def __post_init__(self):
        object.__setattr__(self, "state", _frozen_array(self.state, (6,)))

    def state_ric(self) -> np.ndarray:
        from rvops.frames import to_ric

        return to_ric(self.state, self.frame)


@dataclass(frozen=True, eq=False)
class OnboardEstimateRecord(_Record):
    """The vehicle's own estimate x (6,) [m, m/s] and covariance P (6, 6) at ``t_s``."""

    t_s: float
    x: np.ndarray
    P: np.ndarray
    frame: str = "RIC"
    index: int = field(default=-1, compare=False)
    record: str = field(default="", compare=False)

    def __post_init__(self):
        object.__setattr__(self, "x", _frozen_array(self.x, (6,)))
        object.__setattr__(self, "P", _frozen_array(self.P, (6, 6)))

    def in_ric(self) -> tuple[np.ndarray, np.ndarray]:
        from rvops.frames import to_ric, to_ric_cov

        return to_ric(self.x, self.frame), to_ric_cov(self.P, self.frame)


@dataclass(frozen=True, eq=False)
class EventRecord(_Record):
    """An operational event (kind: phase, hold, fault, capture, abort, dropout, note ...)."""

    t_s: float
    kind: str
    text: str = ""
    data: dict = field(default_factory=dict)
    index: int = field(default=-1, compare=False)
    record: str = field(default="", compare=False)


Record = MeasurementRecord | ManeuverRecord | TruthRecord | OnboardEstimateRecord | EventRecord


def to_position_measurement(m: MeasurementRecord, validated: bool = False):
    """The estimation layer's PositionMeasurement for ``m``.

    Field mapping (same names): t_s, position_m, covariance_m2, frame, sensor_id, record.
    The frame is passed through; PositionMeasurement converts to RIC. ``validated``: the
    record comes from a reader (file, ROS 2 or ``RecordStream``) that has checked it, so it
    is not checked again (``PositionMeasurement.from_checked``).
    """
    from rvops.estimation.measurements import PositionMeasurement

    if not validated:
        return PositionMeasurement(
            t_s=m.t_s, position_m=np.array(m.position_m), covariance_m2=np.array(m.covariance_m2),
            frame=m.frame, sensor_id=m.sensor_id, record=m.record,
        )  # fmt: skip
    return PositionMeasurement.from_checked(
        m.t_s, np.array(m.position_m), np.array(m.covariance_m2), m.frame, m.sensor_id, m.record
    )


def to_impulsive_maneuver(m: ManeuverRecord):
    """The dynamics layer's ImpulsiveManeuver (delta-v converted to RIC) for ``m``.

    Mapping: t_s -> t_s, to_ric(dv_mps, frame) -> dv_ric_mps, magnitude_sigma_frac and
    pointing_sigma_rad unchanged. Callers decide what to do with ``executed=False`` burns.
    """
    from rvops.dynamics.maneuvers import ImpulsiveManeuver
    from rvops.frames import to_ric

    return ImpulsiveManeuver(
        t_s=m.t_s,
        dv_ric_mps=to_ric(np.array(m.dv_mps), m.frame),
        magnitude_sigma_frac=m.magnitude_sigma_frac,
        pointing_sigma_rad=m.pointing_sigma_rad,
    )


# ---------------------------------------------------------------- run metadata

_ELEMENT_KEYS = ELEMENT_NAMES
_KNOWN_KEYS = (
    "schema_version",
    "scenario",
    "seed",
    "central_body",
    "epoch_utc",
    "chief_orbit",
    "hardbody_radius_m",
    "target_box_half_extents_m",
    "p_fault_per_observation",
    "p_fault_per_maneuver",
    "description",
)


CORRIDOR_KEY = "capture_corridor"  # optional (docs/mcap-schema.md §4)


def parse_epoch_utc(text: str, where: str) -> int:
    """Integer ns since 1970-01-01 (POSIX, no leap seconds) of 'YYYY-MM-DDTHH:MM:SS[.f…]Z',
    exact, between the first spacecraft and the end of int64 ns (``bounds``)."""
    try:
        ns = parse_utc_ns(text)
    except ValueError as e:
        raise SchemaError(f"{where}: epoch_utc {text!r}: {e}") from None
    problem = utc_problem(ns)
    if problem:
        raise SchemaError(f"{where}: epoch_utc {text!r} is {problem}")
    return ns


@dataclass(frozen=True)
class RunMetadata:
    """Run parameters: the MCAP metadata record ``rvops.run`` (docs/mcap-schema.md)."""

    central_body: str
    epoch_utc: str  # ISO-8601 UTC, the run epoch (t = 0) and the epoch of the chief elements
    chief_elements: dict  # a_m, e, i_rad, raan_rad, argp_rad, nu0_rad (osculating, at epoch)
    hardbody_radius_m: float
    target_box_half_extents_m: tuple[float, float, float]
    p_fault_per_observation: float
    p_fault_per_maneuver: float
    scenario: str = ""
    seed: int | None = None
    description: str = ""
    schema_version: str = SCHEMA_VERSION
    extra: dict = field(default_factory=dict)  # unknown keys, passed through as strings
    capture_corridor: dict | None = None  # planned final-approach corridor (optional key)

    @classmethod
    def from_chief(cls, chief: ChiefOrbit, epoch_utc: str, **kwargs) -> RunMetadata:
        elements = {k: float(getattr(chief, k)) for k in _ELEMENT_KEYS}
        return cls(
            central_body=chief.body.name, epoch_utc=epoch_utc, chief_elements=elements, **kwargs
        )

    @property
    def epoch_ns(self) -> int:
        return parse_epoch_utc(self.epoch_utc, "rvops.run")

    def chief_orbit(self) -> ChiefOrbit:
        return ChiefOrbit(
            get_body(self.central_body), **{k: self.chief_elements[k] for k in _ELEMENT_KEYS}
        )

    def to_mcap(self) -> dict[str, str]:
        """The MCAP metadata map (all values strings; structured values JSON-encoded)."""
        out = {
            "schema_version": self.schema_version,
            "scenario": self.scenario,
            "seed": "" if self.seed is None else str(int(self.seed)),
            "central_body": self.central_body,
            "epoch_utc": self.epoch_utc,
            "chief_orbit": json.dumps({k: float(self.chief_elements[k]) for k in _ELEMENT_KEYS}),
            "hardbody_radius_m": repr(float(self.hardbody_radius_m)),
            "target_box_half_extents_m": json.dumps(
                [float(v) for v in self.target_box_half_extents_m]
            ),
            "p_fault_per_observation": repr(float(self.p_fault_per_observation)),
            "p_fault_per_maneuver": repr(float(self.p_fault_per_maneuver)),
            "description": self.description,
        }
        if self.capture_corridor is not None:
            out[CORRIDOR_KEY] = json.dumps(self.capture_corridor)
        out.update({k: str(v) for k, v in self.extra.items() if k not in out})
        return out

    @classmethod
    def from_mcap(cls, data: dict[str, str], where: str) -> RunMetadata:
        """Parse the ``rvops.run`` map; SchemaError naming ``where`` and the key on bad input."""
        check_version(data.get("schema_version"), f"{where} metadata 'rvops.run'")
        values = {k: _parse_value(k, data.get(k), where) for k in _KNOWN_KEYS if k != "seed"}
        seed_text = data.get("seed", "")
        values["seed"] = None if seed_text == "" else _parse_int("seed", seed_text, where)
        values["chief_elements"] = values.pop("chief_orbit")
        _check_ranges(values, f"{where} metadata 'rvops.run'")
        extra = {k: v for k, v in data.items() if k not in (*_KNOWN_KEYS, CORRIDOR_KEY)}
        corridor = data.get(CORRIDOR_KEY)
        if corridor is not None:
            values["capture_corridor"] = _parse_corridor(corridor, where)
        return cls(extra=extra, **values)

    @classmethod
    def from_mapping(cls, data: dict, where: str) -> RunMetadata:
        """Build from native values (e.g. a TOML table for ROS 2 input without rvops.run)."""
        data = dict(data)
        data.setdefault("schema_version", SCHEMA_VERSION)
        as_text = {
            k: v if isinstance(v, str) else json.dumps(v) for k, v in data.items() if v is not None
        }
        return cls.from_mcap(as_text, where)


def _check_ranges(v: dict, where: str) -> None:
    """Physically meaningful values only (SchemaError naming the key)."""
    problems = []
    if not 0 < v["hardbody_radius_m"] <= MAX_DISTANCE_M:
        problems.append(
            f"hardbody_radius_m = {v['hardbody_radius_m']} must be in (0, {MAX_DISTANCE_M:g}]"
        )
    # a flat box holds no volume: its Pc would be 0 whatever the drift
    if not all(0 < h <= MAX_DISTANCE_M for h in v["target_box_half_extents_m"]):
        problems.append(
            f"target_box_half_extents_m = {v['target_box_half_extents_m']} must be in "
            f"(0, {MAX_DISTANCE_M:g}]"
        )
    for key in ("p_fault_per_observation", "p_fault_per_maneuver"):
        if not 0.0 <= v[key] <= 1.0:
            problems.append(f"{key} = {v[key]} must be in [0, 1]")
    elements = v["chief_elements"]
    for element, problem in chief_orbit_problems(get_body(v["central_body"]), elements):
        problems.append(f"chief_orbit.{element}: {problem}")
    if problems:
        raise SchemaError(f"{where}: {'; '.join(problems)}")


def _parse_int(key: str, text: str, where: str) -> int:
    try:
        return int(text)
    except (TypeError, ValueError):
        raise SchemaError(
            f"{where} metadata 'rvops.run': {key}={text!r} is not an integer"
        ) from None


def _parse_float(key: str, text, where: str) -> float:
    try:
        value = float(json.loads(text)) if isinstance(text, str) else float(text)
    except (TypeError, ValueError):
        raise SchemaError(f"{where} metadata 'rvops.run': {key}={text!r} is not a number") from None
    if not math.isfinite(value):
        raise SchemaError(f"{where} metadata 'rvops.run': {key}={text!r} is not finite")
    return value


def _parse_value(key: str, text: str | None, where: str):
    if text is None:
        if key == "description" or key == "scenario":
            return ""
        raise SchemaError(f"{where} metadata 'rvops.run' lacks the key {key!r}")
    if key in ("schema_version", "scenario", "central_body", "description"):
        if key == "central_body":
            try:
                get_body(text)
            except ConfigError as exc:  # bad input of this file, not of the command line
                raise SchemaError(f"{where} metadata 'rvops.run': central_body: {exc}") from None
        return text
    if key == "epoch_utc":
        parse_epoch_utc(text, f"{where} metadata 'rvops.run'")
        return text
    if key == "chief_orbit":
        return _parse_elements(text, where)
    if key == "target_box_half_extents_m":
        values = _parse_json(key, text, where)
        if not (isinstance(values, list) and len(values) == 3):
            raise SchemaError(
                f"{where} metadata 'rvops.run': {key} must be a JSON list of 3 numbers"
            )
        return tuple(_parse_float(key, v, where) for v in values)
    return _parse_float(key, text, where)


def _parse_json(key: str, text: str, where: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        raise SchemaError(
            f"{where} metadata 'rvops.run': {key} is not valid JSON: {text!r}"
        ) from None


def _parse_corridor(text: str, where: str) -> dict:
    """The optional ``capture_corridor`` JSON object (rvops.safety.corridor keys)."""
    from rvops.safety.corridor import corridor_problems

    value = _parse_json(CORRIDOR_KEY, text, where)
    problems = corridor_problems(value) if isinstance(value, dict) else [("", "not an object")]
    if problems:
        detail = "; ".join(f"{k}: {p}" if k else p for k, p in problems)
        raise SchemaError(f"{where} metadata 'rvops.run': {CORRIDOR_KEY}: {detail}")
    return value


def _parse_elements(text: str, where: str) -> dict:
    values = _parse_json("chief_orbit", text, where)
    missing = [k for k in _ELEMENT_KEYS if not isinstance(values, dict) or k not in values]
    if missing:
        raise SchemaError(f"{where} metadata 'rvops.run': chief_orbit lacks {', '.join(missing)}")
    return {k: _parse_float(f"chief_orbit.{k}", values[k], where) for k in _ELEMENT_KEYS}
