"""A pair of CCSDS OEMs as an observation source: the chief's and the deputy's ephemerides
with covariance, as a flight-dynamics team delivers them (docs/ccsds.md, "Reading").

At every deputy state within its segment's span the relative position deputy − chief is
taken in the chief's RIC frame and becomes a position fix (the chief's state there is its
state in the segment holding that epoch, or interpolated between that segment's states by
Lagrange's formula, with a checked error: never across a segment boundary, where a manoeuvre
splits an ephemeris); its covariance is the sum of the two objects' position covariances
(independent orbit determinations), each the latest one at or before the epoch, rotated from
its COV_REF_FRAME (the ephemeris frame, or the object's own RTN) into the chief's RIC. The run
epoch is the first fix's; the chief's orbit is the osculating elements of its first state.
What an OEM cannot say (hard-body radius, fault probabilities) comes from the analysis
config, and its absence is a configuration error.
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import numpy as np

from rvops.bodies import ELEMENT_NAMES, get_body
from rvops.errors import ConfigError, InputError, TimeOrderError
from rvops.frames import inertial_delta_to_ric, inertial_to_kepler, ric_basis
from rvops.replay.options import AnalysisOptions
from rvops.replay.read import PassInput, read_records
from rvops.telemetry.ccsds import Ephemeris, ccsds_epoch, read_oem
from rvops.telemetry.records import MeasurementRecord, RunMetadata

INERTIAL_FRAMES = ("EME2000", "J2000", "ICRF", "GCRF", "TOD", "MOD")
LOCAL_FRAMES = ("RTN", "RIC", "RSW")  # the object's own radial / along / normal axes
EPOCH_MATCH_NS = 1_000  # a deputy epoch and a chief epoch within 1 us are the same instant
LAGRANGE_POINTS = 9  # degree 8; flight-dynamics OEMs commonly state degree 7 to 9
# The error estimate: the degree-8 and the degree-7 interpolant (the 8 states nearest the
# epoch) may differ by at most this, a tenth of a typical 0.1 m fix sigma.
INTERPOLATION_CHECK_M = 0.01


@dataclasses.dataclass(frozen=True)
class ObjectEphemeris:
    """One object's OEM: its segments in time order and the span each one holds (its
    USEABLE_START_TIME / USEABLE_STOP_TIME where given, else its first and last state). Spans
    may touch (a segment ending at a manoeuvre, the next starting there: at that instant the
    later segment holds) but not overlap."""

    path: Path
    segments: tuple[Ephemeris, ...]
    spans_ns: np.ndarray  # (S, 2) int64
    repeated_states: int  # identical state lines given twice in a segment, dropped

    def segment_of(self, epoch_ns: np.ndarray, what: str) -> np.ndarray:
        """(N,) the index of the segment holding each epoch; InputError naming the first
        epoch none holds (``what``: how the caller names its epochs)."""
        k = np.searchsorted(self.spans_ns[:, 0], epoch_ns, side="right") - 1
        held = (k >= 0) & (epoch_ns <= self.spans_ns[np.maximum(k, 0), 1])
        if not np.all(held):
            i = int(np.argmin(held))
            raise InputError(
                f"{self.path}: no segment holds the epoch of {what} #{i + 1} "
                f"({ccsds_epoch(int(epoch_ns[i]))}: outside its span, or between segments)"
            )
        return k

    def state_at(self, epoch_ns: np.ndarray, what: str = "deputy state") -> np.ndarray:
        """(N, 6) the states at ``epoch_ns``, each from the segment holding it
        (``segment_state_at``)."""
        k = self.segment_of(epoch_ns, what)
        out = np.empty((epoch_ns.size, 6))
        for s in np.unique(k):
            here = k == s
            out[here] = segment_state_at(
                self.segments[s], epoch_ns[here], self.path, np.flatnonzero(here)
            )
        return out

    def position_cov(self, epoch_ns: np.ndarray) -> np.ndarray:
        """(N, 3, 3) position covariance, inertial: the latest at or before each epoch (at a
        segment boundary, the later segment's)."""
        path = self.path
        cov_ns = np.concatenate([s.cov_epoch_ns for s in self.segments])
        if cov_ns.size == 0:
            raise InputError(f"{path}: no COVARIANCE block (the fixes need their uncertainty)")
        order = np.argsort(cov_ns, kind="stable")  # segments in time order: the later last
        idx = np.searchsorted(cov_ns[order], epoch_ns, side="right") - 1
        if np.any(idx < 0):
            raise InputError(f"{path}: the first state has no covariance at or before its epoch")
        covs = np.concatenate([s.covs_m2 for s in self.segments])[order][idx][:, :3, :3]
        frames = np.array([f for s in self.segments for f in s.cov_frames], dtype=object)
        frames = frames[order][idx]
        local = np.isin([f.upper() for f in frames], LOCAL_FRAMES)
        frame = self.segments[0].frame
        unknown = [f for f in set(frames) if f.upper() not in (*LOCAL_FRAMES, frame.upper())]
        if unknown:
            raise InputError(f"{path}: COV_REF_FRAME {unknown[0]}: expected {frame} or RTN")
        if np.any(local):
            C, _ = ric_basis(self.state_at(epoch_ns[local]))  # rows: the object's R, T, N axes
            covs = covs.copy()
            covs[local] = np.einsum("nki,nkl,nlj->nij", C, covs[local], C)
        return covs

    def held_states(self) -> tuple[np.ndarray, np.ndarray, int]:
        """(epoch_ns (N,), states (N, 6), beyond) the states each within its own segment's
        span, in time order; ``beyond``: how many lie outside it (USEABLE times)."""
        epoch_ns = np.concatenate([s.epoch_ns for s in self.segments])
        own = np.repeat(np.arange(len(self.segments)), [s.epoch_ns.size for s in self.segments])
        lo, hi = self.spans_ns[own, 0], self.spans_ns[own, 1]
        inside = (epoch_ns >= lo) & (epoch_ns <= hi)
        k = np.searchsorted(self.spans_ns[:, 0], epoch_ns, side="right") - 1
        # a segment's last state at the instant the next one starts: the next one holds it
        keep = inside & (k == own)
        states = np.concatenate([s.states_m for s in self.segments])
        return epoch_ns[keep], states[keep], int(np.count_nonzero(~inside))


def read_ephemeris(path: Path) -> ObjectEphemeris:
    """The OEM's segments (they must share object, centre, frame; an inertial frame, UTC),
    each with its states going forward in time, in time order, their spans not overlapping."""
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
    checked = [_forward_in_time(s, path, i + 1) for i, s in enumerate(segments)]
    spans = np.array([_span(s) for s, _ in checked], dtype=np.int64)
    order = np.argsort(spans[:, 0], kind="stable")  # segments in any order
    spans = spans[order]
    overlap = np.flatnonzero(spans[1:, 0] < spans[:-1, 1])
    if overlap.size:
        a, b = (int(order[overlap[0] + j]) + 1 for j in (0, 1))
        raise InputError(
            f"{path}: segments {min(a, b)} and {max(a, b)} overlap in time "
            f"({ccsds_epoch(int(spans[overlap[0] + 1, 0]))} to "
            f"{ccsds_epoch(int(min(spans[overlap[0], 1], spans[overlap[0] + 1, 1])))}): "
            "their USEABLE_START_TIME / USEABLE_STOP_TIME must say which holds"
        )
    return ObjectEphemeris(
        path,
        tuple(checked[i][0] for i in order),
        spans,
        sum(n for _, n in checked),
    )


def _forward_in_time(seg: Ephemeris, path: Path, number: int) -> tuple[Ephemeris, int]:
    """The segment without repeated identical states, and how many were dropped;
    TimeOrderError where its states or covariances go back in time, or two different ones
    share an epoch."""
    where = f"{path} segment {number}"
    step = np.diff(seg.epoch_ns)
    back = np.flatnonzero(step < 0)
    if back.size:
        i = int(back[0]) + 1
        raise TimeOrderError(
            f"{where} state #{i + 1} ({ccsds_epoch(int(seg.epoch_ns[i]))}) is before state "
            f"#{i}: an OEM's states go forward in time"
        )
    same = np.flatnonzero(step == 0)
    differ = same[np.any(seg.states_m[same] != seg.states_m[same + 1], axis=1)]
    if differ.size:
        i = int(differ[0]) + 1
        raise TimeOrderError(
            f"{where} states #{i} and #{i + 1} are at the same epoch "
            f"({ccsds_epoch(int(seg.epoch_ns[i]))}) with different values"
        )
    cov_step = np.diff(seg.cov_epoch_ns)
    cov_same = np.flatnonzero(cov_step == 0)
    bad = cov_step < 0
    bad[cov_same[np.any(seg.covs_m2[cov_same] != seg.covs_m2[cov_same + 1], (1, 2))]] = True
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise TimeOrderError(
            f"{where} covariance #{i + 2} ({ccsds_epoch(int(seg.cov_epoch_ns[i + 1]))}): "
            f"{'before' if cov_step[i] < 0 else 'at the epoch of, and different from,'} "
            f"covariance #{i + 1}: an OEM's covariances go forward in time"
        )
    if same.size == 0:
        return seg, 0
    keep = np.ones(seg.epoch_ns.size, dtype=bool)
    keep[same + 1] = False
    seg = dataclasses.replace(seg, epoch_ns=seg.epoch_ns[keep], states_m=seg.states_m[keep])
    return seg, int(same.size)


def _span(seg: Ephemeris) -> tuple[int, int]:
    """The segment's span: its USEABLE times where given, else its first and last state."""
    lo = seg.useable_start_ns if seg.useable_start_ns is not None else seg.epoch_ns[0]
    hi = seg.useable_stop_ns if seg.useable_stop_ns is not None else seg.epoch_ns[-1]
    return int(lo), int(hi)


def segment_state_at(
    eph: Ephemeris, epoch_ns: np.ndarray, path: Path, numbers: np.ndarray
) -> np.ndarray:
    """(N, 6) states of one segment (its epochs increasing) at ``epoch_ns``: its own state
    within EPOCH_MATCH_NS, else Lagrange interpolation over the LAGRANGE_POINTS nearest
    states (what an OEM states as INTERPOLATION = LAGRANGE), refused outside its states or
    where the degree-7 check differs by more than INTERPOLATION_CHECK_M (too sparse);
    ``numbers``: the epochs' indices in the caller's list, to name one in an error."""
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
            f"{path}: no state at or around the epoch of deputy state #{numbers[k] + 1} "
            f"(outside its segment's states, or fewer than {LAGRANGE_POINTS} states there to "
            "interpolate)"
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
            f"{path}: too sparse to interpolate to the epoch of deputy state #{numbers[k] + 1} "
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
    deputy: ObjectEphemeris, chief: ObjectEphemeris
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, int]]:
    """(epoch_ns (N,), RIC position (N, 3) m, RIC covariance (N, 3, 3) m², skipped) of deputy −
    chief at the deputy's states; skipped: the deputy states not used, by reason."""
    d0, c0 = deputy.segments[0], chief.segments[0]
    if d0.center.upper() != c0.center.upper() or d0.frame.upper() != c0.frame.upper():
        raise InputError(
            f"{deputy.path}: CENTER_NAME/REF_FRAME {d0.center}/{d0.frame} differ from "
            f"{chief.path}'s {c0.center}/{c0.frame}"
        )
    same_id = d0.object_id.strip().upper() == c0.object_id.strip().upper()
    if same_id and d0.object_name.strip().upper() == c0.object_name.strip().upper():
        raise InputError(
            f"{deputy.path}: the deputy and the chief OEM ({chief.path}) are of the same object "
            f"({d0.object_name}, OBJECT_ID {d0.object_id})"
        )
    epoch_ns, states, beyond = deputy.held_states()
    if epoch_ns.size == 0:
        raise InputError(f"{deputy.path}: no state within its segments' USEABLE times")
    chief_states = chief.state_at(epoch_ns)
    rel = inertial_delta_to_ric(chief_states, states - chief_states)
    P = deputy.position_cov(epoch_ns) + chief.position_cov(epoch_ns)
    C, _ = ric_basis(chief_states)
    repeated = deputy.repeated_states + chief.repeated_states
    skipped = {"outside_useable_time": beyond, "repeated_state": repeated}
    return (
        epoch_ns,
        rel[:, :3],
        np.einsum("nik,nkl,njl->nij", C, P, C),
        {k: v for k, v in skipped.items() if v},
    )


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
    deputy, chief = read_ephemeris(deputy_path), read_ephemeris(chief_path)
    epoch_ns, pos, cov, skipped = relative_fixes(deputy, chief)
    meta = pair_metadata(chief.segments[0], int(epoch_ns[0]), options, str(deputy_path))
    t_s = (epoch_ns - epoch_ns[0]) / 1e9
    records = [
        MeasurementRecord(t_s=float(t), position_m=p, covariance_m2=c, frame="RIC", sensor_id="oem")
        for t, p, c in zip(t_s, pos, cov)
    ]
    pass_input = read_records(meta, records, options, source=str(deputy_path))
    digest = hashlib.sha256(deputy_path.read_bytes() + chief_path.read_bytes()).hexdigest()
    skipped = {k: pass_input.origin.skipped.get(k, 0) + skipped.get(k, 0)
               for k in pass_input.origin.skipped.keys() | skipped.keys()}  # fmt: skip
    origin = dataclasses.replace(pass_input.origin, sha256=digest, skipped=skipped)
    return dataclasses.replace(pass_input, origin=origin)
