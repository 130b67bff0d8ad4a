"""Real-browser tests of ``ctrack serve --live replay:DIR`` (issue #18 section 2): draw a box on the live
image and the state follows; record a few frames into a new session, found in the store with that many
frames; a watch-only viewer sees the stream but cannot draw or record."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.e2e.conftest import REPO, start_server
from tests.e2e.ui import close_notifications, wait_for

pytestmark = pytest.mark.browser

TOKEN = "live-presenter-1234"
VIEWER = "live-viewer-5678"
FRAMES = 160
FPS = 3  # 53 s of stream: it outlasts the page's start; Start stream plays it again if not
NOTES = Path("/work/notes")


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("live-e2e") / "note"
    subprocess.run([sys.executable, "-m", "app.cli", "synth", "note", "--out", str(out), "--seed", "1",
                    "--frames", str(FRAMES)], cwd=REPO, check=True, capture_output=True, timeout=600)
    return out


def _open(browser, url: str, context=None):
    context = context or browser.new_context(viewport={"width": 1400, "height": 800})
    page = context.new_page()
    page.goto(url)
    page.get_by_text("Connected").first.wait_for(timeout=90_000)
    page.get_by_role("tab", name="Live").wait_for(timeout=90_000)
    return page


def _status(page) -> str:
    # Read what is there now: the status is re-rendered every second, and a count-then-read could wait 30 s
    # for a paragraph that had just been replaced.
    texts = page.locator("p", has_text=re.compile(r"Live: ")).all_inner_texts()
    return texts[0] if texts else ""


def _streaming(page) -> bool:
    text = _status(page)
    if "Live: ended" in text:  # a loaded machine took long to get here: play the replay again
        page.get_by_role("button", name="Start stream", exact=True).click()
    return "Live: streaming" in text and "frame " in text


def _drag(page, x0: float, y0: float, x1: float, y1: float, frame_w: int = 640, frame_h: int = 480) -> None:
    """A drag between two colour-image pixels of the side-by-side composite fitted into the canvas."""
    close_notifications(page)
    bb = page.locator('canvas[data-engine^="three.js"]').bounding_box()
    s = min(bb["width"] / (2 * frame_w), bb["height"] / frame_h)
    ox, oy = bb["x"] + (bb["width"] - 2 * frame_w * s) / 2, bb["y"] + (bb["height"] - frame_h * s) / 2
    page.mouse.move(ox + x0 * s, oy + y0 * s)
    page.mouse.down()
    page.mouse.move(ox + x1 * s, oy + y1 * s, steps=10)
    page.mouse.up()


def _target_in_view(page, gt):
    """The GT box of the frame the status names while streaming (None: not streaming, or the target hidden).
    One read of the status: two reads may see two different lines (the status changes 4 times a second)."""
    text = _status(page)
    if "Live: ended" in text:  # a loaded machine took long to get here: play the replay again
        page.get_by_role("button", name="Start stream", exact=True).click()
    m = re.search(r"frame (\d+)", text)
    return "Live: streaming" in text and m is not None and gt[int(m.group(1))].box_xywh


def _draw_the_target(page, scene: Path, attempts: int = 3) -> None:
    """Drag the target's GT box of the frame on screen until the tracker takes it. Under heavy load the page
    was kept busy by the stream and a drag took up to a minute to reach the server (the pacer of
    app/web/live_display.py is the fix; docs/experiments.md, "Live tab: drags under load"); a drag made just as
    the replay ends is refused ("the stream is not running"). A person would drag again, so the test does, and
    says why on stderr."""
    from sessions.readers import open_sequence

    gt = open_sequence(scene).ground_truth
    for attempt in range(1, attempts + 1):
        # A frame on which the target is in view (the scene hides it behind an occluder for a while).
        box = wait_for(lambda: _target_in_view(page, gt), "a streamed frame with the target in view", 120)
        _drag(page, box.x, box.y, box.x + box.w, box.y + box.h)
        try:
            wait_for(lambda: re.search(r"State (tracking|lost|recovering)", _status(page)), "the tracker's state", 60)
            return
        except AssertionError:
            toasts = page.locator(".mantine-Notification-root").all_inner_texts()
            print(f"live e2e: drag {attempt} of {attempts} was not taken within 60 s; status {_status(page)!r}; "
                  f"toasts {toasts!r}", file=sys.stderr)
    raise AssertionError(f"none of {attempts} drawn boxes started the tracker")


def _shot(page, artifacts: Path, name: str) -> None:
    path = artifacts / f"e2e-live-{name}.png"
    try:
        page.screenshot(path=str(path), timeout=90_000)
    except Exception:  # noqa: BLE001 - a picture for people, not part of what is tested (slow on a loaded machine)
        return
    if NOTES.is_dir():  # the screenshots the note refers to
        shutil.copy(path, NOTES / f"live-{name}.png")


def test_draw_a_box_and_record_a_new_session(browser, scene, tmp_path, artifacts):
    from sessions.readers import open_sequence
    from sessions.store import Store

    home = tmp_path / "home"
    srv = start_server(home, "--sequence", str(scene), "--live", f"replay:{scene}@{FPS}")
    try:
        page = _open(browser, srv.url)
        wait_for(lambda: _streaming(page), "the stream in the Live tab", 120)
        if int(re.search(r"frame (\d+)", _status(page)).group(1)) > FRAMES // 4:
            # A loaded machine took long to get here: play the replay from its start, so that drawing and
            # recording have most of it.
            page.get_by_role("button", name="Stop stream", exact=True).click()
            wait_for(lambda: "Live: stopped" in _status(page), "the stopped stream", 60)
            page.get_by_role("button", name="Start stream", exact=True).click()
            wait_for(lambda: _streaming(page), "the stream again", 120)
        assert "State waiting for a box" in _status(page)
        _shot(page, artifacts, "waiting")
        _draw_the_target(page, scene)  # the target's box on the frame now showing (the scene moves slowly)
        assert "Frame-to-screen latency" in _status(page) and "Skipped" in _status(page)
        _shot(page, artifacts, "tracking")

        page.get_by_role("button", name="Record", exact=True).click()
        wait_for(lambda: (m := re.search(r"Recording (\d+) frame", _status(page))) and int(m.group(1)) >= 3,
                 "3 recorded frames", 60)
        _shot(page, artifacts, "recording")
        from playwright.sync_api import TimeoutError as PlaywrightTimeout

        try:
            page.get_by_role("button", name="Stop recording", exact=True).click(timeout=10_000)
        except PlaywrightTimeout:  # disabled: the replay ended meanwhile, which saved the recording itself
            assert "Live: ended" in _status(page)
        saved = wait_for(lambda: re.search(r"Saved session '([^']+)': (\d+) frame\(s\) in (\S+)", _status(page)),
                         "the saved session", 60)
        name, n, path = saved.group(1), int(saved.group(2)), Path(saved.group(3))
        assert n >= 3 and path.parent == home.resolve() / "recordings"
        _shot(page, artifacts, "saved")
        with Store(home) as store:
            info = store.get_session(name)
            assert info.frame_count == n and Path(info.sequence_path) == path
        assert len(open_sequence(path)) == n
        # Open it here: the canvas goes back to the tab's frames, now the new session's.
        page.get_by_role("button", name="Open the recorded session", exact=True).click()
        page.get_by_role("tab", name="Annotate").click()
        page.get_by_text(re.compile(rf"{re.escape(name)}.*frame \d+ / {n - 1}")).first.wait_for(timeout=60_000)
        page.get_by_role("tab", name="Live").click()
        page.get_by_role("button", name="Stop stream", exact=True).click()
        # Stopped; or ended, if the replay reached its end first (Stop itself: test_live_tab.py).
        wait_for(lambda: re.search(r"Live: (stopped|ended)", _status(page)), "the stopped stream", 60)
        wait_for(lambda: page.get_by_role("button", name="Record", exact=True).is_disabled(), "Record disabled", 30)
        page.close()
    finally:
        srv.stop()
    assert any("frame-to-screen latency, tracked: p50" in line for line in srv.errors), srv.errors[-10:]


def test_a_viewer_watches_but_cannot_draw_or_record(browser, scene, tmp_path, artifacts):
    srv = start_server(tmp_path / "home", "--sequence", str(scene), "--live", f"replay:{scene}@{FPS}",
                       "--token", TOKEN, "--viewer-token", VIEWER)
    try:
        base = srv.url.split("?")[0]
        ctx = browser.new_context(viewport={"width": 1400, "height": 800})  # its own cookies, as another machine's
        viewer = _open(browser, base + f"?token={VIEWER}", ctx)
        wait_for(lambda: "Live: streaming" in _status(viewer) and "frame " in _status(viewer), "the stream", 120)
        assert "View only" in viewer.inner_text("body")
        for button in ("Record", "Stop recording", "Start stream", "Stop stream"):
            assert viewer.get_by_role("button", name=button, exact=True).count() == 0
        close_notifications(viewer)
        _drag(viewer, 200, 150, 320, 300)
        viewer.get_by_text("View only").last.wait_for(timeout=30_000)  # the refusal, as a toast
        assert "State waiting for a box" in _status(viewer)
        _shot(viewer, artifacts, "viewer")
        # The frames keep coming to the viewer (the frame number moves on).
        first = int(re.search(r"frame (\d+)", _status(viewer)).group(1))
        wait_for(lambda: (m := re.search(r"frame (\d+)", _status(viewer))) and int(m.group(1)) > first
                 or "Live: ended" in _status(viewer), "a later frame", 60)
        ctx.close()
    finally:
        srv.stop()


def _css(page, x: float, y: float, frame_w: int = 640, frame_h: int = 480) -> tuple[float, float]:
    """A colour-image pixel of the side-by-side composite fitted into the canvas -> page coordinates."""
    bb = page.locator('canvas[data-engine^="three.js"]').bounding_box()
    s = min(bb["width"] / (2 * frame_w), bb["height"] / frame_h)
    ox, oy = bb["x"] + (bb["width"] - 2 * frame_w * s) / 2, bb["y"] + (bb["height"] - frame_h * s) / 2
    return ox + x * s, oy + y * s


def test_floor_calibration_by_clicking_four_floor_points_gives_the_targets_floor_position(
        browser, scene, tmp_path, artifacts):
    # Issue #18 §3 in the Live tab: four floor points clicked on the stream, their floor coordinates typed in
    # metres -> the homography is saved and the tracked target's floor position is in the status.
    from sessions.floor import load_calibration

    home = tmp_path / "home"
    srv = start_server(home, "--sequence", str(scene), "--live", f"replay:{scene}@{FPS}")
    try:
        page = _open(browser, srv.url)
        wait_for(lambda: _streaming(page), "the stream in the Live tab", 120)
        assert "no floor calibration" in _status(page)
        page.get_by_text("Floor calibration (robot guidance)", exact=True).click()
        page.get_by_role("button", name="Pick 4 floor points", exact=True).click()
        page.get_by_text(re.compile(r"Click floor point 1 of 4")).first.wait_for(timeout=30_000)
        pixels = [(100, 100), (540, 100), (540, 380), (100, 380)]
        floor = [(0.0, 0.0), (0.8, 0.0), (0.8, 0.6), (0.0, 0.6)]
        close_notifications(page)
        for k, (x, y) in enumerate(pixels):
            page.mouse.click(*_css(page, x + 0.5, y + 0.5))
            if k < 3:  # each click is taken before the next (the server numbers them)
                page.get_by_text(re.compile(rf"Click floor point {k + 2} of 4")).first.wait_for(timeout=30_000)
        page.get_by_text(re.compile(r"Clicked 1: \(\d+, \d+\) px")).first.wait_for(timeout=30_000)
        _shot(page, artifacts, "floor-points")  # the four numbered marks on the stream
        for k, (fx, fy) in enumerate(floor):
            row = page.locator(f"xpath=//label[normalize-space(.)='Floor point {k + 1} [m]']"
                               "/ancestor::div[contains(@class,'mantine-Flex-root')][1]//input")
            for i, value in enumerate((fx, fy)):
                row.nth(i).fill(str(value))
                row.nth(i).press("Enter")
        page.evaluate("document.activeElement && document.activeElement.blur()")
        save = page.get_by_role("button", name="Save floor calibration", exact=True)
        wait_for(lambda: save.is_enabled(), "Save enabled once four points are clicked", 30)
        save.click()
        page.locator(".mantine-Notification-root", has_text="Floor calibration saved").first.wait_for(timeout=30_000)
        path = home / "floor" / "live.json"
        calib = wait_for(lambda: path.is_file() and load_calibration(path), "the saved calibration", 30)
        page.get_by_text(re.compile(r"In use: a homography through 4 clicked points")).first.wait_for(timeout=30_000)
        for (x, y), f in zip(pixels, floor):  # the clicks land within a pixel of where they were aimed
            assert calib.to_floor(x + 0.5, y + 0.5) == pytest.approx(f, abs=0.01)
        # A tracked box: its floor position in the status, a point of the floor inside the image. (A loaded
        # machine may have reached the replay's end by now: _streaming plays it again, the calibration stays.)
        _draw_the_target(page, scene)
        got = wait_for(lambda: re.search(r"Target on the floor: x = (-?\d+\.\d+) m, y = (-?\d+\.\d+) m", _status(page)),
                       "the target's floor position in the status", 60)
        u, v = calib.to_image(float(got.group(1)), float(got.group(2)))
        assert 0 <= u <= 640 and 0 <= v <= 480, (u, v)
        _shot(page, artifacts, "floor")
        page.close()
    finally:
        srv.stop()
