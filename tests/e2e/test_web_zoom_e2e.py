"""Wheel zoom at the pointer, right-drag pan and R in a real browser (issue #19; app/web/pointer.py).

What is asserted is read from the page: the region named in the status line ("Zoom: x a–b, y c–d")
and the frame point under the pointer, computed from the canvas geometry (tests/e2e/ui.py), not
from the app's mapping code; and a box drawn in the zoomed view is stored in frame pixels.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from sessions.store import Store

from .ui import FRAME_W, Tab, wait_for

pytestmark = pytest.mark.browser

ZOOM = re.compile(r"Zoom: x (\d+)–(\d+), y (\d+)–(\d+)")


def _region(tab: Tab) -> tuple[int, int, int, int] | None:
    m = ZOOM.search(tab.status_text())
    return tuple(int(g) for g in m.groups()) if m else None  # type: ignore[return-value]


def test_wheel_zooms_at_the_pointer_right_drag_pans_and_r_shows_the_whole_frame(
        browser, start_server, demo_home, artifacts: Path) -> None:
    srv = start_server(demo_home)
    try:
        tab = Tab(browser, srv.url)
        tab.goto_frame(40)
        tab.close_notifications()
        fx, fy = 200.0, 300.0  # a frame point on the colour half
        px, py = tab.frame_to_css(fx, fy)
        tab.page.mouse.move(px, py)
        tab.page.mouse.wheel(0, -300)  # one event of three notches: ×1.2³
        region = wait_for(lambda: _region(tab), "the status line to name the zoomed region")
        x0, x1, y0, y1 = region
        assert abs((x1 - x0) - FRAME_W / 1.2**3) <= 2, region
        # The frame point under the pointer is where it was (the composite keeps its place and size).
        bx, by = tab.frame_to_css(0, 0)
        ux, uy = tab.frame_to_css(FRAME_W, 0)
        rel = (px - bx) / (ux - bx)  # where on the half the pointer is, 0..1
        s = (x1 - x0) / FRAME_W
        assert abs(x0 + rel * FRAME_W * s - fx) <= 3
        rel_y = (py - by) / (ux - bx) * FRAME_W  # half px (the halves are square-pixelled)
        assert abs(y0 + rel_y * s - fy) <= 3
        tab.shot(artifacts, "zoom-wheel")
        # A right-drag to the left moves the frame with the pointer: the region moves right.
        tab.page.mouse.down(button="right")
        tab.page.mouse.move(px - 120, py, steps=8)
        tab.page.mouse.up(button="right")
        # The whole drag arrives: 120 css px of the view, at its scale in frame px (viser's GUI sender keeps
        # one message per 50 ms and replaces a waiting one, so unbatched pan steps were lost on the way).
        moved = 120 / ((ux - bx) / (x1 - x0))
        panned = wait_for(lambda: (r := _region(tab)) is not None and abs(r[0] - x0 - moved) <= 4 and r,
                          f"the region to pan right by {moved:.0f} px (shows {_region(tab)})")
        assert panned[1] - panned[0] == x1 - x0 and panned[2] == y0  # same size, same rows
        # A box drawn in the zoomed view is stored in frame pixels of the region shown. The drag's last pan
        # events may still be on their way (seen under load: the region read here moved on by 11 px), but the
        # server handles a tab's events in order, so the box is mapped in the region after the whole pan.
        scale = (ux - bx) / (panned[1] - panned[0])  # css px per frame px in the zoomed view
        a = (bx + 30 * scale, by + 40 * scale)
        b = (bx + 80 * scale, by + 110 * scale)  # 50 × 70: not the demo's own box there
        tab.close_notifications()
        tab.page.mouse.move(*a)
        tab.page.mouse.down()
        tab.page.mouse.move(*b, steps=10)
        tab.page.mouse.up()

        def stored():
            with Store(srv.home) as store:
                ann = store.get_annotation("demo", 40)
            return ann if ann is not None and ann.box is not None and abs(ann.box.w - 50) <= 3 else None

        ann = wait_for(stored, "the box drawn in the zoomed view")
        assert abs(ann.box.h - 70) <= 3
        # The status line names that final region (a box mapped in any other place never matches it).
        final = wait_for(lambda: (r := _region(tab)) is not None and abs(ann.box.x - (r[0] + 30)) <= 3
                         and abs(ann.box.y - (r[2] + 40)) <= 3 and r, "the status to name the region the box is in")
        assert final[0] >= panned[0] and final[1] - final[0] == x1 - x0
        tab.shot(artifacts, "zoom-panned-box")
        tab.blur()
        tab.press("r")
        wait_for(lambda: _region(tab) is None, "R to show the whole frame again")
        tab.close()
    finally:
        srv.stop()
