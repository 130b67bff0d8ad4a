"""The Live tab of ``ctrack serve --live SOURCE``: the stream as it happens, with the tracker's box, its
feedback state and Table 1 row; a box drawn on the image starts (or restarts) the tracker; Record saves
a new session.

One :class:`~app.live.service.LiveService` per server runs the shared live loop
(:class:`app.live.run.LiveTracker`, the one ``ctrack live`` runs). Its loop thread only hands each frame
to the server's :class:`~app.web.live_display.LiveDisplay` (its own thread: it draws and JPEG-encodes the
newest frame once per canvas size and sends it to every tab showing the stream, see there); this module
is each tab's widgets, the floor-calibration fold, the status lines and ``on_serve``.

**Frame-to-screen latency** (shown per tab): from the moment the host received the frame from the
camera (``CapturedFrame.received_s``) to the moment this tab's page had taken its image — tracked,
drawn, JPEG-encoded, sent, and applied by the page (its answer to the round trip that follows the
image, see :class:`~app.web.live_display.BrowserPacer`). It covers the capture hand-off, the tracker's
step, the display thread, drawing, encoding, the network both ways and the page's message queue; not
the browser's JPEG decode and paint after that (a few ms), nor the sensor's own exposure and USB
transfer before the host got the frame.

**Floor calibration** (robot guidance, issue #18 §3): *Pick 4 floor points*, click four points of the
floor on the colour image (numbered marks appear on the stream, in every tab), type each one's floor
coordinates in metres, *Save floor calibration*: the image→floor homography
(:class:`sessions.floor.FloorHomography`) is used by the running loop at once (the status names the
tracked target's floor position; the guide messages carry it), saved to ``<home>/floor/live.json``
(``--live-floor`` loads it next time) and given to each recording saved from then on as its session's
calibration (``<home>/floor/<session>.json``).

While a tab shows the stream it owns that tab's canvas (``ClientView.canvas_owner``): the Annotate
tab's frames are not drawn and its box gestures are ignored; untick *Show the live stream* (or open the
recorded session) to annotate. A watch-only viewer (``--viewer-token``) sees the stream and the status,
has no Start/Stop/Record controls, and a box drawn on a viewer's tab is refused (``for_editors``).
"""

from __future__ import annotations

import argparse
import collections
import functools
import sys
import threading
import weakref
from pathlib import Path
from typing import Any

import numpy as np

from app.live.service import LiveFrame, LiveService, ServiceStatus
from app.tuning.access import for_editors
from app.web import render
from app.web.context import PANELS, AppContext, ClientView, Panel, PanelSpec, register_panel
from app.web.live_display import BrowserPacer, LiveDisplay, LiveImage
from sessions.floor import FloorHomography, FloorPlane
from tracker.feedback import ROWS_BY_ID

TAB = "Live"
#: The window of the latency shown, s.
LATENCY_WINDOW_S = 2.0

_DISPLAYS: weakref.WeakKeyDictionary[AppContext, LiveDisplay] = weakref.WeakKeyDictionary()

FLOOR_POINTS = 4  # the clicks a floor calibration takes (the homography is exact through 4)
#: Floor coordinates the four fields start with (m): a 1 m square, to show the format.
FLOOR_DEFAULTS = ((0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0))


def floor_in_use(floor: Any, path: Any) -> str:
    """What floor calibration the stream uses, for the calibration fold."""
    if floor is None:
        return "*No floor calibration in use.*"
    if isinstance(floor, FloorHomography):
        what = f"a homography through {len(floor.image_px)} clicked points"
    else:
        what = f"a floor plane fitted to depth (rms {floor.inlier_rms_m * 100:.1f} cm)"
    saved = f", saved in `{path}`" if path is not None and Path(path).is_file() else ""
    return f"In use: {what}{saved}."


def floor_line(st: ServiceStatus, last: LiveFrame | None) -> str:
    """Where the tracked target is on the floor (or why that is not known)."""
    if st.floor is None:
        return "Floor position: no floor calibration (*Floor calibration* below, or `--live-floor`)"
    if last is None or last.box is None:
        return "Floor position: no target tracked"
    if last.floor_m is None:
        return "Floor position: not known for this frame"
    x, y = last.floor_m
    xyz = "" if last.xyz_m is None else " · camera XYZ (" + ", ".join(f"{c:.2f}" for c in last.xyz_m) + ") m"
    return f"Target on the floor: **x = {x:.3f} m, y = {y:.3f} m**{xyz}"


