"""app.tuning.state: the server-wide tuning controller over a real session store (no browser)."""

from __future__ import annotations

import dataclasses
import time

import pytest

from app.tuning.state import TuningEvent, TuningState
from app.web.context import AppContext, ServeConfig
from sessions.store import RunStatus, Store
from sessions.synthetic import write_scenario

pytestmark = pytest.mark.slow  # left out of the quick loop (CONTRIBUTING: Running)

N = 30


@pytest.fixture(scope="module")
def seq_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("seq") / "note30"
    write_scenario("note", out, seed=0, frames=N)
    return out


@pytest.fixture
def state(tmp_path, seq_dir):
    store = Store(tmp_path / "home")
    store.create_session("s", seq_dir, import_gt=True)
    ctx = AppContext(ServeConfig(home=tmp_path / "home"), store)
    ctx.open_session("s")
    st = TuningState(ctx, debounce_s=0.05)
    yield st
    st.close()
    ctx.close()
    store.close()


def wait_runs(st: TuningState, n: int, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while len(st.latencies_s) < n and time.monotonic() < deadline:
        cur = st.current
        assert cur is None or not cur.run.error, cur.run.error
        time.sleep(0.02)
    assert len(st.latencies_s) >= n, "run did not complete"


def test_run_is_shown_scored_and_stored(state):
    st = state
    assert st.tracker == "rgbd" and st.start_frame == 0
    st.run()
    wait_runs(st, 1)
    cur = st.current
    assert cur.done and len(cur.records) == N and cur.series.covered[1:].all()
    assert cur.score is not None and 0.0 <= cur.score.score.sr <= 100.0
    assert st.last_latency_s is not None and st.last_latency_s > 0
    (info,) = st.ctx.store.list_runs("s")
    assert info.status is RunStatus.FINISHED and info.tracker == "rgbd" and info.n_frames == N
    # The store scored it against the same GT: the same SR.
    assert info.metrics["sr"] == pytest.approx(cur.score.score.sr)
    assert "SR %" in st.metrics_markdown() and "request → result shown" in st.metrics_markdown()


def test_param_change_moves_thresholds_at_once_then_reruns(state):
    st = state
    st.run()
    wait_runs(st, 1)
    events: list[tuple[TuningEvent, float]] = []
    st.listen(lambda kind: events.append((kind, st.feedback_params.lambda0_px)))
    first = st.current.run
    moved = dataclasses.replace(st.params, feedback=dataclasses.replace(st.params.feedback, lambda0_px=1.0))
    st.set_params(moved)
    # The PARAMS event (threshold lines) fired synchronously, before any new run frame.
    assert events[0] == (TuningEvent.PARAMS, 1.0)
    wait_runs(st, 2)
    assert st.current.run is not first and st.current.run.request.params == moved
    assert (TuningEvent.RUN, 1.0) in events
    # λ0 = 1 px: nearly every frame's d_CD is now in the middle band, so row 2 fires where row 1 did.
    before = {r.detail.row_id for r in first.records if r.detail is not None}
    after = {r.detail.row_id for r in st.current.records if r.detail is not None}
    assert before != after and 2 in after
    assert len(st.ctx.store.list_runs("s")) == 2


def test_pin_and_compare(state):
    st = state
    with pytest.raises(ValueError, match="nothing to pin"):
        st.pin()
    st.run()
    wait_runs(st, 1)
    st.pin()
    assert st.comparison is None  # B is A until something changes
    moved = dataclasses.replace(st.params, feedback=dataclasses.replace(st.params.feedback, lambda0_px=1.0))
    st.set_params(moved)
    wait_runs(st, 2)
    c = st.comparison
    assert c is not None and c.a.score.n_scored == c.b.score.n_scored == N
    assert st.param_differences() == [("feedback.lambda0_px", st.pinned.run.request.params.feedback.lambda0_px, 1.0)]
    assert "A (pinned)" in st.metrics_markdown()
    st.unpin()
    assert st.comparison is None and st.pinned is None


def test_parameter_sets_round_trip_through_the_store(state):
    st = state
    moved = dataclasses.replace(st.params, feedback=dataclasses.replace(st.params.feedback, delta1=0.77))
    st.set_params(moved, rerun=False)
    st.save_params("wide-delta")
    st.apply_preset("default")
    assert st.params.feedback.delta1 != 0.77
    assert "wide-delta" in st.saved_param_names()
    st.load_params("wide-delta")
    assert st.params == moved
    assert "paper" in st.preset_names() and "default" in st.preset_names()


def test_start_frame_without_gt_is_a_clear_error(state):
    st = state
    st.ctx.store.clear("s", 4, author="test")
    st.ctx.gt.refresh()
    with pytest.raises(ValueError, match="frame 4 has no ground-truth box"):
        st.run(4)
    run = st.run(4, init_box=(100, 100, 40, 40))
    assert run.request.init_box == (100, 100, 40, 40)


def test_partial_results_are_progress_and_the_complete_one_is_run(state):
    st = state
    st.UI_PERIOD_S = 0.0  # every partial result reaches the listeners (instance override)
    st.manager.progress_every_s = 0.0
    seen: list[tuple[TuningEvent, int, bool]] = []
    st.listen(lambda kind: seen.append((kind, len(st.current.records), st.current.done))
              if kind in (TuningEvent.PROGRESS, TuningEvent.RUN) else None)
    st.run()
    wait_runs(st, 1)
    kinds = [k for k, _, _ in seen]
    # Panels keep PROGRESS cheap and refresh everything on RUN: RUN comes once, last, complete.
    assert kinds.count(TuningEvent.RUN) == 1 and kinds[-1] is TuningEvent.RUN
    assert seen[-1][1:] == (N, True)
    assert all(not done for k, _, done in seen if k is TuningEvent.PROGRESS)
    assert TuningEvent.PROGRESS in kinds
