"""Real-browser tests of the tuning view (issue 8): thresholds, timeline, compare, export, presenter, token.

The server runs ``ctrack serve --sequence`` on a 90-frame synthetic ``note`` scenario written to a
temporary folder (the rgbd tracker re-runs it in about a second). Assertions read what the browser
shows (text, images) and, where the UI writes data, the session store or the exported file.
"""

from __future__ import annotations

import re
import time
import urllib.error
import urllib.request
from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.e2e.conftest import start_server
from tests.e2e.ui import close_notifications, wait_for

pytestmark = pytest.mark.browser

N_FRAMES = 90
TOKEN = "presenter-token-1234"
VIEWER = "viewer-token-5678"


@pytest.fixture(scope="module")
def note_dir(tmp_path_factory) -> Path:
    from sessions.synthetic import write_scenario

    out = tmp_path_factory.mktemp("seq") / "note90"
    write_scenario("note", out, seed=0, frames=N_FRAMES)
    return out


@pytest.fixture(scope="module")
def tuning_server(note_dir, tmp_path_factory):
    srv = start_server(tmp_path_factory.mktemp("home"), "--sequence", str(note_dir))
    yield srv
    srv.stop()


def _open(browser, url: str):
    page = browser.new_page(viewport={"width": 1500, "height": 950})
    page.goto(url)
    page.get_by_role("tab", name="Tune").wait_for(timeout=90_000)
    close_notifications(page)
    return page


def _metrics_text(page) -> str:
    return page.get_by_text(re.compile(r"frames, (done|running…)")).first.inner_text()


def _wait_done(page, timeout_s: float = 120.0, not_text: str | None = None) -> str:
    """Wait until the metrics line says the current run is complete (and differs from ``not_text``)."""
    deadline = time.monotonic() + timeout_s
    last = ""
    while time.monotonic() < deadline:
        loc = page.get_by_text(re.compile(rf"{N_FRAMES}/{N_FRAMES} frames, done"))
        if loc.count():
            last = loc.first.locator("xpath=ancestor::div[1]").inner_text()
            if not_text is None or last != not_text:
                return last
        time.sleep(0.3)
    raise AssertionError(f"run did not finish; last metrics: {last!r}")


def _metrics_block(page) -> str:
    """The metrics markdown of the current tab (run line + table)."""
    return page.get_by_text(re.compile(r"B \(current\)")).first.locator("xpath=ancestor::table[1]").inner_text()


FRAME_W, FRAME_H = 640, 480  # the synthetic note scenario


def _band_css(page) -> dict[str, float]:
    """Where the timeline band is on the page, derived independently of the app's code: the
    1280×480 colour|depth composite is fitted (letterboxed, centred) into the canvas, and the band
    (``BAND_H`` composite rows, after a ``BAND_GAP`` gap) spans its width just under it, inside the
    padding (the 1500×950 viewport leaves ample room)."""
    from app.web.render import BAND_GAP, BAND_H

    bb = page.locator('canvas[data-engine^="three.js"]').bounding_box()
    assert bb is not None
    s = min(bb["width"] / (2 * FRAME_W), bb["height"] / FRAME_H)
    ox = (bb["width"] - 2 * FRAME_W * s) / 2
    oy = (bb["height"] - FRAME_H * s) / 2
    assert oy >= (BAND_GAP + BAND_H) * s, "the canvas leaves no room for the band under the halves"
    return {"x": bb["x"] + ox, "y": bb["y"] + oy + (FRAME_H + BAND_GAP) * s, "width": 2 * FRAME_W * s,
            "height": BAND_H * s}


def _timeline_png(page) -> np.ndarray:
    """The band as the browser shows it (a screenshot of its rows of the canvas, 2 px inset)."""
    b = _band_css(page)
    clip = {"x": b["x"] + 2, "y": b["y"] + 2, "width": b["width"] - 4, "height": b["height"] - 4}
    return cv2.imdecode(np.frombuffer(page.screenshot(clip=clip), np.uint8), cv2.IMREAD_COLOR)


