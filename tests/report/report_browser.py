"""Open a report in headless Chromium: a screenshot, and whether every image loaded."""

from __future__ import annotations

import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--window-size=1280,2000",
]

# Added to a copy of the page: after the load event, count the images that decoded and any
# script error, and write the result into the DOM for --dump-dom to show.
CHECK = """<script>
var vscliErrors = 0;
window.addEventListener('error', function () { vscliErrors += 1; }, true);
window.addEventListener('load', function () {
  var imgs = document.images, ok = 0;
  for (var i = 0; i < imgs.length; i++) { if (imgs[i].complete && imgs[i].naturalWidth > 0) { ok += 1; } }
  var m = document.createElement('div');
  m.id = 'vscli-check';
  m.textContent = 'images ' + ok + '/' + imgs.length + ' errors ' + vscliErrors;
  document.body.appendChild(m);
});
</script>"""


@dataclass
class BrowserView:
    screenshot: Path
    images_loaded: int
    images_total: int
    errors: int


def chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        exe = shutil.which(name)
        if exe:
            return exe
    pytest.skip("headless Chromium is not installed (apt-get install chromium)")


def open_report(page: Path, work: Path) -> BrowserView:
    """Load a copy of ``page`` (in another folder: it must need nothing beside it) in Chromium."""
    exe = chromium()
    work.mkdir(parents=True, exist_ok=True)
    copy = work / "check.html"
    copy.write_text(page.read_text(encoding="utf-8").replace("</body>", CHECK + "</body>"), encoding="utf-8")
    common = [exe, *FLAGS, f"--user-data-dir={work / 'profile'}", "--virtual-time-budget=10000"]
    dom = subprocess.run(
        [*common, "--dump-dom", copy.as_uri()], capture_output=True, text=True, timeout=180, check=True
    ).stdout
    shot = work / "screenshot.png"
    subprocess.run(
        [*common, f"--screenshot={shot}", page.as_uri()], capture_output=True, timeout=180, check=True
    )
    match = re.search(r'id="vscli-check">images (\d+)/(\d+) errors (\d+)<', dom)
    assert match, "the page's load event never fired"
    return BrowserView(shot, int(match[1]), int(match[2]), int(match[3]))


def assert_visible(view: BrowserView, min_images: int) -> None:
    """Every image decoded, no script error, and the screenshot shows figures (not a blank page)."""
    assert view.errors == 0
    assert view.images_total >= min_images
    assert view.images_loaded == view.images_total, "every <img> decoded (naturalWidth > 0)"
    shot = cv2.imread(str(view.screenshot), cv2.IMREAD_GRAYSCALE)
    assert shot is not None and shot.shape == (2000, 1280)
    assert float(shot.std()) > 20.0, "the screenshot is not blank"
    # Figures draw dark lines and text over a white plot area: a good share of dark pixels.
    assert float(np.mean(shot < 128)) > 0.01
