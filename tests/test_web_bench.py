"""Speed of one step in the web tool, server side, without a browser (pytest-benchmark; disabled by default).

``ClientView.goto`` on a 640×480 RGB-D sequence: frame cache (with prefetch) → colourised depth →
composite with boxes, letterboxed to a 1076×800 canvas → viser's own JPEG encoding and queueing
(``set_background_image``; no browser is attached, so nothing is sent). The cache is warm (as when
stepping through with prefetch); the baseline in the same run is decoding one frame pair from
disk, which is what a cache miss adds. Run with
``pytest tests/test_web_bench.py --benchmark-enable``.
"""

from __future__ import annotations

import itertools
import time

import numpy as np
import pytest
import viser

from app.web.context import AppContext, ClientView, ServeConfig
from sessions.frames import Frame, GroundTruth
from sessions.readers import write_sequence
from sessions.store import Store

pytestmark = pytest.mark.slow  # left out of the quick loop (CONTRIBUTING: Running)

N = 40


class _Client:
    """The two things ClientView uses of a viser ClientHandle when no panel is built."""

    def __init__(self, server: viser.ViserServer) -> None:
        self.client_id = 1
        self.scene = server.scene  # the real encoder and message queue, broadcasting to no one
        self.sent = 0

    def add_notification(self, *args, **kwargs):  # pragma: no cover - only on errors
        raise AssertionError(f"unexpected error notification: {args}")


@pytest.fixture(scope="module")
def view(tmp_path_factory):
    root = tmp_path_factory.mktemp("bench")
    rng = np.random.default_rng(0)
    base = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
    depth = np.clip(rng.normal(2.0, 0.3, (480, 640)), 0.5, 4.5).astype(np.float32)
    frames = (Frame(i, np.roll(base, 3 * i, axis=1), depth, i / 30, GroundTruth.box(100 + 3 * i, 100, 60, 80)) for i in range(N))
    seq_dir = write_sequence(root / "seq", "seq", 30.0, frames)
    store = Store(root / "home")
    store.create_session("b", seq_dir, import_gt=True)
    ctx = AppContext(ServeConfig(home=root / "home"), store)
    ctx.open_session("b")
    server = viser.ViserServer(port=0, verbose=False)
    v = ClientView(ctx, _Client(server))  # type: ignore[arg-type]
    v.set_canvas(1076.0, 800.0)
    yield v
    server.stop()
    ctx.close()
    store.close()


def test_step_cost_vs_decoding_a_frame(benchmark, view: ClientView) -> None:
    for i in range(N):  # warm the cache, as stepping forward with prefetch does
        view.goto(i)
    steps = itertools.cycle(range(N))
    benchmark(lambda: view.goto(next(steps)))
    assert view.letterbox is not None and view.letterbox.padded_w / view.letterbox.padded_h == pytest.approx(1076 / 800, rel=2e-3)
    assert len(view.ctx.latency.samples) > 0  # every step was timed


def test_baseline_decode_one_frame_pair(benchmark, view: ClientView) -> None:
    seq = view.ctx.sequence
    steps = itertools.cycle(range(N))

    def decode() -> tuple[np.ndarray, np.ndarray | None]:
        i = next(steps)
        return seq.load_colour(i), seq.load_depth(i)

    colour, depth = benchmark(decode)
    # The baseline decodes a whole pair as written: 640×480 BGR, and depth in metres within the written 0.5–4.5 m.
    assert colour.shape == (480, 640, 3) and colour.dtype == np.uint8
    assert depth is not None and depth.shape == (480, 640) and depth.dtype == np.float32
    assert 0.5 <= float(depth.min()) and float(depth.max()) <= 4.5


# ---------------------------------------------------------------------------------------------------
# Part 2's Feedback panel: what a cursor move costs it (it updates after every image, on every tab).

N_RUN = 120


class _GuiClient(_Client):
    """A stand-in ClientHandle that also builds panels (the server's broadcast GUI, sent to no one)."""

    def __init__(self, server: viser.ViserServer) -> None:
        super().__init__(server)
        self.gui = server.gui


@pytest.fixture(scope="module")
def feedback(tmp_path_factory):
    from app.tuning.feedback_panel import FeedbackPanel
    from app.tuning.state import TuningState
    from sessions.synthetic import write_scenario

    root = tmp_path_factory.mktemp("bench-fb")
    seq_dir = write_scenario("note", root / "note", seed=0, frames=N_RUN)
    store = Store(root / "home")
    store.create_session("f", seq_dir, import_gt=True)
    ctx = AppContext(ServeConfig(home=root / "home"), store)
    ctx.open_session("f")
    state = TuningState(ctx, debounce_s=0.01)
    ctx.tuning = state
    state.run()
    deadline = time.monotonic() + 180
    while not state.latencies_s and time.monotonic() < deadline:
        time.sleep(0.05)
    assert state.current is not None and state.current.done, "the tracker run did not finish"
    server = viser.ViserServer(port=0, verbose=False)
    v = ClientView(ctx, _GuiClient(server))  # type: ignore[arg-type]
    panel = FeedbackPanel(v)
    yield v, panel, state
    panel.close()
    state.close()
    server.stop()
    ctx.close()
    store.close()


def test_feedback_timeline_shown_is_the_full_redraw(feedback) -> None:
    """The cached band (strip + cursor) is exactly what drawing the whole strip with that cursor gives,
    and the tab's canvas image carries it; a click on it lands on the frame under it."""
    from app.tuning import feedback_view as fv
    from app.web import render

    v, panel, state = feedback
    cur = state.current
    iou = cur.score.iou if cur.score is not None else None
    width = 1280
    for i in (0, 37, N_RUN - 1, 5):
        v.index = i
        full = fv.timeline_image(cur.series, iou, state.gt_absent(), width=width, height=render.BAND_H, cursor=i)
        band = panel.band(v, i, width)
        np.testing.assert_array_equal(band, full[:, :, ::-1])
        assert panel.band(v, i, width) is band  # unchanged: the same array, so the image is not re-sent
    v.set_canvas(1076.0, 800.0)
    v.request_redraw()
    assert v.band_shown and v.letterbox is not None
    hw, hh = v.view.half_size
    for x, frame in [(0.5, 0), (width * 0.4, int(0.4 * N_RUN)), (width - 0.5, N_RUN - 1)]:
        uv = v.letterbox.content_to_canvas(x, hh + render.BAND_GAP + render.BAND_H / 2)
        assert panel.frame_at_click(uv) == frame
    assert panel.frame_at_click(v.letterbox.content_to_canvas(300, 200)) is None  # on the colour half


def test_feedback_panel_cost_per_cursor_move(benchmark, feedback) -> None:
    v, panel, _ = feedback
    steps = itertools.cycle(range(N_RUN))

    def move() -> None:
        v.index = next(steps)
        panel.band(v, v.index, 1280)  # what the tab's redraw asks of it
        panel.on_frame()

    benchmark(move)
    assert int(panel.jump.value) == v.index  # the panel followed the cursor
