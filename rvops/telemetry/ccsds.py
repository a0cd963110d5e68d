"""CCSDS Navigation Data Messages in and out: OEM (ephemeris with covariance) and CDM
(conjunction data), through the ``ccsds-ndm-py`` library (import name ``ccsds_ndm``; why this
library: docs/ccsds.md). The only module of rvops that imports it.

Arrays in SI units (m, m/s, m², s); the messages in the CCSDS units (km, km/s, km² for OEM
states and covariances; m, m/s, m² for CDM). Epochs are integer ns since 1970 (UTC) here and
ISO-8601 UTC text in the messages. Messages are written as KVN (the format conjunction and
flight-dynamics teams exchange) and checked with the library's ``validate()`` before writing;
reading parses, validates and converts, and any failure is one InputError naming the file.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import ccsds_ndm
import numpy as np

from rvops.atomic import atomic_path
from rvops.errors import CovarianceError, InputError
from rvops.linalg import check_covariance
from rvops.telemetry import bounds
from rvops.telemetry.messages import covariance_sizes_ok

KM = 1000.0
# CCSDS epochs (UTC, no zone suffix), to the microsecond.
_EPOCH_UNIT = "us"


def ccsds_epoch(epoch_ns) -> list[str] | str:
    """ISO-8601 UTC text without zone suffix, as CCSDS writes epochs."""
    text = np.datetime_as_string(
        np.asarray(epoch_ns, dtype="int64").astype("datetime64[ns]"), _EPOCH_UNIT
    )
    return str(text) if text.ndim == 0 else [str(t) for t in text]


def parse_ccsds_epochs(texts, where: str) -> np.ndarray:
    """int64 ns since 1970 of CCSDS epoch texts (UTC; 'Z' accepted; day-of-year not)."""
    try:
        return np.array([np.datetime64(str(t).rstrip("Z"), "ns") for t in texts]).astype("int64")
    except ValueError as exc:
        raise InputError(f"{where}: an epoch is not ISO-8601 calendar time ({exc})") from exc


@dataclass(frozen=True)
class Ephemeris:
    """One OEM segment: states and covariances of one object about ``center`` in ``frame``."""

    object_name: str
    object_id: str
    center: str
    frame: str  # REF_FRAME of the states (EME2000, ICRF, GCRF, RTN, ...)
    epoch_ns: np.ndarray  # (N,) int64
    states_m: np.ndarray  # (N, 6) m, m/s
    cov_epoch_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # (M,)
    covs_m2: np.ndarray = field(default_factory=lambda: np.zeros((0, 6, 6)))  # (M, 6, 6) SI
    cov_frames: tuple[str, ...] = ()  # COV_REF_FRAME per covariance
    time_system: str = "UTC"
    comments: tuple[str, ...] = ()
    # USEABLE_START_TIME / USEABLE_STOP_TIME: the span the producer recommends using (the states
    # beyond it support interpolation at its edges); None where the message does not say
    useable_start_ns: int | None = None
    useable_stop_ns: int | None = None


def _optional_epoch(epoch_ns: int | None) -> str | None:
    return None if epoch_ns is None else str(ccsds_epoch(epoch_ns))


def _km_scale() -> np.ndarray:
    return np.full(6, 1.0 / KM)


def write_oem(path: Path, eph: Ephemeris, originator: str, creation_ns: int) -> None:
    """Write ``eph`` as a KVN OEM (validated; atomic: the file appears only when complete)."""
    _write(path, lambda: _oem(eph, originator, creation_ns))


def _oem(eph: Ephemeris, originator: str, creation_ns: int):
    k = _km_scale()
    cov_epochs = ccsds_epoch(eph.cov_epoch_ns) if eph.cov_epoch_ns.size else None
    data = ccsds_ndm.OemData.from_numpy(
        ccsds_epoch(eph.epoch_ns),
        np.ascontiguousarray(eph.states_m * k),
        covariance_matrix_epochs=cov_epochs,
        covariance_matrix_numpy=(
            np.ascontiguousarray(eph.covs_m2 * np.multiply.outer(k, k)) if cov_epochs else None
        ),
        cov_ref_frames=list(eph.cov_frames) if cov_epochs else None,
    )
    meta = ccsds_ndm.OemMetadata(
        object_name=eph.object_name,
        object_id=eph.object_id,
        start_time=ccsds_epoch(eph.epoch_ns[0]),
        stop_time=ccsds_epoch(eph.epoch_ns[-1]),
        center_name=eph.center,
        ref_frame=eph.frame,
        time_system=eph.time_system,
        useable_start_time=_optional_epoch(eph.useable_start_ns),
        useable_stop_time=_optional_epoch(eph.useable_stop_ns),
        comment=list(eph.comments) or None,
    )
    header = ccsds_ndm.OdmHeader(creation_date=ccsds_epoch(creation_ns), originator=originator)
    return ccsds_ndm.Oem(header, [ccsds_ndm.OemSegment(meta, data)])


@contextlib.contextmanager
def _library_errors(path: Path) -> Iterator[None]:
    """The library's errors (it validates while building, writing and reading) as one
    InputError naming the file."""
    try:
        yield
    except (ccsds_ndm.NdmError, ValueError, TypeError, OSError) as exc:
        raise InputError(
            f"{path}: not a valid CCSDS message ({' '.join(str(exc).split())})"
        ) from exc


def _write(path: Path, build) -> None:
    """Build the message (``build()``), validate and serialise it, then write it atomically."""
    with _library_errors(path):
        text = build().to_str("kvn", validate=True)
    with atomic_path(Path(path)) as tmp:
        tmp.write_text(text, encoding="utf-8")


# Optional CDM 1.0 OD / physical parameters (CCSDS 508.0-B-1, tables 3-5 and 3-6) that some
# producers set to NaN for "not available" (NASA CARA's sample CDMs do); the library rejects
# NaN, so such lines are dropped before parsing. A NaN anywhere else still fails.
CDM_OPTIONAL_NUMERIC = frozenset(
    [
        "RECOMMENDED_OD_SPAN", "ACTUAL_OD_SPAN", "OBS_AVAILABLE", "OBS_USED", "TRACKS_AVAILABLE",
        "TRACKS_USED", "RESIDUALS_ACCEPTED", "WEIGHTED_RMS", "AREA_PC", "AREA_DRG", "AREA_SRP",
        "MASS", "CD_AREA_OVER_MASS", "CR_AREA_OVER_MASS", "THRUST_ACCELERATION", "SEDR",
    ]
)  # fmt: skip


def _without_nan_optionals(text: str) -> str:
    kept = []
    for line in text.splitlines():
        key, _, value = line.partition("=")
        if key.strip() in CDM_OPTIONAL_NUMERIC and value.split()[:1] == ["NaN"]:
            continue
        kept.append(line)
    return "\n".join(kept) + "\n"


def _read(path: Path, kind: type):
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    with _library_errors(path):
        # utf-8-sig: editors on Windows start a text file with a byte-order mark
        text = path.read_text(encoding="utf-8-sig")
        if kind is ccsds_ndm.Cdm:
            text = _without_nan_optionals(text)
        message = ccsds_ndm.from_str(text)
        message.validate()
    if not isinstance(message, kind):
        raise InputError(
            f"{path}: a {type(message).__name__.upper()}, expected an {kind.__name__.upper()}"
        )
    return message


def read_oem(path: Path) -> list[Ephemeris]:
    """Every segment of an OEM (KVN or XML) as an Ephemeris in SI units."""
    oem = _read(path, ccsds_ndm.Oem)
    k = 1.0 / _km_scale()
    out = []
    for i, seg in enumerate(oem.segments):
        where = f"{path} segment {i + 1}"
        md, data = seg.metadata, seg.data
        states = np.asarray(data.state_vector_numpy, dtype=float)[:, :6] * k
        n_cov = len(data.covariance_matrix_epochs)
        covs = (
            np.asarray(data.covariance_matrix_numpy, dtype=float) * np.multiply.outer(k, k)
            if n_cov
            else np.zeros((0, 6, 6))
        )
        _check_ephemeris(states, covs, where)
        out.append(
            Ephemeris(
                object_name=md.object_name,
                object_id=md.object_id,
                center=str(md.center_name),
                frame=str(md.ref_frame),
                epoch_ns=parse_ccsds_epochs(data.state_vector_epochs, where),
                states_m=states,
                cov_epoch_ns=parse_ccsds_epochs(data.covariance_matrix_epochs, where),
                covs_m2=covs,
                cov_frames=tuple(
                    str(c.cov_ref_frame or md.ref_frame) for c in data.covariance_matrix
                ),
                time_system=str(md.time_system),
                useable_start_ns=_optional_epoch_ns(md.useable_start_time, where),
                useable_stop_ns=_optional_epoch_ns(md.useable_stop_time, where),
            )
        )
    return out


def _optional_epoch_ns(text, where: str) -> int | None:
    return None if text is None else int(parse_ccsds_epochs([text], where)[0])


# CDM covariance keywords in the order of the lower triangle of [R, T, N, Rdot, Tdot, Ndot].
_CDM_COV_KEYS = (
    "cr_r", "ct_r", "ct_t", "cn_r", "cn_t", "cn_n",
    "crdot_r", "crdot_t", "crdot_n", "crdot_rdot",
    "ctdot_r", "ctdot_t", "ctdot_n", "ctdot_rdot", "ctdot_tdot",
    "cndot_r", "cndot_t", "cndot_n", "cndot_rdot", "cndot_tdot", "cndot_ndot",
)  # fmt: skip
_LOWER = [(i, j) for i in range(6) for j in range(i + 1)]


@dataclass(frozen=True)
class CdmObject:
    """One object of a CDM: its inertial state at TCA (m, m/s) and RTN covariance (SI)."""

    which: str  # "OBJECT1" or "OBJECT2"
    name: str
    state_m: np.ndarray  # (6,)
    cov_rtn: np.ndarray  # (6, 6) m², m²/s, m²/s²
    maneuverable: str = "N/A"


@dataclass(frozen=True)
class Conjunction:
    """The content of one CDM (relative state of OBJECT2 with respect to OBJECT1, in RTN)."""

    message_id: str
    tca_ns: int
    relative_state_m: np.ndarray  # (6,) R, T, N position (m) and velocity (m/s)
    collision_probability: float
    method: str
    hardbody_radius_m: float
    orbit_center: str
    target: CdmObject
    chaser: CdmObject
    comments: tuple[str, ...] = ()

    @property
    def miss_distance_m(self) -> float:
        return float(np.linalg.norm(self.relative_state_m[:3]))


def _cdm_segment(obj: CdmObject, center: str):
    meta = ccsds_ndm.CdmMetadata(
        object=obj.which,
        object_designator=obj.name,
        catalog_name="RVOPS",
        object_name=obj.name,
        international_designator="UNKNOWN",
        ref_frame="EME2000",
        ephemeris_name="NONE",
        covariance_method="CALCULATED",
        maneuverable=obj.maneuverable,
        orbit_center=center,
    )
    state = ccsds_ndm.CdmStateVector(*(np.asarray(obj.state_m, dtype=float) / KM).tolist())
    cov = ccsds_ndm.CdmCovarianceMatrix(
        **{k: float(obj.cov_rtn[i, j]) for k, (i, j) in zip(_CDM_COV_KEYS, _LOWER, strict=True)}
    )
    return ccsds_ndm.CdmSegment(meta, ccsds_ndm.CdmData(state, cov))


def write_cdm(path: Path, c: Conjunction, originator: str, creation_ns: int) -> None:
    """Write ``c`` as a KVN CDM (validated; atomic)."""
    _write(path, lambda: _cdm(c, originator, creation_ns))


def _cdm(c: Conjunction, originator: str, creation_ns: int):
    rel = np.asarray(c.relative_state_m, dtype=float)
    relative = ccsds_ndm.RelativeMetadataData(
        tca=ccsds_epoch(c.tca_ns),
        miss_distance=c.miss_distance_m,
        relative_speed=float(np.linalg.norm(rel[3:])),
        relative_position=rel[:3].tolist(),
        relative_velocity=rel[3:].tolist(),
        collision_probability=float(c.collision_probability),
        collision_probability_method=c.method,
        comment=list(c.comments),
    )
    header = ccsds_ndm.CdmHeader(
        creation_date=ccsds_epoch(creation_ns), originator=originator, message_id=c.message_id
    )
    body = ccsds_ndm.CdmBody(
        relative, [_cdm_segment(c.target, c.orbit_center), _cdm_segment(c.chaser, c.orbit_center)]
    )
    return ccsds_ndm.Cdm(header, body)


def _cdm_object(segment) -> CdmObject:
    md, data = segment.metadata, segment.data
    cm = data.covariance_matrix
    cov = np.zeros((6, 6))
    for k, (i, j) in zip(_CDM_COV_KEYS, _LOWER, strict=True):
        cov[i, j] = cov[j, i] = float(getattr(cm, k))
    sv = data.state_vector
    state = np.array([sv.x, sv.y, sv.z, sv.x_dot, sv.y_dot, sv.z_dot], dtype=float) * KM
    return CdmObject(str(md.object), md.object_name, state, cov, str(md.maneuverable))


def read_cdm(path: Path) -> Conjunction:
    """A CDM (KVN or XML) in SI units."""
    cdm = _read(path, ccsds_ndm.Cdm)
    rel = cdm.body.relative_metadata_data
    objects = [_cdm_object(s) for s in cdm.body.segments]
    if len(objects) != 2:
        raise InputError(f"{path}: a CDM with {len(objects)} object segments, expected 2")
    for obj in objects:
        _check_object(obj, f"{path} {obj.which}")
    (tca,) = parse_ccsds_epochs([rel.tca], str(path))
    relative = _relative_state(rel.relative_state_vector)
    problem = bounds.state_problem(relative, "relative ")
    if problem:
        raise InputError(f"{path}: {problem}")
    return Conjunction(
        message_id=str(cdm.header.message_id),
        tca_ns=int(tca),
        relative_state_m=relative,
        collision_probability=_optional_float(rel.collision_probability),  # optional keys
        method=""
        if rel.collision_probability_method is None
        else str(rel.collision_probability_method),
        hardbody_radius_m=_hbr_from_comments(rel.comment),
        orbit_center=str(cdm.body.segments[0].metadata.orbit_center or "EARTH"),  # CDM default
        target=objects[0],
        chaser=objects[1],
        comments=tuple(rel.comment),
    )


def _check_ephemeris(states: np.ndarray, covs: np.ndarray, where: str) -> None:
    """InputError naming the first state (or CovarianceError the first covariance) of an OEM
    segment beyond the physical bounds (NaN included), before any frame arithmetic. Screened
    as whole arrays; only the rows the screen flags (a superset of the offenders) are
    described one by one, in order."""
    within = (np.abs(states[:, :3]) <= bounds.MAX_DISTANCE_M).all(1) & (
        np.abs(states[:, 3:]) <= bounds.MAX_SPEED_MPS
    ).all(1)
    for i in np.flatnonzero(~within):
        problem = bounds.state_problem(states[i], "state ")
        if problem:
            raise InputError(f"{where} state #{i + 1}: {problem}")
    limits = bounds.state_limits(6)
    for i in np.flatnonzero(~covariance_sizes_ok(covs, limits)):
        problem = bounds.covariance_problem("covariance", covs[i].ravel().tolist(), 6, limits)
        if problem:
            raise CovarianceError(f"{where} covariance #{i + 1}: {problem}")


def _check_object(obj: CdmObject, where: str) -> None:
    """InputError (CovarianceError) naming ``where`` unless the object's state is physical and
    its RTN covariance of physical size and positive semi-definite (what Pc needs)."""
    problem = bounds.state_problem(obj.state_m, "state ")
    if problem:
        raise InputError(f"{where}: {problem}")
    cov_problem = bounds.covariance_problem(
        "RTN covariance", obj.cov_rtn.ravel().tolist(), 6, bounds.state_limits(6)
    )
    if cov_problem:
        raise CovarianceError(f"{where}: {cov_problem}")
    check_covariance(obj.cov_rtn, where, "RTN covariance", dim=6, require="semidefinite")


def _optional_float(value) -> float:
    return float("nan") if value is None else float(value)


def _relative_state(v) -> np.ndarray:
    names = ("position_r", "position_t", "position_n", "velocity_r", "velocity_t", "velocity_n")
    return np.array([float(getattr(v, f"relative_{n}")) for n in names])


def _hbr_from_comments(comments) -> float:
    """The hard-body radius of a comment 'HBR = R [m]' (rvops' and CARA's CDMs; NaN if absent:
    CDM 1.0 has no keyword for it)."""
    for line in comments or ():
        key, _, value = line.partition("=")
        if key.strip() == "HBR" and value.split():
            try:
                return float(value.split()[0])
            except ValueError:
                return float("nan")
    return float("nan")
