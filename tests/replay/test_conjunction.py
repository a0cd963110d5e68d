"""``rvops conjunction CASE.cdm`` on NASA CARA's Alfano (2009) CDMs against CARA's values.

Inputs: tests/data/alfano_2009/AlfanoTestCase01..11.cdm (nasa/CARA_Analysis_Tools a80d016,
``DataFiles/SampleCDMs``), read through ccsds-ndm-py; windows TCA +- final_time_s from
``cases.json`` (CARA's Alfano supplementary data). References:
``A09TestCases_01_12_Distributed.csv`` (``Pc3D_Hall_Utils/Output_AlfanoTestCases_Pc3D``):
CARA_Pc2D (``Pc2D_Foster``), CARA_Pc3D (``Pc3D_Hall``) and CARA_PcMC (1e8 trials).
"""

import csv
import json
import re
from pathlib import Path

import pytest

from rvops.cli import main as cli_main
from rvops.replay.conjunction import assess_cdm, table

DATA = Path(__file__).resolve().parents[1] / "data" / "alfano_2009"
VS_CARA_2D = 5e-4  # Foster's integral: CARA's and ours agree to ~1e-5 (2.2e-4 on case 8)
VS_CARA_3D = 5e-3
MC_SAMPLES = 3000
N_SE = 4.0


def _refs():
    with open(DATA / "A09TestCases_01_12_Distributed.csv", newline="") as f:
        rows = {int(r["Case"]): r for r in csv.DictReader(f)}
    windows = {
        c["case"]: c["final_time_s"] for c in json.loads((DATA / "cases.json").read_text())["cases"]
    }
    return rows, windows


@pytest.mark.slow
@pytest.mark.parametrize("number", range(1, 12))
def test_alfano_cdm_against_cara(number):
    rows, windows = _refs()
    ref = rows[number]
    cdm = DATA / f"AlfanoTestCase{number:02d}.cdm"
    a = assess_cdm(cdm, window_s=windows[number], mc_samples=MC_SAMPLES, seed=number).assessment
    assert a.pc_2d == pytest.approx(float(ref["CARA_Pc2D"]), rel=VS_CARA_2D)
    assert a.nc_entries == pytest.approx(float(ref["CARA_Pc3D"]), rel=VS_CARA_3D)
    mc_cara = float(ref["CARA_PcMC"])
    se = (mc_cara * (1 - mc_cara) / MC_SAMPLES) ** 0.5  # binomial error at the reference value
    assert abs(float(a.mc.p_entered[0]) - mc_cara) <= N_SE * se
    assert a.recommended_pc == pytest.approx(mc_cara, rel=0.03)  # what it trusts is right
    # wherever the 2D Pc is more than 5 % off CARA's Monte Carlo, a usage violation says so
    if abs(a.pc_2d / mc_cara - 1) > 0.05:
        assert a.usage_2d.violations
        assert a.recommended != "2d"
    assert a.pc_instant_max <= a.nc_entries + a.pc_inside_start + 1e-9


def test_fast_conjunction_trusts_the_2d_pc_and_slow_one_does_not():
    _, windows = _refs()
    fast = assess_cdm(DATA / "AlfanoTestCase03.cdm", window_s=windows[3], mc_samples=0).assessment
    slow = assess_cdm(DATA / "AlfanoTestCase02.cdm", window_s=windows[2], mc_samples=0).assessment
    assert fast.usage_2d.violations == ()
    assert fast.recommended == "2d"
    assert {"Extended", "Offset"} <= set(slow.usage_2d.violations)
    assert slow.recommended == "horizon_nc"
    text = table(assess_cdm(DATA / "AlfanoTestCase02.cdm", window_s=windows[2], mc_samples=0))
    assert "2D Pc not trusted" in text
    assert "trust: horizon_nc" in text


def _cli(args, capsys):
    code = 0
    try:
        cli_main(args)
    except SystemExit as exc:
        code = exc.code or 0
    out = capsys.readouterr()
    return code, out.out, out.err


def test_cli_json(capsys):
    code, out, _ = _cli(
        ["conjunction", str(DATA / "AlfanoTestCase05.cdm"), "--window-s", "1419",
         "--mc-samples", "500", "--json"], capsys,
    )  # fmt: skip
    assert code == 0
    doc = json.loads(out)
    assert doc["hardbody_radius_m"] == 10.0
    assert doc["recommended"] in ("2d", "horizon_nc", "monte_carlo")
    assert doc["usage_2d"]["violations"] == []


@pytest.mark.parametrize(
    "extra, code_expected, text",
    [
        ((), 1, "no such file"),
        (("--window-s", "-5"), 2, "--window-s must be > 0"),
        (("--mc-samples", "-1"), 2, "--mc-samples must be >= 0"),
    ],
)
def test_cli_errors_are_one_line(tmp_path, capsys, extra, code_expected, text):
    path = tmp_path / "missing.cdm" if code_expected == 1 else DATA / "AlfanoTestCase05.cdm"
    code, _, err = _cli(["conjunction", str(path), *extra], capsys)
    assert code == code_expected
    assert text in err
    assert len(err.strip().splitlines()) == 1


