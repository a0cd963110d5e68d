"""Small test passes written to MCAP: CW truth, noisy position fixes, optional manoeuvres.

Good files go through rvops's RunWriter (the telemetry contract is tested elsewhere); broken
ones are made with plain ``mcap`` calls or by damaging bytes, so each failure is the one meant.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer

from rvops.bodies import MARS, ChiefOrbit
from rvops.dynamics.cw import propagate_state
from rvops.telemetry.mcap_io import RunWriter
from rvops.telemetry.records import (
    ManeuverRecord,
    MeasurementRecord,
    OnboardEstimateRecord,
    RunMetadata,
    TruthRecord,
)

EPOCH_UTC = "2030-01-01T00:00:00Z"
EPOCH_NS = 1893456000 * 10**9
# Goggin Exhibit 4: Mars, 479 km circular, i = 0.
CHIEF = ChiefOrbit.circular(MARS, 479e3, 0.0)


def metadata(**overrides) -> RunMetadata:
    kw = dict(
        hardbody_radius_m=1.0,
        target_box_half_extents_m=(0.5, 0.5, 0.5),
        p_fault_per_observation=1e-4,
        p_fault_per_maneuver=1e-3,
        scenario="test-pass",
        seed=1,
    )
    kw.update(overrides)
    return RunMetadata.from_chief(CHIEF, EPOCH_UTC, **kw)


def cw_truth(x0, t_s, burns=()) -> np.ndarray:
    """CW truth (N, 6) at t_s, with impulsive burns [(t_burn, dv (3,))] applied exactly."""
    n = CHIEF.mean_motion_rad_s
    out = np.empty((t_s.size, 6))
    x, t0 = np.asarray(x0, float), 0.0
    events = sorted(burns, key=lambda b: b[0])
    k = 0
    for i, t in enumerate(t_s):
        while k < len(events) and events[k][0] <= t:
            x = propagate_state(x, n, events[k][0] - t0)
            x = x + np.r_[0.0, 0.0, 0.0, events[k][1]]
            t0 = events[k][0]
            k += 1
        out[i] = propagate_state(x, n, t - t0)
    return out


def write_pass(
    path: Path,
    n: int = 60,
    dt_s: float = 10.0,
    x0=(0.0, 50.0, 0.0, 0.0, 0.0, 0.0),
    sigma_m: float = 0.1,
    burns=(),
    truth: bool = True,
    seed: int = 0,
    meta: RunMetadata | None = None,
    chunk_size: int = 1024 * 1024,
    onboard: bool = False,
) -> Path:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt_s
    xs = cw_truth(x0, t, burns)
    with RunWriter(path, meta or metadata(), chunk_size=chunk_size) as w:
        for tb, dv in burns:
            w.write(ManeuverRecord(tb, np.asarray(dv, float), "RIC", 0.015, 0.015, "hop", True))
        for i in range(n):
            z = xs[i, :3] + rng.normal(0.0, sigma_m, 3)
            w.write(MeasurementRecord(t[i], z, np.eye(3) * sigma_m**2, "RIC", "lidar"))
            if truth:
                w.write(TruthRecord(t[i], xs[i], "RIC"))
            if onboard:
                # A made-up onboard estimate: truth offset by 1 cm, a fixed covariance.
                P = np.diag([0.01, 0.01, 0.01, 1e-6, 1e-6, 1e-6])
                w.write(OnboardEstimateRecord(t[i], xs[i] + 0.01, P, "RIC"))
    return path


def raw_mcap(
    path: Path, meta: dict | None, messages: list[tuple[str, int, bytes]], chunked=True
) -> Path:
    """Plain-mcap file: ``messages`` = [(topic, t_ns since epoch, JSON bytes)]."""
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD, use_chunking=chunked)
        w.start(profile="", library="test")
        if meta is not None:
            w.add_metadata("rvops.run", meta)
        channels: dict[str, int] = {}
        for i, (topic, t_ns, data) in enumerate(messages):
            if topic not in channels:
                channels[topic] = w.register_channel(
                    topic=topic, message_encoding="json", schema_id=0
                )
            w.add_message(
                channel_id=channels[topic], log_time=EPOCH_NS + t_ns, publish_time=EPOCH_NS + t_ns,
                sequence=i, data=data,
            )  # fmt: skip
        w.finish()
    return path


def measurement_json(t_s: float, position=(0.0, 50.0, 0.0), cov=None, version="1.0") -> bytes:
    cov = list(np.eye(3).ravel() * 0.01) if cov is None else cov
    msg = {
        "schema_version": version, "t_s": t_s, "position_m": list(position),
        "covariance_m2": cov, "frame": "RIC", "sensor_id": "lidar",
    }  # fmt: skip
    return json.dumps(msg).encode()


# A cheap analysis for tests of plumbing and error handling (not of the physics): a short
# horizon on a coarse grid keeps each run well under a second.
FAST_CONFIG = """
[prediction]
horizon_revs = 0.05
grid_points = 16
"""


def fast_config(folder: Path) -> Path:
    p = folder / "fast.toml"
    p.write_text(FAST_CONFIG)
    return p


# The output set of `rvops analyze in.mcap`, the input included (the fuzz tests).
FUZZ_OUTPUTS = ["in.epochs.parquet", "in.mcap", "in.rrd", "in.summary.json"]
# The fuzz tests' pass: a 150 s V-bar hold and a radial hop at 0.1 Hz (16 fixes, a burn,
# truth, events).
FUZZ_SCENARIO = {
    "run": {"name": "fuzz", "seed": 3, "model": "cw", "end": "duration", "duration_s": 150.0},
    "chief": {"body": "earth", "mean_motion_rad_s": 0.001},
    "chaser": {"type": "ric", "position_m": [0.0, 20.0, 0.0]},
    "sensor": {"rate_hz": 0.1, "sigma_m": 0.1},
    "safety": {"hardbody_radius_m": 2.0, "p_fault_per_observation": 0.001},
    "phase": [
        {"name": "wait", "type": "hold", "duration_s": 20.0},
        {"name": "hop", "type": "radial_hop", "to_m": 5.0},
    ],
}