def status_markdown(st: ServiceStatus, latency: tuple[float, float] | None, not_drawn: int,
                    last: LiveFrame | None = None, busy: int = 0) -> str:
    """The Live tab's status: source and phase, state and Table 1 row, rates, skips, latency, floor
    position, recording."""
    live = st.live
    lines = [f"**Live: {st.phase}** · `{st.uri}`"]
    if live is not None and live.frame >= 0:
        row = "" if live.row is None else f" · Table 1 row **{live.row}**"
        fps = "" if live.fps != live.fps else f" · {live.fps:.1f} fps"
        lines.append(f"State **{live.state}**{row} · frame {live.frame}{fps}")
        table_row = ROWS_BY_ID.get(live.row) if live.row is not None else None
        if table_row is not None:  # what the row measured and did, as Table 1 prints it
            lines.append(f"Row {live.row}: {table_row.text}")
        lines.append(f"Skipped **{live.skipped}** frame(s) while the tracker was busy (it always takes the newest) · "
                     f"source dropped {live.source_dropped} · not drawn {not_drawn}"
                     + (f" · {busy} not sent here (this browser was still busy)" if busy else ""))
    if latency is not None:
        tracker = ("" if live is None or live.latency_ms != live.latency_ms
                   else f"; {live.latency_ms:.0f} ms of it to the tracker's result")
        lines.append(f"Frame-to-screen latency **{latency[0]:.0f} ms** (max {latency[1]:.0f} ms, last "
                     f"{LATENCY_WINDOW_S:g} s): camera frame received → tracked → image taken by this browser"
                     f"{tracker}")
    if live is not None and live.frame >= 0:
        lines.append(floor_line(st, last))
    rec = st.recording
    if rec is not None:
        lines.append(f"● Recording **{rec.written} frame(s), {rec.seconds:.1f} s** → `{rec.path}`"
                     + (f" ({rec.dropped} dropped: the disk fell behind)" if rec.dropped else ""))
    elif st.saved is not None:
        lines.append(f"Saved {st.saved.line()} — annotate it in the other tabs (*Open the recorded session*)")
    if st.error:
        lines.append(f"⚠ {st.error}")
    return "  \n".join(lines)


