"""Letterboxing and canvas -> frame pixel mapping of the web tool (no browser)."""

from __future__ import annotations

import numpy as np
import pytest

from app.tuning.feedback_view import frame_at
from app.web.render import (
    BAND_GAP,
    BAND_H,
    BoxDraw,
    Letterbox,
    View,
    canvas_rect_to_box,
    canvas_to_band,
    canvas_to_frame,
    colourise_depth,
    rect_touches_band,
    compose,
    fit_with_band,
    label_origin,
)
from tracker.types import BoxXYWH


@pytest.mark.parametrize(
    ("content", "canvas", "expect"),
    [
        ((1280, 480), (1076, 800), (1280, 952, 0, 236)),  # wide content on a tall canvas: pad top/bottom
        ((1280, 480), (2000, 500), (1920, 480, 320, 0)),  # canvas wider than content: pad left/right
        ((1280, 480), (1280, 480), (1280, 480, 0, 0)),  # same aspect: nothing
    ],
)
def test_letterbox_pads_to_canvas_aspect(content, canvas, expect):
    box = Letterbox.fit(*content, *canvas)
    assert (box.padded_w, box.padded_h, box.pad_x, box.pad_y) == expect
    assert box.padded_w / box.padded_h == pytest.approx(canvas[0] / canvas[1], rel=2e-3)
    img = np.zeros((content[1], content[0], 3), np.uint8)
    assert box.pad(img).shape[:2] == (box.padded_h, box.padded_w)


def test_letterbox_round_trip_and_padding_position():
    box = Letterbox.fit(1280, 480, 1076, 800)
    for x, y in [(0, 0), (639.5, 240.25), (1279, 479)]:
        u, v = box.content_to_canvas(x, y)
        assert box.canvas_to_content(u, v) == pytest.approx((x, y))
    img = np.full((480, 1280, 3), 255, np.uint8)
    padded = box.pad(img)
    assert padded[box.pad_y - 1, 10].tolist() != [255, 255, 255]  # padding row above the content
    assert padded[box.pad_y, 10].tolist() == [255, 255, 255]  # first content row


def test_rect_on_colour_and_depth_halves_maps_to_same_frame_pixels():
    view = View.full(640, 480)
    box = Letterbox.fit(*view.composite_size, 1076, 800)
    # A drag over frame pixels (100, 150)-(300, 350) on the colour half ...
    uv0 = box.content_to_canvas(100, 150)
    uv1 = box.content_to_canvas(300, 350)
    assert canvas_rect_to_box(uv0, uv1, view, box) == pytest.approx(BoxXYWH(100, 150, 200, 200))
    # ... and the same drag on the depth half (shifted by one frame width).
    uv0 = box.content_to_canvas(640 + 100, 150)
    uv1 = box.content_to_canvas(640 + 300, 350)
    assert canvas_rect_to_box(uv0, uv1, view, box) == pytest.approx(BoxXYWH(100, 150, 200, 200))


def test_drag_into_padding_is_clipped_and_start_in_padding_ignored():
    view = View.full(640, 480)
    box = Letterbox.fit(1280, 480, 1076, 800)
    # Ends below the image: clipped to the frame's bottom edge.
    got = canvas_rect_to_box(box.content_to_canvas(10, 400), (box.content_to_canvas(50, 0)[0], 0.999), view, box)
    assert got == pytest.approx(BoxXYWH(10, 400, 40, 80))
    # Starts in the padding above the image: not an annotation.
    assert canvas_rect_to_box((0.1, 0.01), (0.2, 0.5), view, box) is None
    assert canvas_to_frame(0.1, 0.01, view, box)[2] == -1


def test_zoom_view_maps_back_to_frame_pixels():
    target = BoxXYWH(300, 200, 20, 16)
    view = View.zoom_on(target, 640, 480)
    rx, ry, rw, rh = view.region
    assert rx <= 300 and ry <= 200 and rx + rw >= 320 and ry + rh >= 216
    assert view.scale > 4  # a 20 px target is magnified
    box = Letterbox.fit(*view.composite_size, 1076, 800)
    hx0, hy0 = view.frame_to_half(302, 203)
    hx1, hy1 = view.frame_to_half(318.5, 214)
    got = canvas_rect_to_box(box.content_to_canvas(hx0, hy0), box.content_to_canvas(hx1, hy1), view, box)
    assert got == pytest.approx(BoxXYWH(302, 203, 16.5, 11), abs=1e-6)


