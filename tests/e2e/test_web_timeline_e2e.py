"""The labelling timeline, hold-last-box / range marks and the depth readout, in a real browser (issue #19)."""

from __future__ import annotations

import re
import time
from pathlib import Path

import pytest

from sessions.store import Store

from .ui import Tab, wait_for

pytestmark = [pytest.mark.browser, pytest.mark.slow]

N = 300  # the demo's frames
BAND_MID = 480 + 8 + 24  # composite rows: the halves, render.BAND_GAP, half of render.BAND_H


def _band_css(tab: Tab, frame: int) -> tuple[float, float]:
    """Where frame ``frame`` sits on the strip under the image (the strip spans both halves)."""
    return tab.frame_to_css((frame + 0.5) / N * 2 * tab.frame_w, BAND_MID)


def test_timeline_hold_range_and_depth(browser, start_server, demo_home, artifacts: Path) -> None:
    srv = start_server(demo_home)
    try:
        tab = Tab(browser, srv.url)
        tab.page.get_by_text(re.compile(r"300 / 300 labelled")).first.wait_for(timeout=30000)
        # A click on the strip goes to that frame.
        tab.close_notifications()
        tab.page.mouse.click(*_band_css(tab, 150))
        wait_for(lambda: abs(tab.frame() - 150) <= 1, f"the click on the strip goes to frame 150 ({tab.frame()})")
        # Range: frames 150..160 absent in one edit, then hold the box of 170 forward to 180.
        at = tab.frame()
        tab.page.get_by_text("Range", exact=True).click()
        tab.fill_number("To frame k", 160)
        tab.page.get_by_role("button", name="Absent", exact=True).click()
        with Store(srv.home) as s:
            wait_for(lambda: all(s.get_annotation("demo", f).box is None for f in range(at, 161)), "range absent")
            rev = s.revision("demo")
        tab.page.get_by_text(re.compile(r"\d+ absent")).first.wait_for(timeout=10000)
        tab.goto_frame(170)
        tab.fill_number("To frame k", 180)
        tab.click_button("Hold box to k")
        with Store(srv.home) as s:
            wait_for(lambda: s.revision("demo") == rev + 1, "hold box: one edit")
            held = s.get_annotation("demo", 170).box
            assert all(s.get_annotation("demo", f).box == held for f in range(170, 181))
        tab.goto_frame(155)
        time.sleep(0.7)
        tab.shot(artifacts, "19-timeline")
        # Depth readout: a click on the depth half names the depth there, in metres.
        tab.goto_frame(20)
        x, y = tab.frame_to_css(tab.frame_w + 320, 240)
        tab.page.mouse.click(x, y)
        tab.page.get_by_text(re.compile(r"Depth at \(3\d\d, 2\d\d\): \d+\.\d{3} m")).first.wait_for(timeout=10000)
        time.sleep(0.5)
        tab.shot(artifacts, "20-depth-readout")
        tab.close()
    finally:
        srv.stop()
