"""The Live tab's display thread (app/web/live_display.py) without a browser: each live frame is drawn and
JPEG-encoded once per canvas size, and every tab of that size is sent the same bytes (issue #18)."""

from __future__ import annotations

import time
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from app.live.service import LiveFrame, ServiceStatus
from app.web import live_display, live_panel
from app.web.context import AppContext, ClientView, ServeConfig
from sessions.sources.base import CameraIntrinsics, CapturedFrame
from sessions.store import Store
from tests.e2e.ui import wait_for
from tracker.types import BoxXYWH

pytestmark = pytest.mark.slow  # a viser server per test (CONTRIBUTING: Running)

W, H = 160, 120
COLOUR_BGR = (30, 60, 200)
K = CameraIntrinsics(200.0, 200.0, W / 2, H / 2, W, H)


class _Client:
    def __init__(self, client_id: int, gui) -> None:
        self.client_id = client_id
        self.gui = gui
        self.sent: list = []
        self.scene = SimpleNamespace(_websock_interface=SimpleNamespace(queue_message=self.sent.append),
                                     on_rect_select=lambda: (lambda fn: fn), on_click=lambda: (lambda fn: fn))
        # The page answers the pacer's round trip at once (a quick browser).
        self.local_storage = SimpleNamespace(get_item=lambda key, timeout=None: None)

    def add_notification(self, *args, **kwargs):
        return SimpleNamespace(remove=lambda: None)


@pytest.fixture()
def tabs(tmp_path):
    import viser

    server = viser.ViserServer(port=0, verbose=False)
    store = Store(tmp_path / "home")
    ctx = AppContext(ServeConfig(home=tmp_path / "home"), store)
    floors: list = []
    service = SimpleNamespace(status=lambda: ServiceStatus("replay:x", "streaming", None, None, None, None),
                              set_floor=lambda calib: floors.append(calib) or tmp_path / "floor.json", floors=floors,
                              floor=None, floor_file=None, intrinsics=lambda: K)
    display = live_display.LiveDisplay(service)  # type: ignore[arg-type]
    live_panel._DISPLAYS[ctx] = display  # noqa: SLF001 - what on_serve does with --live
    panels = []
    for k, canvas in enumerate([(1000.0, 500.0), (1000.0, 500.0), (800.0, 600.0)]):
        view = ClientView(ctx, _Client(k + 1, server.gui))  # type: ignore[arg-type]
        view.set_canvas(*canvas)
        panels.append(live_panel.LivePanel(view))
    yield display, panels
    display.close()
    ctx.close()
    store.close()
    server.stop()


def _frame() -> LiveFrame:
    colour = np.zeros((H, W, 3), np.uint8)
    colour[:] = COLOUR_BGR
    depth = np.full((H, W), 1.5, np.float32)
    captured = CapturedFrame(0, 0, 0.0, colour, depth, time.perf_counter())
    return LiveFrame(captured, BoxXYWH(40, 30, 50, 40), "tracking", 2)


