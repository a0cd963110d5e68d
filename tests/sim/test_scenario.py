"""Scenario files: loading, units, dotted-key overrides and ConfigErrors that name the key."""

from pathlib import Path

import numpy as np
import pytest

from rvops.bodies import EARTH, MARS
from rvops.errors import ConfigError
from rvops.sim.overrides import apply_overrides
from rvops.sim.phases import (
    EiSpiralPhase,
    HoldPhase,
    RadialHopPhase,
    StraightLinePhase,
    VbarHopsPhase,
)
from rvops.sim.scenario import load_scenario, scenario_from_dict

SCENARIOS = Path(__file__).resolve().parents[2] / "pipelines" / "scenarios"
SHIPPED = sorted(p.name for p in SCENARIOS.glob("*.toml"))

MINIMAL = {
    "run": {"model": "cw"},
    "chief": {"body": "mars", "altitude_m": 479e3},
    "chaser": {"position_m": [0.0, 50.0, 0.0]},
    "sensor": {"rate_hz": 0.1, "sigma_m": 0.1},
    "safety": {"hardbody_radius_m": 2.0},
    "phase": [
        {"name": "hold", "type": "hold", "duration_revs": 0.5},
        {"name": "hop", "type": "radial_hop"},
    ],
}


def test_the_papers_scenarios_are_all_shipped():
    assert set(SHIPPED) >= {
        "msr_ballistic.toml",
        "msr_four_hops_straight_line.toml",
        "leo_far_range_ei_spiral.toml",
        "safety_circle_hold.toml",
        "msr_ballistic_fault.toml",
        "msr_four_hops_straight_line_fault.toml",
    }


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenarios_load_and_cite_their_source(name):
    scn = load_scenario(SCENARIOS / name)
    assert scn.run.name == name.removesuffix(".toml")
    text = (SCENARIOS / name).read_text()
    assert any(k in text for k in ("Exhibit", "sec.", "section")), "cite the source exhibit"


def test_goggin_case_parameters_exhibit_4():
    scn = load_scenario(SCENARIOS / "msr_ballistic.toml")
    assert scn.chief.body is MARS
    assert scn.chief.a_m == MARS.radius_m + 479e3
    assert scn.chief.e == 0
    assert scn.chief.i_rad == 0
    np.testing.assert_array_equal(scn.chaser_state, [0, 50, 0, 0, 0, 0])
    np.testing.assert_array_equal(scn.sensor.sigma_m, [0.1, 0.1, 0.1])
    assert scn.execution.magnitude_sigma_frac == 0.015
    assert scn.execution.pointing_sigma_rad == 0.015
    hold, hop = scn.phases
    assert isinstance(hold, HoldPhase)
    assert hold.duration_s == pytest.approx(0.5 * scn.period_s)
    assert isinstance(hop, RadialHopPhase)
    assert hop.to_m == 0.0


def test_case_2_has_four_hops_to_ten_metres_then_a_straight_line():
    scn = load_scenario(SCENARIOS / "msr_four_hops_straight_line.toml")
    _, hops, final = scn.phases
    assert isinstance(hops, VbarHopsPhase)
    assert (hops.n, hops.to_m) == (4, 10.0)
    assert isinstance(final, StraightLinePhase)
    assert final.to_m == 0.0


def test_degrees_in_the_file_radians_inside():
    scn = load_scenario(SCENARIOS / "leo_far_range_ei_spiral.toml")
    assert scn.chief.body is EARTH
    assert scn.chief.i_rad == pytest.approx(np.radians(85.0), rel=1e-15)
    assert scn.chief.raan_rad == pytest.approx(np.radians(30.0), rel=1e-15)
    assert scn.drag is not None
    assert scn.sensor.frame == "LVLH"
    assert isinstance(scn.phases[1], EiSpiralPhase)


