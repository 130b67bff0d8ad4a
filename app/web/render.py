"""Compose the canvas image (colour | colourised depth, boxes drawn in) and map canvas events to pixels.

viser's background image is stretched to fill the canvas, so the server letterboxes the composite to
the canvas aspect itself; then a canvas-normalised event coordinate ``(u, v)`` in 0..1 maps to a
composite pixel by ``u * padded_w - pad_x`` exactly (viser reports ``u = (x_css + 0.5) / css_w``, the
centre of the css pixel, which is the right continuous position).

Below the halves the composite may carry a *band* (:data:`BAND_H` rows, full composite width, after
a :data:`BAND_GAP` gap): an extension's strip that is clicked on the canvas (the tuning view's
timeline). It goes into the letterbox padding under the halves when there is room, so the halves —
and the pixel mapping of every drag on them — stay exactly where they are without a band; only a
canvas too wide for it moves the halves up (:func:`fit_with_band`). :func:`canvas_to_band` maps a
click into it.

A :class:`View` says which region of the frame is shown (the whole frame, or a magnified crop for
small targets) and at what scale; colour and depth always show the same region side by side, so a
drag on the depth half maps to the same frame pixels as on the colour half (Kinect depth registered
to colour, which every reader delivers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from tracker.types import BoxXYWH

# BGR colours of the box kinds; chosen to stay distinguishable on the turbo depth map too.
COLOUR_KEYFRAME = (60, 220, 60)
COLOUR_INTERPOLATED = (0, 215, 255)
COLOUR_INITIAL = (255, 200, 0)
COLOUR_PROPOSAL = (255, 60, 255)
COLOUR_PAD = (32, 32, 32)

# The band under the halves, composite (content) pixels: tall enough to hit with a mouse, low
# enough to fit in the padding of the usual canvases (aspect <= ~2.2 for a 1280x480 composite).
BAND_H = 48
BAND_GAP = 8


@dataclass(frozen=True)
class View:
    """The frame region shown, in frame pixels, and the magnification applied to it.

    Args:
        region: (x, y, w, h) of the frame shown, integer pixels inside the frame.
        scale: output pixels per frame pixel (1 for the full view; >1 magnifies with nearest
            neighbour so single pixels stay visible while boxing a small target).
        frame_w: width of one frame, px (the depth half starts at ``region.w * scale``).
    """

    region: tuple[int, int, int, int]
    scale: float
    frame_w: int
    frame_h: int

    @classmethod
    def full(cls, frame_w: int, frame_h: int) -> View:
        return cls((0, 0, frame_w, frame_h), 1.0, frame_w, frame_h)

    @classmethod
    def zoom_on(cls, box: BoxXYWH, frame_w: int, frame_h: int, *, context: float = 2.0, out_w: int = 640) -> View:
        """A crop around ``box`` (``context`` times its size, at least 32 px, frame aspect kept)
        magnified so each half is about ``out_w`` pixels wide."""
        aspect = frame_w / frame_h
        cw = max(box.w * context, box.h * context * aspect, 32.0)
        cw = min(cw, float(frame_w))
        ch = min(cw / aspect, float(frame_h))
        cw = ch * aspect
        cx, cy = box.centre
        x0 = int(round(min(max(cx - cw / 2, 0), frame_w - cw)))
        y0 = int(round(min(max(cy - ch / 2, 0), frame_h - ch)))
        rw, rh = int(round(cw)), int(round(ch))
        rw, rh = max(1, min(rw, frame_w - x0)), max(1, min(rh, frame_h - y0))
        scale = min(out_w / rw, 12.0)
        return cls((x0, y0, rw, rh), max(scale, 1.0), frame_w, frame_h)

    @property
    def half_size(self) -> tuple[int, int]:
        """(w, h) of one half of the composite, output pixels."""
        _, _, rw, rh = self.region
        return int(round(rw * self.scale)), int(round(rh * self.scale))

    @property
    def composite_size(self) -> tuple[int, int]:
        w, h = self.half_size
        return 2 * w, h

    def frame_to_half(self, x: float, y: float) -> tuple[float, float]:
        """Frame pixel -> position inside one half of the composite (output pixels)."""
        rx, ry, _, _ = self.region
        return (x - rx) * self.scale, (y - ry) * self.scale

    def half_to_frame(self, hx: float, hy: float) -> tuple[float, float]:
        rx, ry, _, _ = self.region
        return rx + hx / self.scale, ry + hy / self.scale


@dataclass(frozen=True)
class Letterbox:
    """How the composite was padded to the canvas aspect: padded size and the composite's offset."""

    padded_w: int
    padded_h: int
    pad_x: int
    pad_y: int

    @classmethod
    def fit(cls, content_w: int, content_h: int, canvas_w: float, canvas_h: float) -> Letterbox:
        """Pad (never scale) ``content`` so its aspect equals the canvas aspect; content centred."""
        if content_w <= 0 or content_h <= 0:
            raise ValueError(f"letterbox: content size must be positive, got {content_w}x{content_h}")
        if canvas_w <= 0 or canvas_h <= 0:
            return cls(content_w, content_h, 0, 0)
        canvas_aspect = canvas_w / canvas_h
        if content_w / content_h >= canvas_aspect:
            pw, ph = content_w, max(content_h, int(round(content_w / canvas_aspect)))
        else:
            pw, ph = max(content_w, int(round(content_h * canvas_aspect))), content_h
        return cls(pw, ph, (pw - content_w) // 2, (ph - content_h) // 2)

    def canvas_to_content(self, u: float, v: float) -> tuple[float, float]:
        """Canvas-normalised (0..1, top-left origin) -> composite pixel."""
        return u * self.padded_w - self.pad_x, v * self.padded_h - self.pad_y

    def content_to_canvas(self, x: float, y: float) -> tuple[float, float]:
        return (x + self.pad_x) / self.padded_w, (y + self.pad_y) / self.padded_h

    def pad(self, image: np.ndarray) -> np.ndarray:
        h, w = image.shape[:2]
        if (w, h) == (self.padded_w, self.padded_h):
            return image
        bottom = self.padded_h - h - self.pad_y
        right = self.padded_w - w - self.pad_x
        return cv2.copyMakeBorder(image, self.pad_y, bottom, self.pad_x, right, cv2.BORDER_CONSTANT, value=COLOUR_PAD)


def fit_with_band(content_w: int, content_h: int, band: bool, canvas_w: float, canvas_h: float) -> Letterbox:
    """The letterbox of the halves (``content_w`` × ``content_h``) with, if ``band``, room for the band
    under them: the halves keep the position :meth:`Letterbox.fit` gives them when the padding below
    holds ``BAND_GAP + BAND_H`` rows, else halves and band are fitted together (halves on top)."""
    box = Letterbox.fit(content_w, content_h, canvas_w, canvas_h)
    if not band:
        return box
    need = content_h + BAND_GAP + BAND_H
    if box.padded_h - box.pad_y >= need:
        return box
    return Letterbox.fit(content_w, need, canvas_w, canvas_h)


def canvas_to_band(u: float, v: float, view: View, box: Letterbox) -> float | None:
    """Canvas-normalised point -> horizontal position (0..1) across the band, or None when the
    point is not on the band (callers check that a band was drawn)."""
    cx, cy = box.canvas_to_content(u, v)
    hw, hh = view.half_size
    top = hh + BAND_GAP
    if not (top <= cy < top + BAND_H and 0 <= cx < 2 * hw):
        return None
    return cx / (2 * hw)


def band_frame(u: float, n: int) -> int:
    """The frame under horizontal position ``u`` (0..1) across a band of ``n`` frames, clamped: the inverse
    of drawing column x of a band ``width`` wide with frame floor(x * n / width)."""
    if n <= 0:
        raise ValueError("band_frame: empty sequence")
    return int(min(max(math.floor(u * n), 0), n - 1))


def rect_touches_band(uv_min: tuple[float, float], uv_max: tuple[float, float], view: View, box: Letterbox) -> bool:
    """Whether a rect-select reaches down onto the band (callers check that a band was drawn).

    viser reports a rect-select as sorted corners, so a drag that started on the band and went up
    into the halves looks like one that started on the halves and ended on the band; neither may
    draw a box (a drag that starts on the timeline is not an annotation), so both are refused.
    """
    x0, _ = box.canvas_to_content(*uv_min)
    x1, y1 = box.canvas_to_content(*uv_max)
    hw, hh = view.half_size
    return y1 >= hh + BAND_GAP and x1 >= 0 and x0 < 2 * hw


def canvas_to_frame(u: float, v: float, view: View, box: Letterbox) -> tuple[float, float, int]:
    """Canvas-normalised point -> (x, y) frame pixels and which half (0 colour, 1 depth, -1 outside)."""
    cx, cy = box.canvas_to_content(u, v)
    hw, hh = view.half_size
    if cy < 0 or cy > hh or cx < 0 or cx > 2 * hw:
        half = -1
    else:
        half = 0 if cx < hw else 1
    hx = cx - hw if half == 1 else cx
    x, y = view.half_to_frame(hx, cy)
    return x, y, half


def canvas_rect_to_box(
    uv_min: tuple[float, float], uv_max: tuple[float, float], view: View, box: Letterbox
) -> BoxXYWH | None:
    """A rect-select on the canvas -> a box in frame pixels, clipped to the frame.

    The half is decided by where the drag started; a drag that starts in the padding or yields an
    empty box returns None (not an annotation).
    """
    x0, y0, half0 = canvas_to_frame(uv_min[0], uv_min[1], view, box)
    hw, _ = view.half_size
    # The end point belongs to the same half as the start: re-express it relative to that half.
    cx1, cy1 = box.canvas_to_content(*uv_max)
    if half0 == -1:
        return None
    x1, y1 = view.half_to_frame(cx1 - hw * half0, cy1)
    rx, ry, rw, rh = view.region
    x0, x1 = np.clip([x0, x1], rx, rx + rw)
    y0, y1 = np.clip([y0, y1], ry, ry + rh)
    w, h = float(x1 - x0), float(y1 - y0)
    if w < 1.0 or h < 1.0:
        return None
    return BoxXYWH(float(x0), float(y0), w, h)


def colourise_depth(depth_m: np.ndarray | None, shape_hw: tuple[int, int], *, near_m: float = 0.5, far_m: float = 4.5) -> np.ndarray:
    """Depth in metres -> BGR turbo map over the Kinect range; no reading (0) is black."""
    if depth_m is None:
        out = np.full((*shape_hw, 3), 48, np.uint8)
        cv2.putText(out, "no depth", (16, 40), cv2.FONT_HERSHEY_SIMPLEX, 1.0, (200, 200, 200), 2, cv2.LINE_AA)
        return out
    # Near = warm: invert, g = 255 (far - d) / (far - near), saturated. Clamping at far first keeps
    # convertScaleAbs's |.| from folding depths beyond the range back up (it is 3x faster than numpy).
    grey = cv2.convertScaleAbs(cv2.min(depth_m, far_m), alpha=-255.0 / (far_m - near_m), beta=255.0 * far_m / (far_m - near_m))
    out = cv2.applyColorMap(grey, cv2.COLORMAP_TURBO)
    return cv2.bitwise_and(out, out, mask=cv2.compare(depth_m, 0.0, cv2.CMP_GT))


@dataclass(frozen=True)
class BoxDraw:
    """One box to draw: frame pixels, BGR colour, label, and whether it is dashed (interpolated)."""

    box: BoxXYWH
    colour: tuple[int, int, int]
    label: str = ""
    dashed: bool = False
    thickness: int = 2
    label_below: bool = False  # e.g. proposals, so their label does not cover the GT's


def draw_banner(image_rgb: np.ndarray, text: str, x: int, y: int, colour_rgb: tuple[int, int, int]) -> None:
    """A short state label (e.g. "ABSENT") on a dark plate, top-left at (x, y), in place."""
    (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.7, 2)
    cv2.rectangle(image_rgb, (x, y), (x + tw + 12, y + th + base + 10), (20, 20, 20), -1)
    cv2.putText(image_rgb, text, (x + 6, y + th + 5), cv2.FONT_HERSHEY_SIMPLEX, 0.7, colour_rgb, 2, cv2.LINE_AA)


def _dashed_rect(img: np.ndarray, p0: tuple[int, int], p1: tuple[int, int], colour, thickness: int, dash: int = 8) -> None:
    (x0, y0), (x1, y1) = p0, p1
    for a, b, fixed, horizontal in ((x0, x1, y0, True), (x0, x1, y1, True), (y0, y1, x0, False), (y0, y1, x1, False)):
        for s in range(min(a, b), max(a, b), 2 * dash):
            e = min(s + dash, max(a, b))
            if horizontal:
                cv2.line(img, (s, fixed), (e, fixed), colour, thickness, cv2.LINE_AA)
            else:
                cv2.line(img, (fixed, s), (fixed, e), colour, thickness, cv2.LINE_AA)


_LABEL_FONT, _LABEL_SCALE, _LABEL_THICK = cv2.FONT_HERSHEY_SIMPLEX, 0.6, 2


def label_origin(
    p0: tuple[int, int], p1: tuple[int, int], size_wh: tuple[int, int], below: bool,
    taken: list[tuple[int, int, int, int]], image_h: int,
) -> tuple[int, int]:
    """Where a box's label goes (text origin, bottom-left): above the box (or below it when asked),
    moved on outward past labels already placed (``taken``: x0, y0, x1, y1), so boxes that coincide —
    the initial box, run A and run B on the start frame — keep legible labels; a label with no room
    above the box goes below it. The placed rectangle is appended to ``taken``."""
    tw, th = size_wh
    step = th + 3
    x = p0[0] + 1

    def free(y: int) -> bool:
        r = (x, y - th, x + tw, y)
        return all(r[2] < t[0] or t[2] < r[0] or r[3] < t[1] or t[3] < r[1] for t in taken)

    y = None
    if not below:
        y = p0[1] - 6
        while y - th >= 0 and not free(y):
            y -= step
        if y - th < 0:
            y = None
    if y is None:
        y = p1[1] + th + 4
        while not free(y) and y < image_h + 4 * step:
            y += step
    taken.append((x, y - th, x + tw, y))
    return x, y


def draw_boxes(half: np.ndarray, view: View, boxes: list[BoxDraw]) -> None:
    """Draw boxes (frame pixels) into one half of the composite, in place: all rectangles first, then
    all labels, so no box outline is drawn across another box's label."""
    corners = []
    for d in boxes:
        x0, y0 = view.frame_to_half(d.box.x, d.box.y)
        x1, y1 = view.frame_to_half(d.box.x + d.box.w, d.box.y + d.box.h)
        p0, p1 = (int(round(x0)), int(round(y0))), (int(round(x1)), int(round(y1)))
        corners.append((p0, p1))
        # A dark under-stroke keeps every box readable on noise and on any depth colour.
        if d.dashed:
            _dashed_rect(half, p0, p1, (0, 0, 0), d.thickness + 2)
            _dashed_rect(half, p0, p1, d.colour, d.thickness)
        else:
            cv2.rectangle(half, p0, p1, (0, 0, 0), d.thickness + 2, cv2.LINE_AA)
            cv2.rectangle(half, p0, p1, d.colour, d.thickness, cv2.LINE_AA)
    taken: list[tuple[int, int, int, int]] = []
    for d, (p0, p1) in zip(boxes, corners):
        if d.label:
            (tw, th), base = cv2.getTextSize(d.label, _LABEL_FONT, _LABEL_SCALE, _LABEL_THICK + 2)
            org = label_origin(p0, p1, (tw, th + base), d.label_below, taken, half.shape[0])
            cv2.putText(half, d.label, org, _LABEL_FONT, _LABEL_SCALE, (0, 0, 0), _LABEL_THICK + 2, cv2.LINE_AA)
            cv2.putText(half, d.label, org, _LABEL_FONT, _LABEL_SCALE, d.colour, _LABEL_THICK, cv2.LINE_AA)


def compose(
    colour_bgr: np.ndarray,
    depth_bgr: np.ndarray,
    view: View,
    boxes: list[BoxDraw],
    box: Letterbox | None = None,
    out_scale: float = 1.0,
    band: np.ndarray | None = None,
) -> np.ndarray:
    """The view region of colour and (already colourised) depth side by side, boxes drawn, letterboxed.

    Each half is resized once to its output size (``out_scale`` × its size: the server sends no
    more pixels than the canvas shows), boxes are drawn after resizing so they stay crisp, and the
    padding is added last. ``band`` (RGB, ``BAND_H`` × composite width, see :func:`fit_with_band`
    for ``box``) goes under the halves. Returns RGB (viser takes RGB arrays), ``out_scale`` × the
    padded size.
    """
    hw, hh = view.half_size
    box = box or Letterbox(2 * hw, hh + (BAND_GAP + BAND_H if band is not None else 0), 0, 0)
    out_w, out_h = max(1, int(round(box.padded_w * out_scale))), max(1, int(round(box.padded_h * out_scale)))
    dw, dh = max(1, int(round(hw * out_scale))), max(1, int(round(hh * out_scale)))
    rx, ry, rw, rh = view.region
    scaled = View(view.region, view.scale * dw / hw, view.frame_w, view.frame_h)
    halves = []
    for src in (colour_bgr, depth_bgr):
        crop = src[ry : ry + rh, rx : rx + rw]
        if (dw, dh) != (rw, rh):
            # Magnifying (zoom): nearest, so single pixels stay visible; shrinking: bilinear.
            interp = cv2.INTER_NEAREST if dw > rw else cv2.INTER_LINEAR
            half = cv2.resize(crop, (dw, dh), interpolation=interp)
        else:
            half = crop.copy()
        draw_boxes(half, scaled, boxes)
        halves.append(half)
    content = cv2.cvtColor(np.concatenate(halves, axis=1), cv2.COLOR_BGR2RGB)
    if band is not None:
        if band.shape[:2] != (BAND_H, 2 * hw) or band.dtype != np.uint8:
            raise ValueError(f"band: expected {BAND_H}x{2 * hw} uint8 RGB, got {band.shape} {band.dtype}")
        # Band rows start at the scaled (hh + gap) so clicks map through the same out_scale as the halves.
        gap = max(int(round((hh + BAND_GAP) * out_scale)) - dh, 0)
        bh = max(int(round((hh + BAND_GAP + BAND_H) * out_scale)) - dh - gap, 1)
        # Bilinear, not INTER_AREA: area resampling at a non-integer ratio cost 0.7 ms a frame here
        # (half of compose), and the strip (flat colour runs, 1-2 px lines) looks the same.
        interp = cv2.INTER_LINEAR if out_scale < 1.0 else cv2.INTER_NEAREST
        strip = band if (2 * dw, bh) == (2 * hw, BAND_H) else cv2.resize(band, (2 * dw, bh), interpolation=interp)
        content = np.concatenate([content, np.full((gap, 2 * dw, 3), COLOUR_PAD[::-1], np.uint8), strip], axis=0)
    ch = content.shape[0]
    top = max(min(int(round(box.pad_y * out_scale)), out_h - ch), 0)
    left = min(int(round(box.pad_x * out_scale)), out_w - 2 * dw)
    bottom, right = max(out_h - ch - top, 0), max(out_w - 2 * dw - left, 0)
    if top or bottom or left or right:
        content = cv2.copyMakeBorder(content, max(top, 0), bottom, max(left, 0), right, cv2.BORDER_CONSTANT, value=COLOUR_PAD[::-1])
    return content
