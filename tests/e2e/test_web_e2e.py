"""``ctrack serve`` in a real headless Chromium: step, draw, mark absent, undo, propagate, two tabs, restart.

The tests of this module share one server (and its data directory) and run in file order, each
building on the state the previous one left, the way an annotator works through a session; the
last one restarts the server on the same data directory and finds everything still there.
What is asserted is what the store holds (read from this process) and what the page shows.
"""

from __future__ import annotations

import json
import re
import time
import zipfile
from pathlib import Path

import pytest

from sessions.store import Store
from sessions.store.types import Annotation, Origin

from .ui import Tab, wait_for

pytestmark = [pytest.mark.browser, pytest.mark.slow]

SESSION = "demo"


def stored(home: Path, frame: int) -> Annotation | None:
    with Store(home) as s:
        return s.get_annotation(SESSION, frame)


@pytest.fixture(scope="module")
def tab(browser, server):
    t = Tab(browser, server.url)
    yield t
    t.close()


def test_url_line_and_demo_opens(server, tab: Tab, artifacts: Path) -> None:
    url_lines = [ln for ln in server.output if "http://" in ln]
    assert len(url_lines) == 1 and url_lines[0].startswith("ctrack serve: session 'demo'")
    assert tab.frame() == 0
    assert "GT: box" in tab.status_text()  # the demo's own GT was imported
    assert tab.page.get_by_text(re.compile(r"Ctrl\+K lists every command")).first.is_visible()  # on the first screen
    tab.shot(artifacts, "01-demo")


def test_step_with_hotkeys(tab: Tab) -> None:
    for _ in range(3):
        tab.press("ArrowRight")
    tab.wait_frame(3)
    tab.press("Shift+ArrowRight")
    tab.wait_frame(13)
    assert "t = 0.433 s" in tab.status_text()  # the frame's timestamp (the demo runs at 30 frames/s)
    tab.press("ArrowLeft")
    tab.wait_frame(12)
    tab.press("End")
    tab.wait_frame(299)
    tab.press("Shift+ArrowLeft")
    tab.wait_frame(289)
    tab.press("Home")
    tab.wait_frame(0)


def test_step_buttons_and_play_button(tab: Tab) -> None:
    for name, want in (("▶", 1), ("+10", 11), ("◀", 10), ("Last", 299), ("−10", 289), ("First", 0)):
        tab.click_button(name)
        tab.wait_frame(want)
    tab.click_button("Play (Space)")
    wait_for(lambda: tab.frame() >= 10, "playback advances")
    tab.click_button("Pause (Space)")  # the same button, relabelled while playing

    def paused() -> int | None:
        f = tab.frame()
        time.sleep(0.5)
        return f if tab.frame() == f else None

    stopped = wait_for(paused, "playback pauses")
    assert 10 <= stopped < 299
    tab.page.get_by_role("button", name="Play (Space)", exact=True).first.wait_for(timeout=10000)
    tab.click_button("First")
    tab.wait_frame(0)


def test_draw_box_with_mouse_is_stored_in_pixels(tab: Tab, server, artifacts: Path) -> None:
    tab.press("ArrowRight")
    tab.press("ArrowRight")
    tab.wait_frame(2)
    tab.drag_box(100, 150, 300, 350)
    ann = wait_for(lambda: (a := stored(server.home, 2)) is not None and a.origin is Origin.DRAWN and a, "drawn box")
    assert ann.keyframe
    # Within a pixel: the mouse sits on a css pixel and viser reports that pixel's centre (+0.5 css px,
    # about +0.6 frame px here); the letterbox mapping itself adds no error.
    for got, want in zip(ann.box, (100, 150, 200, 200)):
        assert abs(got - want) <= 1.0, (ann.box, "expected (100, 150, 200, 200) ±1 px")
    wait_for(lambda: "keyframe" in tab.status_text(), "status shows the keyframe")
    # The Saved line is its own GUI update, which can arrive after the status line's on a loaded machine.
    tab.page.get_by_text(re.compile(r"Saved \d\d:\d\d:\d\d")).first.wait_for(timeout=30_000)
    tab.shot(artifacts, "02-drawn-box")


