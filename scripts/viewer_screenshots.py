"""Screenshots of a run's recording in the Rerun web viewer, as a user sees it in a browser.

Usage::

    .venv/bin/python scripts/viewer_screenshots.py out/paper_k2.5 [--out out/screenshots]
        [--size 1280x800] [--wait 150]

Serves the run folder's ``recording.rrd`` (or an ``.rrd`` file) on 127.0.0.1 as ``sphere-rotors
view`` does, opens the link in headless Chromium (Debian's ``/usr/bin/chromium`` with software
WebGL, driven by playwright) and saves ``viewer.png``: the layout the viewer opens on, after
``--wait`` seconds. Software WebGL is slow: the 3-D views take 30-60 s of wall time to draw, the
plots longer. Needs ``apt-get install chromium`` and ``pip install playwright`` (no
``playwright install``). (The other tabs are drawn on the viewer's canvas, out of reach of a
click by name, and a second blueprint served with the recording does not replace the one in
it: they are not shot.)
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from sphere_rotors.app.view import recording_of
from sphere_rotors.app.viewer import WebViewer

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                 "--disable-background-networking", "--disable-component-update",
                 "--no-first-run"]  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("target", help="run folder (or .rrd file)")
    ap.add_argument("--out", type=Path, default=Path("out/screenshots"), help="folder of the PNGs")
    ap.add_argument("--size", default="1280x800", help="viewport WxH (default 1280x800)")
    ap.add_argument("--wait", type=float, default=150.0, help="seconds for the viewer to draw")
    args = ap.parse_args(argv)
    if not CHROMIUM.is_file():
        print(f"error: {CHROMIUM} is not installed (apt-get install chromium)", file=sys.stderr)
        return 2
    w, h = (int(v) for v in args.size.split("x"))
    rrd = recording_of(Path(args.target))
    args.out.mkdir(parents=True, exist_ok=True)
    _shoot(rrd, args.out / "viewer.png", (w, h), args.wait)
    print(args.out / "viewer.png")
    return 0


def _shoot(rrd: Path, png: Path, size: tuple[int, int], wait: float) -> None:
    """One screenshot of ``rrd`` served in the web viewer, in headless Chromium."""
    from playwright.sync_api import sync_playwright

    viewer = WebViewer(rrd)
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
