"""The report renders in headless Chromium, offline.

Chromium (Debian package ``chromium``; .ci/run installs it, the tests skip without it)
takes a screenshot that must not be blank, and the page must load nothing: the rendered DOM has
only data: URIs in src/href of loading elements, and Chromium's NetLog records no request initiated by the
page (Chromium's own background services are told apart by their initiator). A deliberately broken
page is checked the same way to show the checks can fail.
"""

from __future__ import annotations

import io
import json
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from rvops.report.build import build_report
from tests._support.system import chromium_or_skip

CHROMIUM_TIMEOUT_S = 90.0  # a loaded 2-core machine starts Chromium slowly
CHROMIUM_TRIES = 3  # a hung headless start is retried (the page itself is static)
MIN_PIXEL_STD = 10.0  # grey levels (0-255): a blank or single-colour page is ~0
WINDOW = "1280,2200"
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--hide-scrollbars",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-default-apps",
    "--disable-quic",
    "--disable-dev-shm-usage",
    "--run-all-compositor-stages-before-draw",
    "--virtual-time-budget=5000",
    f"--window-size={WINDOW}",
)
LOADING_TAGS = {
    "img",
    "script",
    "link",
    "iframe",
    "source",
    "video",
    "audio",
    "embed",
    "object",
    "input",
}


@pytest.fixture(scope="module")
def chromium() -> str:
    return chromium_or_skip()


def run_chromium(chromium: str, args: list[str], out: Path, text: bool = False):
    """Run headless Chromium with its own fresh profile (two instances sharing the default
    profile hand over to each other and hang), retrying a start that hangs."""
    for attempt in range(CHROMIUM_TRIES):
        profile = out / f"profile-{len(list(out.glob('profile-*')))}"
        try:
            return subprocess.run(
                [chromium, *FLAGS, f"--user-data-dir={profile}", *args],
                check=True,
                capture_output=True,
                text=text,
                timeout=CHROMIUM_TIMEOUT_S,
            )
        except subprocess.TimeoutExpired:
            if attempt == CHROMIUM_TRIES - 1:
                raise
    raise AssertionError("unreachable")


def render(chromium: str, page: Path, out: Path) -> tuple[bytes, str, set[str]]:
    """(screenshot PNG, rendered DOM, URLs in the NetLog) of ``page``."""
    png, netlog = out / "shot.png", out / "net.json"
    url = page.resolve().as_uri()
    run_chromium(chromium, [f"--screenshot={png}", f"--log-net-log={netlog}", url], out)
    dom = run_chromium(chromium, ["--dump-dom", url], out, text=True).stdout
    log = json.loads(netlog.read_text())
    start_job = log["constants"]["logEventTypes"]["URL_REQUEST_START_JOB"]
    # Chromium's own services (clock, updates, spell-check dictionary) start requests with
    # initiator "not an origin"; anything the page loads has the page's origin as initiator.
    urls = {
        e["params"]["url"]
        for e in log["events"]
        if e["type"] == start_job
        and "url" in e.get("params", {})
        and e["params"].get("initiator") != "not an origin"
    }
    return png.read_bytes(), dom, urls


class _Loads(HTMLParser):
    def __init__(self):
        super().__init__()
        self.external: list[str] = []

    def handle_starttag(self, tag, attrs):
        for name, value in attrs:
            loads = tag in LOADING_TAGS and name in ("src", "href", "data", "poster")
            if loads and value and not value.startswith("data:"):
                self.external.append(f"<{tag} {name}={value}>")


def external_loads(dom: str, urls: set[str]) -> list[str]:
    p = _Loads()
    p.feed(dom)
    return p.external + sorted(urls)


def pixel_std(png: bytes) -> float:
    return float(np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=float).std())


def test_report_renders_offline_in_chromium(chromium, analysed, tmp_path):
    folder, _ = analysed
    page = tmp_path / "report.html"
    build_report(folder, page)
    png, dom, urls = render(chromium, page, tmp_path)
    assert png.startswith(b"\x89PNG")
    assert pixel_std(png) > MIN_PIXEL_STD
    assert "rvops nightly report" in dom
    assert dom.count("data:image/png;base64,") == 5  # 2 runs x 2 figures + trends
    assert external_loads(dom, urls) == []


def test_checks_catch_a_page_with_external_resources(chromium, tmp_path):
    page = tmp_path / "bad.html"
    page.write_text(
        '<html><body><h1>broken</h1><img src="missing.png">'
        '<link rel="stylesheet" href="https://example.invalid/a.css"></body></html>'
    )
    _, dom, urls = render(chromium, page, tmp_path)
    found = external_loads(dom, urls)
    assert "<img src=missing.png>" in found
    assert any("example.invalid" in f for f in found)
