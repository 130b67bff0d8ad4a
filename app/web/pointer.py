"""Wheel zoom at the cursor and drag-to-pan on the frame view (issue #19).

viser sends the server no wheel or pan events for the background image: the wheel and the right
drag only move viser's 3-D camera (camera-controls, which dollies towards its look-at point, not
the cursor, and whose moves the background ignores). So a small browser-side script, placed with
``gui.add_html`` (viser renders that HTML as-is, so an inline ``onerror`` handler runs), listens on
the canvas before the camera does and forwards

* ``wheel u v dy`` — the wheel over the canvas (canvas-normalised cursor, deltaY),
* ``pan du dv`` — a right- or middle-button drag, summed per animation frame (canvas-normalised),

through a text widget whose row it hides (the one channel from a page script to the server that
viser offers). The server keeps each tab's zoomed region in frame pixels (:class:`FreeZoom`), so
the frame is re-rendered at full resolution for the region, and every click, drag and box
mapping goes through the same :class:`~app.web.render.View` as the M zoom's.
"""

from __future__ import annotations

import html
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from app.web import render

CHANNEL_LABEL = "__ctrack_pointer"  # the hidden text widget's label, which the script looks for
WHEEL_STEP = 1.2  # zoom factor per wheel notch (deltaY 100)
MIN_REGION_PX = 16.0  # the smallest region shown, frame px wide
OUT_W = 640  # a zoomed half is drawn about this wide, like the M zoom's

_SCRIPT = r"""
(function(){
  if (window.__ctrackPointer) return; window.__ctrackPointer = true;
  var LABEL = "%(label)s", seq = 0;
  function channel(){
    var l = Array.from(document.querySelectorAll('label')).find(function(e){ return e.textContent.trim() === LABEL; });
    if (!l) return null;
    var row = l.closest('.mantine-Flex-root'); if (row) row.style.display = 'none';
    return document.getElementById(l.htmlFor) || (row && row.querySelector('input'));
  }
  function send(s){
    var i = channel(); if (!i) return;
    seq += 1;  // a repeated message is still a change
    Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, 'value').set.call(i, s + ' ' + seq);
    i.dispatchEvent(new Event('input', {bubbles: true}));
  }
  function attach(){
    var c = document.querySelector('canvas[data-engine^="three.js"]');
    if (!c || !c.parentElement) { setTimeout(attach, 300); return; }
    var host = c.parentElement, drag = null, du = 0, dv = 0, queued = false;
    channel();
    host.addEventListener('wheel', function(e){
      var r = c.getBoundingClientRect();
      e.preventDefault(); e.stopPropagation();
      send('wheel ' + ((e.clientX - r.left) / r.width).toFixed(5) + ' ' + ((e.clientY - r.top) / r.height).toFixed(5)
           + ' ' + e.deltaY.toFixed(1));
    }, {capture: true, passive: false});
    host.addEventListener('contextmenu', function(e){ e.preventDefault(); }, {capture: true});
    host.addEventListener('pointerdown', function(e){
      if (e.button !== 1 && e.button !== 2) return;
      e.preventDefault(); e.stopPropagation();
      drag = {x: e.clientX, y: e.clientY, id: e.pointerId};
    }, {capture: true});
    window.addEventListener('pointermove', function(e){
      if (!drag || e.pointerId !== drag.id) return;
      var r = c.getBoundingClientRect();
      du += (e.clientX - drag.x) / r.width; dv += (e.clientY - drag.y) / r.height;
      drag.x = e.clientX; drag.y = e.clientY;
      e.stopPropagation();
      if (!queued) { queued = true; requestAnimationFrame(function(){
        queued = false; if (du || dv) send('pan ' + du.toFixed(5) + ' ' + dv.toFixed(5)); du = 0; dv = 0; }); }
    }, {capture: true});
    window.addEventListener('pointerup', function(e){
      if (drag && e.pointerId === drag.id) { drag = null; e.stopPropagation(); }
    }, {capture: true});
  }
  attach();
})();
"""


def plugin_html() -> str:
    """The HTML that installs the page script (once per page, however often it is rendered)."""
    js = _SCRIPT % {"label": CHANNEL_LABEL}
    return f'<img src="data:," alt="" style="display:none" onerror="{html.escape(js, quote=True)}">'


