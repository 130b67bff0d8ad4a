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


def test_without_a_budget_every_frame_is_kept(seq, capsys):
    frames = FrameCache(seq, max_bytes=None).load()
    assert len(frames.kept) == len(seq) and capsys.readouterr().err == ""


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
