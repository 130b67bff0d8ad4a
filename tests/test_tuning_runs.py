"""app.tuning.runs: background runs, newest wins, cancellation, debounce, sink calls."""

from __future__ import annotations

import time

from dataclasses import dataclass

import pytest

from app.tuning.runs import Run, RunManager, RunRequest
from sessions.synthetic import make_scenario
from tracker import registry
from tracker.registry import TrackerSpec, register
from tracker.static import StaticParams, StaticTracker
from tracker.types import BoxXYWH, FrameRecord


@pytest.fixture(scope="module")
def seq():
    return make_scenario("note", seed=0, frames=30)


def request(seq, tracker="static", start=0, **kw) -> RunRequest:
    box = seq.ground_truth[start].box_xywh
    return RunRequest(tracker, registry.get(tracker).default_params(), start, box, **kw)


class ListSink:
    def __init__(self) -> None:
        self.started: list[int] = []
        self.frames: dict[int, list[int]] = {}
        self.finished: list[tuple[int, bool, str]] = []

    def run_started(self, run: Run) -> int:
        self.started.append(run.generation)
        self.frames[run.generation] = []
        return 1000 + run.generation

    def run_frames(self, run: Run, records: list[FrameRecord]) -> None:
        self.frames[run.generation].extend(r.index for r in records)

    def run_finished(self, run: Run) -> None:
        self.finished.append((run.generation, run.cancelled, run.error))


@pytest.mark.slow
def test_run_from_a_frame_covers_the_rest_and_is_stored(seq):
    sink = ListSink()
    m = RunManager(seq, debounce_s=0.0, progress_every_s=0.0, sink=sink)
    try:
        run = m.submit(request(seq, start=5))
        assert m.wait_idle(60)
        assert run.done and not run.cancelled and run.error == ""
        assert [r.index for r in run.records] == list(range(5, 30))
        assert run.records[0].box_xywh == seq.ground_truth[5].box_xywh
        assert m.latest_complete is run and run.latency_s is not None and run.latency_s > 0
        assert sink.frames[run.generation] == list(range(5, 30))  # every frame stored exactly once
        assert sink.finished == [(run.generation, False, "")]
        assert run.store_id == 1000 + run.generation
        boxes = run.boxes(len(seq))
        assert boxes[:5] == [None] * 5 and boxes[5] is not None
    finally:
        m.close()


@pytest.mark.slow
def test_records_reach_the_store_in_batches_not_per_progress(seq):
    calls: list[int] = []

    class CountingSink(ListSink):
        def run_frames(self, run: Run, records: list[FrameRecord]) -> None:
            calls.append(len(records))
            super().run_frames(run, records)

    sink = CountingSink()
    # Progress after every frame, store writes at most once a minute: one write, at the end.
    m = RunManager(seq, debounce_s=0.0, progress_every_s=0.0, store_every_s=60.0, sink=sink)
    progress: list[int] = []
    m.on_progress(lambda r: progress.append(len(r.records)))
    try:
        run = m.submit(request(seq, start=0))
        assert m.wait_idle(60) and run.done
        assert len(progress) >= 25  # the UI still saw the records as they came
        assert calls == [30] and sink.frames[run.generation] == list(range(30))
    finally:
        m.close()


@pytest.mark.slow
def test_newer_request_cancels_the_running_one(seq):
    sink = ListSink()
    m = RunManager(seq, debounce_s=0.0, progress_every_s=0.0, sink=sink)
    second: list[Run] = []
    finished: list[Run] = []
    m.on_finished(finished.append)

    def on_progress(run: Run) -> None:
        # Deterministic race: while run 1 is at its 3rd frame, a newer request arrives.
        if run.generation == 1 and len(run.records) == 3 and not second:
            second.append(m.submit(request(seq, start=0, label="second"), debounce=False))

    m.on_progress(on_progress)
    try:
        first = m.submit(request(seq, start=0))
        assert m.wait_idle(60)
        assert first.cancelled and len(first.records) == 3
        (newer,) = second
        assert newer.done and not newer.cancelled and len(newer.records) == 30
        assert m.latest_complete is newer and m.current is newer
        assert finished == [newer]  # a cancelled run never reports as finished
        assert (first.generation, True, "") in sink.finished and (newer.generation, False, "") in sink.finished
    finally:
        m.close()