def test_each_live_frame_is_encoded_once_per_canvas_size_and_sent_to_every_tab_of_that_size(tabs, monkeypatch):
    from viser._scene_api import _encode_image_binary  # noqa: PLC2701 - what set_background_image encodes with

    display, panels = tabs
    encoded: list[np.ndarray] = []
    real = live_display.background_message

    def counting(image, *args, **kwargs):
        encoded.append(image.copy())
        return real(image, *args, **kwargs)

    monkeypatch.setattr(live_display, "background_message", counting)
    display.offer(_frame())
    wait_for(lambda: all(p.view.client.sent for p in panels), "every tab to be sent the frame", 20)
    a, b, c = (p.view.client.sent[0] for p in panels)
    assert len(encoded) == 2  # two canvas sizes, three tabs
    assert a is b and a.rgb_data is b.rgb_data  # the same bytes to both tabs of one size
    assert c is not a and c.rgb_data != a.rgb_data
    # The bytes are what viser's own set_background_image(image, "jpeg", 80) sends for that image.
    assert {m.rgb_data for m in (a, c)} == {_encode_image_binary(img, "jpeg", 80)[1] for img in encoded}
    assert all(m.format == "jpeg" and m.depth_data is None for m in (a, c))
    img_a = cv2.imdecode(np.frombuffer(a.rgb_data, np.uint8), cv2.IMREAD_COLOR)
    img_c = cv2.imdecode(np.frombuffer(c.rgb_data, np.uint8), cv2.IMREAD_COLOR)
    assert img_a.shape[1] / img_a.shape[0] == pytest.approx(1000 / 500, rel=0.02)
    assert img_c.shape[1] / img_c.shape[0] == pytest.approx(800 / 600, rel=0.02)
    # The colour half holds the frame's colour (no channel swap), away from the box and the banner.
    lb = panels[0]._geometry[1]  # noqa: SLF001
    s = img_a.shape[1] / lb.padded_w
    y, x = int((lb.pad_y + 110) * s), int((lb.pad_x + 10) * s)
    assert np.abs(img_a[y, x].astype(int) - COLOUR_BGR).max() <= 12, img_a[y, x]
    # Each tab maps its own drags through the image it was sent.
    assert panels[0]._geometry[1] == panels[1]._geometry[1] != panels[2]._geometry[1]  # noqa: SLF001
    # A tab that does not show the stream is sent nothing and costs no encoding.
    panels[2].show_live.value = False
    encoded.clear()
    display.offer(_frame())
    wait_for(lambda: len(panels[0].view.client.sent) == 2, "the next frame", 20)
    assert len(encoded) == 1 and len(panels[2].view.client.sent) == 1


def test_four_floor_points_clicked_on_the_stream_and_typed_floor_coordinates_make_the_homography(tabs):
    # Issue #18 §3 in the Live tab: Pick, four clicks on the colour image (mapped through the image the tab
    # was sent), the floor coordinates typed in, Save -> the image-to-floor homography goes to the stream.
    from app.web import render

    display, panels = tabs
    display.offer(_frame())
    wait_for(lambda: all(p.view.client.sent for p in panels), "every tab to be sent the frame", 20)
    editor, other = panels[0], panels[2]
    assert editor.save_floor.disabled
    editor.start_picking()
    assert display.picking and "point **1** of 4" in editor.floor_points_md.content
    pixels = [(20.5, 100.5), (140.5, 100.5), (130.5, 20.5), (30.5, 20.5)]  # frame px of the colour half
    floor = [(0.0, 0.0), (0.8, 0.0), (0.8, 0.6), (0.0, 0.6)]
    view, box, _ = editor._geometry  # noqa: SLF001
    for k, (x, y) in enumerate(pixels):
        tab = editor if k % 2 == 0 else other  # any editor's tab adds to the one calibration
        v, b, _ = tab._geometry  # noqa: SLF001 - each tab clicks on the image it was sent (its canvas size)
        tab.floor_click(b.content_to_canvas(*v.frame_to_half(x, y)))
        clicked = display.floor_points[-1]
        assert clicked == pytest.approx((x, y), abs=0.01)
    assert not display.picking and not editor.save_floor.disabled and not other.save_floor.disabled
    editor.floor_click(box.content_to_canvas(*view.frame_to_half(70, 70)))  # a fifth click is not a point
    assert len(display.floor_points) == 4
    # The marks are drawn on the stream (magenta, numbered) while the points are being picked.
    display.offer(_frame())
    wait_for(lambda: len(editor.view.client.sent) >= 2, "the next frame with the marks", 20)
    img = cv2.imdecode(np.frombuffer(editor.view.client.sent[-1].rgb_data, np.uint8), cv2.IMREAD_COLOR)
    s = img.shape[1] / box.padded_w
    mx, my = view.frame_to_half(*pixels[0])
    ring = img[int((box.pad_y + my) * s) - 3:int((box.pad_y + my) * s) + 4,
               int((box.pad_x + mx) * s) - 3:int((box.pad_x + mx) * s) + 4].reshape(-1, 3).astype(int)
    assert (np.abs(ring - (255, 0, 255)).max(axis=1) < 60).any()  # the mark's magenta around point 1
    for field, f in zip(editor.floor_fields, floor):
        field.value = f
    calib = editor.calibrate()
    assert display.service.floors == [calib]
    for (x, y), f in zip(pixels, floor):
        assert calib.to_floor(x, y) == pytest.approx(f, abs=1e-6)
    assert display.floor_points == [] and editor.save_floor.disabled
    display.service.floor = calib  # what LiveService.set_floor keeps
    editor._show_floor_points()  # noqa: SLF001
    assert editor.floor_points_md.content.startswith("In use: a homography through 4 clicked points")
    # Typing the same floor coordinates twice is refused with one line, nothing handed over.
    editor.start_picking()
    for x, y in pixels:
        editor.floor_click(box.content_to_canvas(*view.frame_to_half(x, y)))
    editor.floor_fields[1].value = floor[0]
    with pytest.raises(ValueError, match="same floor coordinates"):
        editor.calibrate()
    assert len(display.service.floors) == 1
    assert render.canvas_to_frame(0.0, 0.0, view, box)[2] == -1  # (the padding: not a point)