def test_breger_mean_motion_is_exact():
    scn = load_scenario(SCENARIOS / "safety_circle_hold.toml")
    assert scn.mean_motion_rad_s == pytest.approx(1e-3, rel=1e-12)
    x = scn.chaser_state
    assert np.hypot(x[0], x[2]) == pytest.approx(20.0)  # on the safety circle
    assert x[4] == pytest.approx(-2 * scn.mean_motion_rad_s * x[0])  # drift-free: vy = -2 n x


def test_dotted_overrides_reach_the_trade_parameters():
    path = SCENARIOS / "msr_four_hops_straight_line.toml"
    scn = load_scenario(
        path,
        {
            "phase.hops.n": 7,
            "phase.hops.to_m": 8.0,
            "sensor.sigma_m": 0.3,
            "sensor.rate_hz": 1.0,
            "safety.p_fault_per_maneuver": 1e-3,
            "run.seed": 11,
        },
    )
    hops = scn.phases[1]
    assert (hops.n, hops.to_m) == (7, 8.0)
    np.testing.assert_array_equal(scn.sensor.sigma_m, [0.3] * 3)
    assert scn.sensor.rate_hz == 1.0
    assert scn.safety.p_fault_per_maneuver == 1e-3
    assert scn.run.seed == 11
    by_index = load_scenario(path, {"phase.1.n": 2})
    assert by_index.phases[1].n == 2


def test_override_creates_an_optional_table():
    scn = load_scenario(SCENARIOS / "msr_ballistic.toml", {"fault.t_s": 5000.0})
    assert scn.fault.t_s == 5000.0
    assert not scn.fault.random


