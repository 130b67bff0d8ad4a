"""The depth readout follows the hovering pointer, through the zoom region, in a real browser (issue #19).

The expected pixel is computed from the canvas geometry (tests/e2e/ui.py) and the region the status
line names, and the expected depth is read from the session's own depth file, not from the app's
mapping or display code. Hovering must neither move the frame nor edit anything.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

from sessions.store import Store

from .ui import FRAME_W, Tab, wait_for

pytestmark = pytest.mark.browser

READING = re.compile(r"Depth at \((\d+), (\d+)\): (\d+\.\d{3}) m")
ZOOM = re.compile(r"Zoom: x (\d+)–(\d+), y (\d+)–(\d+)")
NOTES = Path("/work/notes")  # where the helper's screenshots go when it exists (not in CI)


def _reading(tab: Tab) -> tuple[int, int, float] | None:
    # The texts there are now, without waiting: a count-then-read raced the readout clearing (the moment the
    # last check waits for), and the read then waited 30 s for an element that had gone.
    for text in tab.page.get_by_text(READING).all_inner_texts():
        if m := READING.search(text):
            return int(m[1]), int(m[2]), float(m[3])
    return None


def _shot(tab: Tab, artifacts: Path, name: str) -> None:
    try:  # best-effort: a screenshot can take long on a loaded machine
        tab.shot(artifacts, name)
        if NOTES.is_dir():
            shutil.copy(artifacts / f"e2e-{name}.png", NOTES / f"web5-{name}.png")
    except Exception:  # noqa: BLE001
        pass


def test_depth_readout_follows_the_hovering_pointer_through_the_zoom_region(
        browser, start_server, demo_home, artifacts: Path) -> None:
    srv = start_server(demo_home)
    try:
        with Store(srv.home) as s:
            depth = s.open_sequence("demo").load_depth(20)
            rev = s.revision("demo")

        def expect(x: int, y: int) -> float:
            return float(depth[y, x])

        tab = Tab(browser, srv.url)
        tab.goto_frame(20)
        tab.close_notifications()
        tab.blur()
        # Hover over a point of the colour half: no click, the readout names that pixel and its depth.
        fx, fy = 200.0, 300.0
        px, py = tab.frame_to_css(fx, fy)
        tab.page.mouse.move(px - 40, py - 30)
        tab.page.mouse.move(px, py, steps=6)
        got = wait_for(lambda: (r := _reading(tab)) is not None and abs(r[0] - fx) <= 2 and abs(r[1] - fy) <= 2
                       and r, f"the readout at ({fx:.0f}, {fy:.0f}) (shows {_reading(tab)})")
        assert got[2] == pytest.approx(expect(got[0], got[1]), abs=0.0015), got
        _shot(tab, artifacts, "hover-depth")
        # Over the depth half: the same frame pixel (the halves show one frame).
        dx, dy = tab.frame_to_css(FRAME_W + 400.0, 120.0)
        tab.page.mouse.move(dx, dy, steps=5)
        got = wait_for(lambda: (r := _reading(tab)) is not None and abs(r[0] - 400) <= 2 and abs(r[1] - 120) <= 2
                       and r, f"the readout at (400, 120) from the depth half (shows {_reading(tab)})")
        assert got[2] == pytest.approx(expect(got[0], got[1]), abs=0.0015), got
        # Zoomed in with the wheel, the readout is the zoom region's pixel under the pointer.
        tab.page.mouse.move(px, py)
        tab.page.mouse.wheel(0, -300)
        region = wait_for(lambda: (m := ZOOM.search(tab.status_text())) and tuple(int(g) for g in m.groups()),
                          "the status line to name the zoomed region")
        x0, x1, y0, _ = region
        bx, by = tab.frame_to_css(0, 0)
        ux, _ = tab.frame_to_css(FRAME_W, 0)
        s = (ux - bx) / (x1 - x0)  # css px per frame px in the zoomed view
        qx, qy = bx + 150 * s, by + 90 * s  # frame point (x0 + 150, y0 + 90)
        tab.page.mouse.move(qx, qy, steps=5)
        want = (x0 + 150, y0 + 90)
        got = wait_for(lambda: (r := _reading(tab)) is not None and abs(r[0] - want[0]) <= 2
                       and abs(r[1] - want[1]) <= 2 and r, f"the readout at {want} in the zoomed view "
                       f"(shows {_reading(tab)})")
        assert got[2] == pytest.approx(expect(got[0], got[1]), abs=0.0015), got
        _shot(tab, artifacts, "hover-depth-zoomed")
        # The pointer leaves the canvas: no stale reading.
        tab.page.mouse.move(bx - 30 if bx > 40 else 5, 5)
        wait_for(lambda: _reading(tab) is None, "the readout to clear when the pointer leaves the image")
        assert tab.frame() == 20
        with Store(srv.home) as st:
            assert st.revision("demo") == rev  # hovering edited nothing
        tab.close()
    finally:
        srv.stop()