@pytest.mark.slow
def test_burst_of_requests_inside_the_debounce_window_runs_once(seq):
    m = RunManager(seq, debounce_s=0.5, progress_every_s=0.0)
    started: list[int] = []
    m.on_progress(lambda r: started.append(r.generation) if r.generation not in started else None)
    try:
        m.cache.load()
        runs = [m.submit(request(seq, start=s)) for s in (0, 1, 2, 3)]
        assert m.wait_idle(60)
        # One run per settled value: none of the burst but the last ever starts (typing "60" runs
        # 60, not 6 and then 60; issue #19 bug 7).
        assert started == [runs[-1].generation]
        assert all(r.started_at is None for r in runs[:-1])
        assert [r for r in runs if r.done and not r.cancelled] == [runs[-1]]
        assert runs[-1].records[0].index == 3
    finally:
        m.close()


@pytest.mark.slow
def test_a_debounced_change_waits_for_the_values_to_rest_and_a_newer_one_cancels_the_run(seq):
    m = RunManager(seq, debounce_s=60.0, progress_every_s=0.0)
    try:
        m.cache.load()
        lone = m.submit(request(seq, start=0))
        time.sleep(0.5)
        assert lone.started_at is None and m.busy  # not started while a newer value may still come
        now = m.submit(request(seq, start=0), debounce=False)  # the Run button: at once
        assert m.wait_idle(30) and now.done and not now.cancelled and lone.started_at is None
    finally:
        m.close()
    # A newer debounced value cancels the run in progress at once, not when its own window ends.
    m = RunManager(seq, debounce_s=60.0, progress_every_s=0.0)
    newer: list[Run] = []

    def on_progress(run: Run) -> None:
        if run.generation == 1 and len(run.records) == 3 and not newer:
            newer.append(m.submit(request(seq, start=1)))

    m.on_progress(on_progress)
    try:
        m.cache.load()
        first = m.submit(request(seq, start=0), debounce=False)
        deadline = time.monotonic() + 30
        while not first.cancelled and time.monotonic() < deadline:
            time.sleep(0.01)
        assert first.cancelled and len(first.records) == 3 and newer[0].started_at is None
        m.cancel()
    finally:
        m.close()


def test_bad_requests_fail_in_the_caller(seq):
    m = RunManager(seq, debounce_s=0.0)
    try:
        with pytest.raises(ValueError, match="out of range"):
            m.submit(request(seq, start=0).__class__("static", registry.get("static").default_params(), 99,
                                                     BoxXYWH(1, 1, 5, 5)))
        with pytest.raises(ValueError, match="expects"):
            m.submit(RunRequest("ct", registry.get("static").default_params(), 0, BoxXYWH(1, 1, 5, 5)))
        with pytest.raises(ValueError, match="positive width"):
            RunRequest("static", None, 0, BoxXYWH(1, 1, 0, 5))
    finally:
        m.close()


@dataclass(frozen=True)
class _FailParams:
    """No parameters."""


class _FailsOnThirdStep(StaticTracker):
    name = "test-fails-on-third-step"

    def __init__(self, params: _FailParams, seed: int = 0) -> None:
        super().__init__(StaticParams(), seed)
        self.steps = 0

    def step(self, colour_bgr, depth_m):
        self.steps += 1
        if self.steps == 3:
            raise RuntimeError("model diverged")
        return super().step(colour_bgr, depth_m)


register(TrackerSpec("test-fails-on-third-step", "test only", _FailParams, _FailsOnThirdStep,
                     presets={"default": _FailParams()}))


@pytest.mark.slow
def test_a_failing_tracker_reports_an_error_and_the_worker_survives(seq):
    sink = ListSink()
    m = RunManager(seq, debounce_s=0.0, progress_every_s=0.0, sink=sink)
    finished: list[Run] = []
    m.on_finished(finished.append)
    try:
        bad = m.submit(RunRequest("test-fails-on-third-step", _FailParams(), 2, seq.ground_truth[2].box_xywh))
        assert m.wait_idle(60)
        assert finished == [bad] and bad.done
        # init on frame 2, steps on 3, 4, then the third step (frame 5) raises.
        assert bad.error == "test-fails-on-third-step from frame 5: model diverged"
        assert sink.finished == [(bad.generation, False, bad.error)]
        assert m.latest_complete is None
        ok = m.submit(request(seq))
        assert m.wait_idle(60)
        assert ok.done and not ok.error and len(ok.records) == 30
    finally:
        m.close()
