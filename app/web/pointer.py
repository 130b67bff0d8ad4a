"""Wheel zoom at the cursor and drag-to-pan on the frame view (issue #19).

viser sends the server no wheel or pan events for the background image: the wheel and the right
drag only move viser's 3-D camera (camera-controls, which dollies towards its look-at point, not
the cursor, and whose moves the background ignores). So a small browser-side script, placed with
``gui.add_html`` (viser renders that HTML as-is, so an inline ``onerror`` handler runs), listens on
the canvas before the camera does and forwards

* ``wheel u v dy`` — the wheel over the canvas (canvas-normalised cursor, deltaY),
* ``pan du dv`` — a right- or middle-button drag, summed between messages (canvas-normalised),
* ``move u v`` / ``out`` — the pointer hovering over the canvas (the depth readout), or leaving it,

through a text widget whose row it hides (the one channel from a page script to the server that
viser offers). The server keeps each tab's zoomed region in frame pixels (:class:`FreeZoom`), so
the frame is re-rendered at full resolution for the region, and every click, drag and box
mapping goes through the same :class:`~app.web.render.View` as the M zoom's.
"""

from __future__ import annotations

import html
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from app.web import render

CHANNEL_LABEL = "__ctrack_pointer"  # the hidden text widget's label, which the script looks for
WHEEL_STEP = 1.2  # zoom factor per wheel notch (deltaY 100)
MIN_REGION_PX = 16.0  # the smallest region shown, frame px wide
OUT_W = 640  # a zoomed half is drawn about this wide, like the M zoom's

# The page script sends at most one message per GAP_MS (viser's GUI sender keeps one message per 50 ms
# window and replaces a waiting one with the newer: two of ours in one window lost the first, e.g. a
# pan step), each carrying everything queued since the last (wheel notches in order, the summed pan,
# the latest hover), and none within QUIET_MS of the user's last input elsewhere on the page (a
# checkbox, a slider, a typed number), whose own message must not be the one replaced.
GAP_MS = 70
QUIET_MS = 150