def test_mark_absent_then_undo_then_redo(tab: Tab, server, artifacts: Path) -> None:
    tab.press("ArrowRight")
    tab.wait_frame(3)
    before = stored(server.home, 3)
    assert before is not None and before.box is not None
    tab.press("a")
    wait_for(lambda: (a := stored(server.home, 3)) is not None and a.box is None, "frame 3 absent in the store")
    wait_for(lambda: "absent" in tab.status_text(), "status shows absent")
    tab.shot(artifacts, "03-absent")
    tab.press("Control+z")
    wait_for(lambda: (a := stored(server.home, 3)) is not None and a.box == before.box, "undo restores frame 3")
    wait_for(lambda: "absent" not in tab.status_text(), "status no longer absent")
    tab.press("Control+Shift+z")
    wait_for(lambda: (a := stored(server.home, 3)) is not None and a.box is None, "redo marks it absent again")
    tab.press("Control+z")
    wait_for(lambda: (a := stored(server.home, 3)) is not None and a.box == before.box, "undone again")


def test_propagate_with_tracker_and_accept_up_to_k(tab: Tab, server, artifacts: Path) -> None:
    tab.goto_frame(20)
    tab.blur()
    tab.fill_number("Frames", 20)
    tab.click_button("Propagate (P)")
    tab.page.get_by_text(re.compile(r"rgbd: 20 proposals")).first.wait_for(timeout=60000)
    tab.press("ArrowRight")
    tab.wait_frame(21)
    tab.shot(artifacts, "04-proposals")
    tab.fill_number("Accept up to frame", 32)
    time.sleep(0.3)
    tab.click_button("Accept")
    wait_for(lambda: (a := stored(server.home, 32)) is not None and a.origin is Origin.PROPOSED_ACCEPTED, "accepted")
    with Store(server.home) as s:
        ann = {a.frame: a for a in s.annotations(SESSION)}
        last = s.history(SESSION, limit=1, with_changes=False)[0]
    assert all(ann[i].origin is Origin.PROPOSED_ACCEPTED and ann[i].keyframe for i in range(21, 33))
    assert ann[33].origin is Origin.IMPORTED and ann[20].origin is Origin.IMPORTED
    assert last.n_frames == 12 and last.kind.value == "edit"  # one batch, one undo step
    wait_for(lambda: "No proposals" in tab.page.locator("p", has_text="proposals").first.inner_text(), "proposals cleared")
    time.sleep(0.7)  # let the redrawn frame reach the page before the screenshot
    tab.shot(artifacts, "05-accepted")


def test_two_tabs_have_own_cursor_and_see_each_others_edits(browser, tab: Tab, server, artifacts: Path) -> None:
    other = Tab(browser, server.url)
    try:
        assert other.frame() == 0  # its own cursor, not tab 1's
        tab.goto_frame(40)
        other.goto_frame(40)
        assert "absent" not in other.status_text()
        tab.press("a")
        wait_for(lambda: "absent" in other.status_text(), "tab 2 shows tab 1's edit without reload", timeout_s=20)
        other.press("ArrowRight")
        other.wait_frame(41)
        other.drag_box(200, 100, 260, 180)
        wait_for(lambda: (a := stored(server.home, 41)) is not None and a.origin is Origin.DRAWN, "tab 2's box")
        tab.press("ArrowRight")
        tab.wait_frame(41)
        assert "keyframe" in tab.status_text()
        other.shot(artifacts, "06-second-tab")
        # Undo is per tab (issue #19 bug 3): tab 1's Ctrl+Z takes back its own "absent" on 40, not tab 2's
        # newer box on 41, names it and goes to the frame; redo puts it back.
        last_edit = re.compile(r"Last edit: box on frame 41 by browser-\S+ \(another browser's\)")
        tab.page.get_by_text(last_edit).first.wait_for(timeout=10000)
        tab.press("Control+z")
        wait_for(lambda: (a := stored(server.home, 40)) is not None and a.box is not None, "tab 1's edit undone")
        assert stored(server.home, 41).origin is Origin.DRAWN
        tab.wait_frame(40)
        tab.page.locator(".mantine-Notification-root", has_text="frame 40 absent").first.wait_for(timeout=10000)
        tab.press("Control+Shift+z")
        wait_for(lambda: (a := stored(server.home, 40)) is not None and a.box is None, "tab 1's edit redone")
        assert stored(server.home, 41).origin is Origin.DRAWN
    except AssertionError:
        other.shot(artifacts, "06-second-tab-failed")
        tab.shot(artifacts, "06-first-tab-failed")
        raise
    finally:
        other.close()


def test_edit_from_another_process_appears(tab: Tab, server) -> None:
    tab.goto_frame(50)
    with Store(server.home) as s:  # this test process is "another process" on the same store
        s.set_absent(SESSION, 50, author="script")
    wait_for(lambda: "absent" in tab.status_text(), "tab shows the other process's edit", timeout_s=20)
    tab.press("Control+z")  # shared, linear history: undoes the script's edit
    wait_for(lambda: (a := stored(server.home, 50)) is not None and a.box is not None, "undo of the script's edit")


