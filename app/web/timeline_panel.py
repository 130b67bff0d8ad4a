"""The labelling timeline: every frame's label as a coloured strip under the image, clicked to jump there,
and how much of the session is labelled ("44 / 100 labelled"), as CVAT / DarkLabel show it; and the
depth readout (the depth in metres at the frame pixel under the pointer as it hovers, through the zoom
region shown; a click reads it too) with the depth picture's colour bar.

The strip is the tab's band (:attr:`ClientView.band`, drawn by :func:`app.web.render.compose` under the
colour|depth halves); when the Feedback tab also has a band, the two share it (this one on top).
"""

from __future__ import annotations

import math
import threading
from typing import Any

import cv2
import numpy as np

from app.web import pointer, render
from app.web.context import ClientView, Panel
from app.web.player_panel import player_of
from sessions.store.types import Annotation, Origin

# Per-frame state codes, and their colours in the strip (RGB, like the composite).
UNLABELLED, KEYFRAME, INTERPOLATED, OCCLUDED, ABSENT, OUT_OF_VIEW, PROPOSAL = range(7)
COLOURS = np.array([
    (60, 60, 60),  # unlabelled: a gap
    (40, 170, 70),  # keyframe box (drawn, accepted, imported)
    (235, 200, 40),  # interpolated
    (255, 140, 0),  # box, occluded
    (220, 50, 50),  # absent
    (140, 30, 90),  # out of view
    (210, 60, 210),  # tracker proposal (not accepted yet)
], dtype=np.uint8)
NAMES = ("unlabelled", "keyframe", "interpolated", "occluded", "absent", "out of view", "proposal")


def state_of(ann: Annotation | None) -> int:
    if ann is None:
        return UNLABELLED
    if ann.box is None:
        return OUT_OF_VIEW if ann.out_of_view else ABSENT
    if ann.occluded:
        return OCCLUDED
    return INTERPOLATED if ann.origin is Origin.INTERPOLATED else KEYFRAME


def states(anns: dict[int, Annotation], n: int, proposals: frozenset[int] = frozenset()) -> np.ndarray:
    """State code per frame ``0..n-1``; frames with a pending proposal and no label show the proposal."""
    out = np.full(n, UNLABELLED, np.uint8)
    for i, a in anns.items():
        if 0 <= i < n:
            out[i] = state_of(a)
    for i in proposals:
        if 0 <= i < n and out[i] == UNLABELLED:
            out[i] = PROPOSAL
    return out


