"""Analysis config TOML: defaults, tables, and one-line ConfigErrors naming file and key."""

from __future__ import annotations

import pytest

from rvops.errors import ConfigError
from rvops.estimation.base import DEFAULT_VELOCITY_SIGMA_MPS
from rvops.estimation.integrity import IntegrityConfig
from rvops.estimation.recovery import RecoveryConfig
from rvops.replay.config import AnalysisConfig, load_config
from rvops.replay.stages import integrity_config, recovery_config
from rvops.safety.corridor import DEFAULT_CAPTURE_SIGMA
from rvops.telemetry.ros2 import DEFAULT_MANEUVER_SIGMAS
from tests._support import passes
from tests._support.cli import run_cli_clean


def write(tmp_path, text: str):
    p = tmp_path / "cfg.toml"
    p.write_text(text)
    return p


def test_no_file_gives_defaults():
    assert load_config(None) == AnalysisConfig()


def test_tables_set_their_keys(tmp_path):
    cfg = load_config(
        write(
            tmp_path,
            """
[prediction]
horizon_revs = 8
grid_points = 500
[monitor]
warning_threshold = 1e-6
consecutive_warnings = 5
[risk]
p_fault_per_observation = 2e-5
p_fault_per_maneuver = 2e-4
[target]
hardbody_radius_m = 1.5
box_half_extents_m = [1, 2, 3]
[ros2]
topic = "/chaser/relpos"
point_sigma_m = 0.1
[run]
central_body = "mars"
""",
        )
    )
    assert cfg.horizon_revs == 8.0
    assert cfg.grid_points == 500
    assert cfg.warning_threshold == 1e-6
    assert cfg.consecutive_warnings == 5
    assert cfg.p_fault_per_observation == 2e-5
    assert cfg.p_fault_per_maneuver == 2e-4
    assert cfg.hardbody_radius_m == 1.5
    assert cfg.box_half_extents_m == (1.0, 2.0, 3.0)
    assert cfg.topic == "/chaser/relpos"
    assert cfg.point_sigma_m == (0.1, 0.1, 0.1)
    assert cfg.run == {"central_body": "mars"}


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (
            "[prediction]\nhorizon_rev = 1",
            r"cfg.toml: \[prediction\] horizon_rev: unknown key; did you mean 'horizon_revs'\?",
        ),
        ("[nonsense]\nx = 1", r"cfg.toml: \[nonsense\]: unknown table"),
        (
            "[prediction]\ngrid_points = 1.5",
            r"\[prediction\] grid_points: expected an integer from 2 to 100000, got 1\.5",
        ),
        (
            "[monitor]\nwarning_threshold = 2.0",
            r"\[monitor\] warning_threshold: expected a number in \(0, 1\], got 2\.0",
        ),
        (
            "[risk]\np_fault_per_observation = -1e-3",
            r"\[risk\] p_fault_per_observation: expected a number in \[0, 1\]",
        ),
        (
            "[target]\nhardbody_radius_m = 0",
            r"\[target\] hardbody_radius_m: expected a number in \(0, 1e\+08\], got 0",
        ),
        # physical bounds (rvops.telemetry.bounds): past them the arithmetic overflows
        (
            "[target]\nhardbody_radius_m = 1e300",
            r"\[target\] hardbody_radius_m: expected a number in \(0, 1e\+08\], got 1e\+300",
        ),
        (
            "[target]\nbox_half_extents_m = [1, 1e9, 1]",
            r"\[target\] box_half_extents_m: expected a list of 3 numbers in \(0, 1e\+08\]",
        ),
        (
            "[filter]\nunmodelled_accel_mps2 = [0, 0, 1e300]",
            r"\[filter\] unmodelled_accel_mps2: expected a number in \[0, 1000\] or a list",
        ),
        ("[filter]\nq_m2_s3 = 1e300", r"\[filter\] q_m2_s3: expected a number in \[0, 1e\+06\]"),
        (
            "[filter]\ninitial_velocity_sigma_mps = 1e300",
            r"initial_velocity_sigma_mps: expected a number in \[1e-09, 100000\], got 1e\+300",
        ),
        (
            "[filter]\ninitial_velocity_sigma_mps = 1e-300",
            r"initial_velocity_sigma_mps: expected a number in \[1e-09, 100000\], got 1e-300",
        ),
        ("[monitor]\nellipsoid_k = 1e300", r"ellipsoid_k: expected a number in \(0, 10000\]"),
        ("[ros2]\nmaneuver_magnitude_sigma_frac = 2", r"expected a number in \[0, 1\], got 2"),
        ("[ros2]\nmaneuver_pointing_sigma_rad = 4", r"expected a number in \[0, 3\.14159\]"),
        (
            "[ros2]\npoint_sigma_m = 1e9",
            r"\[ros2\] point_sigma_m: expected a number in \(0\.001, 1e\+08\]",
        ),
        (
            "[ros2]\npoint_sigma_m = 1e-4",
            r"\[ros2\] point_sigma_m: expected a number in \(0\.001, 1e\+08\]",
        ),
        (
            "[target]\nbox_half_extents_m = [1, 2]",
            r"\[target\] box_half_extents_m: expected a list of 3 numbers",
        ),
        ('[ros2]\nframe = "ECI"', r'\[ros2\] frame: expected one of "RIC", "LVLH", got "ECI"'),
        ("[prediction\n", r"cfg.toml: not valid TOML"),
        (
            '[navigation]\ndetect_maneuvers = "yes"',
            r'\[navigation\] detect_maneuvers: expected one of "auto", "on", "off", got "yes"',
        ),
        (
            "[navigation]\nnis_window_fixes = 0",
            r"\[navigation\] nis_window_fixes: expected an integer from 1 to 10000, got 0",
        ),
        (
            "[navigation]\nmax_rejected_fraction = 1.5",
            r"\[navigation\] max_rejected_fraction: expected a number in \[0, 1\]",
        ),
        (
            "[capture_corridor]\nlength_m = -1\nspeed = 2",
            r"cfg.toml: \[capture_corridor\]: speed: unknown key; length_m: expected a number in \(0, 1e\+08\]",
        ),
        ("[capture_corridor]\nstart_s = 0", r"\[capture_corridor\]: length_m: required"),
        (
            "[capture_corridor]\nplanned_arc = [[0, 0, 50, 0, 0], [10, 0, 49, 0]]",
            r"\[capture_corridor\]: planned_arc: row 1: expected 5 finite numbers",
        ),
        (
            "[capture_corridor]\nplanned_arc = [[0, 0, 50, 0, 0], [10, 0, 49, 0, 1]]\nlength_m = 5",
            r"\[capture_corridor\]: length_m: not with planned_arc \(a tube\)",
        ),
        (
            "[monitor]\ncapture_sigma = -1",
            r"\[monitor\] capture_sigma: expected a number in \[0, 10\]",
        ),
        # at 1e9 every corridor epoch was CAPTURED: the counted sequence ended at its entrance
        (
            "[monitor]\ncapture_sigma = 1e9",
            r"\[monitor\] capture_sigma: expected a number in \[0, 10\]",
        ),
        (
            '[filter]\nmodel_compensation = "colored"',
            r'\[filter\] model_compensation: expected one of "white", "gauss_markov", got "colored"',
        ),
        (
            '[filter]\nmodel_compensation = "gauss_markov"\nq_m2_s3 = 1e-12',
            r"model_compensation: 'gauss_markov' .* cannot be used with a fixed q_m2_s3",
        ),
        (
            '[filter]\ntime_update = "sideways"',
            r'\[filter\] time_update: expected one of "model", "world", got "sideways"',
        ),
        (
            '[filter]\ntime_update = "world"\nmodel_compensation = "gauss_markov"',
            r"model_compensation: 'gauss_markov' cannot be combined with time_update = 'world'",
        ),
    ],
)
def test_bad_config_is_one_line_config_error(tmp_path, text, match):
    with pytest.raises(ConfigError, match=match) as info:
        load_config(write(tmp_path, text))
    assert "\n" not in str(info.value).strip()


