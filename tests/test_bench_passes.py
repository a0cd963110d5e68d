"""The passes the long-pass benchmark generates: the growth row's two passes share their
first 1,000 epochs (hold, transfer burn, approach, capture), so their peak RSS differs by what
the length costs."""

from __future__ import annotations

import numpy as np

from benchmarks.long_pass import TRANSFER_BURN_S, TRANSFER_S, write_transfer_pass
from rvops.telemetry.mcap_io import open_run
from rvops.telemetry.records import ManeuverRecord, MeasurementRecord, TruthRecord


def _records(path):
    with open_run(path) as run:
        return list(run.iter_records())


def _of(records, kind):
    return [r for r in records if isinstance(r, kind)]


def test_the_growth_passes_share_their_first_thousand_epochs(tmp_path):
    short = _records(write_transfer_pass(tmp_path / "short.mcap", 1000))
    long = _records(write_transfer_pass(tmp_path / "long.mcap", 2500))
    for kind in (MeasurementRecord, TruthRecord, ManeuverRecord):
        a, b = _of(short, kind), _of(long, kind)
        assert a == [r for r in b if r.t_s < 1000.0]
        assert len(b) > len(a) or kind is ManeuverRecord


def test_the_transfer_pass_holds_then_passes_through_the_target_after_its_burn(tmp_path):
    records = _records(write_transfer_pass(tmp_path / "t.mcap", 2500))
    (burn,) = _of(records, ManeuverRecord)
    assert burn.t_s == TRANSFER_BURN_S
    truth = {r.t_s: r.state for r in _of(records, TruthRecord)}
    np.testing.assert_array_equal(truth[TRANSFER_BURN_S - 1.0], [0.0, 50.0, 0.0, 0.0, 0.0, 0.0])
    assert np.linalg.norm(truth[TRANSFER_BURN_S + TRANSFER_S][:3]) < 1e-9
    # then it drifts away: no second pass near the target in the rest of this pass
    later = np.array([s[:3] for t, s in truth.items() if t > TRANSFER_BURN_S + TRANSFER_S + 100])
    assert np.linalg.norm(later, axis=1).min() > 5.0