def test_the_floor_plane_fitted_to_the_frames_depth_anchored_by_the_four_points(tabs):
    # The other calibration of issue #18 §3, from the same four clicks: the floor plane fitted to the depth of
    # the frame shown (here a floor 1.5 m straight below the camera), its floor axes fixed by the points.
    from sessions.floor import FloorPlane, back_project

    display, panels = tabs
    display.offer(_frame())  # depth 1.5 m everywhere: the floor
    wait_for(lambda: panels[0].view.client.sent, "the frame", 20)
    editor = panels[0]
    editor.start_picking()
    view, box, _ = editor._geometry  # noqa: SLF001
    pixels = [(20.5, 100.5), (140.5, 100.5), (130.5, 20.5), (30.5, 20.5)]
    for x, y in pixels:
        editor.floor_click(box.content_to_canvas(*view.frame_to_half(x, y)))

    def typed(u: float, v: float) -> tuple[float, float]:
        # Floor coordinates of a right-handed floor frame (z up, towards the camera): x right, y up the image.
        p = back_project(np.array([u]), np.array([v]), np.array([1.5]), K)[0]
        return float(p[0] + 1.0), float(-p[1] + 2.0)

    for field, (x, y) in zip(editor.floor_fields, pixels):
        field.value = typed(x, y)
    calib = editor.calibrate(plane=True)
    assert isinstance(calib, FloorPlane) and display.service.floors == [calib]
    assert calib.inlier_rms_m < 1e-3
    for u, v in [(70.5, 50.5), (10.5, 110.5)]:  # other floor pixels land on their floor coordinates
        p = back_project(np.array([u]), np.array([v]), np.array([1.5]), K)[0]
        assert calib.to_floor_xyz(p) == pytest.approx(typed(u, v), abs=1e-3)


def test_a_tab_whose_browser_is_busy_is_sent_the_newest_frame_when_it_has_taken_the_last(tabs):
    # A loaded page applied every frame pushed to it and had no time left for a drag (docs/experiments.md,
    # "Live tab: drags under load"): each tab is sent the next frame only once its page answered the round trip
    # after the last; the frames that came meanwhile are counted in its status, the other tabs get every frame.
    import threading

    display, panels = tabs
    busy, quick = panels[0], panels[1]
    answer = threading.Event()
    busy.view.client.local_storage = SimpleNamespace(get_item=lambda key, timeout=None: answer.wait(60))
    frames = [_frame() for _ in range(4)]
    display.offer(frames[0])  # the first image of a canvas size goes at once
    wait_for(lambda: busy.view.client.sent and quick.view.client.sent, "the first frame in both tabs", 20)
    for k, f in enumerate(frames[1:], start=2):
        display.offer(f)
        wait_for(lambda k=k: len(quick.view.client.sent) == k, f"frame {k} in the quick tab", 20)
    assert len(busy.view.client.sent) == 2  # the second is in flight, the third and fourth wait
    assert busy.pacer.replaced == 1 and quick.pacer.replaced == 0
    assert busy._geometry[2] is frames[1]  # noqa: SLF001 - drags map through the image the page has
    answer.set()
    wait_for(lambda: len(busy.view.client.sent) == 3, "the newest frame once the page answered", 20)
    assert busy._geometry[2] is frames[3]  # noqa: SLF001
    st = ServiceStatus("replay:x", "streaming", None, None, None, None)
    busy.show_status(st, display.not_drawn)
    assert busy._latency  # noqa: SLF001 - the page's answers time the frame-to-screen latency
