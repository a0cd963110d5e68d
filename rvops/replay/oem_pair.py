"""A pair of CCSDS OEMs as an observation source: the chief's and the deputy's ephemerides
with covariance, as a flight-dynamics team delivers them (docs/ccsds.md, "Reading").

At every deputy epoch the relative position deputy − chief is taken in the chief's RIC frame
and becomes a position fix (the chief's state there is its ephemeris state, or interpolated
between its states by Lagrange's formula, with a checked error); its covariance is the sum of
the two objects' position covariances (independent orbit determinations), each the latest
one at or before the epoch, rotated from its COV_REF_FRAME (the ephemeris frame, or the
object's own RTN) into the chief's RIC. The run epoch is the first deputy epoch; the chief's orbit is the osculating elements of
its first state. What an OEM cannot say (hard-body radius, fault probabilities) comes from the
analysis config, and its absence is a configuration error.
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import numpy as np

from rvops.bodies import ELEMENT_NAMES, get_body
from rvops.errors import ConfigError, InputError
from rvops.frames import inertial_delta_to_ric, inertial_to_kepler, ric_basis
from rvops.replay.options import AnalysisOptions
from rvops.replay.read import PassInput, read_records
from rvops.telemetry.ccsds import Ephemeris, read_oem
from rvops.telemetry.records import MeasurementRecord, RunMetadata

INERTIAL_FRAMES = ("EME2000", "J2000", "ICRF", "GCRF", "TOD", "MOD")
LOCAL_FRAMES = ("RTN", "RIC", "RSW")  # the object's own radial / along / normal axes
EPOCH_MATCH_NS = 1_000  # a deputy epoch and a chief epoch within 1 us are the same instant
LAGRANGE_POINTS = 9  # degree 8; flight-dynamics OEMs commonly state degree 7 to 9
# The error estimate: the degree-8 and the degree-7 interpolant (the 8 states nearest the
# epoch) may differ by at most this, a tenth of a typical 0.1 m fix sigma.
INTERPOLATION_CHECK_M = 0.01


def one_ephemeris(path: Path) -> Ephemeris:
    """The OEM's segments joined into one ephemeris sorted by epoch (they must share object,
    centre, frame)."""
    segments = read_oem(path)
    if not segments:
        raise InputError(f"{path}: an OEM without a segment")
    first = segments[0]
    for s in segments[1:]:
        if (s.object_name, s.center, s.frame) != (first.object_name, first.center, first.frame):
            raise InputError(f"{path}: segments of different objects, centres or frames")
    if first.frame.upper() not in INERTIAL_FRAMES:
        raise InputError(
            f"{path}: REF_FRAME {first.frame}: expected an inertial frame "
            f"({', '.join(INERTIAL_FRAMES)})"
        )
    if first.time_system.upper() != "UTC":
        raise InputError(f"{path}: TIME_SYSTEM {first.time_system}: only UTC is read")
    epoch_ns = np.concatenate([s.epoch_ns for s in segments])
    order = np.argsort(epoch_ns, kind="stable")  # segments in any order, states by epoch
    return dataclasses.replace(
        first,
        epoch_ns=epoch_ns[order],
        states_m=np.concatenate([s.states_m for s in segments])[order],
        cov_epoch_ns=np.concatenate([s.cov_epoch_ns for s in segments]),
        covs_m2=np.concatenate([s.covs_m2 for s in segments]),
        cov_frames=tuple(f for s in segments for f in s.cov_frames),
    )


def position_cov_inertial(eph: Ephemeris, epoch_ns: np.ndarray, path: Path) -> np.ndarray:
    """(N, 3, 3) position covariance, inertial, the latest at or before each epoch."""
    if eph.cov_epoch_ns.size == 0:
        raise InputError(f"{path}: no COVARIANCE block (the fixes need their uncertainty)")
    order = np.argsort(eph.cov_epoch_ns, kind="stable")
    idx = np.searchsorted(eph.cov_epoch_ns[order], epoch_ns, side="right") - 1
    if np.any(idx < 0):
        raise InputError(f"{path}: the first state has no covariance at or before its epoch")
    covs = eph.covs_m2[order][idx][:, :3, :3]
    frames = np.array(eph.cov_frames, dtype=object)[order][idx]
    local = np.isin([f.upper() for f in frames], LOCAL_FRAMES)
    unknown = [f for f in set(frames) if f.upper() not in (*LOCAL_FRAMES, eph.frame.upper())]
    if unknown:
        raise InputError(f"{path}: COV_REF_FRAME {unknown[0]}: expected {eph.frame} or RTN")
    if np.any(local):
        states = state_at(eph, epoch_ns[local], path)
        C, _ = ric_basis(states)  # rows: the object's R, T, N axes in inertial coordinates
        covs = covs.copy()
        covs[local] = np.einsum("nki,nkl,nlj->nij", C, covs[local], C)
    return covs


def state_at(eph: Ephemeris, epoch_ns: np.ndarray, path: Path) -> np.ndarray:
    """(N, 6) states of the ephemeris (sorted by epoch) at ``epoch_ns``: its own state within
    EPOCH_MATCH_NS, else Lagrange interpolation over the LAGRANGE_POINTS nearest states
    (what an OEM states as INTERPOLATION = LAGRANGE), refused outside its span or where the
    degree-7 check differs by more than INTERPOLATION_CHECK_M (too sparse)."""
    t = eph.epoch_ns
    j = np.clip(np.searchsorted(t, epoch_ns), 0, t.size - 1)
    j_near = np.where((j > 0) & (np.abs(t[j - 1] - epoch_ns) < np.abs(t[j] - epoch_ns)), j - 1, j)
    out = eph.states_m[j_near].copy()
    between = np.abs(t[j_near] - epoch_ns) > EPOCH_MATCH_NS
    if not np.any(between):
        return out
    outside = between & ((epoch_ns < t[0]) | (epoch_ns > t[-1]))
    if np.any(outside) or t.size < LAGRANGE_POINTS:
        k = int(np.argmax(outside if np.any(outside) else between))
        raise InputError(
            f"{path}: no state at or around the epoch of deputy state #{k + 1} "
            f"(outside its span, or fewer than {LAGRANGE_POINTS} states to interpolate)"
        )
    x_s = (epoch_ns[between] - t[0]) / 1e9
    start = np.clip(j[between] - LAGRANGE_POINTS // 2, 0, t.size - LAGRANGE_POINTS)
    window = start[:, None] + np.arange(LAGRANGE_POINTS)
    nodes_s = (t[window] - t[0]) / 1e9
    states = eph.states_m[window]
    high = np.einsum("nk,nki->ni", lagrange_weights(nodes_s, x_s), states)
    near = np.sort(np.argsort(np.abs(nodes_s - x_s[:, None]), axis=1)[:, : LAGRANGE_POINTS - 1], 1)
    low = np.einsum(
        "nk,nki->ni",
        lagrange_weights(np.take_along_axis(nodes_s, near, 1), x_s),
        np.take_along_axis(states, near[..., None], 1),
    )
    gap = np.linalg.norm(high[:, :3] - low[:, :3], axis=-1)
    if np.any(gap > INTERPOLATION_CHECK_M):
        k = int(np.flatnonzero(between)[np.argmax(gap > INTERPOLATION_CHECK_M)])
        raise InputError(
            f"{path}: too sparse to interpolate to the epoch of deputy state #{k + 1} "
            f"(degree 8 and 7 differ by {gap.max():.3g} m > {INTERPOLATION_CHECK_M:g} m)"
        )
    out[between] = high
    return out


def lagrange_weights(nodes_s: np.ndarray, x_s: np.ndarray) -> np.ndarray:
    """(N, K) weights of the Lagrange interpolant through nodes (N, K) at x (N,)."""
    k = nodes_s.shape[1]
    off = ~np.eye(k, dtype=bool)
    diff = x_s[:, None] - nodes_s  # (N, K)
    num = np.prod(np.where(off, diff[:, None, :], 1.0), axis=-1)
    den = np.prod(np.where(off, nodes_s[:, :, None] - nodes_s[:, None, :], 1.0), axis=-1)
    return num / den


def relative_fixes(
    deputy: Ephemeris, chief: Ephemeris, deputy_path: Path, chief_path: Path
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(epoch_ns (N,), RIC position (N, 3) m, RIC covariance (N, 3, 3) m²) of deputy − chief."""
    if deputy.center.upper() != chief.center.upper() or deputy.frame.upper() != chief.frame.upper():
        raise InputError(
            f"{deputy_path}: CENTER_NAME/REF_FRAME {deputy.center}/{deputy.frame} differ from "
            f"{chief_path}'s {chief.center}/{chief.frame}"
        )
    chief_states = state_at(chief, deputy.epoch_ns, chief_path)
    rel = inertial_delta_to_ric(chief_states, deputy.states_m - chief_states)
    P = position_cov_inertial(deputy, deputy.epoch_ns, deputy_path)
    P = P + position_cov_inertial(chief, deputy.epoch_ns, chief_path)
    C, _ = ric_basis(chief_states)
    return deputy.epoch_ns, rel[:, :3], np.einsum("nik,nkl,njl->nij", C, P, C)