def test_overrides_do_not_touch_the_input_document():
    doc = {"phase": [{"name": "a", "n": 1}]}
    out = apply_overrides(doc, {"phase.a.n": 5}, "x.toml")
    assert doc["phase"][0]["n"] == 1
    assert out["phase"][0]["n"] == 5


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"phase.nosuch.n": 3}, r"override 'phase.nosuch.n': no element 'nosuch'"),
        ({"nosuch.key": 3}, r"override 'nosuch.key': no table 'nosuch'"),
        ({"sensor.rate_hz.x": 3}, r"sensor.rate_hz is not a table"),
    ],
)
def test_bad_override_paths(overrides, match):
    with pytest.raises(ConfigError, match=match):
        scenario_from_dict(MINIMAL, "base.toml", overrides)


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        (
            {"sensor.rate_hz": -1.0},
            r"base\.toml: \[sensor\] rate_hz: expected a number > 0, got -1\.0",
        ),
        ({"sensor.rate_hz": "fast"}, r'\[sensor\] rate_hz: expected a number > 0, got "fast"'),
        (
            {"sensor.sigma_m": [0.1, 1e-4, 0.1]},
            r"\[sensor\] sigma_m: expected sigmas above 0\.001 m, got \[0\.1, 0\.0001, 0\.1\]",
        ),
        (
            {"sensor.sigma_m": [1e-2, 1e-2, 1e4]},
            r"\[sensor\] sigma_m: the smallest sigma must be above 1e-05 x their root sum",
        ),
        (
            {"sensor.sigma_m": [0.1, 0.2]},
            r"\[sensor\] sigma_m: expected a number in \(0, 1e\+08\] or a list of 3",
        ),
        ({"sensor.rate_hx": 1.0}, r"\[sensor\] rate_hx: unknown key; did you mean 'rate_hz'\?"),
        ({"sensor.frame": "ECI"}, r'\[sensor\] frame: expected one of "RIC", "LVLH", got "ECI"'),
        ({"sensor.dropouts_s": [[10.0, 5.0]]}, r"\[sensor\] dropouts_s\[0\]: expected \[t_start"),
        (
            {"sensor.outlier_probability": 0.1},
            r"\[sensor\] outlier_sigma_m: expected a number > 0 when",
        ),
        ({"run.model": "sgp4"}, r'\[run\] model: expected one of "hifi", "cw"'),
        ({"run.seed": -2}, r"\[run\] seed: expected an integer from 0 to"),
        ({"run.epoch_utc": "yesterday"}, r"\[run\] epoch_utc: expected ISO-8601 UTC"),
        ({"run.duration_s": 10.0, "run.duration_revs": 1.0}, r"\[run\]: give exactly one of"),
        ({"chief.body": "pluto"}, r"\[chief\] body: unknown central body 'pluto'"),
        # read as some other orbit before: a typo of a degree value, or a value of no turn
        ({"chief.i_deg": 720.0}, r"\[chief\] i_deg: expected a number in \[0, 180\]"),
        ({"chief.raan_deg": 1e300}, r"\[chief\] raan_deg: expected a number in \[-360, 360\]"),
        (
            {"chaser.position_m": [-1e6, 0.0, 0.0]},  # 1,000 km below a 479 km orbit
            r"\[chaser\]: the chaser starts .* m from the centre of .*, inside it",
        ),
        ({"chief.a_m": 7e6}, r"\[chief\]: give exactly one of altitude_m, a_m, mean_motion_rad_s"),
        ({"chief.e": 0.1}, r"\[chief\] e: the cw model needs a circular chief"),
        ({"chief.altitude_m": -4e6}, r"\[chief\] altitude_m: expected a number in \(0, 1e\+09\]"),
        ({"chaser.type": "halo"}, r"\[chaser\] type: expected one of"),
        (
            {"chaser.position_m": [0, "a", 0]},
            r'\[chaser\] position_m: expected a list of 3 numbers in .*, got \[0, "a", 0\]',
        ),
        (
            {"safety.hardbody_radius_m": 0.0},
            r"\[safety\] hardbody_radius_m: expected a number in \(0, 1e\+08\]",
        ),
        # the bounds of the records a scenario writes (rvops.telemetry.bounds)
        (
            {"chaser.position_m": [0.0, 1e300, 0.0]},
            r"\[chaser\] position_m: expected a list of 3 numbers in \[-1e\+08, 1e\+08\]",
        ),
        ({"chaser.velocity_mps": [1e6, 0, 0]}, r"velocity_mps: .* in \[-100000, 100000\]"),
        ({"sensor.sigma_m": 1e300}, r"\[sensor\] sigma_m: expected a number in \(0, 1e\+08\]"),
        (
            {"maneuver": [{"t_s": 5.0, "dv_ric_mps": [0.0, 1e300, 0.0]}]},
            r"\[\[maneuver\]\] #1 dv_ric_mps: .* in \[-10000, 10000\]",
        ),
        (
            {"onboard": {"initial_velocity_sigma_mps": 1e300}},
            r"\[onboard\] initial_velocity_sigma_mps: expected a number in \[1e-09, 100000\]",
        ),
        (
            {"run.duration_s": 1e300},
            r"\[run\] duration_s: expected a number in \(0, 3\.16224e\+07\]",
        ),
        ({"phase.hop.to_m": -1e300}, r"\[\[phase\]\] #2 \(hop\) to_m: expected a number in"),
        (
            {"safety.box_half_extents_m": [1.0, 1e300, 1.0]},
            r"\[safety\] box_half_extents_m: expected a number in \(0, 1e\+08\] or a list of 3",
        ),
        (
            {"safety.p_fault_per_maneuver": 2.0},
            r"\[safety\] p_fault_per_maneuver: expected a number in \[0, 1\], got 2\.0",
        ),
        ({"phase.hop.type": "teleport"}, r"\[\[phase\]\] #2 \(hop\) type: expected one of"),
        ({"phase.hop.to_m": "here"}, r"\[\[phase\]\] #2 \(hop\) to_m: expected a number"),
        ({"phase.hold.name": "hop"}, r"\[\[phase\]\] #2 \(hop\) name: duplicate phase name 'hop'"),
        (
            {"phase.hold.duration_s": 5.0},
            r"\[\[phase\]\] #1 \(hold\): give exactly one of duration_s",
        ),
        ({"onboard": {"filter": "ukf"}}, r"\[onboard\] filter: the ukf onboard filter needs"),
        ({"fault": {"t_s": 5.0, "random": True}}, r"\[fault\]: give either t_s"),
        ({"maneuver": [{"t_s": 5.0}]}, r"\[\[maneuver\]\] #1 dv_ric_mps: required key is missing"),
        ({"drag": {"rho0_kg_m3": 1e-12}}, r"\[drag\] scale_height_m: required key is missing"),
        (
            {
                "drag": {
                    "rho0_kg_m3": 1e-6,
                    "h0_m": 479e3,
                    "scale_height_m": 1e4,
                    "ballistic_coeff_chief_m2_kg": 0.01,
                    "ballistic_coeff_deputy_m2_kg": 0.01,
                }
            },
            r"\[drag\]: the drag deceleration at the chief's perigee \(479 km\) is up to 0\.0",
        ),  # fmt: skip
        ({"extra": {}}, r"base\.toml: \[extra\]: unknown table"),
    ],
)
def test_bad_values_raise_config_error_naming_file_and_key(overrides, match):
    doc = apply_overrides(MINIMAL, {}, "base.toml")
    for key, value in overrides.items():
        if "." not in key:
            doc[key] = value
            continue
        head, _, rest = key.partition(".")
        if head == "phase":
            name, _, leaf = rest.partition(".")
            next(p for p in doc["phase"] if p["name"] == name)[leaf] = value
        else:
            doc[head][rest] = value
    with pytest.raises(ConfigError, match=match):
        scenario_from_dict(doc, "base.toml")


