"""Property: any valid record survives write -> read unchanged (floats, unicode text, frames)."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from rvops.bodies import EARTH, ChiefOrbit
from rvops.telemetry.bounds import MAX_DISTANCE_M, MAX_DV_MPS, MIN_SIGMA_M
from rvops.telemetry.mcap_io import RunWriter, open_run
from rvops.telemetry.records import EventRecord, ManeuverRecord, MeasurementRecord, RunMetadata

MAX_EXAMPLES = 25  # each example writes and reads a file (~10 ms); keeps the file under 1 s

# within what a record may hold (rvops.telemetry.bounds, docs/mcap-schema.md §3)
finite = st.floats(
    allow_nan=False, allow_infinity=False, min_value=-MAX_DV_MPS, max_value=MAX_DV_MPS
)
position = st.floats(min_value=-MAX_DISTANCE_M, max_value=MAX_DISTANCE_M)
vec3 = st.lists(finite, min_size=3, max_size=3)
frame = st.sampled_from(["RIC", "LVLH"])
t_ms = st.integers(min_value=0, max_value=10**9)  # whole ms: exact in integer-ns log_time


@st.composite
def measurement(draw):
    # sigmas from the floor to 1e8 m, within 1e4 of each other (bounds.MIN_SIGMA_RATIO)
    base = draw(st.floats(min_value=1.001 * MIN_SIGMA_M, max_value=1e4))
    spread = st.floats(min_value=1.0, max_value=1e4)
    sig = [base * f for f in draw(st.lists(spread, min_size=3, max_size=3))]
    return MeasurementRecord(
        draw(t_ms) / 1e3,
        draw(st.lists(position, min_size=3, max_size=3)),
        np.diag(np.square(sig)),
        draw(frame),
        draw(st.text(max_size=12)),
    )


@st.composite
def maneuver(draw):
    executed_dv = draw(st.one_of(st.none(), vec3))
    return ManeuverRecord(
        draw(t_ms) / 1e3,
        draw(vec3),
        draw(frame),
        draw(st.floats(min_value=0, max_value=1)),
        draw(st.floats(min_value=0, max_value=math.pi)),
        draw(st.from_regex(r"[a-z][a-z0-9_]{0,8}", fullmatch=True)),
        draw(st.booleans()),
        executed_dv,
    )


@st.composite
def event(draw):
    data = draw(
        st.dictionaries(
            st.text(max_size=5),
            st.one_of(st.text(max_size=5), st.booleans(), st.integers(-10, 10)),
            max_size=3,
        )
    )
    return EventRecord(
        draw(t_ms) / 1e3,
        draw(st.from_regex(r"[a-z][a-z_]{0,8}", fullmatch=True)),
        draw(st.text(max_size=30)),
        data,
    )


METADATA = RunMetadata.from_chief(
    ChiefOrbit.circular(EARTH, 400e3, i_rad=1.48),
    "2031-06-30T12:00:00.5Z",
    hardbody_radius_m=3.0,
    target_box_half_extents_m=(5.0, 5.0, 5.0),
    p_fault_per_observation=0.0,
    p_fault_per_maneuver=0.01,
)


@settings(max_examples=MAX_EXAMPLES, deadline=None)
@given(
    st.lists(
        st.one_of(measurement(), maneuver(), event()),
        min_size=1,
        max_size=8,
        unique_by=lambda r: (type(r), r.t_s),
    )
)
def test_any_records_round_trip(records):
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "p.mcap"
        with RunWriter(path, METADATA) as w:
            for r in records:
                w.write(r)
        with open_run(path) as run:
            back = list(run.iter_records())
            assert run.metadata == METADATA
    key = lambda r: (r.t_s, type(r).__name__)  # noqa: E731 - log-time order, file order on ties
    assert sorted(back, key=key) == sorted(records, key=key)
    assert [r.t_s for r in back] == sorted(r.t_s for r in records)