def test_draw_box_in_the_zoom_view(tab: Tab, server, artifacts: Path) -> None:
    tab.goto_frame(70)
    tab.press("m")  # zoom on this frame's (imported) box
    text = wait_for(lambda: "Zoom: x" in (t := tab.status_text()) and t, "status names the zoomed region")
    rx0, rx1, ry0, ry1 = map(int, re.search(r"Zoom: x (\d+)–(\d+), y (\d+)–(\d+)", text).groups())
    rw, rh = rx1 - rx0, ry1 - ry0
    assert rw < tab.frame_w / 2  # magnified, not the whole frame
    # The server maps the drag with the view it drew last, which the status line already names.
    # The zoom keeps the frame's aspect, so the region fills the canvas where the full frame did:
    # frame pixel (x, y) sits where the full view shows ((x - rx) W / rw, (y - ry) H / rh).
    want = (rx0 + 0.2 * rw, ry0 + 0.25 * rh, 0.5 * rw, 0.45 * rh)

    def full_equivalent(x: float, y: float) -> tuple[float, float]:
        return (x - rx0) * tab.frame_w / rw, (y - ry0) * tab.frame_h / rh

    (ax, ay), (bx, by) = full_equivalent(want[0], want[1]), full_equivalent(want[0] + want[2], want[1] + want[3])
    tab.drag_box(ax, ay, bx, by)
    ann = wait_for(lambda: (a := stored(server.home, 70)) is not None and a.origin is Origin.DRAWN and a, "box drawn in zoom")
    for got, exp in zip(ann.box, want):
        assert abs(got - exp) <= 1.0, (ann.box, want, "expected ±1 frame px")
    time.sleep(0.5)
    tab.shot(artifacts, "15-zoom-drawn")
    tab.press("m")
    wait_for(lambda: "Zoom:" not in tab.status_text(), "zoom off")


def test_propagate_backward_and_accept(tab: Tab, server, artifacts: Path) -> None:
    tab.goto_frame(120)
    start = stored(server.home, 120)
    assert start is not None and start.box is not None
    tab.page.get_by_label("Direction").click()
    tab.page.get_by_role("option", name="backward").click()
    tab.fill_number("Frames", 10)
    tab.click_button("Propagate (P)")
    tab.page.get_by_text(re.compile(r"rgbd: 10 proposals")).first.wait_for(timeout=60000)
    wait_for(lambda: "frames 110–120" in tab.page.locator("p", has_text="proposals").first.inner_text(),
             "proposals listed for frames 110–120")
    tab.press("ArrowLeft")
    tab.wait_frame(119)
    tab.shot(artifacts, "16-backward-proposals")
    tab.fill_number("Accept up to frame", 114)
    wait_for(lambda: tab.number_box("Accept up to frame").input_value() == "114", "accept bound set")
    tab.click_button("Accept")
    wait_for(lambda: (a := stored(server.home, 114)) is not None and a.origin is Origin.PROPOSED_ACCEPTED,
             "accepted backward")
    with Store(server.home) as s:
        ann = {a.frame: a for a in s.annotations(SESSION)}
        last = s.history(SESSION, limit=1, with_changes=False)[0]
    assert all(ann[i].origin is Origin.PROPOSED_ACCEPTED and ann[i].keyframe for i in range(114, 120))
    assert ann[113].origin is Origin.IMPORTED and ann[120].origin is Origin.IMPORTED  # k and the start are bounds
    assert last.n_frames == 6 and last.description == "accept rgbd frames 114-119"
    tab.page.get_by_text(re.compile(r"Undo: accept rgbd frames 114-119 by browser-\S+")).first.wait_for(timeout=10000)
    # Undo is one step: the six frames go back to their imported boxes together.
    tab.click_button("Undo (Ctrl+Z)")
    wait_for(lambda: all(stored(server.home, i).origin is Origin.IMPORTED for i in range(114, 120)), "undo of the accept")