def _shown_frame(page) -> int:
    """The frame of the Feedback tab's actions block ("frame N")."""
    m = re.search(r"frame (\d+)", page.get_by_text(re.compile(r"^frame \d+")).first.inner_text())
    return int(m.group(1)) if m else -1


def _row(page, label: str):
    """The visible control row of a viser slider/number labelled ``label``."""
    lab = page.locator("label:visible", has_text=re.compile(rf"^{re.escape(label)}$")).first
    return lab.locator("xpath=ancestor::div[contains(@class, 'mantine-Flex-root')][1]")


def _number_box(page, label: str):
    return _row(page, label).locator("input.mantine-NumberInput-input").first


def _set_number(page, label: str, value: float) -> None:
    field = _number_box(page, label)
    field.fill(str(value))
    field.press("Enter")
    field.blur()


def _run_line(page) -> str | None:
    loc = page.get_by_text(re.compile(r"frames, (done|running…)"))
    return loc.first.locator("xpath=ancestor::div[1]").inner_text() if loc.count() else None


def _transition_options(page) -> list[str]:
    """The entries of the transitions dropdown (frame, from-row → to-row, why), read by opening it."""
    page.get_by_role("tab", name="Feedback").click()
    page.get_by_label("Transitions").click()
    page.get_by_role("option").first.wait_for(timeout=10_000)
    texts = [o.inner_text() for o in page.get_by_role("option").all()]
    page.keyboard.press("Escape")
    return [t for t in texts if re.match(r"^#\d+:", t)]


def _run_once(page) -> str:
    """Start a run and wait for *it* (the run number in the line changes) to finish."""
    page.get_by_role("tab", name="Tune").click()
    before = _run_line(page)  # the server-wide current run may already be shown as done
    page.get_by_role("button", name="Run from start frame").click()
    return _wait_done(page, not_text=before)


def test_threshold_slider_changes_timeline_and_metrics(browser, tuning_server, artifacts):
    page = _open(browser, tuning_server.url)
    _run_once(page)
    before_metrics = _metrics_block(page)
    page.get_by_role("tab", name="Feedback").click()
    time.sleep(0.5)
    strip_before = _timeline_png(page)
    page.screenshot(path=str(artifacts / "tuning-feedback-before.png"))
    transitions_before = _transition_options(page)

    page.get_by_role("tab", name="Tune").click()
    _set_number(page, "λ0 lambda0 [px]", 1)
    # Threshold line label updates at once (before the re-run finishes): the d_CD plot legend.
    page.get_by_role("tab", name="Feedback").click()
    page.get_by_text("λ0 = 1", exact=True).first.wait_for(timeout=10_000)
    page.get_by_role("tab", name="Tune").click()
    after_line = _wait_done(page, not_text=None)
    deadline = time.monotonic() + 60
    while _metrics_block(page) == before_metrics and time.monotonic() < deadline:
        time.sleep(0.3)
    after_metrics = _metrics_block(page)
    assert after_metrics != before_metrics, "metrics did not change after moving λ0"
    assert "#2" in after_line or "rgbd" in after_line

    page.get_by_role("tab", name="Feedback").click()
    time.sleep(0.8)
    strip_after = _timeline_png(page)
    page.screenshot(path=str(artifacts / "tuning-feedback-after.png"))
    # The list itself, not its length: on this sequence λ0 = 1 moves the transitions but keeps their count.
    transitions_after = _transition_options(page)
    assert strip_before.shape == strip_after.shape
    assert np.abs(strip_before.astype(int) - strip_after.astype(int)).mean() > 1.0, "timeline did not change"
    assert transitions_before and transitions_after != transitions_before
    page.close()


