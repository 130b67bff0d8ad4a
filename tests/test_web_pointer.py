"""The pointer over one tab's canvas (no browser): the depth readout under the hovering pointer, hover
events coalesced, wheel zoom and pan, and presenter mode's viewers following the presenter's zoom."""

from __future__ import annotations

import re
import threading
from types import SimpleNamespace

import pytest

from app.web import render
from app.web.context import ClientView
from tests.web_view_fixtures import (  # noqa: F401 - panels and view are fixtures
    H,
    W,
    Client,
    SceneWithEvents,
    depth_image,
    panels,
    view,
    wait,
)


def test_depth_readout_follows_the_hovering_pointer_through_the_zoom_region(panels) -> None:
    # Issue #19: the depth in metres under the hovering pointer (not only a click), at the frame pixel
    # the tab shows there, so a wheel-zoomed view reads the pixel magnified under the pointer.
    from app.web.timeline_panel import DEPTH_IDLE, TimelinePanel

    view, player, _ = panels
    timeline = TimelinePanel(view)
    view.panels.append(timeline)
    view.set_canvas(1400.0, 700.0)
    view.goto(2)
    wait(lambda: view.view is not None, "the first image")
    ramp = depth_image(2)[0]  # columns 0.6 … 4.0 m, the same on every row outside the hole

    def reading() -> tuple[int, int, float]:
        m = re.fullmatch(r"Depth at \((\d+), (\d+)\): \*\*(\d+\.\d{3}) m\*\*", timeline.depth.content)
        assert m, timeline.depth.content
        return int(m[1]), int(m[2]), float(m[3])

    u, v = 0.3, 0.45  # on the colour half
    x, y, half = render.canvas_to_frame(u, v, view.view, view.letterbox)
    assert half == 0
    player.pointer.handle(f"move {u} {v} #1")  # as the page script sends a hover
    rx, ry, d = reading()
    assert (rx, ry) == (int(x), int(y)) and d == pytest.approx(ramp[int(x)], abs=0.002)
    player.pointer.handle("wheel 0.3 0.45 -300;move 0.1 0.5 #2")  # zoomed in, then hovered elsewhere
    zx, zy, half = render.canvas_to_frame(0.1, 0.5, view.view, view.letterbox)
    assert view.free_view is not None and half == 0
    rx, ry, d = reading()
    assert (rx, ry) == (int(zx), int(zy)) and d == pytest.approx(ramp[int(zx)], abs=0.002)
    full_x, _, _ = render.canvas_to_frame(0.1, 0.5, render.View.full(W, H), view.letterbox)
    assert abs(zx - full_x) > 5  # the zoom region's pixel, not the whole frame's at that canvas point
    player.pointer.handle("out #4")  # the pointer left the canvas
    assert timeline.depth.content == DEPTH_IDLE
    view.canvas_owner = "Live"  # the canvas shows the live stream: hover, wheel and pan are not about the frames
    player.pointer.handle("move 0.3 0.45;wheel 0.3 0.45 -300 #5")
    assert timeline.depth.content == DEPTH_IDLE and view.free_view is not None
    region = view.free_view.region
    player.pointer.handle("wheel 0.3 0.45 -300;pan 0.05 0 #6")
    assert view.free_view.region == region