def test_zoom_near_border_stays_inside_frame():
    view = View.zoom_on(BoxXYWH(630, 470, 8, 8), 640, 480)
    rx, ry, rw, rh = view.region
    assert rx >= 0 and ry >= 0 and rx + rw <= 640 and ry + rh <= 480


def test_compose_draws_boxes_on_both_halves_and_returns_rgb():
    colour = np.zeros((48, 64, 3), np.uint8)
    colour[..., 0] = 255  # pure blue in BGR
    depth = np.full((48, 64), 2.0, np.float32)
    depth[:4] = 0.0
    dvis = colourise_depth(depth, (48, 64))
    assert dvis[0, 0].tolist() == [0, 0, 0]  # no reading is black
    view = View.full(64, 48)
    out = compose(colour, dvis, view, [BoxDraw(BoxXYWH(10, 10, 20, 20), (0, 255, 0), thickness=1)])
    assert out.shape == (48, 128, 3)
    assert out[30, 40].tolist() == [0, 0, 255]  # RGB: blue last
    assert out[10, 20, 1] > 200 and out[10, 64 + 20, 1] > 200  # box edge on colour and on depth


def test_compose_letterboxed_and_scaled_keeps_geometry():
    colour = np.zeros((48, 64, 3), np.uint8)
    dvis = np.zeros((48, 64, 3), np.uint8)
    view = View.full(64, 48)
    box = Letterbox.fit(128, 48, 100, 100)  # padded to 128x128, content 40 px down
    out = compose(colour, dvis, view, [BoxDraw(BoxXYWH(10, 10, 20, 20), (0, 255, 0), thickness=1)], box, 0.5)
    assert out.shape == (64, 64, 3)
    # Frame (10, 10) -> composite (10, 50) -> output (5, 25); the depth half starts at x = 32.
    assert out[25, 10, 1] > 200 and out[25, 32 + 10, 1] > 200
    assert out[10, 10].tolist() == out[60, 10].tolist() != [0, 0, 0]  # padding above and below
    assert out[30, 20].tolist() == [0, 0, 0]  # inside the image, away from the box
    # The mapping used for events is unchanged by the output scale.
    u, v = box.content_to_canvas(10, 10)
    assert (u * 64, v * 64) == pytest.approx((5, 25))


def test_colourise_depth_saturates_at_both_ends_and_blacks_out_no_reading():
    import cv2

    d = np.array([[0.3, 0.5, 2.5, 4.5, 6.0, 0.0]], np.float32)
    out = colourise_depth(d, (1, 6))
    lut = cv2.applyColorMap(np.arange(256, dtype=np.uint8)[None, :], cv2.COLORMAP_TURBO)[0]
    assert out[0, 0].tolist() == out[0, 1].tolist() == lut[255].tolist()  # nearer than 0.5 m: warmest
    assert out[0, 3].tolist() == out[0, 4].tolist() == lut[0].tolist()  # beyond 4.5 m does not fold back
    assert out[0, 2].tolist() == lut[128].tolist() or out[0, 2].tolist() == lut[127].tolist()  # mid-range
    assert out[0, 5].tolist() == [0, 0, 0]


def _disjoint(rects) -> bool:
    return all(a[2] < b[0] or b[2] < a[0] or a[3] < b[1] or b[3] < a[1]
               for i, a in enumerate(rects) for b in rects[i + 1:])


def test_labels_of_coinciding_boxes_stack_above_without_overlap():
    taken: list = []
    for _ in range(3):  # initial box, run A, run B on the start frame: the same rectangle
        label_origin((100, 100), (160, 180), (50, 20), False, taken, 480)
    assert len(taken) == 3 and _disjoint(taken)
    assert all(r[3] < 100 for r in taken)  # all above the box


def test_label_with_no_room_above_goes_below_the_box():
    taken: list = []
    for _ in range(2):
        label_origin((10, 5), (60, 50), (40, 20), False, taken, 480)
    assert _disjoint(taken) and all(r[1] > 50 for r in taken)