def test_timeline_click_lands_on_that_frame(browser, tuning_server, artifacts):
    from app.tuning.feedback_view import frame_at
    from sessions.store import Store

    page = _open(browser, tuning_server.url)
    _run_once(page)  # the band is drawn once a run with feedback records exists
    page.get_by_role("tab", name="Feedback").click()
    time.sleep(0.8)
    with Store(tuning_server.home) as store:
        session = store.list_sessions()[0].name
        revision = store.revision(session)
    b = _band_css(page)
    for frac in (0.4, 0.83, 0.07):
        x = b["x"] + frac * b["width"]
        page.mouse.click(x, b["y"] + b["height"] / 2)
        expected = frame_at((x - b["x"]) / b["width"], N_FRAMES)
        deadline = time.monotonic() + 10
        shown = _shown_frame(page)
        while abs(shown - expected) > 1 and time.monotonic() < deadline:
            time.sleep(0.2)
            shown = _shown_frame(page)
        assert abs(shown - expected) <= 1, f"clicked the band over frame {expected}, the view shows frame {shown}"
    page.screenshot(path=str(artifacts / "tuning-band-click.png"))
    # The band's cursor (blue, BGR ~ (255, 80, 0)) moved to the clicked frame's columns.
    strip = _timeline_png(page).astype(int)
    blue = (strip[..., 0] > 170) & (strip[..., 2] < 100)
    cols = np.flatnonzero(blue.mean(axis=0) > 0.5)
    assert cols.size, "no cursor on the band"
    frame_px = b["width"] / N_FRAMES
    assert abs((cols.mean() + 2) - (expected + 0.5) * frame_px) <= frame_px + 3
    # A drag that starts on the band draws no box, and the clicks edited nothing.
    page.mouse.move(b["x"] + 0.2 * b["width"], b["y"] + b["height"] / 2)
    page.mouse.down()
    page.mouse.move(b["x"] + 0.3 * b["width"], b["y"] - 200, steps=10)
    page.mouse.up()
    time.sleep(1.0)
    with Store(tuning_server.home) as store:
        assert store.revision(session) == revision, "a click or drag on the band changed the annotations"
    # The Annotate tab's player is on the same frame (one cursor per tab).
    page.get_by_role("tab", name="Annotate").click()
    assert page.get_by_text(re.compile(rf"\b{shown}\b")).count() > 0
    # Transitions list: picking one jumps to its frame.
    page.get_by_role("tab", name="Feedback").click()
    page.get_by_role("tab", name="Tune").click()
    if page.get_by_text(re.compile(r"frames, done")).count() == 0:
        _run_once(page)
    page.get_by_role("tab", name="Feedback").click()
    page.get_by_label("Transitions").click()
    option = page.get_by_role("option", name=re.compile(r"^#\d+:")).first
    target = int(re.match(r"#(\d+):", option.inner_text()).group(1))
    option.click()
    page.get_by_text(re.compile(rf"^frame {target}$")).first.wait_for(timeout=10_000)
    page.screenshot(path=str(artifacts / "tuning-timeline-jump.png"))
    page.close()


def test_pin_and_compare_two_runs(browser, tuning_server, artifacts):
    page = _open(browser, tuning_server.url)
    _run_once(page)
    page.get_by_role("button", name="Pin current run as A").click()
    page.get_by_text(re.compile(r"A pinned")).locator("visible=true").first.wait_for(timeout=10_000)
    _set_number(page, "λ0 lambda0 [px]", 2)
    page.get_by_text(re.compile(r"ΔSR \(B−A\)")).first.wait_for(timeout=120_000)
    _wait_done(page)
    text = page.get_by_text(re.compile(r"ΔSR \(B−A\)")).first.inner_text()
    assert "lambda0_px" in text
    assert re.search(r"first divergence .*: (frame \d+|never)", text)
    table = _metrics_block(page)
    assert "A (pinned)" in table and "B (current)" in table
    page.get_by_text("per-frame IoU").first.wait_for(timeout=10_000)
    page.screenshot(path=str(artifacts / "tuning-compare.png"))
    page.get_by_role("button", name="Clear A").click()
    page.get_by_text("Pin a run, change parameters, and compare.").first.wait_for(timeout=10_000)
    page.close()