def strip(codes: np.ndarray, width: int, height: int) -> np.ndarray:
    """The strip image (RGB, ``height`` × ``width``): column c shows frame ``floor(c n / width)``."""
    n = len(codes)
    if n == 0 or width <= 0:
        return np.zeros((height, max(width, 1), 3), np.uint8)
    frame_of_col = np.minimum((np.arange(width) * n) // width, n - 1)
    row = COLOURS[codes[frame_of_col]]
    img = np.repeat(row[None, :, :], height, axis=0)
    return np.ascontiguousarray(img)


def cursor_span(cursor: int, n: int, width: int) -> tuple[int, int] | None:
    if not 0 <= cursor < n:
        return None
    x0 = (cursor * width) // n
    return x0, max(((cursor + 1) * width) // n - 1, x0)


def gaps(codes: np.ndarray) -> list[tuple[int, int]]:
    """Runs of unlabelled frames, as (first, last)."""
    out: list[tuple[int, int]] = []
    start = None
    for i, c in enumerate(codes.tolist() + [KEYFRAME]):
        if c == UNLABELLED and start is None:
            start = i
        elif c != UNLABELLED and start is not None:
            out.append((start, i - 1))
            start = None
    return out


def progress_text(codes: np.ndarray) -> str:
    """'**44 / 100 labelled** · 12 keyframes · … · unlabelled: 44–99' for the Annotate tab."""
    n = len(codes)
    if n == 0:
        return ""
    counts = np.bincount(codes, minlength=len(NAMES))
    labelled = n - int(counts[UNLABELLED]) - int(counts[PROPOSAL])
    parts = [f"**{labelled} / {n} labelled**"]
    for code in (KEYFRAME, INTERPOLATED, OCCLUDED, ABSENT, OUT_OF_VIEW, PROPOSAL):
        if counts[code]:
            parts.append(f"{int(counts[code])} {NAMES[code]}")
    runs = gaps(codes)
    if runs:
        shown = ", ".join(f"{a}–{b}" if b > a else f"{a}" for a, b in runs[:4]) + (" …" if len(runs) > 4 else "")
        parts.append(f"unlabelled: {shown}")
    return " · ".join(parts)


def legend_html() -> str:
    sw = "display:inline-block;width:10px;height:10px;margin:0 2px 0 6px;vertical-align:middle"
    return "".join(f'<span style="{sw};background:rgb{tuple(int(v) for v in COLOURS[c])}"></span>{NAMES[c]}'
                   for c in range(len(NAMES)))


def stack_bands(top: np.ndarray, bottom: np.ndarray) -> np.ndarray:
    """Two band images of the same width in one band (``top`` gets 40 % of the rows)."""
    h = top.shape[0]
    ht = max(int(round(h * 0.4)), 1)
    a = cv2.resize(top, (top.shape[1], ht), interpolation=cv2.INTER_NEAREST)
    b = cv2.resize(bottom, (top.shape[1], h - ht), interpolation=cv2.INTER_NEAREST)
    return np.ascontiguousarray(np.concatenate([a, b], axis=0))


DEPTH_NEAR_M, DEPTH_FAR_M = 0.5, 4.5  # the range render.colourise_depth maps (its defaults)


def depth_colour_bar(width: int = 256, height: int = 14) -> np.ndarray:
    """The depth picture's colour key (RGB): near (left, warm) to far (right); what each colour means."""
    ramp = np.linspace(DEPTH_NEAR_M, DEPTH_FAR_M, width, dtype=np.float32)[None, :].repeat(height, axis=0)
    bgr = render.colourise_depth(ramp, (height, width), near_m=DEPTH_NEAR_M, far_m=DEPTH_FAR_M)
    return np.ascontiguousarray(bgr[:, :, ::-1])


def depth_at(depth_m: np.ndarray | None, x: float, y: float) -> float | None:
    """Depth in metres at frame pixel (x, y), or None (no depth, outside, or no reading there)."""
    if depth_m is None:
        return None
    h, w = depth_m.shape[:2]
    xi, yi = int(math.floor(x)), int(math.floor(y))
    if not (0 <= xi < w and 0 <= yi < h):
        return None
    d = float(depth_m[yi, xi])
    return d if d > 0 and math.isfinite(d) else None


DEPTH_IDLE = "Depth: point at the image for the depth under the pointer"


def depth_text(depth_m: np.ndarray | None, x: float, y: float) -> str:
    d = depth_at(depth_m, x, y)
    where = f"({math.floor(x)}, {math.floor(y)})"  # the pixel read (rounding could name its neighbour)
    if depth_m is None:
        return f"Depth at {where}: this sequence has no depth"
    return f"Depth at {where}: **{d:.3f} m**" if d is not None else f"Depth at {where}: no reading"


class TimelinePanel(Panel):
    """The labelling timeline band and the labelled-frames count (Annotate tab)."""

    def __init__(self, view: ClientView) -> None:
        super().__init__(view)
        gui = view.client.gui
        self.progress = gui.add_markdown("")
        self.legend = gui.add_html(f'<div style="font-size:0.8em;padding:0 0.6em">{legend_html()} '
                                   "— the strip under the image; click it to go to a frame</div>")
        # Depth readout: the pixel under the pointer (hover, forwarded by the player's page script; a click too).
        player = player_of(view)
        self._idle = DEPTH_IDLE
        self.depth = gui.add_markdown(self._idle)
        self._hover: tuple[float, float] | None = None
        self.colour_bar = gui.add_image(depth_colour_bar(), label=f"depth {DEPTH_NEAR_M:g} m … {DEPTH_FAR_M:g} m",
                                        format="png")
        self._lock = threading.Lock()
        self._key: Any = None
        self._strip: np.ndarray | None = None
        self._band: np.ndarray | None = None
        self._band_cursor: Any = None
        self._codes: np.ndarray | None = None
        self.other_band: Any = None  # a band another panel set before this one (shared, see stack_bands)
        if view.band is not None:
            self.other_band = view.band
        view.band = self.band
        self.pointer: pointer.PointerChannel | None = None
        if player is not None:
            player.hover_listeners.append(self.hover)
        else:  # a viewer's tab has no player: the page script comes from here, for the hover only (the
            # wheel and pan do nothing: the view follows the presenter's)
            self.pointer = pointer.PointerChannel(gui, on_wheel=lambda *_: None, on_pan=lambda *_: None,
                                                  on_error=lambda err: view.notify_error("Depth readout", err),
                                                  on_hover=self.hover)

        view.client.scene.on_click()(view.band_click(self.frame_at_click, elsewhere=self.read_depth))

        self.on_annotations()

    # -- the strip ------------------------------------------------------------------------------------
    def _proposals(self) -> frozenset[int]:
        for layer in self.view.overlays:
            frames = getattr(layer, "proposal_frames", None)
            if frames is not None:
                return frozenset(frames())
        return frozenset()

    def codes(self) -> np.ndarray:
        ctx = self.view.ctx
        gt = ctx.gt
        n = ctx.n_frames
        props = self._proposals()
        key = (gt, gt.revision if gt is not None else -1, n, props)
        with self._lock:
            if self._codes is None or key != self._key[:4]:
                self._codes = states(gt.all() if gt is not None else {}, n, props)
                self._key = (*key, None)
                self._strip = None
            return self._codes

    def band(self, view: ClientView, index: int, width: int) -> np.ndarray | None:
        codes = self.codes()
        n = len(codes)
        if n == 0:
            return None
        with self._lock:
            if self._strip is None or self._strip.shape[1] != width:
                self._strip = strip(codes, width, render.BAND_H)
                self._band = None
            span = cursor_span(index, n, width)
            if self._band is None or span != self._band_cursor:
                band = self._strip.copy()
                if span is not None:
                    cv2.rectangle(band, (span[0] - 1, 0), (span[1] + 1, band.shape[0] - 1), (0, 80, 255), 2)
                self._band, self._band_cursor = band, span
            mine = self._band
        other = self.other_band(view, index, width) if self.other_band is not None else None
        if other is None:
            return mine
        return self._stacked(mine, other)

    def _stacked(self, mine: np.ndarray, other: np.ndarray) -> np.ndarray:
        # The same array while neither band changed: the tab then skips re-sending the image.
        key = (id(mine), id(other))
        cached = getattr(self, "_stack", None)
        if cached is not None and cached[0] == key:
            return cached[1]
        out = stack_bands(mine, other)
        self._stack = (key, out, mine, other)  # keep both referenced: their ids stay theirs
        return out

    def frame_at_click(self, uv: tuple[float, float]) -> int | None:
        return self.view.frame_on_band(uv, self.view.ctx.n_frames)

    def read_depth(self, uv: tuple[float, float]) -> None:
        """The depth under a canvas point on the colour or the depth half (the same pixel of the frame),
        mapped through the view the tab shows (the zoom region)."""
        v = self.view
        if v.view is None or v.letterbox is None or v.ctx.frames is None:
            return
        x, y, half = render.canvas_to_frame(uv[0], uv[1], v.view, v.letterbox)
        text = self._idle
        if half >= 0:
            entry = v.ctx.frames.get(v.index)
            text = depth_text(entry.depth_m, x, y)
        if self.depth.content != text:  # a still pointer sends nothing to the page
            self.depth.content = text

    def hover(self, uv: tuple[float, float] | None) -> None:
        """The pointer moved over the canvas (or left it: None)."""
        if self.view.canvas_owner is not None:  # over another panel's image (the live stream): not our frame
            uv = None
        self._hover = uv
        if uv is None:
            if self.depth.content != self._idle:
                self.depth.content = self._idle
            return
        self.read_depth(uv)

    def on_frame(self) -> None:
        # Stepping with the pointer resting on the image: the readout is this frame's depth there.
        if self._hover is not None:
            self.read_depth(self._hover)

    # -- updates ----------------------------------------------------------------------------------------
    def on_annotations(self) -> None:
        self.progress.content = progress_text(self.codes())

    def on_session(self) -> None:
        self.on_annotations()
        self.view.request_redraw()
