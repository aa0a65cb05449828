"""The dashboard in a real browser: headless Chromium (Debian's package) opens it from disk.

Two runs of the browser: one dumps the DOM of a copy of the page with a small probe script
added (the dashboard itself has no script), which counts the tables and the images the browser
actually decoded; the other takes a screenshot of the page itself, kept in the test's output
(``HDRIL_TEST_OUTPUT`` when set, else the test's tmp folder) and named in the JUnit report.

Skipped only where ``/usr/bin/chromium`` is missing and ``HDRIL_REQUIRE_BROWSER`` is unset; CI
installs the browser and sets the variable, so there a missing browser fails the test.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from tests.report.conftest import BuiltReport

CHROMIUM = Path("/usr/bin/chromium")

PROBE = """<script>
window.addEventListener("load", () => {
  const imgs = Array.from(document.images);
  const probe = document.createElement("pre");
  probe.id = "probe";
  probe.textContent = JSON.stringify({
    tables: document.querySelectorAll("table").length,
    images: imgs.length,
    decoded: imgs.filter((i) => i.complete && i.naturalWidth > 0).length,
    gifs: imgs.filter((i) => i.src.startsWith("data:image/gif") && i.naturalWidth > 0).length,
    best: document.querySelectorAll("td.best").length,
  });
  document.body.appendChild(probe);
});
</script>"""


def _browser() -> Path:
    if CHROMIUM.exists():
        return CHROMIUM
    if os.environ.get("HDRIL_REQUIRE_BROWSER"):
        pytest.fail(f"{CHROMIUM} is missing but HDRIL_REQUIRE_BROWSER is set (apt-get chromium)")
    pytest.skip(f"{CHROMIUM} not installed (Debian package 'chromium')")


def _chromium(profile: Path, *args: str) -> subprocess.CompletedProcess[str]:
    command = [
        str(_browser()),
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        "--hide-scrollbars",
        f"--user-data-dir={profile}",
        *args,
    ]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    return done


def test_dashboard_renders_in_chromium(
    model_report: BuiltReport, tmp_path: Path, record_property: Callable[[str, object], None]
) -> None:
    _browser()
    page = model_report.report.path
    probe_page = tmp_path / "probe.html"
    probe_page.write_text(page.read_text().replace("</body>", PROBE + "</body>"))

    dom = _chromium(
        tmp_path / "profile-dom", "--virtual-time-budget=10000", "--dump-dom", probe_page.as_uri()
    ).stdout
    found = re.search(r'<pre id="probe">(.*?)</pre>', dom)
    assert found, dom[-2000:]
    import json

    counts = json.loads(found.group(1).replace("&quot;", '"'))
    assert counts["tables"] >= 3  # errors, success, provenance (+ the paper's)
    assert counts["images"] >= 8 and counts["decoded"] == counts["images"]  # none broken
    assert counts["gifs"] == 3
    assert counts["best"] >= 7
    assert 'id="errors-table-lift"' in dom and "HDR-IL" in dom

    out = Path(os.environ.get("HDRIL_TEST_OUTPUT") or tmp_path)
    out.mkdir(parents=True, exist_ok=True)
    shot = out / "dashboard.png"
    _chromium(
        tmp_path / "profile-shot",
        "--window-size=1400,2400",
        f"--screenshot={shot}",
        page.as_uri(),
    )
    image = iio.imread(shot)
    assert image.shape[0] == 2400 and image.shape[1] == 1400
    assert float(np.asarray(image, dtype=float).std()) > 10  # not a blank page
    record_property("screenshot", str(shot))
    print(f"screenshot: {shot}")
    shutil.rmtree(tmp_path / "profile-dom", ignore_errors=True)
    shutil.rmtree(tmp_path / "profile-shot", ignore_errors=True)