def test_navigation_and_corridor_tables_set_their_keys(tmp_path):
    cfg = load_config(
        write(
            tmp_path,
            """
[navigation]
nis_window_fixes = 10
reacquire_after_rejections = 4
detect_maneuvers = "on"
[capture_corridor]
start_s = 100.0
length_m = 12.5
axis_ric = [0, -1, 0]
[monitor]
capture_sigma = 2.0
""",
        )
    )
    assert (cfg.nis_window_fixes, cfg.reacquire_after_rejections) == (10, 4)
    assert cfg.detect_maneuvers == "on"
    assert cfg.capture_corridor == {
        "start_s": 100.0,
        "length_m": 12.5,
        "axis_ric": [0.0, -1.0, 0.0],
    }
    assert cfg.capture_sigma == 2.0
    assert cfg.as_dict()["capture_corridor"]["length_m"] == 12.5


def test_a_planned_arc_corridor_in_the_config(tmp_path):
    text = "[capture_corridor]\nplanned_arc = [[0, 0, 50, 0, 0], [100, 0, 0, 0, 2]]\nend_s = 120\n"
    cfg = load_config(write(tmp_path, text))
    assert cfg.capture_corridor == {
        "planned_arc": [[0.0, 0.0, 50.0, 0.0, 0.0], [100.0, 0.0, 0.0, 0.0, 2.0]],
        "end_s": 120,
    }


