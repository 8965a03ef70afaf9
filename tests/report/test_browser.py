"""report.html read in a real browser: Debian's headless Chromium, driven by selenium and chromium-driver.

Every figure must decode (``naturalWidth > 0``) and show at its own width or the report's column's
(what the figure tests' legibility check assumes), the page must fit a laptop's width and log no
console errors. Without Chromium the test skips and says how to install it; ``.ci/run`` installs it
and sets ``MTBENCH_REQUIRE_BROWSER=1``, under which a missing browser fails the test instead.
"""

import base64
import os
import shutil
import struct
from pathlib import Path

import pytest

from mtbench.report import make_report
from mtbench.report.figures import REPORT_WIDTH_PX
from tests.report.test_figures import EVERY_FIGURE, write_runs_with_every_figure

LAPTOP_WIDTH_PX = 1280
INSTALL = "apt-get install chromium chromium-driver (Debian's packages, as .ci/run does)"


def _missing(reason: str) -> None:
    if os.environ.get("MTBENCH_REQUIRE_BROWSER"):
        pytest.fail(f"{reason}; MTBENCH_REQUIRE_BROWSER is set, so the browser test must run")
    pytest.skip(reason)


def open_chromium():
    """Headless Chromium at a laptop's width, keeping its console log; skips (or fails, see above) without it."""
    chromium, chromedriver = shutil.which("chromium"), shutil.which("chromedriver")
    if chromium is None or chromedriver is None:
        _missing(f"Chromium or chromedriver is not on PATH: {INSTALL}")
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        _missing("selenium is not installed: pip install -e '.[dev]'")
    options = webdriver.ChromeOptions()
    options.binary_location = chromium  # with the driver's path, selenium looks nothing up online
    # No sandbox: CI runs as root, where Chromium refuses it; the pages are our own local files.
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                f"--window-size={LAPTOP_WIDTH_PX},900", "--hide-scrollbars"):
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(options=options, service=Service(chromedriver))


@pytest.fixture
def browser():
    driver = open_chromium()
    yield driver
    driver.quit()


def screenshot(browser, png: Path) -> None:
    """The open page, whole: the window's width and the page's full height."""
    size = browser.execute_cdp_cmd("Page.getLayoutMetrics", {})["cssContentSize"]
    clip = {"x": 0, "y": 0, "width": size["width"], "height": size["height"], "scale": 1}
    shot = browser.execute_cdp_cmd("Page.captureScreenshot", {"format": "png", "captureBeyondViewport": True,
                                                               "clip": clip})
    png.write_bytes(base64.b64decode(shot["data"]))


def test_the_report_reads_in_a_browser(browser, tmp_path):
    make_report([write_runs_with_every_figure(tmp_path / "runs")], tmp_path / "report")
    browser.get((tmp_path / "report" / "report.html").as_uri())
    images = browser.execute_script("return Array.from(document.images, i => [i.alt, i.naturalWidth, i.width])")
    assert len(images) == len(EVERY_FIGURE)
    for alt, natural, shown in images:
        assert natural > 0, f"a figure did not load: {alt[:80]}"
        assert shown == min(natural, REPORT_WIDTH_PX), (alt[:80], natural, shown)
    errors = [entry for entry in browser.get_log("browser") if entry["level"] == "SEVERE"]
    assert not errors, errors
    screenshot(browser, tmp_path / "report.png")
    png = (tmp_path / "report.png").read_bytes()
    width, height = struct.unpack(">II", png[16:24])  # the PNG's IHDR
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and width == LAPTOP_WIDTH_PX and height > 3000, "the whole page, no wider"
