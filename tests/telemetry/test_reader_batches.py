"""Both readers (an MCAP file's and records given in memory) convert messages in batches (one
covariance check per batch and kind): the records, and the error of the first bad record in
log-time order, are those of a record-by-record reader."""

from __future__ import annotations

import numpy as np
import pytest

from rvops.errors import CovarianceError, TimeOrderError
from rvops.linalg import check_covariance
from rvops.telemetry.mcap_io import open_run
from rvops.telemetry.memory import RecordStream
from rvops.telemetry.messages import READ_BATCH
from rvops.telemetry.records import MeasurementRecord, OnboardEstimateRecord
from tests._support import mcap_values

NOT_PD = np.diag([1.0, 1.0, -1e-3])  # symmetric, one negative eigenvalue: schema-valid


def _records(n, bad_measurement=None, bad_onboard=None, bad_cov=NOT_PD):
    for k in range(n):
        cov = bad_cov if k == bad_measurement else 0.01 * np.eye(3)
        yield MeasurementRecord(float(k), [0.0, 50.0 + k, 0.0], cov)
        P = np.eye(6) * 1e-2
        if k == bad_onboard:
            P[5, 5] = -1.0
        yield OnboardEstimateRecord(float(k) + 0.5, np.zeros(6), P)


@pytest.fixture(params=["file", "memory"])
def read_all(request, tmp_path, run_metadata):
    """read_all(n, ...): every record of ``_records(n, ...)`` as the reader yields them."""

    def read(n, **bad):  # bad_measurement, bad_onboard: indices; bad_cov: the measurement's
        if request.param == "memory":
            return list(RecordStream(run_metadata, list(_records(n, **bad))))
        # written as another producer would: RunWriter refuses these covariances itself
        messages = mcap_values.messages_of(_records(n, **bad), run_metadata)
        path = mcap_values.write(tmp_path / "pass.mcap", run_metadata, messages)
        with open_run(path) as reader:
            return list(reader.iter_records())

    return read


def test_records_of_many_batches_are_all_read_in_order(read_all):
    n = READ_BATCH + 37  # two measurement + onboard messages per k: several batches
    records = read_all(n)
    assert len(records) == 2 * n
    assert [r.t_s for r in records] == sorted(r.t_s for r in records)
    assert records[-2].position_m[1] == 50.0 + n - 1


def test_a_bad_covariance_past_the_first_batch_names_its_record(read_all):
    with pytest.raises(
        CovarianceError,
        match=r"/rvops/relative_position #300: covariance_m2 is not positive definite",
    ):
        read_all(READ_BATCH + 40, bad_measurement=300)


def _tilted(sigmas_m):
    """A full covariance with principal sigmas ``sigmas_m`` about tilted axes."""
    c, s = np.cos(0.3), np.sin(0.3)
    axes = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ np.array(
        [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
    )
    return axes @ np.diag(np.square(sigmas_m)) @ axes.T


@pytest.mark.parametrize(
    ("sigmas_m", "shown"), [((0.1, 0.1, 3e-5), "3e-05"), ((5.0, 0.2, 0.99e-3), "0.00099")]
)
def test_a_fix_with_a_principal_sigma_at_or_below_the_floor_is_refused(read_all, sigmas_m, shown):
    # its smallest axis is along no RIC axis: the floor is on the principal sigmas, and a
    # batch refuses exactly what the record-by-record check refuses
    with pytest.raises(
        CovarianceError,
        match=rf"/rvops/relative_position #300: covariance_m2 has a principal sigma of {shown} m,"
        r" not above 0\.001 m",
    ):
        read_all(READ_BATCH + 40, bad_measurement=300, bad_cov=_tilted(sigmas_m))


def test_a_fix_too_ill_conditioned_for_the_filter_is_refused(read_all):
    # every sigma above the floor, but 5e6 between them: the filter's update rounded such a
    # fix's posterior indefinite (a negative Mahalanobis distance clipped to 0, an infinite
    # ellipsoid distance, an internal "not positive semi-definite" error)
    with pytest.raises(
        CovarianceError,
        match=r"/rvops/relative_position #300: covariance_m2 has principal sigmas from 0\.0015 m"
        r" to 7\.5e\+03 m, the smallest not above 1e-05 x sqrt\(trace\)",
    ):
        read_all(READ_BATCH + 40, bad_measurement=300, bad_cov=_tilted((7.5e3, 50.0, 1.5e-3)))
    # a spread of 1e4 (e.g. a 10 m range sigma beside 1 mm bearings) is read
    records = read_all(40, bad_measurement=7, bad_cov=_tilted((10.0, 1.0, 1e-3 * 1.0001)))
    assert np.allclose(records[14].covariance_m2, _tilted((10.0, 1.0, 1e-3 * 1.0001)))


def test_a_fix_just_above_the_floor_is_read(read_all):
    records = read_all(40, bad_measurement=7, bad_cov=_tilted((0.1, 0.1, 1.0001e-3)))
    assert np.allclose(records[14].covariance_m2, _tilted((0.1, 0.1, 1.0001e-3)))


def test_the_first_bad_record_in_time_order_raises_whatever_its_kind(read_all):
    # the onboard estimate at t = 5.5 s is bad, and so is the measurement at t = 9 s
    with pytest.raises(
        CovarianceError, match=r"/rvops/onboard_estimate #5: P is not positive definite"
    ):
        read_all(20, bad_measurement=9, bad_onboard=5)
    # the message is the one the record-by-record check gives
    bad = np.eye(6) * 1e-2
    bad[5, 5] = -1.0
    with pytest.raises(CovarianceError, match=r"^x: P is not positive definite"):
        check_covariance(bad, "x", "P", dim=6)


def test_a_bad_covariance_comes_before_a_later_records_other_error(run_metadata):
    # the measurement #3 has a bad covariance (checked with its batch, later); the record
    # after it goes back in time (found as it is read): the earlier error is the one raised
    records = list(_records(10, bad_measurement=3))
    records.insert(8, MeasurementRecord(0.25, [0.0, 50.0, 0.0], 0.01 * np.eye(3)))
    with pytest.raises(CovarianceError, match=r"/rvops/relative_position #3: covariance_m2"):
        list(RecordStream(run_metadata, records))
    without_bad = list(_records(10))
    without_bad.insert(8, MeasurementRecord(0.25, [0.0, 50.0, 0.0], 0.01 * np.eye(3)))
    with pytest.raises(TimeOrderError, match="goes back before"):
        list(RecordStream(run_metadata, without_bad))
