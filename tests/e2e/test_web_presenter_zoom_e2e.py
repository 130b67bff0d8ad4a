"""Presenter mode in a real browser: a viewer's tab shows the presenter's wheel zoom and pan (issue #19).

Both tabs have the same window size, so once the viewer follows, its canvas shows the same picture as
the presenter's; what is compared is the two canvases' pixels as the browser drew them.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from .ui import Tab, wait_for

pytestmark = pytest.mark.browser

TOKEN, VIEWER = "presenter-zoom-1234", "viewer-zoom-5678"
ZOOM = re.compile(r"Zoom: x (\d+)–(\d+), y (\d+)–(\d+)")
NOTES = Path("/work/notes")  # where the helper's screenshots go when it exists (not in CI)


def _canvas(tab: Tab) -> np.ndarray:
    tab.close_notifications()  # a toast over the canvas is in the screenshot
    png = tab.canvas.screenshot(timeout=60_000)
    grey = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_GRAYSCALE)
    # At 1/8 scale: viser renders the canvas at an adaptive resolution (lower when the machine is slow),
    # which blurs one tab's picture against another's; the region shown is what is compared.
    small = cv2.resize(grey, (grey.shape[1] // 8, grey.shape[0] // 8), interpolation=cv2.INTER_AREA)
    return small.astype(np.float32)


def _diff(a: np.ndarray, b: np.ndarray) -> float:
    d = 255.0 if a.shape != b.shape else float(np.abs(a - b).mean())
    print(f"canvas difference {d:.2f}")  # in the test's output: how far apart the pictures were
    return d


def test_a_viewer_shows_the_presenters_zoom_and_pan(browser, start_server, demo_home, artifacts: Path) -> None:
    srv = start_server(demo_home, "--token", TOKEN, "--viewer-token", VIEWER)
    try:
        presenter = Tab(browser, srv.url)
        viewer = Tab(browser, srv.url.split("?")[0] + f"?token={VIEWER}")
        assert viewer.page.get_by_text(re.compile(r"View only")).count() > 0
        presenter.goto_frame(40)
        viewer.wait_frame(40)
        (whole,) = wait_for(lambda: _diff(img := _canvas(viewer), _canvas(presenter)) < 4 and (img,),
                            "the viewer's canvas to show the presenter's frame", timeout_s=60)
        # The presenter zooms with the wheel: the viewer's canvas becomes the presenter's zoomed picture.
        px, py = presenter.frame_to_css(200, 300)
        presenter.page.mouse.move(px, py)
        presenter.page.mouse.wheel(0, -300)
        region = wait_for(lambda: ZOOM.search(presenter.status_text()), "the presenter's status to name the region")
        # The viewer's line names the same region (its status follows the presenter's).
        wait_for(lambda: (m := ZOOM.search(viewer.status_text())) and m.group(0) == region.group(0),
                 f"the viewer's status to name the region {region.group(0)} (shows {viewer.status_text()!r})")
        (zoomed,) = wait_for(lambda: _diff(img := _canvas(viewer), whole) > 8 and _diff(img, _canvas(presenter)) < 4
                             and (img,), "the viewer's canvas to show the presenter's zoomed view", timeout_s=60)
        try:
            viewer.shot(artifacts, "presenter-zoom-viewer")
            if NOTES.is_dir():
                shutil.copy(artifacts / "e2e-presenter-zoom-viewer.png", NOTES / "web5-presenter-zoom-viewer.png")
        except Exception:  # noqa: BLE001 - best-effort on a loaded machine
            pass
        # A right-drag pan too.
        presenter.page.mouse.down(button="right")
        presenter.page.mouse.move(px - 150, py, steps=8)
        presenter.page.mouse.up(button="right")
        wait_for(lambda: _diff(img := _canvas(viewer), zoomed) > 4 and _diff(img, _canvas(presenter)) < 4,
                 "the viewer's canvas to follow the pan", timeout_s=60)
        # The viewer's own pointer reads the depth where it hovers (its tab has the page script too).
        vx, vy = viewer.frame_to_css(200, 300)
        viewer.page.mouse.move(vx - 20, vy)
        viewer.page.mouse.move(vx, vy, steps=4)
        viewer.page.get_by_text(re.compile(r"Depth at \(\d+, \d+\): \d+\.\d{3} m")).first.wait_for(timeout=30_000)
        # R: the whole frame again, on both.
        presenter.press("r")
        wait_for(lambda: not ZOOM.search(presenter.status_text()), "R on the presenter's tab")
        wait_for(lambda: _diff(_canvas(viewer), whole) < 4, "the viewer's canvas back on the whole frame", timeout_s=60)
        viewer.close()
        presenter.close()
    finally:
        srv.stop()
