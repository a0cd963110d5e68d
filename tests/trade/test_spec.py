"""Trade TOML parsing: sweeps (lists, ranges), product vs zip, seeds, metrics, identities and
the errors that name the file and key."""

from __future__ import annotations

from pathlib import Path

import pytest

from rvops.errors import ConfigError
from rvops.trade.spec import load_trade, task_id, trade_from_dict
from rvops.trade.task import make_tasks

DATA = Path(__file__).parent / "data"
HOLD = str(
    Path(__file__).resolve().parents[2] / "pipelines" / "scenarios" / "small" / "vbar_hold.toml"
)
PIPELINES = Path(__file__).parents[2] / "pipelines" / "trades"


def _trade(sweep=None, **trade):
    doc = {"trade": {"base": HOLD} | trade, "sweep": sweep or {}}
    return trade_from_dict(doc, source="t.toml")


def test_product_and_zip_point_counts():
    sweep = {"sensor.sigma_m": [0.1, 0.2, 0.3], "sensor.rate_hz": [0.01, 0.02, 0.05]}
    assert len(_trade(sweep).points()) == 9
    zipped = _trade(sweep, combine="zip").points()
    assert zipped == [
        {"sensor.sigma_m": 0.1, "sensor.rate_hz": 0.01},
        {"sensor.sigma_m": 0.2, "sensor.rate_hz": 0.02},
        {"sensor.sigma_m": 0.3, "sensor.rate_hz": 0.05},
    ]


def test_ranges_step_num_and_concatenated_lists():
    spec = _trade({"sensor.sigma_m": [{"start": 0.1, "stop": 0.3, "step": 0.1}, 0.5,
                                      {"start": 1.0, "stop": 2.0, "num": 3}]})  # fmt: skip
    assert spec.parameters[0].values == (0.1, 0.2, 0.3, 0.5, 1.0, 1.5, 2.0)
    ints = _trade({"sensor.rate_hz": {"start": 1, "stop": 10, "step": 3}})
    assert ints.parameters[0].values == (1, 4, 7, 10)


def test_seeds_count_start_and_list():
    assert _trade(seeds=3, seed_start=5).seeds == (5, 6, 7)
    assert _trade(seeds=[4, 9]).seeds == (4, 9)
    spec = _trade({"sensor.sigma_m": [0.1, 0.2]}, seeds=3)
    tasks = make_tasks(spec)
    assert len(tasks) == 6
    assert len({t.task_id for t in tasks}) == 6
    # Identity = hash of the point parameters and the seed only.
    assert tasks[0].task_id == task_id({"sensor.sigma_m": 0.1}, 0)


def test_fingerprint_changes_with_what_changes_results():
    a = _trade({"sensor.sigma_m": [0.1]})
    b = trade_from_dict({"trade": {"base": HOLD}, "sweep": {"sensor.sigma_m": [0.1]},
                         "set": {"sensor.rate_hz": 0.05}}, source="t.toml")  # fmt: skip
    assert a.fingerprint() != b.fingerprint()
    assert a.fingerprint() == _trade({"sensor.sigma_m": [0.1, 0.2]}).fingerprint()


@pytest.mark.parametrize(
    ("doc", "match"),
    [
        (
            {"trade": {"base": HOLD, "metrics": ["pk_pc"]}},
            r'\[trade\] metrics: unknown metric "pk_pc"; did you mean .peak_pc.',
        ),
        (
            {"trade": {"base": HOLD, "sedes": 3}},
            r"\[trade\] sedes: unknown key; did you mean 'seeds'",
        ),
        ({"trade": {"base": HOLD}, "sweep": {"sensor.sigmaa_m": [0.1]}}, "sensor.sigmaa_m"),
        ({"trade": {"base": HOLD}, "sweep": {"sensor.sigma_m": [-0.1]}}, "sensor.sigma_m"),
        ({"trade": {"base": HOLD}, "sweep": {"phase.hopz.n": [2]}}, "no element 'hopz'"),
        (
            {
                "trade": {"base": HOLD, "combine": "zip"},
                "sweep": {"sensor.sigma_m": [0.1, 0.2], "sensor.rate_hz": [0.1]},
            },
            "equally long",
        ),
        ({"trade": {"base": HOLD}, "sweep": {"sensor.sigma_m": [0.1, 0.1]}}, "repeated value"),
        (
            {"trade": {"base": HOLD}, "sweep": {"sensor.sigma_m": {"start": 1, "stop": 2}}},
            "exactly one of step or num",
        ),
        (
            {"trade": {"base": HOLD, "seeds": 0}},
            r"\[trade\] seeds: expected an integer from 1 to 1000000, got 0",
        ),
        (
            {"trade": {"base": "nope.toml"}},
            r"\[trade\] base: .*nope\.toml: scenario file not found",
        ),
        (
            {"trade": {"base": HOLD}, "analysis": {"grid_pts": 10}},
            r"\[analysis\] grid_pts: unknown key; did you mean 'grid_points'",
        ),
        (
            {"trade": {"base": HOLD}, "analysis": {"model": "exact"}},
            r'\[analysis\] model: expected one of "simplified", "hifi", got "exact"',
        ),
        (
            {"trade": {"base": HOLD, "batch_size": 0}},
            r"\[trade\] batch_size: expected an integer from 1 to 100000, got 0",
        ),
        ({"trade": {"base": HOLD}, "fault_validation": {}}, "only with trade.mode"),
    ],
)
def test_bad_trade_files_raise_config_errors_naming_the_key(doc, match):
    with pytest.raises(ConfigError, match=match):
        trade_from_dict(doc, source="t.toml")


def test_shipped_trades_load():
    counts = {}
    for path in sorted(PIPELINES.glob("*.toml")):
        spec = load_trade(path)
        counts[path.stem] = (len(spec.points()), len(spec.seeds))
    assert counts["goggin_hops"] == (50, 20)  # hops 1..25 x {1x, 10x} manoeuvre fault prob.
    n_transition, _ = counts["goggin_transition"]
    transition = load_trade(PIPELINES / "goggin_transition.toml").parameters[0].values
    assert min(transition) == 2.0
    assert max(transition) == 40.0
    assert sum(5.0 <= v <= 12.0 for v in transition) >= 10  # finer between 5 and 12 m
    assert n_transition == len(transition)
    assert set(counts) == {"goggin_hops", "goggin_transition", "noise_and_rate", "fault_validation"}
