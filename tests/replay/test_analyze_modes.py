"""--estimates onboard and --model hifi through analyze_run (small passes, cheap grid)."""

from __future__ import annotations

import numpy as np
import pytest

from rvops.replay.analyze import analyze_run
from rvops.replay.config import load_config
from rvops.replay.options import AnalysisOptions
from tests._support import passes

# The hifi filter (J2 UKF) and the CW KF see the same 0.1 m fixes of a CW hold: after 40
# fixes both estimates sit within a few sigma of each other (J2 changes little over 400 s).
HIFI_VS_SIMPLE_TOL_M = 0.5


def test_onboard_estimates_are_assessed_as_given(tmp_path):
    f = passes.write_pass(tmp_path / "ob.mcap", n=20, onboard=True)
    cfg = load_config(passes.fast_config(tmp_path))
    r = analyze_run(f, AnalysisOptions(estimates="onboard", config=cfg))
    truth = passes.cw_truth((0.0, 50.0, 0.0, 0.0, 0.0, 0.0), np.arange(20) * 10.0)
    np.testing.assert_allclose(r.epochs.x, truth + 0.01, atol=1e-9)
    np.testing.assert_allclose(r.epochs.P[:, 0, 0], 0.01)
    # the integrity monitor's test: each fix against the estimate of its epoch, with
    # P_rr + R = (0.01 + 0.01) I
    z = r.measurements.position_m
    np.testing.assert_allclose(r.epochs.nis, ((z - r.epochs.x[:, :3]) ** 2).sum(1) / 0.02)
    assert r.epochs.accepted.all()
    assert r.estimates == "onboard"


@pytest.mark.slow
def test_hifi_model_runs_and_agrees_with_simplified_on_a_hold(tmp_path):
    f = passes.write_pass(tmp_path / "hold.mcap", n=40)
    cfg = load_config(passes.fast_config(tmp_path))
    hifi = analyze_run(f, AnalysisOptions(model="hifi", config=cfg))
    simple = analyze_run(f, AnalysisOptions(model="simplified", config=cfg))
    assert hifi.model == "hifi"
    assert len(hifi.epochs) == len(simple.epochs) == 40
    np.testing.assert_allclose(
        hifi.epochs.x[-1, :3], simple.epochs.x[-1, :3], atol=HIFI_VS_SIMPLE_TOL_M
    )
    assert hifi.config["ut_reevaluation"] is None  # default: on for hifi