def test_export_rrd_from_the_ui_and_read_it_back(browser, tuning_server):
    from rerun.chunk import RrdReader

    page = _open(browser, tuning_server.url)
    _run_once(page)
    page.get_by_text("Export", exact=True).click()
    page.get_by_role("button", name="Export run as .rrd (rerun)").click()
    msg = page.get_by_text(re.compile(r"Wrote .*\.rrd")).first
    msg.wait_for(timeout=120_000)
    path = Path(re.search(r"Wrote (\S+\.rrd)", msg.inner_text()).group(1))
    assert path.is_file() and path.parent == tuning_server.home / "exports"
    frames: set[int] = set()
    rows = 0
    for chunk in RrdReader(str(path)).stream():
        rb = chunk.to_record_batch()
        if chunk.entity_path == "/frame/colour":
            frames.update(rb.column("frame").to_pylist())
        if chunk.entity_path == "/feedback/row":
            rows += rb.num_rows
    assert frames == set(range(N_FRAMES))
    assert rows >= N_FRAMES - 1  # every tracked frame after the initial one fires a row
    page.close()


@pytest.fixture(scope="module")
def presenter_server(note_dir, tmp_path_factory):
    srv = start_server(tmp_path_factory.mktemp("home-present"), "--sequence", str(note_dir),
                       "--token", TOKEN, "--viewer-token", VIEWER)
    yield srv
    srv.stop()


def _base(url: str) -> str:
    return url.split("?")[0]


def test_viewer_follows_presenter_and_cannot_edit(browser, presenter_server, artifacts):
    from sessions.store import Store

    base = _base(presenter_server.url)
    assert presenter_server.url.endswith(f"?token={TOKEN}")
    presenter = _open(browser, base + f"?token={TOKEN}")
    # The viewer in its own browser context: its own cookie jar, as on another machine.
    ctx = browser.new_context(viewport={"width": 1500, "height": 950})
    viewer = ctx.new_page()
    viewer.goto(base + f"?token={VIEWER}")
    viewer.get_by_role("tab", name="Tune").wait_for(timeout=90_000)
    close_notifications(viewer)
    # The token is not left in the address bar (a presenter's screen is seen by everyone).
    assert "token" not in presenter.url and "token" not in viewer.url, (presenter.url, viewer.url)

    # The viewer has no editing panels at all, and read-only tuning widgets.
    viewer.get_by_role("tab", name="Annotate").click()
    assert viewer.get_by_text(re.compile(r"View only")).count() > 0
    assert viewer.get_by_role("button", name="Run from start frame").count() == 0 or \
        viewer.get_by_role("button", name="Run from start frame").is_disabled()
    viewer.get_by_role("tab", name="Tune").click()
    assert viewer.get_by_role("button", name="Run from start frame").is_disabled()
    assert _row(viewer, "λ0 lambda0 [px]").locator("[role=slider]").get_attribute("aria-disabled") == "true"

    # Presenter runs and moves to frame 37: the viewer sees the run and follows the cursor.
    _run_once(presenter)
    presenter.get_by_role("tab", name="Feedback").click()
    _set_number(presenter, "Jump to frame", 37)
    viewer.get_by_role("tab", name="Feedback").click()
    viewer.get_by_text(re.compile(r"^frame 37$")).locator("visible=true").first.wait_for(timeout=15_000)
    viewer.get_by_text(re.compile(rf"{N_FRAMES}/{N_FRAMES} frames, done")).locator("visible=true").first.wait_for(
        timeout=30_000)
    viewer.screenshot(path=str(artifacts / "tuning-viewer-follows.png"))

    # A drag on the viewer's canvas draws no box: the GT of the frame is unchanged in the store.
    with Store(presenter_server.home) as store:
        session = store.list_sessions()[0].name
        before = store.get_annotation(session, 37)
        revision = store.revision(session)
    canvas = viewer.locator('canvas[data-engine^="three.js"]')
    cb = canvas.bounding_box()
    assert cb is not None
    viewer.mouse.move(cb["x"] + 100, cb["y"] + 300)
    viewer.mouse.down()
    viewer.mouse.move(cb["x"] + 250, cb["y"] + 420, steps=10)
    viewer.mouse.up()
    time.sleep(1.0)
    with Store(presenter_server.home) as store:
        assert store.get_annotation(session, 37) == before
        assert store.revision(session) == revision
        runs_before = len(store.list_runs(session))
    # viser leaves the number box beside a disabled slider editable: what the viewer types reaches the
    # server, which refuses it (ParamsPanel reverts the widget) — nothing re-runs, the presenter's
    # value stands.
    viewer.get_by_role("tab", name="Tune").click()
    field = _number_box(viewer, "λ0 lambda0 [px]")
    field.fill("3")
    field.press("Enter")
    field.blur()
    viewer.get_by_text("viewers cannot change parameters").first.wait_for(timeout=10_000)
    time.sleep(1.5)
    with Store(presenter_server.home) as store:
        assert len(store.list_runs(session)) == runs_before
    presenter.get_by_role("tab", name="Tune").click()
    assert _number_box(presenter, "λ0 lambda0 [px]").input_value() != "3"
    presenter.close()
    ctx.close()


