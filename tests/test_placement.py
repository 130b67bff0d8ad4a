"""Where the engine asks Dask to run each job (app.jobs.placement): one sequence's jobs on the workers that
decoded it, the work balanced by threads, workers that left forgotten."""

from __future__ import annotations

from collections import Counter

import pytest

from app.jobs.placement import Placement

TWO = {"tcp://a": 1, "tcp://b": 1}


def _by_sequence(keys: list[str], placed: list[str]) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for k, w in zip(keys, placed):
        out.setdefault(k, set()).add(w)
    return out


def test_each_sequence_goes_to_one_worker_and_the_jobs_are_balanced():
    keys = [s for s in "ABCD" for _ in range(6)]  # a table: 4 sequences × 6 seeds
    placed = Placement().place(keys, TWO)
    assert all(len(ws) == 1 for ws in _by_sequence(keys, placed).values())
    assert Counter(placed) == {"tcp://a": 12, "tcp://b": 12}


def test_jobs_are_balanced_by_their_cost_not_their_count():
    """Four sequences of different lengths × 6 seeds (the Dask bench's table): by job counts one worker got
    Couple + Crossing, 64 % of the frames; by frames each gets about half and sequences stay whole but one."""
    frames = {"Couple": 140, "Deer": 71, "Crossing": 120, "Football1": 74}
    keys = [s for s in frames for _ in range(6)]
    costs = [frames[k] for k in keys]
    placed = Placement().place(keys, TWO, costs)
    work = Counter()
    for w, c in zip(placed, costs):
        work[w] += c
    assert max(work.values()) - min(work.values()) <= max(frames.values())  # within one job
    assert sum(len(ws) - 1 for ws in _by_sequence(keys, placed).values()) <= 1  # at most one sequence split
    by_count = Placement().place(keys, TWO)
    work_by_count = Counter()
    for w, c in zip(by_count, costs):
        work_by_count[w] += c
    assert max(work_by_count.values()) - min(work_by_count.values()) > max(frames.values())


def test_a_finished_job_gives_back_its_cost():
    p = Placement()
    placed = p.place(["A", "B"], TWO, [100, 10])
    p.finished(placed[0], 100)
    assert p.load[placed[0]] == 0 and p.load[placed[1]] == 10
    with pytest.raises(ValueError, match="2 jobs but 1 costs"):
        p.place(["A", "B"], TWO, [1])


def test_later_batches_follow_the_sequences_to_their_workers():
    """A tune submits one trial (every sequence) at a time: each trial's jobs go where the last ones went."""
    p = Placement()
    trial = [s for s in "ABCDEFGH" for _ in range(2)]
    first = _by_sequence(trial, p.place(trial, TWO))
    for _ in range(5):
        again = _by_sequence(trial, p.place(trial, TWO))
        assert again == first
    assert sum(p.load.values()) == 6 * len(trial)


def test_a_sequence_with_more_than_a_share_of_jobs_is_split_between_workers():
    """A sweep over one sequence: both workers decode it rather than one doing all the work."""
    placed = Placement().place(["A"] * 10, TWO)
    assert Counter(placed) == {"tcp://a": 5, "tcp://b": 5}


def test_the_share_follows_threads_and_outstanding_jobs():
    p = Placement()
    placed = p.place([s for s in "ABC" for _ in range(4)], {"tcp://big": 2, "tcp://small": 1})
    assert Counter(placed) == {"tcp://big": 8, "tcp://small": 4}
    for w in placed[:4]:
        p.finished(w)  # the first sequence's four jobs end
    assert sum(p.load.values()) == 8
    more = p.place(["D"] * 3, {"tcp://big": 2, "tcp://small": 1})
    # 11 outstanding: big's share 8, small's 4; the least loaded by threads takes the new sequence.
    assert sum(p.load.values()) == 11 and max(p.load[w] for w in p.load) <= 8
    assert len(set(more)) == 1


def test_a_worker_that_left_holds_nothing():
    p = Placement()
    keys = ["A"] * 3 + ["B"] * 3
    first = _by_sequence(keys, p.place(keys, TWO))
    gone = next(iter(first["A"]))
    survivors = {w: 1 for w in TWO if w != gone} | {"tcp://c": 1}
    again = p.place(keys, survivors)
    assert gone not in again and gone not in p.load
    assert all(gone not in ws for ws in p.homes.values())


def test_no_worker_is_an_error():
    with pytest.raises(ValueError, match="no worker"):
        Placement().place(["A"], {})
