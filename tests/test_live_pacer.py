"""The Live tab's per-tab pacer (app/web/live_display.BrowserPacer): a tab's browser is sent the next live frame
only once it has taken the last one, so that a busy page is not buried under frames and still has time for the
user's drag (a box dragged under load reached the server 6-49 s late before; docs/experiments.md)."""

from __future__ import annotations

import threading

import pytest

from app.web.live_display import BrowserPacer
from tests.e2e.ui import wait_for


class _Page:
    """A stand-in page: it takes a frame's round trip only when the test lets it."""

    def __init__(self) -> None:
        self.sent: list[object] = []
        self.taken: list[object] = []
        self.answer = threading.Semaphore(0)
        self.fail: type[BaseException] | None = None
        self.probes = 0

    def send(self, image) -> bool:
        self.sent.append(image)
        return True

    def probe(self, timeout_s: float) -> None:
        self.probes += 1
        if not self.answer.acquire(timeout=60):
            raise AssertionError("the test never let the page answer")
        if self.fail is not None:
            raise self.fail("the page")

    def took(self, image, _when: float) -> None:
        self.taken.append(image)


@pytest.fixture()
def page():
    p = _Page()
    pacer = BrowserPacer(p.send, p.probe, p.took)  # type: ignore[arg-type]
    yield p, pacer
    pacer.close()
    p.answer.release(10)


def test_a_busy_page_is_sent_only_the_newest_frame_once_it_has_taken_the_last(page):
    p, pacer = page
    pacer.offer("f1")  # type: ignore[arg-type]
    wait_for(lambda: p.probes == 1, "the first frame and its round trip")
    for f in ("f2", "f3", "f4"):  # the page is still busy with f1
        pacer.offer(f)  # type: ignore[arg-type]
    assert p.sent == ["f1"] and p.taken == []
    p.answer.release()  # the page applies f1 ...
    wait_for(lambda: p.probes == 2, "the second round trip (a frame of the page's since f1)")
    assert p.sent == ["f1"]
    p.answer.release()  # ... and has drawn it
    wait_for(lambda: p.sent == ["f1", "f4"], "the newest frame after the page took the first")
    assert p.taken == ["f1"] and pacer.replaced == 2  # f2 and f3 never went to this page
    assert len(pacer.round_trips_ms) == 1
    p.answer.release(2)
    wait_for(lambda: p.taken == ["f1", "f4"], "the page to take f4")
    assert p.sent == ["f1", "f4"]  # nothing new was offered: nothing more is sent


def test_a_page_that_does_not_answer_in_time_gets_the_next_frame_and_a_gone_tab_ends_the_pacer(page):
    p, pacer = page
    p.fail = TimeoutError
    pacer.offer("f1")  # type: ignore[arg-type]
    wait_for(lambda: p.probes == 1, "the round trip")
    pacer.offer("f2")  # type: ignore[arg-type]
    p.answer.release()  # ... times out: f1 was not taken, f2 goes anyway
    wait_for(lambda: p.sent == ["f1", "f2"], "the next frame after a timed-out round trip")
    assert p.taken == []
    p.fail = RuntimeError  # the client disconnected
    p.answer.release()
    wait_for(lambda: not pacer._thread.is_alive(), "the pacer to end with its tab")  # noqa: SLF001
    pacer.offer("f3")  # type: ignore[arg-type]
    assert p.sent == ["f1", "f2"]