def test_tokenless_browser_is_refused(browser, presenter_server):
    base = _base(presenter_server.url)
    ctx = browser.new_context()
    page = ctx.new_page()
    response = page.goto(base)
    assert response is not None and response.status == 401
    assert "access token required" in page.content()
    assert page.get_by_text("Connected").count() == 0
    # A wrong token is refused too; the right one connects.
    assert page.goto(base + "?token=not-the-token").status == 401
    assert page.goto(base + f"?token={TOKEN}").status == 200
    page.get_by_role("tab", name="Tune").wait_for(timeout=90_000)
    ctx.close()
    # The raw HTTP check the browser relies on: no cookie, no page.
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(base, timeout=10)
    assert err.value.code == 401


def _visible_run_line(page) -> str | None:
    loc = page.locator("text=/frames, (done|running…)/ >> visible=true")
    return loc.first.locator("xpath=ancestor::div[1]").inner_text() if loc.count() else None


def _slider_max(page, label: str) -> float:
    return float(_row(page, label).get_by_role("slider").first.get_attribute("aria-valuemax"))


def test_tuning_in_the_feedback_tab_beside_its_plots(browser, tuning_server, artifacts):
    # Issue #19: a threshold moved in the Feedback tab re-runs and updates the plots, the metrics and
    # the band in that tab, without switching to Tune; its slider starts on a fine range.
    page = _open(browser, tuning_server.url)
    _run_once(page)
    page.get_by_role("tab", name="Feedback").click()
    label = "λ0 lambda0 [px]"
    _row(page, label).wait_for(timeout=10_000)  # λ0's slider is in this tab, over the d_CD plot
    assert _slider_max(page, label) == 50.0  # 10 px of the declared 0…500
    eps0 = "ε0 eps0 [px]"
    assert _slider_max(page, eps0) == 100.0  # in the d_D fold
    toggles = page.locator("label:visible", has_text="Full slider ranges")
    assert toggles.count() == 1  # one for the tab, not one per fold
    toggles.first.click()
    wait_for(lambda: _slider_max(page, label) == 500.0, "λ0's slider on its declared range")
    wait_for(lambda: _slider_max(page, eps0) == 500.0, "ε0's slider (another fold) on its declared range too")
    assert page.locator("text=/CT's sampling radius/ >> visible=true").count() == 1
    time.sleep(0.8)
    strip_before = _timeline_png(page)
    before = wait_for(lambda: _visible_run_line(page), "the run line in the Feedback tab")
    page.screenshot(path=str(artifacts / "tuning-layout-before.png"))
    value = 3 if "λ0 = 3" not in page.content() else 4
    _set_number(page, label, value)
    page.locator(f"text=/λ0 = {value}$/ >> visible=true").first.wait_for(timeout=10_000)  # the d_CD legend
    after = wait_for(lambda: (line := _visible_run_line(page)) and line != before and "done" in line and line,
                     "the re-run to finish, shown in the Feedback tab", timeout_s=120)
    assert after != before
    wait_for(lambda: np.abs(_timeline_png(page).astype(int) - strip_before.astype(int)).mean() > 1.0,
             "the band to show the re-run's rows", timeout_s=30)
    page.screenshot(path=str(artifacts / "tuning-layout-after.png"))
    page.get_by_role("tab", name="Tune").click()  # the Tune tab's λ0 followed
    wait_for(lambda: float(_number_box(page, label).input_value()) == value, "the Tune tab's λ0")
    page.close()
