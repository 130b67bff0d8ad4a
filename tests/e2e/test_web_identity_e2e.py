"""A reloaded tab is still its browser's: its Ctrl+Z takes back its own edit (issue #19; app/auth.py's
browser id cookie). Each ``browser.new_page`` is a browser context of its own: another browser."""

from __future__ import annotations

import re

import pytest

from sessions.store import Store

from .ui import Tab, wait_for

pytestmark = pytest.mark.browser


def _box(home, frame: int):
    with Store(home) as s:
        ann = s.get_annotation("demo", frame)
    return ann.box if ann is not None else None


def test_a_reloaded_tab_undoes_its_own_edit_not_a_closed_tabs_newer_one(browser, start_server, demo_home) -> None:
    srv = start_server(demo_home)
    try:
        mine = Tab(browser, srv.url)
        box40, box45 = _box(srv.home, 40), _box(srv.home, 45)
        assert box40 is not None and box45 is not None
        mine.goto_frame(40)
        mine.press("a")
        wait_for(lambda: _box(srv.home, 40) is None, "frame 40 absent (this browser's edit)")
        other = Tab(browser, srv.url)  # another browser: its edit is newer, then it goes away
        other.goto_frame(45)
        other.press("a")
        wait_for(lambda: _box(srv.home, 45) is None, "frame 45 absent (the other browser's edit)")
        other.close()
        mine.page.reload()
        mine.page.get_by_text("Connected").first.wait_for(timeout=30000)
        mine.status().wait_for(timeout=30000)
        mine.close_notifications()
        # The Box panel names this browser's edit as the one Ctrl+Z takes back.
        mine.page.get_by_text(re.compile(r"Undo: frame 40 absent by browser-")).first.wait_for(timeout=30000)
        mine.press("Control+z")
        wait_for(lambda: _box(srv.home, 40) == box40, "Ctrl+Z after the reload restores frame 40")
        assert _box(srv.home, 45) is None, "the reloaded tab undid the other browser's edit"
        mine.wait_frame(40)  # and went to the frame it changed
        mine.close()
    finally:
        srv.stop()