def test_compose_keeps_labels_of_coinciding_boxes_apart():
    colour = np.full((200, 160, 3), 128, np.uint8)
    b = BoxXYWH(40, 110, 50, 40)
    cols = [(255, 0, 0), (0, 255, 0), (0, 0, 255)]
    boxes = [BoxDraw(b, c, lab) for c, lab in zip(cols, ("init", "A rgbd", "B rgbd"))]
    img = compose(colour, colour, View.full(160, 120), boxes)[:, :160]  # colour half, RGB
    rows = []
    for c in cols:
        ys = np.flatnonzero((img[:106] == np.array(c[::-1], np.uint8)).all(axis=2).any(axis=1))  # above the box
        assert ys.size, f"label in {c} not drawn"
        rows.append((ys.min(), ys.max()))
    rows.sort()
    assert all(a[1] < b[0] for a, b in zip(rows, rows[1:])), rows  # one label per line


# ---------------------------------------------------------------------------------------------------
# The band under the halves (the tuning timeline)


def test_band_fits_in_the_padding_without_moving_the_halves():
    view = View.full(640, 480)
    plain = Letterbox.fit(1280, 480, 1076, 800)
    banded = fit_with_band(1280, 480, True, 1076, 800)
    assert banded == plain  # 236 padding rows below the halves hold gap + band
    assert fit_with_band(1280, 480, False, 1076, 800) == plain
    # So a drag on the halves maps to the same frame pixels with or without the band.
    uv0, uv1 = plain.content_to_canvas(100, 150), plain.content_to_canvas(300, 350)
    assert canvas_rect_to_box(uv0, uv1, view, banded) == pytest.approx(BoxXYWH(100, 150, 200, 200))


def test_band_on_a_wide_canvas_is_fitted_with_the_halves():
    # 2000x500: no padding below the halves, so halves + gap + band are fitted together, halves on top.
    box = fit_with_band(1280, 480, True, 2000, 500)
    rows = 480 + BAND_GAP + BAND_H
    assert box.padded_h == rows and box.pad_y == 0
    assert box.padded_w == pytest.approx(rows * 4, abs=1) and box.pad_x == (box.padded_w - 1280) // 2
    view = View.full(640, 480)
    # The halves still map exactly (their origin is the content origin).
    uv0, uv1 = box.content_to_canvas(640 + 20, 30), box.content_to_canvas(640 + 90, 400)
    assert canvas_rect_to_box(uv0, uv1, view, box) == pytest.approx(BoxXYWH(20, 30, 70, 370))


@pytest.mark.parametrize("canvas", [(1076, 800), (2000, 500), (900, 900)])
def test_canvas_uv_on_the_band_maps_to_the_strip_frame(canvas):
    view = View.full(640, 480)
    box = fit_with_band(1280, 480, True, *canvas)
    n = 600
    y = 480 + BAND_GAP + BAND_H / 2
    for x, frame in [(0.5, 0), (640.0, 300), (1279.5, 599), (2.2, 1), (426.7, 200)]:
        f = canvas_to_band(*box.content_to_canvas(x, y), view, box)
        assert f == pytest.approx(x / 1280)
        assert frame_at(f, n) == frame
    # Not on the band: the halves, the gap, below the band, the side padding.
    for x, yy in [(640, 240), (640, 480 + BAND_GAP / 2), (640, 480 + BAND_GAP + BAND_H + 1), (-5, y), (1281, y)]:
        assert canvas_to_band(*box.content_to_canvas(x, yy), view, box) is None


def test_band_is_outside_both_halves_so_no_box_starts_there():
    view = View.full(640, 480)
    box = fit_with_band(1280, 480, True, 1076, 800)
    on_band = box.content_to_canvas(300, 480 + BAND_GAP + 10)
    assert canvas_to_frame(*on_band, view, box)[2] == -1  # shift-click corner moves ignore it
    assert canvas_rect_to_box(on_band, box.content_to_canvas(500, 200), view, box) is None  # drag from the band
    # viser sends sorted corners: a drag from the band up into the halves arrives as (halves, band),
    # like a drag from the halves down onto the band; with the band shown both are refused.
    up_from_band = (box.content_to_canvas(300, 200), box.content_to_canvas(500, 480 + BAND_GAP + 10))
    assert rect_touches_band(*up_from_band, view, box)
    assert canvas_rect_to_box(*up_from_band, view, box) is not None  # why the caller must check first
    # A drag inside the halves, or into the gap just under them, still draws (clipped to the frame).
    assert not rect_touches_band(box.content_to_canvas(300, 400), box.content_to_canvas(500, 480 + BAND_GAP - 1),
                                 view, box)
    assert not rect_touches_band(box.content_to_canvas(100, 150), box.content_to_canvas(300, 350), view, box)
    assert canvas_rect_to_box(box.content_to_canvas(300, 400), box.content_to_canvas(500, 485), view, box) == \
        pytest.approx(BoxXYWH(300, 400, 200, 80))