@dataclass(frozen=True)
class FreeZoom:
    """The region of the frame a tab shows after wheel zoom or pan: top-left and width in frame px
    (floats, so small pans add up); the height follows the frame's aspect, so the composite keeps
    its shape and a point stays under the cursor as the region changes."""

    x0: float
    y0: float
    w: float
    frame_w: int
    frame_h: int

    @property
    def h(self) -> float:
        return self.w * self.frame_h / self.frame_w

    @classmethod
    def of(cls, view: render.View) -> FreeZoom:
        """The region ``view`` shows (the fitted view, or the M zoom's crop), widened to the frame aspect."""
        rx, ry, rw, rh = view.region
        w = max(float(rw), rh * view.frame_w / view.frame_h)
        return cls(rx, ry, w, view.frame_w, view.frame_h).clamped()

    def clamped(self) -> FreeZoom:
        w = min(max(self.w, MIN_REGION_PX), float(self.frame_w))
        h = w * self.frame_h / self.frame_w
        x0 = min(max(self.x0, 0.0), self.frame_w - w)
        y0 = min(max(self.y0, 0.0), self.frame_h - h)
        return FreeZoom(x0, y0, w, self.frame_w, self.frame_h)

    @property
    def whole(self) -> bool:
        return self.w >= self.frame_w - 1e-6

    def view(self) -> render.View:
        """The :class:`~app.web.render.View` drawing this region (integer pixels, magnified to ~OUT_W)."""
        x0, y0 = int(math.floor(self.x0)), int(math.floor(self.y0))
        rw = max(1, min(int(round(self.w)), self.frame_w - x0))
        rh = max(1, min(int(round(self.h)), self.frame_h - y0))
        scale = max(min(OUT_W / rw, 12.0), 1.0)
        return render.View((x0, y0, rw, rh), scale, self.frame_w, self.frame_h)

    def zoom_about(self, fx: float, fy: float, factor: float) -> FreeZoom:
        """Magnified by ``factor`` (> 1 in) about frame point (fx, fy), which keeps its place in the region."""
        w = min(max(self.w / factor, MIN_REGION_PX), float(self.frame_w))
        k = w / self.w
        return FreeZoom(fx - (fx - self.x0) * k, fy - (fy - self.y0) * k, w, self.frame_w, self.frame_h).clamped()

    def pan(self, dx: float, dy: float) -> FreeZoom:
        """Moved by (dx, dy) frame px (content follows the pointer: the region moves the other way)."""
        return FreeZoom(self.x0 - dx, self.y0 - dy, self.w, self.frame_w, self.frame_h).clamped()


def wheel_factor(delta_y: float) -> float:
    """The zoom factor of one wheel event: ``WHEEL_STEP`` per notch (deltaY −100 zooms in)."""
    return float(WHEEL_STEP ** (-delta_y / 100.0))


class PointerChannel:
    """The page script and its hidden widget, built in the caller's GUI container; calls
    ``on_wheel(u, v, delta_y)`` and ``on_pan(du, dv)`` (canvas-normalised) for each message."""

    def __init__(self, gui: Any, *, on_wheel: Callable[[float, float, float], None],
                 on_pan: Callable[[float, float], None], on_error: Callable[[BaseException], None]) -> None:
        self.text = gui.add_text(CHANNEL_LABEL, initial_value="")
        self.html = gui.add_html(plugin_html())
        self._on_wheel, self._on_pan, self._on_error = on_wheel, on_pan, on_error

        @self.text.on_update
        def _(ev: Any) -> None:
            if ev.client is None:  # the server's own assignment echoed back
                return
            try:
                self.handle(str(self.text.value))
            except (ValueError, IndexError) as err:
                self._on_error(ValueError(f"pointer message {self.text.value!r}: {err}"))

    def handle(self, message: str) -> None:
        """One message from the page script (``wheel u v dy n`` or ``pan du dv n``)."""
        parts = message.split()
        if parts and parts[0] == "wheel":
            self._on_wheel(float(parts[1]), float(parts[2]), float(parts[3]))
        elif parts and parts[0] == "pan":
            self._on_pan(float(parts[1]), float(parts[2]))
        elif parts:
            raise ValueError(f"unknown kind {parts[0]!r}")

    def remove(self) -> None:
        self.text.remove()
        self.html.remove()
