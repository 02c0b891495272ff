"""Screenshots of a run's recording in the Rerun web viewer, as a user sees it in a browser.

Usage::

    .venv/bin/python scripts/viewer_screenshots.py out/paper_k2.5 [--out out/screenshots]
        [--size 1280x800] [--wait 60]

Serves the run folder's ``recording.rrd`` (or an ``.rrd`` file) on 127.0.0.1 as ``sphere-rotors
view`` does, opens the link in headless Chromium (Debian's ``/usr/bin/chromium`` with software
WebGL, driven by playwright) and saves ``viewer.png`` (the layout the viewer opens on), then one
screenshot per tab of the plots (``tab_<name>.png``), each with that tab active. Software WebGL is
slow: the viewer takes 30-60 s of wall time to draw. Needs ``apt-get install chromium`` and
``pip install playwright`` (no ``playwright install``).
"""

from __future__ import annotations

import argparse
import re
import sys
import tempfile
import time
from pathlib import Path

from sphere_rotors.app.recording import APP_ID, blueprint_for
from sphere_rotors.app.view import recording_of
from sphere_rotors.app.viewer import WebViewer
from sphere_rotors.app.views import TABS
from sphere_rotors.simulation.trace import Trace

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                 "--disable-background-networking", "--disable-component-update",
                 "--no-first-run"]  # fmt: skip


def _slug(title: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", title.lower()).strip("_")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("target", help="run folder (or .rrd file)")
    ap.add_argument("--out", type=Path, default=Path("out/screenshots"), help="folder of the PNGs")
    ap.add_argument("--size", default="1280x800", help="viewport WxH (default 1280x800)")
    ap.add_argument("--wait", type=float, default=60.0, help="seconds for the viewer to draw")
    ap.add_argument("--tab-wait", type=float, default=45.0, help="seconds for each tab")
    ap.add_argument("--no-tabs", action="store_true", help="only the opening layout")
    args = ap.parse_args(argv)
    if not CHROMIUM.is_file():
        print(f"error: {CHROMIUM} is not installed (apt-get install chromium)", file=sys.stderr)
        return 2
    w, h = (int(v) for v in args.size.split("x"))
    rrd = recording_of(Path(args.target))
    args.out.mkdir(parents=True, exist_ok=True)
    _shoot(rrd, None, args.out / "viewer.png", (w, h), args.wait)
    print(args.out / "viewer.png")
    if args.no_tabs:
        return 0
    # The viewer draws its tabs on a canvas, out of reach of clicks by name: each tab is shown
    # by serving the recording with a blueprint whose active tab it is (written to a temporary
    # folder; the run folder is only read).
    trace = Trace.load(rrd.parent / "trace.npz")
    with tempfile.TemporaryDirectory() as tmp:
        for j, title in enumerate(TABS[1:], start=1):
            rbl = Path(tmp) / f"tab{j}.rbl"
            blueprint_for(trace, active_tab=j).save(APP_ID, rbl)
            path = args.out / f"tab_{_slug(title)}.png"
            _shoot(rrd, rbl, path, (w, h), args.tab_wait)
            print(path)
    return 0


def _shoot(rrd: Path, rbl: Path | None, png: Path, size: tuple[int, int], wait: float) -> None:
    """One screenshot of ``rrd`` (with the blueprint ``rbl``) in headless Chromium."""
    from playwright.sync_api import sync_playwright

    viewer = WebViewer(rrd)
    if rbl is not None:
        viewer.cmd.insert(viewer.cmd.index(str(rrd)) + 1, str(rbl))
    with viewer, sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), headless=True,
                                     args=CHROMIUM_ARGS)  # fmt: skip
        try:
            page = browser.new_page(viewport={"width": size[0], "height": size[1]})
            page.goto(viewer.url)
            time.sleep(wait)
            page.screenshot(path=str(png))
        finally:
            browser.close()


if __name__ == "__main__":
    sys.exit(main())
