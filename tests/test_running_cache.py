"""app.running.FrameCache: frames decoded once, and no more of them held than the memory budget allows."""

import numpy as np
import pytest

from app.running import FrameCache, track
from sessions.synthetic import make_scenario


@pytest.fixture(scope="module")
def seq():
    return make_scenario("note", seed=0, frames=30)


def frame_bytes(seq) -> int:
    return seq.load_colour(0).nbytes + seq.load_depth(0).nbytes


@pytest.mark.slow
def test_a_budget_keeps_the_first_frames_and_decodes_the_rest_when_asked(seq, capsys):
    frames = FrameCache(seq, start=2, max_bytes=3 * frame_bytes(seq)).load()
    assert len(frames) == 28 and len(frames.kept) == 3
    assert "keeping frames 2–4 decoded" in capsys.readouterr().err
    assert frames[1] is frames[1]  # kept: the same decoded arrays every time
    late = frames[7]
    assert late is not frames[7]  # past the budget: decoded again, not held
    np.testing.assert_array_equal(late[0], seq.load_colour(9))
    np.testing.assert_array_equal(late[1], seq.load_depth(9))
    np.testing.assert_array_equal(frames[-1][0], seq.load_colour(29))
    with pytest.raises(IndexError):
        frames[28]
    tail = frames[5:10]
    assert len(tail) == 5
    assert [int(np.count_nonzero(c != seq.load_colour(7 + k))) for k, (c, _) in enumerate(tail)] == [0] * 5


@pytest.mark.slow
def test_without_a_budget_every_frame_is_kept(seq, capsys):
    frames = FrameCache(seq, max_bytes=None).load()
    assert len(frames.kept) == len(seq) and capsys.readouterr().err == ""


@pytest.mark.slow
def test_a_run_over_a_budgeted_cache_equals_one_over_a_full_cache(seq):
    budgeted = track(seq, "ct", seed=1, frames=FrameCache(seq, max_bytes=4 * frame_bytes(seq)), start=0)
    full = track(seq, "ct", seed=1, frames=FrameCache(seq, max_bytes=None), start=0)
    assert budgeted.boxes == full.boxes and len(budgeted.records) == len(seq)


def test_a_negative_budget_is_refused(seq):
    with pytest.raises(ValueError, match="budget"):
        FrameCache(seq, max_bytes=-1)


def test_the_default_budget_comes_from_the_environment_with_a_clear_error(seq, monkeypatch):
    monkeypatch.setenv("CTRACK_FRAME_CACHE_MB", "0.5")
    assert FrameCache(seq).max_bytes == 2**19
    monkeypatch.setenv("CTRACK_FRAME_CACHE_MB", "lots")
    with pytest.raises(ValueError, match="CTRACK_FRAME_CACHE_MB.*'lots'"):
        FrameCache(seq)


class _Slow:
    """A sequence whose frame ``fail_at`` cannot be decoded, and whose decodes can be held back."""

    def __init__(self, seq, fail_at=None):
        import threading

        self.inner, self.fail_at, self.gate = seq, fail_at, threading.Semaphore(0)
        self.name = seq.name

    def __len__(self):
        return len(self.inner)

    def load_colour(self, i):
        self.gate.acquire(timeout=30)
        if i == self.fail_at:
            raise ValueError(f"frame {i}: cannot decode")
        return self.inner.load_colour(i)

    def load_depth(self, i):
        return self.inner.load_depth(i)


@pytest.mark.slow
def test_a_run_streams_a_cache_while_a_thread_decodes_it_and_keeps_the_frames(seq):
    from app.running import FrameCache

    slow = _Slow(seq)
    cache = FrameCache(slow, max_bytes=None)
    it = cache.stream()
    for _ in range(3):
        slow.gate.release()
    got = [next(it) for _ in range(3)]  # the first frames arrive before the rest are decoded
    assert cache._frames is None and len(cache._kept) == 3
    for _ in range(len(seq)):
        slow.gate.release()
    rest = list(it)
    assert len(got) + len(rest) == len(seq)
    np.testing.assert_array_equal(rest[-1][0], seq.load_colour(len(seq) - 1))
    assert cache.load().kept[0] is got[0]  # kept for the next run, not decoded again
    assert [f[0] is k[0] for f, k in zip(list(cache.stream(5)), cache.load().kept[5:], strict=True)] == [True] * 25


@pytest.mark.slow
def test_a_decoding_error_on_the_cache_thread_is_raised_in_the_run(seq):
    from app.running import FrameCache

    slow = _Slow(seq, fail_at=4)
    for _ in range(10):
        slow.gate.release()
    with pytest.raises(ValueError, match="frame 4: cannot decode"):
        list(FrameCache(slow, max_bytes=None).stream())


def test_prefetch_decodes_ahead_in_order_raises_at_the_bad_frame_and_stops_when_closed(seq):
    from app.running import Prefetch

    frames = list(Prefetch(seq, 3, 9))
    assert len(frames) == 6
    assert all(np.array_equal(c, seq.load_colour(3 + k)) for k, (c, _) in enumerate(frames))
    slow = _Slow(seq, fail_at=2)
    for _ in range(5):
        slow.gate.release()
    it = iter(Prefetch(slow, 0, 10))
    next(it), next(it)
    with pytest.raises(ValueError, match="frame 2"):
        next(it)
    open_ended = Prefetch(seq, 0, len(seq), ahead=2)
    next(iter(open_ended))
    open_ended.close()
    open_ended._thread.join(timeout=30)
    assert not open_ended._thread.is_alive()


@pytest.mark.slow
def test_a_run_without_frames_given_decodes_on_a_thread_and_equals_a_cached_run(seq):
    threaded = track(seq, "rgbd", seed=2)
    cached = track(seq, "rgbd", seed=2, frames=FrameCache(seq, max_bytes=None), start=0)
    assert threaded.boxes == cached.boxes


def test_prefetches_left_unfinished_are_stopped_at_exit(seq):
    import app.running as running

    left = running.Prefetch(seq, 0, len(seq), ahead=2)
    next(iter(left))  # a run that stopped early (an error, Ctrl+C) and never closed its source
    running._close_prefetches()  # what atexit runs before the interpreter finalises
    assert not left._thread.is_alive()
