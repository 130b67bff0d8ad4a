"""What one tab draws (no browser): the GT box kinds, the state banner, the enhanced-depth toggle.

A :class:`ClientView` on a real session store, with a stand-in client that keeps the images the
tab hands to viser, so the assertions are on the pixels that would be sent.
"""

from __future__ import annotations

import re
import threading
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from app.web import render
from app.web.context import ClientView
from app.web.framecache import enhance_function
from tests.web_view_fixtures import H, N, OCCLUDED, W, Client, depth_image, panels, view, wait  # noqa: F401 - fixtures
from tracker.types import BoxXYWH


def _gt_draw(view: ClientView, index: int) -> render.BoxDraw:
    (d,) = view.overlay_boxes(index)
    return d


def test_keyframes_interpolated_and_initial_box_are_drawn_differently(view: ClientView) -> None:
    gt = view.ctx.gt
    gt.set_box(2, BoxXYWH(10, 10, 20, 20), "t")
    gt.set_box(6, BoxXYWH(30, 20, 20, 20), "t")
    first, mid, key = _gt_draw(view, 2), _gt_draw(view, 4), _gt_draw(view, 6)
    assert (first.colour, first.label, first.dashed) == (render.COLOUR_INITIAL, "init", False)
    assert (mid.colour, mid.label, mid.dashed) == (render.COLOUR_INTERPOLATED, "interp", True)
    assert mid.box == pytest.approx(BoxXYWH(20, 15, 20, 20))
    assert (key.colour, key.label, key.dashed) == (render.COLOUR_KEYFRAME, "GT", False)
    assert len({first.colour, mid.colour, key.colour}) == 3
    # Touching the interpolated frame makes it a keyframe: drawn solid from then on.
    gt.set_occluded(4, True, "t")
    touched = _gt_draw(view, 4)
    assert (touched.colour, touched.label, touched.dashed) == (render.COLOUR_KEYFRAME, "GT occl", False)
    assert view.overlay_boxes(7) == [] and view.overlay_boxes(0) == []


def test_frames_without_a_box_carry_a_state_banner(view: ClientView) -> None:
    gt = view.ctx.gt
    gt.set_box(1, BoxXYWH(10, 10, 20, 20), "t")
    gt.set_absent(3, "t")
    gt.set_absent(4, "t", out_of_view=True)
    assert view.state_banner(1) is None
    assert view.state_banner(3)[0] == "ABSENT"
    assert view.state_banner(4)[0] == "OUT OF VIEW"
    assert view.state_banner(5)[0] == "unlabelled"


