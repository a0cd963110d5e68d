"""Shared fixtures for the telemetry tests: run metadata and a set of records of every topic."""

from __future__ import annotations

import numpy as np
import pytest

from rvops.bodies import MARS, ChiefOrbit
from rvops.telemetry.records import (
    EventRecord,
    ManeuverRecord,
    MeasurementRecord,
    OnboardEstimateRecord,
    RunMetadata,
    TruthRecord,
)

EPOCH_UTC = "2030-01-01T00:00:00Z"
EPOCH_NS = (
    1_893_456_000 * 10**9
)  # 2030-01-01T00:00:00Z in POSIX ns, computed by hand (60 y, 15 leap days)


@pytest.fixture
def run_metadata() -> RunMetadata:
    chief = ChiefOrbit.circular(MARS, 479e3, i_rad=0.1)
    return RunMetadata.from_chief(
        chief,
        EPOCH_UTC,
        hardbody_radius_m=1.5,
        target_box_half_extents_m=(2.0, 3.0, 4.0),
        p_fault_per_observation=1e-4,
        p_fault_per_maneuver=2e-3,
        scenario="unit",
        seed=7,
        description="fixture",
        extra={"producer": "pytest"},
    )


def spd(rng: np.random.Generator, n: int) -> np.ndarray:
    a = rng.normal(size=(n, n))
    return a @ a.T + n * np.eye(n)


def make_records(n: int, rng: np.random.Generator) -> list:
    """n records of each topic at distinct times, times in whole milliseconds (exact in ns)."""
    out = []
    for i in range(n):
        t = i * 1.25
        out.append(
            MeasurementRecord(
                t,
                rng.normal(size=3) * 50,
                spd(rng, 3) * 1e-2,
                "LVLH" if i % 2 else "RIC",
                f"sensor{i % 3}",
            )
        )
        out.append(TruthRecord(t + 0.001, rng.normal(size=6), "RIC"))
        out.append(OnboardEstimateRecord(t + 0.002, rng.normal(size=6), spd(rng, 6), "LVLH"))
        if i % 4 == 0:
            out.append(
                ManeuverRecord(
                    t + 0.003,
                    rng.normal(size=3) * 0.1,
                    "RIC",
                    0.015,
                    0.02,
                    "hop",
                    i % 8 == 0,
                    rng.normal(size=3) * 0.1 if i % 8 else None,
                )
            )
            out.append(EventRecord(t + 0.003, "phase", f"phase {i}", {"n": i, "ok": True}))
    return out


@pytest.fixture
def records() -> list:
    """A run's worth of records of every topic (12 epochs)."""
    return make_records(12, np.random.default_rng(20261212))


@pytest.fixture
def record_factory():
    return make_records