def test_occluded_out_of_view_and_delete_buttons(tab: Tab, server, artifacts: Path) -> None:
    tab.goto_frame(80)
    before = stored(server.home, 80)
    assert before is not None and before.box is not None and not before.occluded
    tab.click_button("Occluded (O)")
    wait_for(lambda: (a := stored(server.home, 80)).occluded and a.box == before.box, "frame 80 occluded")
    wait_for(lambda: "occluded" in tab.status_text(), "status shows occluded")
    tab.page.get_by_text(re.compile(r"Undo: frame 80 occluded by browser-[\w-]+")).first.wait_for(timeout=10000)
    tab.click_button("Occluded (O)")  # a toggle
    wait_for(lambda: not stored(server.home, 80).occluded, "frame 80 no longer occluded")
    tab.click_button("Out of view (V)")
    wait_for(lambda: (a := stored(server.home, 80)).box is None and a.out_of_view, "frame 80 out of view")
    wait_for(lambda: "out of view" in tab.status_text(), "status shows out of view")
    tab.shot(artifacts, "17-out-of-view")
    # Delete clears the label (the imported neighbours are not keyframes, so nothing refills it).
    tab.click_button("Delete (Del)")
    wait_for(lambda: stored(server.home, 80) is None, "frame 80 unlabelled in the store")
    wait_for(lambda: "unlabelled" in tab.status_text(), "status shows unlabelled")
    tab.page.get_by_text(re.compile(r"Undo: delete frame 80 by browser-[\w-]+")).first.wait_for(timeout=10000)


def test_adjust_with_number_fields_and_shift_click(tab: Tab, server, artifacts: Path) -> None:
    tab.goto_frame(60)
    tab.drag_box(100, 100, 200, 180)
    wait_for(lambda: (a := stored(server.home, 60)) is not None and a.origin is Origin.DRAWN, "box on 60")
    x_box = tab.page.locator(
        "xpath=//label[normalize-space(.)='x, y']/ancestor::div[contains(@class,'mantine-Flex-root')][1]"
        "//input[contains(@class,'mantine-NumberInput-input')]"
    ).first
    drawn_x = stored(server.home, 60).box.x
    # The fields follow the store a moment after the write: typing before they do races the sync.
    wait_for(lambda: abs(float(x_box.input_value() or "nan") - drawn_x) <= 0.5, "x field shows the drawn box")  # whole px shown
    with Store(server.home) as s:
        rev = s.revision(SESSION)
    x_box.fill("")
    x_box.press_sequentially("120", delay=60)  # typed key by key: 1, 12, 120
    x_box.press("Enter")
    tab.blur()
    wait_for(lambda: abs(stored(server.home, 60).box.x - 120) < 0.01, "x field moved the box")
    time.sleep(0.6)
    with Store(server.home) as s:
        assert s.revision(SESSION) == rev + 1  # one edit (one undo step), not one per keystroke
    b = stored(server.home, 60).box
    # Shift-click near the bottom-right corner: that corner moves, the top-left one stays.
    px, py = tab.frame_to_css(b.x + b.w + 30, b.y + b.h + 20)
    tab.page.keyboard.down("Shift")
    tab.page.mouse.click(px, py)
    tab.page.keyboard.up("Shift")
    got = wait_for(lambda: (a := stored(server.home, 60)).box.w > b.w + 20 and a.box, "corner moved")
    assert abs(got.x - b.x) < 0.01 and abs(got.y - b.y) < 0.01
    assert abs(got.x + got.w - (b.x + b.w + 30)) <= 1.0 and abs(got.y + got.h - (b.y + b.h + 20)) <= 1.0
    tab.press("m")  # zoom on the box
    time.sleep(1.0)
    tab.shot(artifacts, "09-zoom")
    tab.press("m")
    tab.press("e")  # the paper's enhanced depth
    time.sleep(1.0)
    tab.shot(artifacts, "10-enhanced-depth")
    tab.press("e")


def test_review_lists_possible_occlusions(tab: Tab, artifacts: Path) -> None:
    tab.page.get_by_role("tab", name="Review").click()
    tab.click_button("Scan session")
    summary = tab.page.get_by_text(re.compile(r"\d+ possibly occluded, \d+ jumps"))
    summary.first.wait_for(timeout=60000)
    n_occl = int(re.search(r"(\d+) possibly occluded", summary.first.inner_text()).group(1))
    assert n_occl >= 1  # the demo's occluder passes in front of the target
    tab.shot(artifacts, "11-review")
    tab.page.get_by_label("Flagged").click()
    option = tab.page.get_by_role("option", name=re.compile(r"frame \d+: possibly occluded")).first
    frame = int(re.search(r"frame (\d+):", option.inner_text()).group(1))
    option.click()
    tab.page.get_by_role("tab", name="Annotate").click()
    tab.wait_frame(frame)  # the list went there
    # ... and the Annotate tab says so while the annotator is on the frame, not only the Review list.
    wait_for(lambda: "Review: possibly occluded" in tab.status_text(), "the flag in the status line")
    tab.shot(artifacts, "18-review-flag-in-status")