def test_band_in_a_zoom_view_spans_the_zoomed_composite():
    view = View.zoom_on(BoxXYWH(300, 200, 20, 16), 640, 480)
    hw, hh = view.half_size
    box = fit_with_band(2 * hw, hh, True, 1076, 800)
    f = canvas_to_band(*box.content_to_canvas(1.5 * hw, hh + BAND_GAP + 1), view, box)
    assert f == pytest.approx(0.75)


@pytest.mark.parametrize("out_scale", [1.0, 0.5])
def test_compose_puts_the_band_where_the_mapping_says(out_scale):
    colour = np.zeros((48, 64, 3), np.uint8)
    dvis = np.zeros((48, 64, 3), np.uint8)
    view = View.full(64, 48)
    band = np.zeros((BAND_H, 128, 3), np.uint8)
    band[:, :64] = (255, 0, 0)  # left half red, right half green (RGB)
    band[:, 64:] = (0, 255, 0)
    box = fit_with_band(128, 48, True, 128, 300)
    out = compose(colour, dvis, view, [], box, out_scale, band)
    assert out.shape[:2] == (round(box.padded_h * out_scale), round(box.padded_w * out_scale))
    for x, rgb in [(10, [255, 0, 0]), (100, [0, 255, 0])]:
        u, v = box.content_to_canvas(x, 48 + BAND_GAP + BAND_H / 2)
        assert out[int(v * out.shape[0]), int(u * out.shape[1])].tolist() == rgb
        assert canvas_to_band(u, v, view, box) == pytest.approx(x / 128)
    # The halves are where they are without the band; the gap is padding, not band.
    plain = compose(colour, dvis, view, [], box, out_scale)
    assert np.array_equal(out[: int(box.pad_y * out_scale) + 20], plain[: int(box.pad_y * out_scale) + 20])
    u, v = box.content_to_canvas(10, 48 + BAND_GAP / 2)
    assert out[int(v * out.shape[0]), int(u * out.shape[1])].tolist() != [255, 0, 0]
    with pytest.raises(ValueError, match="band"):
        compose(colour, dvis, view, [], box, out_scale, band[:, :100])


def test_wheel_zoom_keeps_the_frame_point_under_the_cursor_and_pan_moves_the_region():
    # Issue #19 zoom/pan: the region a tab shows after the wheel (app.web.pointer.FreeZoom).
    from app.web import pointer
    from app.web.render import Letterbox, View, canvas_to_frame

    full = View.full(640, 480)
    z = pointer.FreeZoom.of(full)
    assert z.whole and z.view() == full

    def under(view: View, u: float, v: float) -> tuple[float, float]:
        w, h = view.composite_size
        x, y, half = canvas_to_frame(u, v, view, Letterbox.fit(w, h, 1400.0, 700.0))
        assert half == 0
        return x, y

    u, v = 0.2, 0.55
    x, y = under(full, u, v)
    zoomed = z.zoom_about(x, y, pointer.wheel_factor(-300))  # three notches in
    assert zoomed.w == pytest.approx(640 / 1.2**3) and not zoomed.whole
    assert under(zoomed.view(), u, v) == pytest.approx((x, y), abs=1.0)  # the point stayed put
    assert zoomed.h == pytest.approx(zoomed.w * 480 / 640)
    back = zoomed.zoom_about(x, y, pointer.wheel_factor(300))
    assert back.whole
    assert z.zoom_about(x, y, 1000.0).w == pointer.MIN_REGION_PX  # never below the smallest region
    panned = zoomed.pan(10.0, -4.0)
    assert (panned.x0, panned.y0) == pytest.approx((zoomed.x0 - 10.0, zoomed.y0 + 4.0))
    edge = zoomed.pan(1e4, 1e4)
    assert (edge.x0, edge.y0) == (0.0, 0.0)  # clamped inside the frame
    far = zoomed.pan(-1e4, -1e4)
    assert far.x0 + far.w == pytest.approx(640) and far.y0 + far.h == pytest.approx(480)
    assert 'onerror="' in pointer.plugin_html() and pointer.CHANNEL_LABEL in pointer.plugin_html()