def pair_metadata(chief: Ephemeris, epoch_ns: int, options: AnalysisOptions, source: str):
    """Run metadata of the pair: body and chief orbit from the chief OEM, the rest from the
    analysis config (ConfigError naming what is missing)."""
    from rvops.replay.result import utc_iso

    cfg = options.config
    missing = [
        k
        for k in ("hardbody_radius_m", "p_fault_per_observation", "p_fault_per_maneuver")
        if getattr(cfg, k) is None
    ]
    if missing:
        raise ConfigError(
            f"{source}: an OEM pair carries no {', '.join(missing)}: set them in --config "
            "(docs/analysis-config.md, [target] and [risk])"
        )
    try:
        body = get_body(chief.center)
    except ConfigError as exc:
        raise InputError(f"{source}: CENTER_NAME {chief.center} is not a known body") from exc
    kepler = inertial_to_kepler(body.mu_m3_s2, chief.states_m[0])
    names = dict(zip(("a", "e", "i", "raan", "argp", "nu"), ELEMENT_NAMES, strict=True))
    elements = {names[k]: float(v) for k, v in kepler.items()}
    radius = float(cfg.hardbody_radius_m)
    return RunMetadata(
        central_body=body.name,
        epoch_utc=utc_iso(epoch_ns, "ns"),
        chief_elements=elements,
        hardbody_radius_m=radius,
        target_box_half_extents_m=tuple(cfg.box_half_extents_m or (radius,) * 3),
        p_fault_per_observation=float(cfg.p_fault_per_observation),
        p_fault_per_maneuver=float(cfg.p_fault_per_maneuver),
        scenario=f"{chief.object_name} / oem pair",
        description=f"relative fixes from the OEMs of {chief.object_name} and its deputy",
    )


def read_oem_pair(deputy_path: Path, chief_path: Path, options: AnalysisOptions) -> PassInput:
    """The pass of the deputy relative to the chief, read through the in-memory reader's
    validation; its input hash is the SHA-256 of the deputy's then the chief's bytes."""
    deputy_path, chief_path = Path(deputy_path), Path(chief_path)
    deputy, chief = one_ephemeris(deputy_path), one_ephemeris(chief_path)
    epoch_ns, pos, cov = relative_fixes(deputy, chief, deputy_path, chief_path)
    meta = pair_metadata(chief, int(epoch_ns[0]), options, str(deputy_path))
    t_s = (epoch_ns - epoch_ns[0]) / 1e9
    records = [
        MeasurementRecord(t_s=float(t), position_m=p, covariance_m2=c, frame="RIC", sensor_id="oem")
        for t, p, c in zip(t_s, pos, cov)
    ]
    pass_input = read_records(meta, records, options, source=str(deputy_path))
    digest = hashlib.sha256(deputy_path.read_bytes() + chief_path.read_bytes()).hexdigest()
    origin = dataclasses.replace(pass_input.origin, sha256=digest)
    return dataclasses.replace(pass_input, origin=origin)
