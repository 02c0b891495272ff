"""The web viewer in a real browser: headless Chromium (Debian's package, SwiftShader WebGL) opens
the link that :class:`sphere_rotors.app.viewer.WebViewer` prints, and the views render the paths.

Marked ``browser``; skipped when ``/usr/bin/chromium`` or playwright is missing (CI installs
Chromium in ``.ci/run``). The last screenshot is kept in ``out/browser/viewer.png`` (a CI
artefact). Software WebGL is slow: the viewer needs about 45 s of wall time to draw, so the test
polls screenshots until the views show the paths' colours (or a deadline passes).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from sphere_rotors.app.recording import PART_COLOURS, write_recording
from sphere_rotors.app.viewer import WebViewer, rerun_executable
from sphere_rotors.io.scenario_files import load_scenario
from sphere_rotors.planning.planner import plan_motion
from sphere_rotors.simulation.pipeline import planner_params
from sphere_rotors.simulation.robot import RobotGeometry

from .support import trace_from_plan

pytestmark = pytest.mark.browser

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                 "--disable-background-networking", "--disable-component-update",
                 "--no-first-run"]  # fmt: skip
ARTEFACT = Path(__file__).resolve().parent.parent / "out" / "browser" / "viewer.png"
VIEWPORT = {"width": 1280, "height": 800}
#: Wall-time budget for the viewer to load and draw (software WebGL on a shared machine).
DEADLINE_S = 180.0
POLL_S = 3.0
SETTLE_S = 5.0
#: One screenshot's wall-time budget [ms]: playwright's default (30 s) ran out in a full test run
#: beside two other jobs (load 5-7), with the page loaded and its fonts too; a shot that still
#: runs out is taken again within DEADLINE_S.
SHOT_MS = 120_000
#: A pixel "has" a colour when every channel is within this of it (lines are antialiased).
COLOUR_TOL = 40
#: Pixels of each path colour a view must show (a blank or unloaded view has none).
MIN_PIXELS = 60
#: Regions of the blueprint's views as fractions (x0, y0, x1, y1) of the viewport: left column
#: (3/5 of the width) holds the 3-D world view over the sphere view (rows 3 : 2); the right column
#: the time series. Margins keep clear of titles and borders.
REGIONS = {
    "world": (0.02, 0.10, 0.57, 0.55),
    "sphere": (0.02, 0.66, 0.57, 0.92),
    "plots": (0.62, 0.10, 0.98, 0.60),
}
SIMULATED_COLOUR = (230, 120, 20)  # plots._SIMULATED_COLOUR, the MuJoCo series


def _colour_pixels(img: np.ndarray, region: tuple[float, ...], colour: tuple[int, int, int]) -> int:
    h, w = img.shape[:2]
    x0, y0, x1, y1 = region
    crop = img[int(y0 * h) : int(y1 * h), int(x0 * w) : int(x1 * w), :3].astype(int)
    return int((np.abs(crop - np.asarray(colour)).max(axis=2) <= COLOUR_TOL).sum())


def _counts(img: np.ndarray) -> dict[str, int]:
    out = {}
    for view in ("world", "sphere"):
        for kind in ("heading", "position_a", "position_b"):
            out[f"{view}:{kind}"] = _colour_pixels(img, REGIONS[view], PART_COLOURS[kind])
    out["plots:simulated"] = _colour_pixels(img, REGIONS["plots"], SIMULATED_COLOUR)
    return out


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    sc = load_scenario("paper_k2.5")
    plan = plan_motion(sc.start, sc.goal, planner_params(sc), sc.planner).plan
    trace = trace_from_plan(plan, dt=0.05)
    path = tmp_path_factory.mktemp("browser") / "recording.rrd"
    return write_recording(path, trace, name=sc.name, geometry=RobotGeometry.default(1.0),
                           scenario=sc, goal=sc.goal)  # fmt: skip


def test_served_link_renders_the_views_in_chromium(recording):
    if not CHROMIUM.is_file():
        pytest.skip(f"{CHROMIUM} is not installed (apt-get install chromium)")
    playwright = pytest.importorskip("playwright.sync_api")
    if rerun_executable() is None:
        pytest.skip("the Rerun viewer binary (rerun) is not installed")
    from PIL import Image

    ARTEFACT.parent.mkdir(parents=True, exist_ok=True)
    with WebViewer(recording) as viewer, playwright.sync_playwright() as pw:
        assert "?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A" in viewer.url
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), headless=True,
                                     args=CHROMIUM_ARGS)  # fmt: skip
        try:
            page = browser.new_page(viewport=VIEWPORT)
            page.goto(viewer.url)
            deadline = time.monotonic() + DEADLINE_S
            while True:
                try:
                    page.screenshot(path=str(ARTEFACT), timeout=SHOT_MS)
                except playwright.TimeoutError:
                    if time.monotonic() > deadline:
                        raise
                    continue
                img = np.asarray(Image.open(ARTEFACT).convert("RGB"))
                counts = _counts(img)
                if min(counts.values()) >= MIN_PIXELS or time.monotonic() > deadline:
                    break
                time.sleep(POLL_S)
            # The plots animate their axis ranges for a moment after the data arrives: the kept
            # screenshot (and the assertion) is a settled one.
            time.sleep(SETTLE_S)
            page.screenshot(path=str(ARTEFACT), timeout=SHOT_MS)
            img = np.asarray(Image.open(ARTEFACT).convert("RGB"))
            counts = _counts(img)
        finally:
            browser.close()
    assert img.std() > 10, "blank screenshot"
    missing = {k: v for k, v in counts.items() if v < MIN_PIXELS}
    assert not missing, f"views without the path colours (pixels): {missing}; see {ARTEFACT}"
