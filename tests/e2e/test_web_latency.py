"""Measures (does not assert) the server-side key-to-image time and the playback rate in a real browser.

Pressing → in Chromium steps frame after frame; the server logs, at shutdown, the time from each
input to the frame handed to viser (playback frames apart) and the playback rate it achieved. The numbers are written to
``test-artifacts/web-latency.txt`` for the report; what is asserted is behaviour only (every step
produced a frame, playback advanced the cursor and stopped on pause).
"""

from __future__ import annotations

import re
import time
from pathlib import Path

import pytest

from .ui import Tab, wait_for

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def test_step_latency_and_playback_rate(browser, start_server, demo_home, artifacts: Path) -> None:
    srv = start_server(demo_home)
    try:
        tab = Tab(browser, srv.url)
        for i in range(1, 61):
            tab.page.keyboard.press("ArrowRight")
            if i % 20 == 0:
                tab.wait_frame(i)
        tab.press("Space")  # play at the sequence rate ...
        time.sleep(3.0)
        tab.press("Space")  # ... and pause
        stopped = wait_for(lambda: (f := tab.frame(), time.sleep(0.5), tab.frame() == f)[-1] and tab.frame(), "pause")
        assert stopped > 60 + 10  # playback advanced (real time: ~90 frames in 3 s; frames are skipped, not slowed)
        tab.shot(artifacts, "08-after-playback")
        tab.close()
    finally:
        srv.stop()
    line = next(ln for ln in srv.errors if "key-to-image" in ln)
    m = re.search(r"over (\d+) inputs; playback ([\d.]+) frames/s", line)
    assert m is not None, line
    # The 60 key presses (and the first frame on connect) are timed, the ~90 played frames are not
    # among them: presses that arrive while a frame is drawn coalesce into one redraw, so fewer is fine.
    assert 20 <= int(m.group(1)) <= 61, line
    (artifacts / "web-latency.txt").write_text(line + "\n")
    print(line)