def test_missing_config_file(tmp_path):
    with pytest.raises(ConfigError, match=r"nope.toml: analysis config file not found"):
        load_config(tmp_path / "nope.toml")


def test_the_analysis_defaults_are_the_library_defaults():
    cfg = AnalysisConfig()
    assert integrity_config(cfg) == IntegrityConfig()
    assert recovery_config(cfg, detect=False) == RecoveryConfig()
    assert cfg.initial_velocity_sigma_mps == DEFAULT_VELOCITY_SIGMA_MPS
    assert cfg.capture_sigma == DEFAULT_CAPTURE_SIGMA
    assert (
        cfg.maneuver_magnitude_sigma_frac,
        cfg.maneuver_pointing_sigma_rad,
    ) == DEFAULT_MANEUVER_SIGMAS


def test_model_compensation_round_trips_and_reaches_the_filter(tmp_path):
    from rvops.bodies import MARS, ChiefOrbit
    from rvops.estimation.process_noise import MODEL_COMPENSATIONS
    from rvops.replay.config import MODEL_COMPENSATIONS as CONFIG_CHOICES
    from rvops.replay.stages import make_filter

    assert CONFIG_CHOICES == MODEL_COMPENSATIONS
    assert AnalysisConfig().model_compensation == "white"
    cfg = load_config(write(tmp_path, '[filter]\nmodel_compensation = "gauss_markov"'))
    assert cfg.model_compensation == "gauss_markov"
    assert AnalysisConfig(**cfg.as_dict()) == cfg
    chief = ChiefOrbit.circular(MARS, 479e3)
    assert make_filter("simplified", chief, cfg).gauss_markov is not None
    assert make_filter("hifi", chief, cfg).gauss_markov is not None
    assert make_filter("hifi", chief, AnalysisConfig()).gauss_markov is None


def test_time_update_round_trips_and_reaches_the_filter(tmp_path):
    from rvops.bodies import MARS, ChiefOrbit
    from rvops.estimation.acceleration_budget import CW
    from rvops.estimation.navigation import TIME_UPDATES
    from rvops.replay.config import TIME_UPDATES as CONFIG_CHOICES
    from rvops.replay.stages import make_filter

    assert CONFIG_CHOICES == TIME_UPDATES
    cfg = load_config(write(tmp_path, '[filter]\ntime_update = "world"'))
    assert cfg.time_update == "world"
    assert AnalysisConfig(**cfg.as_dict()) == cfg
    chief = ChiefOrbit.circular(MARS, 479e3)
    for model in ("simplified", "hifi"):
        f = make_filter(model, chief, cfg, CW)
        assert f.world is not None
        assert f.world.world == CW
        assert make_filter(model, chief, AnalysisConfig(time_update="model"), CW).world is None


# Every physical bound of the config at its limit, a few keys at a time (the limits are far
# from real values, and together they would only test the first one that bites).
AT_THE_BOUNDS = [
    "[target]\nhardbody_radius_m = 1e8\nbox_half_extents_m = [1e8, 1e8, 1e8]\n"
    "[monitor]\nellipsoid_k = 1e4",
    "[filter]\nq_m2_s3 = 1e6\ninitial_velocity_sigma_mps = 1e5",
    "[filter]\nunmodelled_accel_mps2 = 1e3\ninitial_velocity_sigma_mps = 1e-9",
    '[filter]\nunmodelled_accel_mps2 = [1e3, 0, 1e3]\ntime_update = "world"',
]


@pytest.mark.parametrize("text", AT_THE_BOUNDS)
def test_a_config_at_its_physical_bounds_analyses_without_overflow(tmp_path, text):
    """Within the bounds the arithmetic stays finite: no numpy warning, at most a one-line
    error; past them (the ConfigErrors above) 1e300 overflowed into warnings and tracebacks."""
    mcap = passes.write_pass(tmp_path / "p.mcap", n=30)
    cfg = write(tmp_path, passes.FAST_CONFIG + text)
    run = run_cli_clean(["analyze", mcap, "-q", "--config", cfg])
    assert run.code in (0, 1), run.err
    assert all(line.startswith("rvops: ") for line in run.err_lines), run.err
    if run.code:
        assert len(run.err_lines) == 1, run.err