class LivePanel(Panel):
    """One tab's Live panel; see the module docstring."""

    def __init__(self, view: ClientView) -> None:
        super().__init__(view)
        self.display = _DISPLAYS[view.ctx.server]
        self.service = self.display.service
        gui = view.client.gui
        self.status = gui.add_markdown("**Live:** starting…")
        self.show_live = gui.add_checkbox("Show the live stream", initial_value=True,
                                          hint="Off: the canvas shows the Annotate tab's frames again")
        self._latency: collections.deque[tuple[float, float]] = collections.deque()
        self._geometry: tuple[render.View, render.Letterbox, LiveFrame] | None = None  # of the image on screen
        self._send_lock = threading.Lock()
        self.pacer = BrowserPacer(self.send, view.page_round_trip, self._taken, name=f"live-pacer-{view.author}")
        self.start = self.stop = self.record = self.stop_record = self.open_saved = self.name = None
        self.save_floor: Any = None
        self.save_plane: Any = None
        if view.is_viewer:
            gui.add_markdown("*View only: you are watching the live demo.*")
        else:
            gui.add_markdown("Drag a box on the **colour** image to start tracking it; drag again to restart.")
            self.start = gui.add_button("Start stream", hint="Start the source again (a replay from its start)")
            self.stop = gui.add_button("Stop stream", color="red")
            self.name = gui.add_text("Recording name", initial_value="", hint="Empty: live-DATE-TIME")
            self.record = gui.add_button("Record", color="red", hint="Record into a new session (Princeton layout)")
            self.stop_record = gui.add_button("Stop recording")
            self.open_saved = gui.add_button("Open the recorded session", disabled=True,
                                             hint="Open the last recording in this tab's Annotate/Review tabs")
            self._floor_gui(gui)
            self.start.on_click(for_editors(view, "Start failed")(lambda _ev: self.service.start()))
            self.stop.on_click(for_editors(view, "Stop failed")(lambda _ev: self.service.stop()))
            self.record.on_click(for_editors(view, "Record failed")(lambda _ev: self._record()))
            self.stop_record.on_click(for_editors(view, "Stop recording failed")(lambda _ev: self._stop_record()))
            self.open_saved.on_click(for_editors(view, "Open failed")(lambda _ev: self._open_saved()))

        @self.show_live.on_update
        def _(_ev) -> None:
            self._take_or_release()

        @view.client.scene.on_rect_select()
        @for_editors(view, "Box not used")
        def _(ev) -> None:
            self._on_rect(ev.screen_min, ev.screen_max)

        @view.client.scene.on_click()
        @for_editors(view)  # a viewer's click picks nothing (silently: a click is not an edit attempt)
        def _(ev) -> None:
            self.floor_click(tuple(ev.screen_pos))

        self._take_or_release()
        self.display.add(self)

    # -- canvas ---------------------------------------------------------------------------------------
    @property
    def showing(self) -> bool:
        return bool(self.show_live.value)

    def _take_or_release(self) -> None:
        if self.showing:
            self.view.canvas_owner = TAB
        elif self.view.canvas_owner == TAB:
            self.view.release_canvas()

    def offer(self, shown: LiveImage) -> None:
        """A drawn and encoded frame for this tab: through its pacer, or at once if it is drawn for another
        canvas size than the image on screen (the first frame, a resized window)."""
        if self._geometry is None or self._geometry[1] != shown.letterbox:
            self.pacer.send_now(shown)
        else:
            self.pacer.offer(shown)

    def send(self, shown: LiveImage) -> bool:
        """Queue a drawn and encoded frame to this tab (its pacer calls this); False: not shown here."""
        if not self.showing:
            return False
        try:
            with self._send_lock:
                if self._geometry is not None and shown.frame.frame.received_s < self._geometry[2].frame.received_s:
                    return False  # the pacer's frame is older than one sent meanwhile (send_now)
                # The message viser's set_background_image would build, from bytes encoded once for
                # every tab of this canvas size (viser 1.1 has no public call taking encoded bytes).
                self.view.client.scene._websock_interface.queue_message(shown.message)  # noqa: SLF001
                self._geometry = (shown.view, shown.letterbox, shown.frame)
        except Exception:  # noqa: BLE001 - the tab has gone; it is removed on disconnect
            return False
        return True

    def _taken(self, shown: LiveImage, when: float) -> None:
        ms = (when - shown.frame.frame.received_s) * 1e3
        self.display.taken(shown, ms)
        self._latency.append((when, ms))
        while len(self._latency) > 1 and self._latency[0][0] < when - LATENCY_WINDOW_S:
            self._latency.popleft()  # the newest stays: a slow page still shows its last figure

    # -- floor calibration ----------------------------------------------------------------------------
    def _floor_gui(self, gui: Any) -> None:
        with gui.add_folder("Floor calibration (robot guidance)", expand_by_default=False):
            self.floor_help = gui.add_markdown(
                "*Pick 4 floor points*, click four points **of the floor** on the colour image, type where each "
                "is on the floor (metres), then *Save*: the tracked target's floor position is shown above and "
                "sent to the robot.")
            self.pick = gui.add_button("Pick 4 floor points", hint="The next four clicks on the colour image")
            self.floor_points_md = gui.add_markdown("")
            self.floor_fields = [gui.add_vector2(f"Floor point {k + 1} [m]", initial_value=FLOOR_DEFAULTS[k], step=0.01)
                                 for k in range(FLOOR_POINTS)]
            self.save_floor = gui.add_button("Save floor calibration", disabled=True, color="green",
                                             hint="The image-to-floor homography through the four points")
            self.save_plane = gui.add_button("Save as floor plane (depth)", disabled=True,
                                             hint="The floor plane fitted to this frame's depth, its axes fixed by the "
                                                  "four points: no parallax for a target above the floor (needs the "
                                                  "source's intrinsics)")
        editors = functools.partial(for_editors, self.view)
        self.pick.on_click(editors("Cannot pick floor points")(lambda _ev: self.start_picking()))
        self.save_floor.on_click(editors("Floor calibration not saved")(lambda _ev: self.calibrate()))
        self.save_plane.on_click(editors("Floor plane not saved")(lambda _ev: self.calibrate(plane=True)))
        self._show_floor_points()

    def start_picking(self) -> None:
        d = self.display
        d.floor_points, d.picking = [], True
        self._show_floor_points()

    def floor_click(self, uv: tuple[float, float]) -> None:
        """A click on the stream: the next floor point while picking (on either half: one frame pixel)."""
        d = self.display
        if not d.picking or not self.showing or self._geometry is None:
            return
        view, box, _ = self._geometry
        x, y, half = render.canvas_to_frame(uv[0], uv[1], view, box)
        if half < 0:
            return
        d.floor_points = [*d.floor_points, (x, y)][:FLOOR_POINTS]
        d.picking = len(d.floor_points) < FLOOR_POINTS
        for p in d.panels:
            p._show_floor_points()

    def _show_floor_points(self) -> None:
        if self.save_floor is None:
            return
        pts = self.display.floor_points
        listed = " · ".join(f"{k + 1}: ({x:.0f}, {y:.0f}) px" for k, (x, y) in enumerate(pts))
        if self.display.picking:
            text = f"Click floor point **{len(pts) + 1}** of {FLOOR_POINTS} on the colour image. {listed}"
        elif len(pts) == FLOOR_POINTS:
            text = f"Clicked {listed}. Type their floor coordinates, then *Save*."
        else:
            text = floor_in_use(getattr(self.service, "floor", None), getattr(self.service, "floor_file", None))
        try:
            self.floor_points_md.content = text
            self.save_floor.disabled = self.save_plane.disabled = len(pts) != FLOOR_POINTS
        except Exception:  # noqa: BLE001 - the tab has gone
            pass

    def calibrate(self, *, plane: bool = False) -> FloorHomography | FloorPlane:
        """The homography from the clicked points and the typed floor coordinates (``plane``: the floor
        plane fitted to the depth of the frame shown, anchored by them), handed to the stream."""
        pts = self.display.floor_points
        if len(pts) != FLOOR_POINTS:
            raise ValueError(f"click {FLOOR_POINTS} floor points first ({len(pts)} clicked)")
        floor_m = [tuple(float(c) for c in f.value) for f in self.floor_fields]
        if len(set(floor_m)) != FLOOR_POINTS:
            raise ValueError("two floor points have the same floor coordinates: type each point's own")
        calib: FloorHomography | FloorPlane
        if plane:
            k = self.service.intrinsics()
            shown = self._geometry[2].frame if self._geometry is not None else None
            if k is None or shown is None or shown.depth_m is None:
                raise ValueError("the floor plane needs the frame's depth and the camera's intrinsics "
                                 f"({'no intrinsics from this source' if k is None else 'no depth in this frame'}); "
                                 "Save floor calibration makes the homography from the points alone")
            calib = FloorPlane.fit(shown.depth_m, k).anchored(pts, floor_m, k)
        else:
            calib = FloorHomography.from_points(pts, floor_m)
        path = self.service.set_floor(calib)
        self.display.floor_points = []
        for p in self.display.panels:
            p._show_floor_points()
        where = f" → `{path}`" if path is not None else ""
        what = f"floor plane, {FLOOR_POINTS} anchor points" if plane else f"{FLOOR_POINTS} points"
        self.view.notify("Floor calibration saved", f"{what}{where}", colour="green", seconds=6.0)
        return calib

    def _on_rect(self, uv_min: Any, uv_max: Any) -> None:
        if not self.showing or self._geometry is None:
            return  # the canvas is the Annotate tab's
        view, box, shown = self._geometry
        got = render.canvas_rect_to_box(tuple(uv_min), tuple(uv_max), view, box)
        if got is None:
            return
        self.service.init_box(got, shown.frame)  # on the frame it was drawn on, not the newest
        self.view.notify("Tracking", f"from the box drawn at ({got.x:.0f}, {got.y:.0f}) {got.w:.0f}×{got.h:.0f}",
                         colour="green", seconds=2.0)

    # -- status and recording -------------------------------------------------------------------------
    def show_status(self, st: ServiceStatus, not_drawn: int, last: LiveFrame | None = None) -> None:
        lat = [ms for _, ms in self._latency]
        latency = (float(np.median(lat)), max(lat)) if lat else None
        text = status_markdown(st, latency, not_drawn, last, self.pacer.replaced)
        try:
            if self.status.content != text:
                self.status.content = text
            if self.record is not None and self.stop_record is not None and self.open_saved is not None:
                recording = st.recording is not None
                self.record.disabled = recording or st.phase != "streaming"
                self.stop_record.disabled = not recording
                self.open_saved.disabled = st.saved is None
        except Exception:  # noqa: BLE001 - the tab has gone
            pass

    def _record(self) -> None:
        out = self.service.start_recording(self.name.value if self.name is not None else None)
        if self.name is not None:
            self.name.value = ""
        self.view.notify("Recording", f"into {out}", colour="red", seconds=3.0)

    def _stop_record(self) -> None:
        saved = self.service.stop_recording()
        if saved is not None:
            self.view.notify("Recording saved", saved.line(), colour="green", seconds=6.0)

    def _open_saved(self) -> None:
        saved = self.service.status().saved
        if saved is None:
            raise ValueError("nothing has been recorded yet")
        self.view.ctx.open_session(saved.session)
        self.show_live.value = False  # fires on_update: the canvas shows the session's frames

    def close(self) -> None:
        self.pacer.close()
        self.display.remove(self)


