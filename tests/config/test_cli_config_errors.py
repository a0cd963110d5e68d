"""Bad configuration files through the real CLI (simulate, plan, trade, nightly, analyze
--config): exit 2, exactly one line on stderr naming the file and the key, no traceback, no
output written. One case per kind of bad input; the files start from valid ones."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from tests._support.cli import run_cli

REPO = Path(__file__).resolve().parents[2]
SCENARIO = REPO / "pipelines" / "scenarios" / "safety_circle_hold.toml"
PLAN = REPO / "pipelines" / "plans" / "breger_table1.toml"
TRADE = """[trade]
base = "S.toml"
seeds = 1
[sweep]
"sensor.sigma_m" = [0.1]
[analysis]
grid_points = 50
"""
NIGHTLY = """[nightly]
incoming = "in"
output = "out"
glob = "*.mcap"
workers = 1
"""
ANALYSIS = "[prediction]\ngrid_points = 100\n"


def _files(folder: Path) -> dict[str, Path]:
    """Valid inputs of each command in ``folder`` (the trade's base scenario beside it)."""
    shutil.copy(SCENARIO, folder / "S.toml")
    shutil.copy(PLAN, folder / "P.toml")
    (folder / "T.toml").write_text(TRADE)
    (folder / "N.toml").write_text(NIGHTLY)
    (folder / "in").mkdir()
    (folder / "C.toml").write_text(ANALYSIS)
    return {k: folder / f"{k}.toml" for k in "SPTNC"}


def _args(kind: str, path: Path, out: Path) -> list[str]:
    return {
        "S": ["simulate", str(path), "-o", str(out / "run.mcap"), "-q"],
        "P": ["plan", str(path), "-o", str(out / "plan.json"), "-q"],
        "T": ["trade", str(path), "-o", str(out / "trade.parquet"), "-q"],
        "N": ["nightly", str(path), "-q"],
        "C": ["analyze", str(out / "run.mcap"), "--config", str(path), "-q"],
    }[kind]


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, f"{old!r} not in {path.name}"
    path.write_text(text.replace(old, new, 1))


def _append(path: Path, text: str) -> None:
    path.write_text(path.read_text() + text)


# kind, how to break the file (None: use the path as given), the words the line must hold
CASES = {
    # the file itself, for every command
    **{f"{k}-invalid-utf8": (k, "utf8", "file is not UTF-8 text (byte 0xff") for k in "SPTNC"},
    **{f"{k}-directory": (k, "dir", "is a directory; the ") for k in "SPTNC"},
    **{f"{k}-missing": (k, "missing", "file not found") for k in "SPTNC"},
    **{f"{k}-not-toml": (k, "syntax", "not valid TOML") for k in "SPTNC"},
    # simulate
    "S-wrong-type": ("S", ("rate_hz = 0.1", 'rate_hz = "fast"'), '[sensor] rate_hz: expected a number > 0, got "fast"'),
    "S-unknown-key": ("S", ("rate_hz = 0.1", "rate_hz = 0.1\noutlier_probabilty = 0.1"), "[sensor] outlier_probabilty: unknown key; did you mean 'outlier_probability'?"),
    "S-typo-in-required-key": ("S", ("rate_hz = 0.1", "rate_hx = 0.1"), "[sensor] rate_hz: required key is missing; the file has 'rate_hx' (a typo?)"),
    "S-unknown-table": ("S", ("[run]", "[runn]"), "[runn]: unknown table; did you mean 'run'?"),
    "S-typo-in-required-table": ("S", ("[sensor]", "[sensr]"), "[sensor]: required table is missing; the file has 'sensr' (a typo?)"),
    "S-chief-inside-planet": ("S", ("mean_motion_rad_s = 0.001", "a_m = 1"), "[chief] a_m: perigee a (1 - e) = 1 m is not above the surface of earth"),
    "S-unknown-body": ("S", ('body = "earth"', 'body = "venus"'), "[chief] body: unknown central body 'venus'; known bodies: earth, mars"),
    "S-hyperbolic-chief": ("S", ("i_deg = 0.0", "i_deg = 0.0\ne = 1.5"), "[chief] e: expected a number in [0, 0.99], got 1.5"),
    "S-measurements-limit": ("S", ("rate_hz = 0.1", "rate_hz = 1e4"), "[sensor] rate_hz: 10000 Hz over a 12566.4 s run is 1.26e+08 measurements, more than the limit of 2000000"),
    # physical bounds (rvops.bodies, rvops.telemetry.bounds): past them the arithmetic overflowed
    "S-chief-beyond-the-moon": ("S", ("mean_motion_rad_s = 0.001", "mean_motion_rad_s = 1e-300"), "[chief] mean_motion_rad_s: expected a number >= 6.31348e-07, got 1e-300"),
    "S-chief-altitude-overflow": ("S", ("mean_motion_rad_s = 0.001", "altitude_m = 1e300"), "[chief] altitude_m: expected a number in (0, 1e+09], got 1e+300"),
    "S-safety-circle-overflow": ("S", ("radius_m = 20.0", "radius_m = 1e300"), "[chaser] radius_m: expected a number in (0, 1e+08], got 1e+300"),
    "S-hops-limit": ("S", ('type = "hold"\nduration_revs = 2.0', 'type = "vbar_hops"\nn = 1e9'), "[[phase]] #1 (hold) n: expected an integer from 1 to 10000, got 1000000000.0"),
    # plan
    "P-steps-per-orbit-0": ("P", ("steps_per_orbit = 20", "steps_per_orbit = 0"), "[plan] steps_per_orbit: expected an integer from 1 to 1000, got 0"),
    "P-wrong-type": ("P", ("mass_kg = 45.0", 'mass_kg = "heavy"'), '[plan] mass_kg: expected a number > 0, got "heavy"'),
    "P-unknown-key": ("P", ("mass_kg = 45.0", "mass_kg = 45.0\nmas_kg = 1.0"), "[plan] mas_kg: unknown key; did you mean 'mass_kg'?"),
    "P-unknown-table": ("P", ("[robust]", "[robustness]"), "[robustness]: unknown table; did you mean 'robust'?"),
    "P-steps-limit": ("P", ("steps = 20 ", "steps = 100000 "), "[plan] steps: expected an integer from 1 to 1000, got 100000"),
    # trade
    "T-wrong-type": ("T", ("seeds = 1", 'seeds = "many"'), '[trade] seeds: expected an integer from 1 to 1000000, got "many"'),
    "T-unknown-key": ("T", ("seeds = 1", "seeds = 1\nsedes = 2"), "[trade] sedes: unknown key; did you mean 'seeds'?"),
    "T-unknown-table": ("T", ("[sweep]", "[sweeps]"), "[sweeps]: unknown table; did you mean 'sweep'?"),
    "T-seeds-limit": ("T", ("seeds = 1", "seeds = 1e9"), "[trade] seeds: expected an integer from 1 to 1000000, got 1000000000.0"),
    "T-grid-limit": ("T", ("grid_points = 50", "grid_points = 1e8"), "[analysis] grid_points: expected an integer from 2 to 100000, got 100000000.0"),
    "T-range-limit": ("T", ('[0.1]', "{start = 0.1, stop = 1.0, num = 100000000}"), '[sweep] "sensor.sigma_m": range num: expected an integer from 2 to 1000000'),
    "T-bad-swept-value": ("T", ('[0.1]', "[-0.1]"), '[sweep] "sensor.sigma_m" = -0.1: S.toml: [sensor] sigma_m: expected a number in (0, 1e+08] or a list of 3 numbers in (0, 1e+08], got -0.1'),
    # nightly
    "N-empty-glob": ("N", ('glob = "*.mcap"', 'glob = ""'), '[nightly] glob: expected a non-empty string, got ""'),
    "N-absolute-glob": ("N", ('glob = "*.mcap"', 'glob = "/srv/*.mcap"'), '[nightly] glob: expected a pattern inside the incoming folder (relative, no ..), got "/srv/*.mcap"'),
    "N-escaping-glob": ("N", ('glob = "*.mcap"', 'glob = "../*.mcap"'), '[nightly] glob: expected a pattern inside the incoming folder'),
    "N-wrong-type": ("N", ("workers = 1", 'workers = "all"'), '[nightly] workers: expected an integer from 0 to 1024, got "all"'),
    "N-unknown-key": ("N", ("workers = 1", "workres = 1"), "[nightly] workres: unknown key; did you mean 'workers'?"),
    "N-unknown-table": ("N", ("[nightly]", "[nigthly]"), "[nigthly]: unknown table; did you mean 'nightly'?"),
    "N-inline-analysis-limit": ("N", ("workers = 1", "workers = 1\n[analysis.prediction]\nhorizon_mc_samples = 1e12"), "[analysis.prediction] horizon_mc_samples: expected an integer from 0 to 1000000, got 1000000000000.0"),
    # analyze --config
    "C-grid-limit": ("C", ("grid_points = 100", "grid_points = 1e8"), "[prediction] grid_points: expected an integer from 2 to 100000, got 100000000.0"),
    "C-mc-samples-limit": ("C", ("grid_points = 100", "horizon_mc_samples = 1e12"), "[prediction] horizon_mc_samples: expected an integer from 0 to 1000000, got 1000000000000.0"),
    "C-wrong-type": ("C", ("grid_points = 100", 'grid_points = "abc"'), '[prediction] grid_points: expected an integer from 2 to 100000, got "abc"'),
    "C-unknown-key": ("C", ("grid_points = 100", "grid_pionts = 100"), "[prediction] grid_pionts: unknown key; did you mean 'grid_points'?"),
    "C-hardbody-overflow": ("C", ("grid_points = 100", "grid_points = 100\n[target]\nhardbody_radius_m = 1e300"), "[target] hardbody_radius_m: expected a number in (0, 1e+08], got 1e+300"),
    "C-accel-overflow": ("C", ("grid_points = 100", "grid_points = 100\n[filter]\nunmodelled_accel_mps2 = 1e300"), "[filter] unmodelled_accel_mps2: expected a number in [0, 1000] or a list of 3 numbers in [0, 1000], got 1e+300"),
    "C-unknown-table": ("C", ("[prediction]", "[predictions]"), "[predictions]: unknown table; did you mean 'prediction'?"),
}  # fmt: skip


@pytest.mark.parametrize("case", list(CASES), ids=list(CASES))
def test_bad_config_file_is_one_line_exit_2_and_writes_nothing(tmp_path, case):
    kind, breakage, words = CASES[case]
    path = _files(tmp_path)[kind]
    out = tmp_path / "out"
    out.mkdir()
    if breakage == "utf8":
        path.write_bytes(path.read_bytes() + b"\n# \xff\n")
    elif breakage == "dir":
        path.unlink()
        path.mkdir()
    elif breakage == "missing":
        path.unlink()
    elif breakage == "syntax":
        _append(path, "\n[unclosed\n")
    else:
        _edit(path, *breakage)
    run = run_cli(_args(kind, path, out))
    code, stdout, stderr = run.code, run.out, run.err
    lines = stderr.splitlines()
    assert code == 2, stderr
    assert len(lines) == 1, stderr
    assert lines[0].startswith(f"rvops: error: {path}: "), lines[0]
    assert words in lines[0], lines[0]
    assert "Traceback" not in stderr
    assert stdout == ""
    assert list(out.iterdir()) == [], "output written"
