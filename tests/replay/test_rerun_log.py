"""The recording: verifies, reads back to the same arrays, ellipsoid axes are right."""

from __future__ import annotations

import numpy as np
import polars as pl
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader
from scipy.spatial.transform import Rotation

from rvops.replay import recording_layout, rerun_log
from rvops.safety.states import STATE_NAMES
from tests._support import rrd_read

# Rerun stores scalars as float64: the read-back must be bit-exact up to float64 round-off.
SCALAR_RTOL = 1e-12
# Mission elapsed time goes through integer nanoseconds: 1 ns round-trip.
TIME_ATOL_S = 1e-9
# Ellipsoid surface check: float64 eigen-decomposition round-off.
SURFACE_RTOL = 1e-9


def test_ellipsoid_axes_put_surface_points_on_the_k_level_set():
    # Independent check: each semi-axis end, rotated by the quaternion, must satisfy
    # r' C^-1 r = k for the covariance it came from (a random rotation of a known diagonal).
    rng = np.random.default_rng(3)
    R = Rotation.random(50, random_state=rng).as_matrix()
    sig2 = rng.uniform(0.01, 100.0, (50, 3))
    C = R @ (sig2[:, :, None] * np.eye(3)) @ np.swapaxes(R, -1, -2)
    k = 14.157
    half, quat = rerun_log.ellipsoid_axes(C, k)
    rot = Rotation.from_quat(quat.reshape(-1, 4)).as_matrix().reshape(50, 3, 3)
    for axis in range(3):
        local = np.zeros((50, 3))
        local[:, axis] = half[:, axis]
        r = np.einsum("nij,nj->ni", rot, local)
        m2 = np.einsum("ni,nij,nj->n", r, np.linalg.inv(C), r)
        np.testing.assert_allclose(m2, k, rtol=SURFACE_RTOL)
    np.testing.assert_allclose(
        np.sort(half**2, axis=-1), np.sort(k * sig2, axis=-1), rtol=SURFACE_RTOL
    )


def test_log10_pc_floors_zero_and_keeps_values():
    out = rerun_log.log10_pc(np.array([0.0, 1e-7, 1.0]))
    np.testing.assert_allclose(out, [recording_layout.LOG10_PC_FLOOR, -7.0, 0.0])


def test_state_changes_marks_every_transition():
    s = np.array(["NOMINAL", "NOMINAL", "CAUTION", "CAUTION", "WARNING", "NOMINAL"], dtype=object)
    assert rerun_log.state_changes(s).tolist() == [0, 2, 4, 5]


@pytest.fixture
def written(tmp_path, synth):
    path = tmp_path / "synth.rrd"
    rerun_log.write_recording(synth, path)
    return path, synth


def test_recording_verifies(written):
    path, _ = written
    proc = rrd_read.verify(path)
    assert proc.returncode == 0, proc.stderr


def test_pc_series_reads_back(written):
    path, r = written
    met, pc = rrd_read.scalar_series(path, "/metrics/pc/max")
    np.testing.assert_allclose(met, r.epochs.t_s, atol=TIME_ATOL_S)
    np.testing.assert_allclose(pc, r.epochs.pc_max, rtol=SCALAR_RTOL)
    _, lg = rrd_read.scalar_series(path, "/metrics/log10_pc/max")
    assert lg.min() == recording_layout.LOG10_PC_FLOOR
    # horizon probability only where computed (every 10th epoch in the synthetic pass)
    met_h, _ = rrd_read.scalar_series(path, "/metrics/log10_pc/horizon")
    np.testing.assert_allclose(met_h, r.epochs.t_s[::10], atol=TIME_ATOL_S)


def test_states_read_back_as_transitions(written):
    path, r = written
    met, states = rrd_read.state_changes(path)
    idx = rerun_log.state_changes(r.epochs.state)
    assert states == ["NOMINAL", "CAUTION", "WARNING", "ABORT", "CAPTURED"]
    np.testing.assert_allclose(met, r.epochs.t_s[idx], atol=TIME_ATOL_S)


def test_one_row_per_epoch_for_points_ellipsoids_and_arcs(written):
    path, r = written
    n = len(r.epochs)
    assert rrd_read.row_counts(path, "/world/chaser/estimate", "Points3D:positions") == n
    assert (
        rrd_read.row_counts(path, "/world/chaser/estimate/cov3sigma", "Ellipsoids3D:half_sizes")
        == n
    )
    assert (
        rrd_read.row_counts(path, "/world/prediction/arc", "LineStrips3D:strips")
        == r.arcs.epoch_index.size
    )
    assert rrd_read.texts(path) == ["ABORT recommended"]


def test_indicator_distances_in_sigma_are_plotted_apart_from_the_metres(written):
    # Goggin's projection and Mahalanobis distances are dimensionless (1-sigma units): they
    # must not share the y axis of the range and the ellipsoid distance, which are metres.
    path, r = written
    paths = set(recording_layout.SCALARS)
    assert {p for p in paths if p.startswith("metrics/distance/")} == {
        "metrics/distance/range_m",
        "metrics/distance/ellipsoid_distance_m",
    }
    assert {p for p in paths if p.startswith("metrics/sigma/")} == {
        "metrics/sigma/projection_distance_sigma",
        "metrics/sigma/mahalanobis_distance",
    }
    met, dp = rrd_read.scalar_series(path, "/metrics/sigma/projection_distance_sigma")
    np.testing.assert_allclose(met, r.epochs.t_s, atol=TIME_ATOL_S)
    np.testing.assert_allclose(dp, r.epochs.projection_distance_sigma, rtol=SCALAR_RTOL)
    origins = [
        str(view.origin) for view in rrd_read.blueprint_views(rerun_log.blueprint(r).root_container)
    ]
    assert "/metrics/sigma" in origins
    assert "/metrics/distance" in origins


def test_the_state_lane_knows_every_state_with_its_own_colour(written):
    path, _ = written
    chunks = RrdReader(str(path)).stream().filter(content="/status", is_static=True).to_chunks()
    table = pl.from_arrow(pa.Table.from_batches([c.to_record_batch() for c in chunks]))
    values = [c for c in table.columns if c.endswith(":values")]
    colors = [c for c in table.columns if c.endswith(":colors")]
    assert table[values[0]].to_list()[0] == list(STATE_NAMES)
    assert len(set(table[colors[0]].to_list()[0])) == len(STATE_NAMES)
    assert "NAV_DEGRADED" in STATE_NAMES
