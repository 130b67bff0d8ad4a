"""``ctrack serve --sequence DIR`` and creating a session from an uploaded zip, in a real browser."""

from __future__ import annotations

import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from sessions.frames import Frame, GroundTruth
from sessions.readers import write_sequence
from sessions.store import Store
from tracker.types import BoxXYWH

from .ui import Tab, wait_for

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def _sequence(folder: Path, n: int, x0: int) -> Path:
    rng = np.random.default_rng(x0)
    frames = []
    for i in range(n):
        img = rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)
        frames.append(Frame(i, img, np.full((240, 320), 2.0, np.float32), i / 30, GroundTruth.box(x0 + i, 50, 40, 30)))
    return write_sequence(folder, folder.name, 30.0, frames)


def test_sequence_flag_and_zip_upload(browser, start_server, tmp_path, artifacts: Path) -> None:
    seq = _sequence(tmp_path / "data" / "walk", 12, 20)
    up = _sequence(tmp_path / "upload" / "hop", 9, 60)
    zpath = tmp_path / "hop.zip"
    with zipfile.ZipFile(zpath, "w") as zf:
        for p in up.rglob("*"):
            if p.is_file():
                zf.write(p, Path("hop") / p.relative_to(up))
    bad = tmp_path / "broken.zip"
    bad.write_bytes(zpath.read_bytes()[: len(zpath.read_bytes()) // 2])
    home = tmp_path / "home"
    srv = start_server(home, "--sequence", str(seq), "--data-root", str(tmp_path / "data"))
    try:
        assert "session 'walk'" in srv.output[0]
        tab = Tab(browser, srv.url)
        assert tab.status_text().startswith("walk — frame 0 / 11")
        # A second tab keeps its own session and cursor while the first one opens others (issue #19 bug 2).
        other = Tab(browser, srv.url)
        other.goto_frame(5)
        tab.page.get_by_role("tab", name="Session").click()
        tab.page.get_by_text("New session").click()
        tab.settle(tab.page.get_by_text("Export ground truth").first, "the New session folder open")
        tab.shot(artifacts, "12-session-tab")
        # A corrupt archive: a notification that says so, no session, the UI keeps working.
        with tab.page.expect_file_chooser() as fc:
            tab.click_button("Create from zip…")
        fc.value.set_files(str(bad))
        tab.page.get_by_text("Cannot import archive").first.wait_for(timeout=30000)
        assert "broken.zip" in tab.page.locator(".mantine-Notification-root", has_text="Cannot import archive").first.inner_text()
        with Store(home) as s:
            assert [x.name for x in s.list_sessions()] == ["walk"]
        with tab.page.expect_file_chooser() as fc:
            tab.click_button("Create from zip…")
        fc.value.set_files(str(zpath))
        wait_for(lambda: tab.status_text().startswith("hop — frame 0 / 8"), "the uploaded session opens", timeout_s=30)
        with Store(home) as s:
            assert sorted(x.name for x in s.list_sessions()) == ["hop", "walk"]
            assert s.get_annotation("hop", 2).box == BoxXYWH(62, 50, 40, 30)
        tab.shot(artifacts, "13-uploaded-session")
        assert other.status_text().startswith("walk — frame 5 / 11")
        # A session without the dataset's GT: two drawn keyframes, the frames between interpolated.
        tab.page.get_by_role("tab", name="Session").click()
        tab.field("Name").fill("fresh")
        tab.page.get_by_text("Start from dataset GT", exact=True).click()  # untick
        tab.click_button("Create from folder")
        wait_for(lambda: tab.status_text().startswith("fresh — frame 0 / 11"), "the new session opens", timeout_s=30)
        assert "unlabelled" in tab.status_text()
        tab.page.get_by_role("tab", name="Annotate").click()
        tab.frame_w, tab.frame_h = 320, 240
        tab.close_notifications()
        tab.drag_box(150, 120, 210, 180)
        wait_for(lambda: "keyframe" in tab.status_text(), "keyframe 0")
        tab.goto_frame(4)
        tab.drag_box(200, 150, 260, 210)
        wait_for(lambda: "keyframe" in tab.status_text(), "keyframe 4")
        tab.goto_frame(2)
        assert "interpolated" in tab.status_text()
        with Store(home) as s:
            ann = {a.frame: a for a in s.annotations("fresh")}
        assert sorted(ann) == [0, 1, 2, 3, 4]
        assert [ann[i].origin.value for i in (1, 2, 3)] == ["interpolated"] * 3
        mid = ann[2].box
        for got, want in zip(mid, ((ann[0].box.x + ann[4].box.x) / 2, (ann[0].box.y + ann[4].box.y) / 2)):
            assert abs(got - want) < 1e-6
        time.sleep(0.5)
        tab.shot(artifacts, "14-interpolated")
        # A synthetic scenario, then back to an existing session picked from the list.
        tab.page.get_by_role("tab", name="Session").click()
        assert tab.field("Name").input_value() == ""  # not the last session's name again (bug 8)
        tab.page.get_by_text("Start from dataset GT", exact=True).click()  # tick again (unticked for "fresh")
        frames = tab.field("Frames")  # the Session tab's (Propagate has a "Frames" field too)
        frames.fill("30")
        frames.press("Enter")
        tab.blur()
        tab.click_button("Create synthetic")
        wait_for(lambda: tab.status_text().startswith("note-0 — frame 0 / 29"), "the synthetic session opens",
                 timeout_s=60)
        with Store(home) as s:
            assert s.open_sequence("note-0").has_depth and len(s.annotations("note-0")) == 30  # its exact GT
        tab.page.get_by_label("Session", exact=True).click()
        tab.page.get_by_role("option", name="walk", exact=True).click()
        tab.click_button("Open session")
        wait_for(lambda: tab.status_text().startswith("walk — frame 0 / 11"), "the picked session opens",
                 timeout_s=30)
        assert other.status_text().startswith("walk — frame 5 / 11")  # never moved by the other tab
        other.close()
        tab.close()
    finally:
        srv.stop()


def test_an_upload_over_the_cap_is_refused_in_the_browser(browser, start_server, tmp_path) -> None:
    """--max-upload-mb 1 and a 3 MB archive: a notification naming the file and the limit, no session, no file."""
    seq = _sequence(tmp_path / "data" / "walk", 6, 20)
    big = tmp_path / "big.zip"
    with zipfile.ZipFile(big, "w", zipfile.ZIP_STORED) as zf:
        zf.writestr("big/noise.bin", np.random.default_rng(0).bytes(3 << 20))
    home = tmp_path / "home"
    srv = start_server(home, "--sequence", str(seq), "--max-upload-mb", "1")
    try:
        tab = Tab(browser, srv.url)
        tab.page.get_by_role("tab", name="Session").click()
        tab.page.get_by_text("New session").click()
        with tab.page.expect_file_chooser() as fc:
            tab.click_button("Create from zip…")
        fc.value.set_files(str(big))
        note = tab.page.locator(".mantine-Notification-root", has_text="Upload refused").first
        note.wait_for(timeout=30000)
        assert "big.zip" in note.inner_text() and "upload limit of 1 MiB" in note.inner_text()
        with Store(home) as s:
            assert [x.name for x in s.list_sessions()] == ["walk"]
        assert not [p for p in home.iterdir() if p.name.startswith(".upload-")]
        tab.close()
    finally:
        srv.stop()
