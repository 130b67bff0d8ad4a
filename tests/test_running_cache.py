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
    assert not any(t.is_alive() for t in open_ended._threads)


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
    assert not any(t.is_alive() for t in left._threads)


def test_prefetch_with_several_threads_keeps_the_order_and_the_bad_frame(seq):
    from app.running import Prefetch

    frames = list(Prefetch(seq, 1, 12, ahead=4, workers=3))
    assert [int(np.count_nonzero(c != seq.load_colour(1 + k))) for k, (c, _) in enumerate(frames)] == [0] * 11
    assert all(np.array_equal(d, seq.load_depth(1 + k)) for k, (_, d) in enumerate(frames))
    slow = _Slow(seq, fail_at=5)
    for _ in range(30):
        slow.gate.release()
    it = iter(Prefetch(slow, 0, 10, workers=2))
    assert len([next(it) for _ in range(5)]) == 5  # frames 0-4, though thread 0 has failed on 5 after 4
    with pytest.raises(ValueError, match="frame 5"):
        next(it)
    with pytest.raises(ValueError, match="decoder threads"):
        Prefetch(seq, 0, 3, workers=0)


@pytest.fixture(scope="module")
def on_disk(tmp_path_factory):
    from sessions.readers import open_sequence
    from sessions.synthetic.sequence import write_scenario

    out = tmp_path_factory.mktemp("on-disk") / "note"
    write_scenario("note", out, seed=0, frames=30)
    return open_sequence(out)


@pytest.mark.slow  # writes a 30-frame scene
def test_files_decode_on_two_threads_and_a_depth_png_needs_no_stderr(seq, on_disk, monkeypatch):
    import threading

    from app.running import Prefetch, decode_workers
    from sessions.readers import _common

    monkeypatch.setattr("os.sched_getaffinity", lambda pid: {0, 1})
    assert decode_workers(on_disk) == 2 and decode_workers(seq) == 1
    monkeypatch.setattr("os.sched_getaffinity", lambda pid: {1})
    assert decode_workers(on_disk) == 1  # pinned to one core: a second thread would only take turns
    done = threading.Event()
    with _common._STDERR_LOCK:  # a colour decode holding stderr does not hold up a depth decode
        threading.Thread(target=lambda: (on_disk.load_depth(2), done.set()), daemon=True).start()
        assert done.wait(60)
    frames = list(Prefetch(on_disk, 0, len(on_disk), workers=2))
    assert all(np.array_equal(c, on_disk.load_colour(k)) and np.array_equal(d, on_disk.load_depth(k))
               for k, (c, d) in enumerate(frames))


@pytest.mark.slow  # shares the 30-frame scene
def test_a_damaged_depth_png_still_names_what_libpng_said(on_disk, tmp_path):
    import shutil

    from sessions.errors import DatasetError
    from sessions.readers import _common

    src = on_disk.path / "depth" / "000001.png"
    bad = tmp_path / "000001.png"
    data = bytearray(src.read_bytes())
    at = data.index(b"IDAT") + 40
    data[at : at + 64] = bytes(64)  # inside the compressed data: the IEND end marker stays
    bad.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match=r"cannot decode depth image \(libpng") as err:
        _common.decode_depth_u16(bad, 1, on_disk.image_size)
    assert "000001.png" in str(err.value) and "frame 1" in str(err.value)
    shutil.copy(src, bad)
    assert _common.decode_depth_u16(bad, 1, on_disk.image_size).dtype == np.uint16