def test_hover_is_coalesced_one_call_at_a_time_latest_position_last() -> None:
    # viser runs the channel's callbacks on its thread pool: hovers arriving while a readout runs must
    # not occupy more threads (the hotkeys' callbacks share that pool); the newest position always lands.
    import time as _time

    from app.web import pointer

    seen: list[tuple[float, float] | None] = []
    busy = threading.Semaphore(1)
    overlapped: list[bool] = []

    def on_hover(uv) -> None:
        if not busy.acquire(blocking=False):
            overlapped.append(True)
            return
        try:
            _time.sleep(0.01)
            seen.append(uv)
        finally:
            busy.release()

    class _Gui:
        def add_text(self, *_a, **_k):
            return SimpleNamespace(on_update=lambda fn: fn, value="", remove=lambda: None)

        def add_html(self, *_a, **_k):
            return SimpleNamespace(remove=lambda: None)

    ch = pointer.PointerChannel(_Gui(), on_wheel=lambda *a: None, on_pan=lambda *a: None, on_error=print,
                                on_hover=on_hover)
    threads = [threading.Thread(target=ch.handle, args=(f"move 0.{i:02d} 0.5 #{i}",)) for i in range(1, 41)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    ch.handle("move 0.99 0.5 #99")
    assert not overlapped
    assert seen[-1] == (0.99, 0.5) and len(seen) < 41  # coalesced: fewer readouts than messages


def test_presenter_mode_viewers_show_the_presenters_zoom_and_pan(panels) -> None:
    # Issue #19: in presenter mode the viewers follow the presenter's wheel zoom, pan, M zoom and R,
    # not only the frame; without presenter mode another tab's zoom is its own.
    from app.tuning.access import follow_presenters

    view, player, _ = panels
    ctx = view.ctx.server
    ctx.client_is_viewer = lambda client: client.client_id == 8
    viewer_client = Client()
    viewer_client.client_id = 8
    viewer_client.gui = view.client.gui
    viewer_client.scene = SceneWithEvents(view.client.scene._events, viewer_client.scene)  # noqa: SLF001
    viewer = ClientView(ctx, viewer_client)  # type: ignore[arg-type]
    assert viewer.is_viewer and not view.is_viewer
    from app.web.context import ViewerNotice

    notice = ViewerNotice(viewer, "player")  # what a viewer's Annotate tab has in place of the player
    viewer.panels.append(notice)
    ctx.views.update({7: view, 8: viewer})
    follow_presenters(ctx)
    ctx.presenter_mode = True
    for v in (view, viewer):
        v.set_canvas(1400.0, 700.0)
    view.goto(2)
    wait(lambda: viewer.index == 2 and viewer.view is not None, "the viewer to follow to frame 2")
    ctx.presenter_mode = False
    player.pointer.handle("wheel 0.3 0.45 -200 #1")
    assert view.free_view is not None and viewer.free_view is None  # not presenting: the tab's own zoom
    player.whole_frame()
    ctx.presenter_mode = True
    player.pointer.handle("wheel 0.3 0.45 -200 #2")
    assert viewer.free_view == view.free_view is not None
    assert viewer.view == view.view  # what the viewer's last image was drawn with: the presenter's region
    zoom_line = player.status.content.split("  \n")[-1]
    assert zoom_line.startswith("Zoom: x ") and notice.where.content.endswith(zoom_line)  # and it says so
    player.pointer.handle("pan -0.05 0.0 #3")
    assert viewer.view == view.view and viewer.view.region[0] > 0
    player.zoom.value = True  # M
    assert viewer.zoom and viewer.free_view is None and viewer.view == view.view
    player.whole_frame()  # R
    assert viewer.view == view.view == render.View.full(W, H)
    assert "Zoom" not in notice.where.content
    # The viewer's depth readout follows its own pointer too (its tab has no player: the timeline has the channel).
    from app.web.timeline_panel import TimelinePanel

    timeline = TimelinePanel(viewer)
    viewer.panels.append(timeline)
    assert timeline.pointer is not None
    timeline.pointer.handle("move 0.3 0.45 #1")
    assert timeline.depth.content.startswith("Depth at (")
    timeline.pointer.handle("wheel 0.3 0.45 -300 #2")  # a viewer's wheel changes nothing: it follows
    assert viewer.free_view is None
    sent = len(viewer_client.scene.images)
    player.pointer.handle("pan 0.1 0.1 #4")  # nothing to pan on the whole frame: no re-send to viewers
    assert len(viewer_client.scene.images) == sent


def test_wheel_zoom_at_the_pointer_pan_and_whole_frame_in_a_tab(panels) -> None:
    # Issue #19 zoom/pan, server side: the page script's messages (app.web.pointer) zoom the tab's
    # view about the frame point under the pointer, pan it, and R / the button bring the frame back.
    view, player, _ = panels
    view.set_canvas(1400.0, 700.0)
    view.goto(2)
    wait(lambda: view.view is not None, "the first image")

    def under(u: float, v: float) -> tuple[float, float]:
        x, y, half = render.canvas_to_frame(u, v, view.view, view.letterbox)
        assert half in (0, 1)
        return x, y

    u, v = 0.3, 0.45
    x, y = under(u, v)
    player.pointer.handle("wheel 0.3 0.45 -200 1")  # as the page script sends it: two notches in
    assert view.free_view is not None and view.view == view.free_view
    assert view.view.region[2] == pytest.approx(W / 1.2**2, abs=1)
    assert under(u, v) == pytest.approx((x, y), abs=1.0)
    assert "Zoom: x " in player.status.content and not player.reset_view.disabled
    before = view.view.region
    player.pointer.handle("pan -0.05 0.0 2")  # dragged left: the frame follows, the region moves right
    assert view.view.region[0] > before[0] and view.view.region[1] == before[1]
    player.zoom.value = True  # M takes over from the wheel's region...
    assert view.free_view is None and view.zoom
    player.wheel(u, v, -100)  # ...and the wheel from M's
    assert view.free_view is not None and not player.zoom.value and not view.zoom
    player.whole_frame()
    assert view.free_view is None and view.view == render.View.full(W, H) and player.reset_view.disabled
    player.pan(0.1, 0.1)  # nothing to pan on the whole frame
    assert view.free_view is None
    with pytest.raises(ValueError, match="unknown kind"):
        player.pointer.handle("spin 1 2 3")