_SCRIPT = r"""
(function(){
  if (window.__ctrackPointer) return; window.__ctrackPointer = true;
  var LABEL = "%(label)s", GAP = %(gap)d, QUIET = %(quiet)d, seq = 0, input = null;
  var wheels = [], du = 0, dv = 0, hover = null, lastHover = null, lastSent = -1e9, lastOther = -1e9, timer = null;
  function channel(){
    if (input && input.isConnected) return input;
    var l = Array.from(document.querySelectorAll('label')).find(function(e){ return e.textContent.trim() === LABEL; });
    if (!l) return null;
    var row = l.closest('.mantine-Flex-root'); if (row) row.style.display = 'none';
    input = document.getElementById(l.htmlFor) || (row && row.querySelector('input'));
    return input;
  }
  function due(){ return Math.max(lastSent + GAP, lastOther + QUIET) - performance.now(); }
  function queue(){ if (!timer) timer = setTimeout(flush, Math.max(due(), 0)); }
  function flush(){
    timer = null;
    var wait = due();
    if (wait > 0) { timer = setTimeout(flush, wait); return; }
    var parts = wheels; wheels = [];
    if (du || dv) parts.push('pan ' + du.toFixed(5) + ' ' + dv.toFixed(5));
    du = 0; dv = 0;
    if (hover !== null && hover !== lastHover) { parts.push(hover); lastHover = hover; }
    hover = null;
    var i = channel(); if (!parts.length || !i) return;
    seq += 1;  // a repeated message is still a change
    lastSent = performance.now();
    Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, 'value').set.call(i, parts.join(';') + ' #' + seq);
    i.dispatchEvent(new Event('input', {bubbles: true}));
  }
  function attach(){
    var c = document.querySelector('canvas[data-engine^="three.js"]');
    if (!c || !c.parentElement) { setTimeout(attach, 300); return; }
    var host = c.parentElement, drag = null;
    channel();
    function uv(e){
      var r = c.getBoundingClientRect();
      return ((e.clientX - r.left) / r.width).toFixed(5) + ' ' + ((e.clientY - r.top) / r.height).toFixed(5);
    }
    ['input', 'change', 'click', 'pointerdown', 'pointerup', 'keydown'].forEach(function(kind){
      document.addEventListener(kind, function(e){
        if (e.target !== input && !host.contains(e.target)) lastOther = performance.now();
      }, true);
    });
    host.addEventListener('wheel', function(e){
      e.preventDefault(); e.stopPropagation();
      wheels.push('wheel ' + uv(e) + ' ' + e.deltaY.toFixed(1)); queue();
    }, {capture: true, passive: false});
    host.addEventListener('contextmenu', function(e){ e.preventDefault(); }, {capture: true});
    host.addEventListener('pointerdown', function(e){
      if (e.button !== 1 && e.button !== 2) return;
      e.preventDefault(); e.stopPropagation();
      drag = {x: e.clientX, y: e.clientY, id: e.pointerId};
    }, {capture: true});
    host.addEventListener('pointermove', function(e){
      if (drag || e.buttons) return;  // hover only: a drag is a box or a pan
      hover = 'move ' + uv(e); queue();
    }, {capture: true});
    host.addEventListener('pointerleave', function(){ hover = 'out'; queue(); });
    window.addEventListener('pointermove', function(e){
      if (!drag || e.pointerId !== drag.id) return;
      var r = c.getBoundingClientRect();
      du += (e.clientX - drag.x) / r.width; dv += (e.clientY - drag.y) / r.height;
      drag.x = e.clientX; drag.y = e.clientY;
      e.stopPropagation(); queue();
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
    js = _SCRIPT % {"label": CHANNEL_LABEL, "gap": GAP_MS, "quiet": QUIET_MS}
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


Hover = tuple[float, float] | None  # canvas-normalised pointer position, None once it left the canvas


class PointerChannel:
    """The page script and its hidden widget, built in the caller's GUI container; calls
    ``on_wheel(u, v, delta_y)`` and ``on_pan(du, dv)`` (canvas-normalised) for each message, and
    ``on_hover(uv)`` with the pointer's position over the canvas (None when it left).

    Hover is coalesced on the server too: viser runs update callbacks on a thread pool (the one the
    hotkeys' callbacks run on), so while one ``on_hover`` runs, newer positions only replace the one
    waiting, and it is called again with the latest; at most one pool thread is ever busy with it.
    """

    def __init__(self, gui: Any, *, on_wheel: Callable[[float, float, float], None],
                 on_pan: Callable[[float, float], None], on_error: Callable[[BaseException], None],
                 on_hover: Callable[[Hover], None] | None = None) -> None:
        self.text = gui.add_text(CHANNEL_LABEL, initial_value="")
        self.html = gui.add_html(plugin_html())
        self._on_wheel, self._on_pan, self._on_error, self._on_hover = on_wheel, on_pan, on_error, on_hover
        self._hover_lock = threading.Lock()
        self._hover_pending = False
        self._hover_latest: Hover = None

        @self.text.on_update
        def _(ev: Any) -> None:
            if ev.client is None:  # the server's own assignment echoed back
                return
            try:
                self.handle(str(self.text.value))
            except (ValueError, IndexError) as err:
                self._on_error(ValueError(f"pointer message {self.text.value!r}: {err}"))

    def handle(self, message: str) -> None:
        """One message from the page script: commands separated by ``;`` (``wheel u v dy``,
        ``pan du dv``, ``move u v``, ``out``), then `` #n`` (a counter, so a repeat is a change)."""
        hover: list[Hover] = []
        for command in message.split("#", 1)[0].split(";"):
            parts = command.split()
            if not parts:
                continue
            if parts[0] == "wheel":
                self._on_wheel(float(parts[1]), float(parts[2]), float(parts[3]))
            elif parts[0] == "pan":
                self._on_pan(float(parts[1]), float(parts[2]))
            elif parts[0] == "move":
                hover.append((float(parts[1]), float(parts[2])))
            elif parts[0] == "out":
                hover.append(None)
            else:
                raise ValueError(f"unknown kind {parts[0]!r}")
        if hover:
            self.hover(hover[-1])

    def hover(self, uv: Hover) -> None:
        """Hand the latest pointer position to ``on_hover``: now, or to the call already running."""
        if self._on_hover is None:
            return
        with self._hover_lock:
            self._hover_latest = uv
            if self._hover_pending:
                return  # the running call picks this one up
            self._hover_pending = True
        while True:
            with self._hover_lock:
                uv = self._hover_latest
            try:
                self._on_hover(uv)
            except Exception as err:  # noqa: BLE001 - a failed readout is a notification, the loop ends cleanly
                with self._hover_lock:
                    self._hover_pending = False
                self._on_error(err)
                return
            with self._hover_lock:
                if self._hover_latest == uv:
                    self._hover_pending = False
                    return

    def remove(self) -> None:
        self.text.remove()
        self.html.remove()