def on_serve(ctx: AppContext, _server: Any, args: argparse.Namespace | None) -> None:
    """With ``--live SOURCE``: start the stream and add the Live tab (first); without, nothing changes."""
    uri = getattr(args, "live", None)
    if uri is None:
        return
    from app.commands.record import open_source_arg
    from app.running import load_params

    from app.live.guide import open_guide
    from sessions.floor import load_calibration

    tracker = getattr(args, "live_tracker", None) or "rgbd"
    params = load_params(tracker, None, getattr(args, "live_preset", None) or "default")
    floor_path = getattr(args, "live_floor", None)
    floor_file = ctx.config.home / "floor" / "live.json"  # where the Live tab saves its calibration
    if floor_path is None and floor_file.is_file():
        floor_path = floor_file  # the one calibrated in the Live tab last time
        print(f"ctrack serve: live: floor calibration from {floor_file}", file=sys.stderr, flush=True)
    floor = load_calibration(floor_path) if floor_path is not None else None
    guides = [open_guide(url) for url in getattr(args, "live_guide", None) or []]
    for g in guides:
        print(f"ctrack serve: live: guide stream on {g.url}", file=sys.stderr, flush=True)
    service = LiveService(uri, open_source_arg, tracker, params, store=ctx.store,
                          recordings=ctx.config.home / "recordings", guides=guides, floor=floor,
                          floor_file=floor_file)
    display = LiveDisplay(service)
    said: list[str | None] = [None]

    def changed() -> None:
        display.poke()
        error = service.status().error
        if error is not None and error != said[0]:  # the operator's console hears it too, once
            print(f"ctrack serve: live: {error}", file=sys.stderr, flush=True)
        said[0] = error

    service.on_frame, service.on_change = display.offer, changed
    _DISPLAYS[ctx] = display
    spec = PanelSpec("live", TAB, -10, LivePanel, viewer_safe=True)
    register_panel(spec)

    def close() -> None:
        service.close()
        display.close()
        for g in guides:
            g.close()
        if spec in PANELS:  # a later server in this process without --live has no Live tab
            PANELS.remove(spec)
        report = display.report()
        if report is not None:
            print(f"ctrack serve: {report}", file=sys.stderr, flush=True)

    ctx.on_close(close)
    print(f"ctrack serve: live: starting {uri} through {tracker} (Live tab)", file=sys.stderr, flush=True)
    service.start()