def test_enhanced_depth_toggle_swaps_the_depth_half_only(view: ClientView) -> None:
    # A canvas of the composite's own size: no padding, no scaling, so the halves are compared exactly.
    view.set_canvas(2.0 * W, float(H))
    sent = view.client.scene.images
    view.goto(5)
    plain = sent[-1]
    assert plain.shape == (H, 2 * W, 3)
    depth = view.ctx.sequence.load_depth(5)  # as stored (millimetre PNG), not the float ramp written
    colourised = cv2.cvtColor(render.colourise_depth(depth, (H, W)), cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(plain[:, W:], colourised)
    view.enhanced = True
    view.request_redraw()
    enhanced = sent[-1]
    grey = cv2.cvtColor(enhance_function()(depth), cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(enhanced[:, W:], grey)
    assert not np.array_equal(enhanced[:, W:], plain[:, W:])
    assert (enhanced[:, W:, 0] == enhanced[:, W:, 1]).all()  # the paper's enhanced depth is grey
    assert (enhanced[210, W + 120] == 0).all() and (plain[210, W + 120] == 0).all()  # no reading stays black
    np.testing.assert_array_equal(enhanced[:, :W], plain[:, :W])  # the colour half is untouched
    view.enhanced = False
    view.request_redraw()
    np.testing.assert_array_equal(sent[-1], plain)


@pytest.mark.slow
def test_saved_indicator_says_not_saved_when_the_store_write_fails(panels, monkeypatch) -> None:
    from sessions.errors import StoreError

    view, player, annotate = panels
    store = view.ctx.store
    view.goto(3)
    annotate.xy.value, annotate.wh.value = (10.0, 12.0), (30.0, 20.0)  # as typed in the number fields
    wait(lambda: (a := store.get_annotation("v", 3)) is not None and a.box == BoxXYWH(10, 12, 30, 20), "box stored")
    wait(lambda: player.saved.content.startswith("**Saved**"), "saved indicator")

    def locked(*_args, **_kwargs):
        raise StoreError("session 'v': database is locked")

    monkeypatch.setattr(store, "annotate", locked)
    annotate.xy.value = (40.0, 12.0)
    wait(lambda: player.saved.content.startswith("**NOT SAVED**"), "not-saved indicator")
    assert "database is locked" in player.saved.content
    wait(lambda: any("Box not saved" in n[0] for n in view.client.notes), "the error notification")
    assert store.get_annotation("v", 3).box.x == 10  # nothing was written
    monkeypatch.undo()
    annotate.xy.value = (41.0, 12.0)
    wait(lambda: player.saved.content.startswith("**Saved**"), "saved again once the store takes the write")
    assert store.get_annotation("v", 3).box.x == 41


def test_a_refused_action_is_a_notification_not_a_failed_save(panels) -> None:
    from app.web.panels import writes

    view, player, annotate = panels
    view.goto(5)
    annotate.set_box(BoxXYWH(5, 5, 10, 10))
    shown = player.saved.content
    assert shown.startswith("**Saved**")
    view.goto(6)  # unlabelled: nothing to flag occluded

    writes(view, "Not saved")(annotate.toggle_occluded)()
    assert player.saved.content == shown  # the earlier save still stands
    assert any(n[0] == "Not saved" and "no box to flag occluded" in n[1] for n in view.client.notes)


def test_playback_sends_the_next_frame_only_once_the_page_took_the_last(panels) -> None:
    """viser queues whatever is sent: playing faster than a busy page (or a slow link) takes frames would
    fill its queue, and the user's own clicks would wait behind it. The page here takes 0.1 s a frame,
    three frame periods: playback skips frames instead, and never has two on their way."""
    view, player, _ = panels
    page = view.client.local_storage
    page.answer_s = 0.1
    player.toggle_play()
    wait(lambda: not player.playing, "the end of playback", timeout_s=60)
    assert view.index == N - 1  # it played to the end, in real time
    assert page.most_untaken == 1 and page.round_trips >= 1
    assert len(view.client.scene.images) < N  # frames were skipped, not queued


def test_stepping_latency_is_kept_apart_from_playback_frames(view: ClientView) -> None:
    view.set_canvas(2.0 * W, float(H))
    stats = view.ctx.latency
    view.goto(1)
    view.goto(2, playback=True)
    view.goto(3, playback=True)
    stats.add_playback(2, 0.5)
    assert len(stats.samples) == 1 and len(stats.play_samples) == 2
    line = stats.report()
    assert "over 1 inputs" in line and "playback 4.0 frames/s over 0.5 s" in line and "tick-to-image" in line


def test_the_slider_following_the_cursor_never_moves_it_back(panels) -> None:
    # on_frame sets the slider to the frame it read; a key press handled meanwhile has moved the
    # cursor on. viser runs the slider's callback for that assignment too (no client): it must not
    # "go" to the stale value (it did: quick presses stepped back and were lost).
    view, player, _ = panels
    view.goto(3)
    view.index = 5
    player.slider.value = 3
    assert view.index == 5


def test_a_step_starts_from_the_cursor_as_it_is_when_the_step_is_made(view: ClientView) -> None:
    import threading
    import time

    view.set_canvas(2.0 * W, float(H))
    with view._cursor_lock:  # another move is being made: the step must wait for it, then count from it
        t = threading.Thread(target=view.step, args=(1,))
        t.start()
        time.sleep(0.2)
        view.index = 6
    t.join(5)
    assert view.index == 7
    view.step(-100)
    assert view.index == 0  # clamped
    view.step(10**9)
    assert view.index == N - 1


@pytest.mark.slow
def test_review_flags_show_in_the_status_line_until_confirmed(panels) -> None:
    from app.web.panels import ReviewPanel

    view, player, _ = panels
    review = ReviewPanel(view)
    view.panels.append(review)
    gt = view.ctx.gt
    gt.set_box(0, BoxXYWH(10, 10, 20, 20), "t")  # the reference: the target's depth on frame 0
    gt.set_box(N - 1, BoxXYWH(10, 10, 20, 20), "t")  # 1..N-2 interpolated between them
    review.run_scan()
    # The occluder's frames; and the box's median depth jumps onto it (7) and back off it (9).
    kinds = sorted((i, " ".join(t.split(": ")[1].split()[:2])) for i, t in review.items)
    assert kinds == [(7, "depth jump"), (7, "possibly occluded"), (8, "possibly occluded"), (9, "depth jump")]
    for i in range(N):
        view.index = i
        player.on_frame()
        status = player.status.content
        assert ("Review: **possibly occluded" in status) == (i in OCCLUDED), (i, status)
        assert ("depth jump" in status) == (i in (7, 9)), (i, status)
    gt.set_occluded(OCCLUDED[0], True, "t")  # the annotator confirms: no longer a question
    view.index = OCCLUDED[0]
    player.on_frame()
    assert "possibly occluded" not in player.status.content and ", occluded)" in player.status.content
    review.on_session()  # another session: the flags named this one's frames
    view.index = OCCLUDED[1]
    player.on_frame()
    assert "Review:" not in player.status.content and review.items == []


def _feedback_tab(view):
    """The Feedback tab's panel over a tuning state of its own, added to the tab's panels; with the state."""
    from app.tuning.feedback_panel import FeedbackPanel
    from app.tuning.state import TuningState

    state = TuningState(view.ctx)
    view.ctx.on_close(state.close)
    view.ctx.tuning = state
    feedback = FeedbackPanel(view)
    view.panels.append(feedback)
    return feedback, state


def test_the_feedback_jump_slider_following_the_cursor_never_moves_it_back(panels) -> None:
    # The Feedback tab's "Jump to frame" slider follows the cursor the same way (set on every frame).
    view, _, _ = panels
    feedback, _ = _feedback_tab(view)
    view.goto(3)
    view.index = 5
    feedback.jump.value = 3
    assert view.index == 5


def test_a_session_whose_folder_changed_says_so_when_opened(panels) -> None:
    # Same frame count and size (so the store opens it), other pixels: the boxes may be off the target.
    from app.web.panels import SessionPanel

    view, _, _ = panels
    ctx = view.ctx
    assert ctx.sequence_problems == ()
    for png in sorted((ctx.sequence.path / "colour").glob("*.png")):
        cv2.imwrite(str(png), np.full((H, W, 3), 200, np.uint8))
    ctx.open_session("v")
    assert ctx.sequence_problems and all("differ" in p for p in ctx.sequence_problems)
    session = SessionPanel(view)
    view.panels.append(session)
    assert "Sequence changed since this session was made" in session.current.content
    assert any(n[0] == "Sequence changed" for n in view.client.notes)


def test_the_help_tab_shows_static_help_and_names_only_real_hotkeys(panels, monkeypatch) -> None:
    import re

    from app.web.help import HELP_FILE, HelpPanel
    from app.web.panels import AnnotatePanel, PlayerPanel, PropagatePanel

    view, _, _ = panels
    gui = view.client.gui
    keys: set[str] = set()
    real_add = gui.add_command

    def recording_add(label, hotkey=None, modifier=None, **kw):
        keys.add(hotkey.upper() if modifier is None else f"{modifier}+{hotkey}".upper())
        return real_add(label, hotkey=hotkey, modifier=modifier, **kw)

    monkeypatch.setattr(gui, "add_command", recording_add)
    for cls in (PlayerPanel, AnnotatePanel, PropagatePanel):
        view.panels.append(cls(view))
    page = HelpPanel(view).page.content
    assert page == HELP_FILE.read_text(encoding="utf-8") and "#### Annotate a sequence" in page
    letters = set(re.findall(r"\*\*([A-Z])\*\*", page))
    assert letters >= {"A", "O", "V", "P", "C", "M"} and letters <= keys, letters - keys
    assert {"CMD/CTRL+Z", "CMD/CTRL+SHIFT+Z", "SPACE", "HOME", "END", "DELETE"} <= keys


def test_long_sequence_paths_keep_their_end_in_the_session_header() -> None:
    from app.web.panels import short_path

    assert short_path("/data/seq") == "/data/seq"
    long = "/srv/ctrack-data/imports/0f3a9c2e5b7d41a8/recordings/kinect_lab_2026-12-01/walk_03"
    shown = short_path(long)
    assert len(shown) == 44 and shown.startswith("…") and shown.endswith("kinect_lab_2026-12-01/walk_03")


def test_zoom_on_a_frame_still_to_be_drawn_centres_on_the_nearest_labelled_box(view: ClientView) -> None:
    gt = view.ctx.gt
    view.goto(0)
    assert view.zoom_target() is None  # nothing labelled yet: the zoom has nothing to centre on
    gt.set_box(2, BoxXYWH(10, 10, 20, 20), "t")
    gt.set_box(9, BoxXYWH(40, 30, 20, 20), "t")
    gt.set_absent(8, "t")
    view.goto(0)
    assert view.zoom_target() == BoxXYWH(10, 10, 20, 20)
    view.goto(7)  # frame 8 is absent, 9 is labelled: 9 is nearer than 2
    assert view.zoom_target() == BoxXYWH(40, 30, 20, 20)
    view.goto(9)
    assert view.zoom_target() == BoxXYWH(40, 30, 20, 20)


def test_a_viewer_gets_no_editing_panel_and_its_forged_edits_are_refused(view) -> None:
    import viser

    from app.tuning.state import TuningState
    from app.tuning.tune_panel import TunePanel
    from app.web.context import PanelSpec, ViewerNotice
    from app.web.panels import AnnotatePanel

    ctx = view.ctx
    ctx.client_is_viewer = lambda _client: True  # what app.tuning.access installs for a viewer's token
    server = viser.ViserServer(port=0, verbose=False)
    try:
        client = Client()
        client.gui = server.gui
        viewer = ClientView(ctx, client)  # type: ignore[arg-type]
        assert viewer.is_viewer and not view.is_viewer  # fixed when the tab is made
        assert isinstance(PanelSpec("annotate", "Annotate", 10, AnnotatePanel).build(viewer), ViewerNotice)
        state = TuningState(ctx)
        ctx.on_close(state.close)
        ctx.tuning = state
        tune = PanelSpec("tune", "Tune", 50, TunePanel, viewer_safe=True).build(viewer)
        assert isinstance(tune, TunePanel) and tune.run_btn.disabled
        # A client can send any message, a click on a disabled button too: the server refuses it.
        for cb in tune.run_btn._impl.update_cb:
            cb(SimpleNamespace(client=client, target=tune.run_btn))
        tune.auto.value = False  # as a forged update message would set it
        for cb in tune.auto._impl.update_cb:
            cb(SimpleNamespace(client=client, target=tune.auto))
        assert state.current is None and state.auto_rerun
        assert [n[:2] for n in client.notes] == [("View only", "viewers cannot change parameters or run trackers")]
        tune.close()
    finally:
        server.stop()


def test_box_fields_are_hidden_on_a_frame_with_no_box_and_buttons_name_their_hotkeys(panels) -> None:
    """Issue #19 bug 8: x/y/w/h read 0 0 0 0 on a frame with no box; the buttons did not show their keys."""
    from app.web.player_panel import NO_EDITS

    view, player, annotate = panels
    assert player.saved.content == NO_EDITS  # the Saved line has its place before the first edit
    view.goto(3)
    annotate.on_frame()
    assert not annotate.xy.visible and not annotate.wh.visible and annotate.no_box.visible
    assert "unlabelled" in annotate.no_box.content
    view.ctx.gt.set_box(3, BoxXYWH(12, 14, 30, 20), view.author)
    annotate.on_frame()
    assert annotate.xy.visible and annotate.xy.value == (12.0, 14.0) and not annotate.no_box.visible
    view.ctx.gt.set_absent(3, view.author)
    annotate.on_frame()
    assert not annotate.xy.visible and "absent" in annotate.no_box.content
    assert annotate.flags.options == ("Absent (A)", "Occluded (O)", "Out of view (V)")
    assert annotate.edit.options == ("Delete (Del)", "Keyframe (K)", "Undo (Ctrl+Z)", "Redo (Ctrl+Shift+Z)")
    assert player.play.label == "Play (Space)"


def test_a_viewers_annotate_tab_shows_the_frame_it_follows(view) -> None:
    import viser

    from app.web.context import PanelSpec
    from app.web.player_panel import PlayerPanel

    view.ctx.client_is_viewer = lambda _client: True
    server = viser.ViserServer(port=0, verbose=False)
    try:
        client = Client()
        client.gui = server.gui
        viewer = ClientView(view.ctx, client)  # type: ignore[arg-type]
        notice = PanelSpec("player", "Annotate", 0, PlayerPanel).build(viewer)
        viewer.panels.append(notice)
        viewer.goto(4)
        notice.on_frame()
        assert notice.where.content == "**v** — frame **4** / 9"
    finally:
        server.stop()


@pytest.mark.slow
def test_the_feedback_tab_has_each_measures_sliders_beside_its_plot_and_a_frame_marker(panels) -> None:
    # Issue #19, tuning layout: λ0/λ1 over d_CD, ε0 over d_D, δ0/δ1 over s_hist, γ in one fold, all in
    # the Feedback tab; a slider there changes the tuning state (so the Tune tab's widget follows), and
    # the plots carry a marker series at the frame shown.
    from app.tuning.tune_panel import TunePanel
    from tracker import feedback as fbk

    view, _, _ = panels
    feedback, state = _feedback_tab(view)
    tune = TunePanel(view)
    view.panels.append(tune)
    assert [[f.path for f in p.fields] for p in feedback.sliders] == [
        [f"feedback.{b}" for b in m.bounds] for m in fbk.MEASURES] + [
        ["ct_kalman.ct.search_radius_px", "feedback.lost_radius_factor"]]
    lam0 = feedback.slider("feedback.lambda0_px")
    assert (lam0.min, lam0.max) == (0.0, 50.0)  # a fine range: the default is 10 of 0…500
    lam0.value = 14.0
    assert state.params.feedback.lambda0_px == 14.0
    assert tune.params_panel.handle("feedback.lambda0_px").value == 14.0
    # The d_CD plot's threshold legend follows the slider before any run.
    assert any(s["label"] == "λ0 = 14" for s in feedback.plots[0].series)
    tune.params_panel.handle("feedback.delta1").value = 0.7  # and the other way round
    assert feedback.slider("feedback.delta1").value == 0.7

    def marker_at() -> int | None:
        m = np.asarray(feedback.plots[0].data[-1])
        hit = np.flatnonzero(m > 0)
        return int(hit[0]) if hit.size else None

    assert marker_at() == 0
    from app.web.panels import panel_events

    panel_events(view)  # what the server does for each tab: FRAME_CHANGED reaches the panels
    view.goto(6)
    wait(lambda: marker_at() == 6, "the d_CD plot's marker at frame 6")
    view.goto(N - 1)  # the last frame's bar spans it and its left neighbour
    wait(lambda: marker_at() == N - 2, "the marker at the last frame")
    assert all((np.asarray(p.data[-1]) > 0).sum() == 2 for p in feedback.plots)


@pytest.mark.slow
def test_the_feedback_tab_has_one_full_slider_ranges_toggle_for_all_its_folds(panels) -> None:
    # Issue #19: one "Full slider ranges" box for the Feedback tab, not one per fold; it switches the
    # sliders of every fold (λ0 in d_CD's, ε0 in d_D's) between their fine and declared ranges.
    view, _, _ = panels
    feedback, _ = _feedback_tab(view)
    assert all(p.full_ranges is None for p in feedback.sliders)  # no fold has a box of its own
    labels = [h.label for h in view.client.gui._gui_input_handle_from_uuid.values()  # noqa: SLF001
              if getattr(h, "label", None) == "Full slider ranges"]
    assert len(labels) == 1 and feedback.full_ranges.visible
    lam0, eps0 = feedback.slider("feedback.lambda0_px"), feedback.slider("feedback.eps0_px")
    assert (lam0.max, eps0.max) == (50.0, 100.0)
    feedback.full_ranges.value = True
    assert (lam0.max, eps0.max) == (500.0, 500.0)
    feedback.full_ranges.value = False
    assert (lam0.max, eps0.max) == (50.0, 100.0)


def _click(button, view) -> None:
    """What viser does on a browser's click: the button's callbacks with an event naming the client."""
    for cb in button._impl.update_cb:  # noqa: SLF001 - no client in these tests to send the message
        cb(SimpleNamespace(client=view.client, target=button))


def test_review_scan_shows_frames_done_in_the_panel_and_cancel_keeps_the_previous_flags(panels, monkeypatch) -> None:
    # Issue #19: progress for a Review scan in the panel (a bar, "k / n frames"), and Cancel.
    from app.web.review_panel import ReviewPanel

    view, _, _ = panels
    gt = view.ctx.gt
    gt.set_box(0, BoxXYWH(10, 10, 20, 20), "t")
    gt.set_box(N - 1, BoxXYWH(10, 10, 20, 20), "t")  # every frame between has an interpolated box
    panel = ReviewPanel(view)
    view.panels.append(panel)
    seq = view.ctx.frames.sequence
    real = seq.load_depth
    seen: list[tuple] = []
    cancel_at: list[int] = []

    scanner = threading.get_ident()  # run_scan runs on this thread

    def load(i: int):
        # Only the scan's reads: the display and its prefetch thread read depth too, also while a scan runs.
        if not panel.scan.disabled or threading.get_ident() != scanner:
            return real(i)
        seen.append((panel.progress.visible, panel.cancel.visible, panel.progress.value, panel.progress_md.content))
        if i in cancel_at:
            _click(panel.cancel, view)
        return real(i)

    monkeypatch.setattr(seq, "load_depth", load)
    panel.run_scan()
    assert len(seen) == N and all(bar and cancel for bar, cancel, _, _ in seen)
    assert [v for _, _, v, _ in seen] == pytest.approx([100.0 * k / N for k in range(N)])
    assert f"**{N - 1} / {N}** frames" in seen[-1][3]
    assert not panel.progress.visible and not panel.cancel.visible and not panel.scan.disabled
    flags, summary = list(panel.items), panel.summary.content
    assert summary.startswith("**")

    seen.clear()
    cancel_at.append(3)
    panel.run_scan()
    assert len(seen) == 4  # stopped at the next frame
    assert panel.progress_md.content == f"Scan cancelled after 4 / {N} frames; the previous flags are kept."
    assert panel.items == flags and panel.summary.content == summary
    assert not panel.progress.visible and not panel.cancel.visible


def test_propagation_shows_frames_done_and_cancel_keeps_the_proposals_so_far(panels, monkeypatch) -> None:
    # Issue #19: progress for propagation in the panel, and Cancel that keeps what was proposed.
    from app.web import propagation as prop
    from app.web.propagate_panel import PropagatePanel

    view, _, _ = panels
    view.ctx.gt.set_box(0, BoxXYWH(10, 10, 20, 20), "t")
    panel = PropagatePanel(view)
    view.panels.append(panel)
    panel.tracker.value = "static"  # the null tracker: the box stays put
    panel.count.value = 50  # more than the sequence has left: the total is what it can do
    seen: list[tuple] = []
    gate = threading.Event()
    real = prop.propagate

    def slow(*args, on_proposal, **kwargs):
        def each(p):
            on_proposal(p)
            seen.append((panel.progress.visible, panel.stop.visible, panel.progress.value, panel.progress_md.content))
            if p.index == 4:
                gate.set()  # the test presses Cancel here
                wait(lambda: panel._cancel.is_set(), "the Cancel click")
        return real(*args, on_proposal=each, **kwargs)

    monkeypatch.setattr(prop, "propagate", slow)
    view.goto(0)
    panel.start()
    wait(gate.is_set, "the propagation at frame 4")
    _click(panel.stop, view)
    wait(lambda: panel.result is not None and not panel.progress.visible, "the propagation to stop")
    assert [s[:2] for s in seen] == [(True, True)] * 4
    assert [s[2] for s in seen] == pytest.approx([100.0 * k / (N - 1) for k in range(1, 5)])
    assert f"**4 / {N - 1}** frames (frame 4)" in seen[-1][3]
    assert [p.index for p in panel.result.proposals] == [1, 2, 3, 4] and panel.result.cancelled
    assert "4** proposals" in panel.info.content and not panel.run.disabled and not panel.stop.visible