def test_vbar_hops_needs_at_least_one_hop():
    doc = apply_overrides(MINIMAL, {}, "base.toml")
    doc["phase"].append({"name": "hops", "type": "vbar_hops", "n": 0})
    with pytest.raises(
        ConfigError, match=r"\[\[phase\]\] #3 \(hops\) n: expected an integer from 1 to"
    ):
        scenario_from_dict(doc, "base.toml")


def test_missing_required_table():
    doc = apply_overrides(MINIMAL, {}, "base.toml")
    del doc["sensor"]
    with pytest.raises(ConfigError, match=r"base\.toml: \[sensor\]: required table is missing"):
        scenario_from_dict(doc, "base.toml")


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match="scenario file not found"):
        load_scenario(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[run\nmodel = 'cw'\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: not valid TOML"):
        load_scenario(bad)


def test_ei_spiral_needs_an_ei_start():
    doc = apply_overrides(MINIMAL, {}, "base.toml")
    doc["phase"] = [
        {
            "type": "ei_spiral",
            "to_along_track_m": -1000.0,
            "to_radial_amplitude_m": 50.0,
            "to_cross_track_amplitude_m": 50.0,
            "duration_s": 1000.0,
            "n_maneuvers": 3,
        }
    ]
    with pytest.raises(ConfigError, match="ei_spiral phase needs chaser.type"):
        scenario_from_dict(doc, "base.toml")


def test_toml_datetime_epoch_and_lvlh_chaser(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(
        "[run]\nmodel='cw'\nepoch_utc=2031-05-06T07:08:09Z\n"
        "[chief]\nbody='earth'\naltitude_m=400e3\n"
        "[chaser]\nposition_m=[10.0, 0.0, -5.0]\nframe='LVLH'\n"
        "[sensor]\nrate_hz=1.0\nsigma_m=[0.1,0.2,0.3]\n"
        "[safety]\nhardbody_radius_m=1.0\n"
        "[[phase]]\ntype='hold'\nduration_s=10.0\n"
    )
    scn = load_scenario(path)
    assert scn.run.epoch_utc == "2031-05-06T07:08:09Z"
    # LVLH x = V-bar = RIC y, LVLH z = -R-bar = -RIC x
    np.testing.assert_array_equal(scn.chaser_state[:3], [5.0, 10.0, 0.0])
    assert scn.phases[0].name == "hold0"