def test_export_from_ui(tab: Tab, server) -> None:
    tab.page.get_by_role("tab", name="Session").click()
    tab.page.get_by_text("Export ground truth").click()
    tab.click_button("Export")
    out = server.home / "exports" / "demo-json.json"
    wait_for(out.exists, "exported file")
    tab.page.get_by_text("Exported").first.wait_for(timeout=10000)
    frames = {f["frame"]: f for f in json.loads(out.read_text())["frames"]}
    assert frames[40]["box"] is None  # marked absent in the two-tabs test
    assert frames[41]["origin"] == "drawn" and frames[22]["origin"] == "proposed-accepted"
    # VOT: its own folder (GT + flag tags), downloaded as one zip.
    tab.page.get_by_label("Format").click()
    tab.page.get_by_role("option", name="vot", exact=True).click()
    tab.click_button("Export")
    # viser offers the file as a link in a notification; following it is the browser's download.
    with tab.page.expect_download(timeout=20000) as dl:
        tab.page.get_by_role("link", name=re.compile(r"demo-vot\.zip")).first.click()
    assert dl.value.suggested_filename == "demo-vot.zip"
    # The panel keeps what was exported (one line per frame) and a download button of its own.
    exported = re.compile(r"Exported demo-vot\.zip: 300 line\(s\), one per frame")
    tab.page.get_by_text(exported).first.wait_for(timeout=10000)
    with tab.page.expect_download(timeout=20000) as again:
        tab.click_button("Download demo-vot.zip")
    assert again.value.suggested_filename == "demo-vot.zip"
    with zipfile.ZipFile(dl.value.path()) as zf:
        members = ("groundtruth.txt", "occlusion.tag", "out-of-frame.tag")
        assert sorted(zf.namelist()) == [f"demo-vot/{n}" for n in members]
        lines = zf.read("demo-vot/groundtruth.txt").decode().splitlines()
    assert len(lines) == 300 and "nan" in lines[40]  # frame 40 was marked absent
    assert (server.home / "exports" / "demo-vot" / "groundtruth.txt").read_text().splitlines() == lines
    # OTB cannot say "absent" (frame 3 was marked absent): refused with the reason, nothing written.
    tab.page.get_by_label("Format").click()
    tab.page.get_by_role("option", name="otb", exact=True).click()
    tab.click_button("Export")
    refusal = tab.page.locator(".mantine-Notification-root", has_text=re.compile(r"OTB cannot hold frame \d+"))
    refusal.first.wait_for(timeout=10000)
    assert not (server.home / "exports" / "demo-otb.txt").exists()
    # Said in the panel too, and the error stays until dismissed (it closed itself after a few seconds).
    tab.page.get_by_text(re.compile(r"Export refused \(otb\): OTB cannot hold frame")).first.wait_for(timeout=10000)
    assert not tab.page.get_by_role("button", name="Download demo-vot.zip").first.is_visible()
    time.sleep(10.0)
    assert refusal.first.is_visible(), "the refusal closed itself"
    refusal.first.locator(".mantine-Notification-closeButton").click()
    refusal.first.wait_for(state="detached", timeout=10000)
    tab.page.get_by_role("tab", name="Annotate").click()


class _SameBrowser:
    """New pages with an open page's cookies (its browser id, app/auth.py): the same browser."""

    def __init__(self, browser, page) -> None:
        self.browser, self.cookies = browser, page.context.cookies()

    def new_page(self, viewport):
        context = self.browser.new_context(viewport=viewport)
        context.add_cookies(self.cookies)
        return context.new_page()


def test_restart_keeps_everything(browser, tab: Tab, server, start_server, artifacts: Path) -> None:
    with Store(server.home) as s:
        before = {a.frame: a for a in s.annotations(SESSION)}
        rev = s.revision(SESSION)
    server.stop()
    again = start_server(server.home)
    try:
        t = Tab(_SameBrowser(browser, tab.page), again.url)  # the same browser: its edits are its own to undo
        with Store(server.home) as s:
            after = {a.frame: a for a in s.annotations(SESSION)}
            assert s.revision(SESSION) == rev
        assert after == before
        t.goto_frame(2)
        assert "keyframe" in t.status_text()
        t.goto_frame(40)
        assert "absent" in t.status_text()
        t.press("Control+z")  # the history survived too: undo the last edit (the shift-click on 60)
        wait_for(lambda: stored(server.home, 60).box.w < before[60].box.w - 20, "undo after restart")
        assert abs(stored(server.home, 60).box.x - 120) < 0.01  # back to the number-field edit
        t.shot(artifacts, "07-after-restart")
        t.close()
    finally:
        again.stop()
