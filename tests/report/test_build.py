"""``rvops report``: the sidecar equals the summaries, risk order, failures, trends, the
covariance ellipses read back from the recording, and a page with no external resources."""

from __future__ import annotations

import base64
import io
import json
import os
import re
import shutil
from html.parser import HTMLParser
from urllib.parse import quote

import numpy as np
import pytest
from PIL import Image

from rvops.errors import InputError
from rvops.report.build import build_report
from rvops.report.covariance import ellipse_outline, read_scaled_covariances

RRD_FLOAT32_RTOL = 1e-5  # the recording stores half sizes and quaternions as float32
RRD_FLOAT32_ATOL = 1e-9  # m^2: float32 rounding of near-zero off-diagonal terms
SHOWN = (
    "epochs",
    "total_collision_probability",
    "total_collision_probability_formulas",
    "peak_pc",
    "peak_pc_time_s",
    "time_on_collision_trajectory_s",
    "first_warning_time_s",
    "abort_time_s",
    "captured_time_s",
    "final_state",
    "scenario",
    "model",
    "run_id",
)


@pytest.fixture(scope="module")
def report(analysed, tmp_path_factory):
    folder, _ = analysed
    out = tmp_path_factory.mktemp("report") / "night.html"
    data = build_report(folder, out)
    return folder, out, data


def test_sidecar_numbers_equal_summaries_and_risk_order(report):
    folder, out, data = report
    assert json.loads(out.with_suffix(".json").read_text()) == data
    assert [r["name"] for r in data["runs"]] == sorted(
        (r["name"] for r in data["runs"]),
        key=lambda n: (
            -json.loads((folder / f"{n}.summary.json").read_text())["total_collision_probability"]
        ),
    )
    for row in data["runs"]:
        summary = json.loads((folder / f"{row['name']}.summary.json").read_text())
        assert {k: row[k] for k in SHOWN} == {k: summary[k] for k in SHOWN}
    h = data["header"]
    assert h["passes"] == 2
    assert h["failures"] == 1
    assert h["worst_total_collision_probability"] == max(
        r["total_collision_probability"] for r in data["runs"]
    )
    assert data["date"] == "2026-12-01"  # the folder's name


def test_failures_and_trends(report):
    _, out, data = report
    assert data["failures"] == [{"file": "/in/bad.mcap", "error": "/in/bad.mcap: not an MCAP file"}]
    # Hand-computed from conftest.HISTORY: p1's later analysis (2e-6, 5e-4) replaces the earlier.
    assert data["trends"] == [
        {
            "date": "2026-11-30",
            "passes": 2,
            "worst_total_collision_probability": 2e-6,
            "worst_peak_pc": 5e-4,
        },
        {
            "date": "2026-12-01",
            "passes": 1,
            "worst_total_collision_probability": 3e-2,
            "worst_peak_pc": 0.5,
        },
    ]
    page = out.read_text()
    assert "/in/bad.mcap: not an MCAP file" in page
    assert "3 %" in page  # 3e-2 formatted as percent in the trends table
    assert "2.0×10⁻⁶" in page


class _Resources(HTMLParser):
    def __init__(self):
        super().__init__()
        self.loads, self.links = [], []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "src" in a:
            self.loads.append(a["src"])
        if tag == "link" and "href" in a:
            self.loads.append(a["href"])
        if tag == "a" and "href" in a:
            self.links.append(a["href"])


def test_page_is_self_contained(report):
    folder, out, data = report
    page = out.read_text()
    p = _Resources()
    p.feed(page)
    imgs_expected = 2 * len(data["runs"]) + 1  # two figures per run and the trends figure
    assert len(p.loads) == imgs_expected
    assert all(src.startswith("data:image/png;base64,") for src in p.loads)
    assert re.findall(r"url\(", page) == []
    assert "<script" not in page
    # Links are in-page anchors or the recordings themselves (navigation, not loads).
    # Each recording is linked twice: from the summary table and from its pass's section.
    rrd_links = [h for h in p.links if not h.startswith("#")]
    expected = sorted(_rel(out, folder, r["name"]) for r in data["runs"])
    assert sorted(rrd_links) == sorted(expected * 2)
    for r in data["runs"]:
        assert f"rvops view {folder / (r['name'] + '.rrd')}" in page


def _rel(out, folder, name):
    return quote(os.path.relpath(folder / f"{name}.rrd", out.parent))