def test_cdm_without_hbr_needs_the_option(tmp_path, capsys):
    text = (DATA / "AlfanoTestCase05.cdm").read_text().replace("COMMENT HBR", "COMMENT XBR")
    cdm = tmp_path / "no_hbr.cdm"
    cdm.write_text(text)
    code, _, err = _cli(["conjunction", str(cdm), "--mc-samples", "0"], capsys)
    assert code == 2
    assert "give --hbr-m" in err
    code, out, _ = _cli(["conjunction", str(cdm), "--mc-samples", "0", "--hbr-m", "10"], capsys)
    assert code == 0
    assert "HBR 10 m" in out


def test_a_nan_in_a_mandatory_field_is_still_refused(tmp_path, capsys):
    lines = (DATA / "AlfanoTestCase05.cdm").read_text().splitlines()
    bad = [line if not line.startswith("X ") else "X = NaN [km]" for line in lines]
    cdm = tmp_path / "bad.cdm"
    cdm.write_text("\n".join(bad))
    code, _, err = _cli(["conjunction", str(cdm)], capsys)
    assert code == 1
    assert "not a valid CCSDS message" in err


def _with(key: str, value: str) -> str:
    """Case 5's CDM with the first line of ``key`` set to ``value`` (OBJECT1's, for a
    per-object key)."""
    lines = (DATA / "AlfanoTestCase05.cdm").read_text().splitlines()
    i = next(k for k, line in enumerate(lines) if line.split("=")[0].strip() == key)
    lines[i] = f"{key} = {value}"
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize(
    "key, value, code_expected, text",
    [
        # pc_sphere refused them with a line naming neither file nor object, or numpy's
        # eigensolver failed to converge (a traceback)
        ("CN_T", "1e4 [m**2]", 1, "OBJECT1: RTN covariance is not positive semi-definite"),
        ("CN_N", "1e400 [m**2]", 1, "OBJECT1: RTN covariance[2][2] = inf is a sigma beyond"),
        ("CTDOT_TDOT", "1e300 [m**2/s**2]", 1, "OBJECT1: RTN covariance[4][4] = 1e+300"),
        ("X", "1e300 [km]", 1, "OBJECT1: state position has a component of 1e+303 m"),
        ("COMMENT HBR", "-15.0", 2, "HBR must be in (0, 1e+08] m, got -15.0"),
    ],
)
def test_a_cdm_without_a_usable_object_is_one_line_naming_file_and_object(
    tmp_path, capsys, key, value, code_expected, text
):
    cdm = tmp_path / "bad.cdm"
    cdm.write_text(_with(key, value))
    code, _, err = _cli(["conjunction", str(cdm), "--mc-samples", "0"], capsys)
    assert code == code_expected, err
    assert err.startswith(f"rvops: error: {cdm}"), err
    assert text in err
    assert len(err.strip().splitlines()) == 1, err


def _covariances_scaled(factor: float) -> str:
    """Case 5's CDM with both objects' state covariances (CR_R ... CNDOT_NDOT) times
    ``factor``."""
    lines = (DATA / "AlfanoTestCase05.cdm").read_text().splitlines()
    for k, line in enumerate(lines):
        key, _, rest = line.partition("=")
        name = key.strip()
        if re.fullmatch(r"C[RTN](DOT)?_[RTN](DOT)?", name):
            value, *unit = rest.split()
            lines[k] = f"{key}= {float(value) * factor!r} {' '.join(unit)}"
    return "\n".join(lines) + "\n"


def test_an_nc_whose_own_error_estimate_is_large_is_not_trusted_alone(tmp_path, capsys):
    # Covariances of micrometres (both scaled by 1e-12), the miss 2.45 m inside a 10 m radius:
    # a certain collision. Hall's Nc comes out 0.965 with an error estimate as large (the
    # sphere rules clip the covariance at 1e-4 R): it was trusted as 0.965 without a word.
    cdm = tmp_path / "thin.cdm"
    cdm.write_text(_covariances_scaled(1e-12))
    a = assess_cdm(cdm, mc_samples=0).assessment
    assert a.nc_entries_err > 0.1 * a.nc_entries
    assert a.recommended == "horizon_nc"
    assert any(r.startswith("horizon Nc uncertain: its error estimate is") for r in a.reasons)
    assert "(error estimate)" in table(assess_cdm(cdm, mc_samples=0))
    with_mc = assess_cdm(cdm, mc_samples=500, seed=1).assessment
    assert with_mc.recommended == "monte_carlo"
    assert with_mc.recommended_pc == 1.0
    assert "Monte Carlo preferred: the horizon Nc's error estimate is" in " ".join(with_mc.reasons)
    # a well-resolved case keeps its Nc trusted
    ok = assess_cdm(DATA / "AlfanoTestCase02.cdm", mc_samples=0).assessment
    assert ok.nc_entries_err < 0.01 * ok.nc_entries
    assert not any("uncertain" in r for r in ok.reasons)
