"""The reader converts messages in batches (one covariance check per batch and kind): the
records, and the error of the first bad record in log-time order, are those of a record-by-
record reader."""

from __future__ import annotations

import numpy as np
import pytest

from rvops.errors import CovarianceError
from rvops.linalg import check_covariance
from rvops.telemetry.mcap_io import READ_BATCH, RunWriter, open_run
from rvops.telemetry.records import MeasurementRecord, OnboardEstimateRecord

NOT_PD = np.diag([1.0, 1.0, -1e-3])  # symmetric, one negative eigenvalue: schema-valid


def _write(path, meta, n, bad_measurement=None, bad_onboard=None):
    with RunWriter(path, meta) as w:
        for k in range(n):
            cov = NOT_PD if k == bad_measurement else 0.01 * np.eye(3)
            w.write(MeasurementRecord(float(k), [0.0, 50.0 + k, 0.0], cov))
            P = np.eye(6) * 1e-2
            if k == bad_onboard:
                P[5, 5] = -1.0
            w.write(OnboardEstimateRecord(float(k) + 0.5, np.zeros(6), P))
    return path


def test_records_of_many_batches_are_all_read_in_order(tmp_path, run_metadata):
    n = READ_BATCH + 37  # two measurement + onboard messages per k: several batches
    path = _write(tmp_path / "ok.mcap", run_metadata, n)
    with open_run(path) as reader:
        records = list(reader.iter_records())
    assert len(records) == 2 * n
    assert [r.t_s for r in records] == sorted(r.t_s for r in records)
    assert records[-2].position_m[1] == 50.0 + n - 1


def test_a_bad_covariance_past_the_first_batch_names_its_record(tmp_path, run_metadata):
    path = _write(tmp_path / "bad.mcap", run_metadata, READ_BATCH + 40, bad_measurement=300)
    with (
        open_run(path) as reader,
        pytest.raises(
            CovarianceError,
            match=r"/rvops/relative_position #300: covariance_m2 is not positive definite",
        ),
    ):
        list(reader.iter_records())


def test_the_first_bad_record_in_time_order_raises_whatever_its_kind(tmp_path, run_metadata):
    # the onboard estimate at t = 5.5 s is bad, and so is the measurement at t = 9 s
    path = _write(tmp_path / "two.mcap", run_metadata, 20, bad_measurement=9, bad_onboard=5)
    with (
        open_run(path) as reader,
        pytest.raises(
            CovarianceError, match=r"/rvops/onboard_estimate #5: P is not positive definite"
        ),
    ):
        list(reader.iter_records())
    # the message is the one the record-by-record check gives
    bad = np.eye(6) * 1e-2
    bad[5, 5] = -1.0
    with pytest.raises(CovarianceError, match=r"^x: P is not positive definite"):
        check_covariance(bad, "x", "P", dim=6)
