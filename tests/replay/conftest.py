"""Shared helpers for the replay tests: a synthetic AnalysisResult built from plain arrays.

The synthetic pass is a chaser closing along V-bar at constant speed; Pc, states and the other
series are made up (they test the plumbing: logging, tables, read-back), not the physics.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rvops.replay.config import AnalysisConfig
from rvops.replay.result import (
    AnalysisResult,
    EpochArrays,
    Event,
    MeasurementSeries,
    PredictedArcs,
)
from rvops.safety.monitor import AbortRecommendation

EPOCH_UTC_NS = 1_767_225_600_000_000_000  # 2026-01-01T00:00:00Z


def synthetic_result(
    n: int = 200, arc_points: int = 16, along: int = 3, truth: bool = True
) -> AnalysisResult:
    rng = np.random.default_rng(7)
    t = np.arange(n) * 10.0
    x = np.zeros((n, 6))
    x[:, 1] = np.linspace(50.0, 0.5, n)
    x[:, 4] = -49.5 / max(t[-1], 1.0)
    P = np.tile(np.diag([0.01, 0.04, 0.01, 1e-6, 1e-6, 1e-6]), (n, 1, 1))
    pc = np.clip(np.logspace(-12, 0, n), 0, 1)
    pc[: n // 10] = 0.0  # underflowed Pc: exercises the log10 floor
    states = np.array(["NOMINAL"] * n, dtype=object)
    states[n // 4 : n // 2] = "CAUTION"
    states[n // 2 : n // 2 + 3] = "WARNING"
    states[n // 2 + 3 : -5] = "ABORT"
    states[-5:] = "CAPTURED"
    accepted = np.ones(n, bool)
    accepted[[17, 99]] = False
    nis = rng.chisquare(3, n)
    nis[~accepted] = 80.0
    p_fault = np.full(n, 1e-4)
    p_ct = p_fault * pc
    e = EpochArrays(
        t_s=t,
        x=x,
        P=P,
        range_m=np.linalg.norm(x[:, :3], axis=-1),
        pc_max=pc,
        pc_max_time_s=t + 100.0,
        pc_indicator=np.array(["mahalanobis"] * n, dtype=object),
        projection_distance_sigma=x[:, 1] * 0.5,
        mahalanobis_distance=x[:, 1] / 0.2,
        pc_mad=pc * 0.9,
        ellipsoid_distance_m=x[:, 1] - 2.0,
        pc_box=pc * 0.5,
        horizon_pc=np.where(np.arange(n) % 10 == 0, np.minimum(pc * 2, 1), np.nan),
        state=states,
        p_fault=p_fault,
        in_risk_window=np.ones(n, bool),
        p_ct=p_ct,
        total_cumulative=1 - np.cumprod(1 - p_ct),
        nis=nis,
        accepted=accepted,
        maneuver=np.zeros(n, bool),
        truth_x=x + rng.normal(0, 0.05, x.shape) if truth else None,
    )
    m = MeasurementSeries(t_s=t.copy(), position_m=x[:, :3] + 0.1, accepted=accepted, nis=nis)
    idx = np.arange(0, n, 2)
    s = np.linspace(0, 1, arc_points)
    arc = x[idx, None, :3] * (1 - s)[None, :, None]
    arcs = PredictedArcs(
        epoch_index=idx,
        positions_m=arc.astype(np.float32),
        pc_max_center_m=arc[:, -1],
        pc_max_cov_m2=np.tile(np.diag([0.5, 4.0, 0.5]), (idx.size, 1, 1)),
        along_center_m=arc[:, :: max(arc_points // along, 1)][:, :along],
        along_cov_m2=np.tile(np.diag([0.2, 1.0, 0.2]), (idx.size, along, 1, 1)),
    )
    k = n // 2 + 3
    aborts = [
        AbortRecommendation(k, float(t[k]), True, "radial+", np.array([0.05, 0, 0]), 0.05, 3e-8)
    ]
    events = [Event(float(t[n // 2 + 3]), "ERROR", "ABORT recommended")]
    return AnalysisResult(
        input_path=Path("synthetic.mcap"),
        input_sha256="0" * 64,
        run_id="synthetic-run",
        scenario="synthetic",
        model="simplified",
        estimates="reprocess",
        epoch_utc_ns=EPOCH_UTC_NS,
        period_s=7326.0,
        hardbody_radius_m=0.5,
        box_half_extents_m=np.array([0.3, 0.3, 0.3]),
        p_fault_per_observation=1e-4,
        p_fault_per_maneuver=1e-3,
        config=AnalysisConfig().as_dict(),
        epochs=e,
        measurements=m,
        arcs=arcs,
        totals={
            "goggin_eq12": float(1 - np.prod(1 - p_ct)),
            "breger_eq21": 0.0,
            "breger_eq22": 0.0,
        },
        aborts=aborts,
        events=events,
        skipped={"unknown_topic": 2},
        rvops_version="test",
        central_body="EARTH",
        chief_elements={
            "a_m": 6_778_137.0,
            "e": 0.0,
            "i_rad": 0.9,
            "raan_rad": 0.0,
            "argp_rad": 0.0,
            "nu0_rad": 0.0,
        },
    )


@pytest.fixture
def synth() -> AnalysisResult:
    return synthetic_result()