def test_same_folder_same_bytes(report, tmp_path):
    folder, out, _ = report
    again = tmp_path / "night.html"
    build_report(folder, again)
    assert again.read_bytes() == out.read_bytes()


def test_recording_covariances_equal_the_analysis(analysed):
    folder, results = analysed
    for name, result in results.items():
        t_s, M = read_scaled_covariances(folder / f"{name}.rrd")
        k = result.config["ellipsoid_k"]
        np.testing.assert_array_equal(t_s, result.epochs.t_s)
        expected = k * result.epochs.P[:, :3, :3]
        np.testing.assert_allclose(M, expected, rtol=RRD_FLOAT32_RTOL, atol=RRD_FLOAT32_ATOL * k)


def test_ellipse_outline_lies_on_the_quadratic_form():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(4, 2, 2))
    M2 = A @ np.swapaxes(A, -1, -2) + 0.1 * np.eye(2)
    c = rng.normal(size=(4, 2))
    o = ellipse_outline(c, M2)
    d = o - c[:, None, :]
    q = np.einsum("kpi,kij,kpj->kp", d, np.linalg.inv(M2), d)
    np.testing.assert_allclose(q, 1.0, rtol=1e-9)


def test_missing_folder_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match=r"no such folder of analysed runs"):
        build_report(tmp_path / "nope", tmp_path / "r.html")


def test_viewer_screenshot_is_embedded_downscaled(analysed, tmp_path):
    folder, _ = analysed
    copy = tmp_path / "2026-12-01"
    shutil.copytree(folder, copy)
    Image.new("RGB", (1920, 1080), (200, 30, 30)).save(copy / "near.peak.png")
    data = build_report(copy, tmp_path / "r.html")
    (jpeg,) = re.findall(r'src="data:image/jpeg;base64,([^"]+)"', (tmp_path / "r.html").read_text())
    assert Image.open(io.BytesIO(base64.b64decode(jpeg))).size == (1280, 720)
    assert {r["name"]: r["screenshot"] for r in data["runs"]} == {"near": True, "far": False}


def test_the_report_command_prints_its_numbers_formatted(analysed, tmp_path, capsys):
    from rvops.cli import main as cli_main

    folder, _ = analysed
    with pytest.raises(SystemExit) as exc:
        cli_main(["report", str(folder), "-o", str(tmp_path / "r.html")])
    assert exc.value.code in (0, None)
    line = capsys.readouterr().err.strip()
    assert "None" not in line
    assert re.search(r"worst total collision probability [0-9.]+( %|×10⁻[⁰¹²³⁴⁵⁶⁷⁸⁹]+) \(", line), (
        line
    )
    assert not re.search(r"\d\.\d{5,}", line)  # no raw float


def test_a_rendered_screenshot_is_never_captioned_by_a_stale_note():
    from rvops.report.html import screenshot_caption

    r = {"peak_pc_time_s": 3725.0}
    stale = "viewer screenshots are off ([nightly].screenshots = false)"
    assert screenshot_caption(r, stale) == "Rerun viewer at the peak-Pc instant (T+1:02:05)"
    own = "Rerun viewer at the peak Pc (headless viewer)"
    assert screenshot_caption(r, own) == own


def test_every_state_has_a_badge_colour(report):
    from rvops.replay.state_style import state_color
    from rvops.safety.states import STATE_NAMES

    _, out, _ = report
    page = out.read_text()
    for name in STATE_NAMES:
        assert f".{name}{{background:{state_color(name)}}}" in page


def test_a_run_whose_name_is_not_utf8_is_a_failure_and_the_page_is_written(analysed, tmp_path):
    folder, _ = analysed
    copy = tmp_path / "2026-12-01"
    shutil.copytree(folder, copy)
    odd = os.fsdecode(b"n\xffear")
    for suffix in (".summary.json", ".epochs.parquet", ".rrd"):
        (copy / f"near{suffix}").rename(copy / f"{odd}{suffix}")
    data = build_report(copy, tmp_path / "r.html")
    assert [r["name"] for r in data["runs"]] == ["far"]
    shown = f"{copy}/n\\xffear.summary.json"
    assert {"file": shown, "error": f"{shown}: the path is not valid UTF-8 (\\x.. marks the "
            "bytes that are not); rvops writes names into its outputs, which hold text: "
            "rename it"} in data["failures"]  # fmt: skip
    assert (tmp_path / "r.html").is_file()
