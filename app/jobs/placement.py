"""Which worker runs each job: the jobs of one sequence go to the workers that already decoded it.

A worker keeps the sequences it decoded (:data:`app.jobs.work.DECODED`), but Dask hands each job to
whichever worker is free, so on N workers every sequence ends up decoded N times — as much CPU as the
tracking itself for RGB-D frames, and N times the memory. The engine asks Dask for the worker chosen
here, loosely (``allow_other_workers``): Dask's work stealing may still move a queued job to an idle
worker, which keeps the end of a run balanced where the job counts used here misjudge the work.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Hashable, Mapping, Sequence


class Placement:
    """The sequences each worker holds (or is about to hold) and the jobs it has outstanding."""

    def __init__(self) -> None:
        self.homes: dict[Hashable, list[str]] = {}
        self.load: Counter[str] = Counter()

    def place(self, keys: Sequence[Hashable], workers: Mapping[str, int]) -> list[str]:
        """A worker for each job of a batch, given by its sequence's key, in the batch's order.

        ``workers`` maps address → threads. Each worker takes at most its share (by threads) of all the
        jobs outstanding once the batch is placed; a sequence goes to a worker that holds it while that
        worker is under its share, else to the least loaded worker, which then holds it too. The biggest
        sequences are placed first, so they are the ones kept whole."""
        if not workers:
            raise ValueError("no worker to place jobs on")
        self._forget_all_but(workers)
        total = sum(self.load[w] for w in workers) + len(keys)
        threads = sum(workers.values())
        share = {w: math.ceil(total * n / threads) for w, n in workers.items()}
        batch: dict[Hashable, list[int]] = {}
        for i, key in enumerate(keys):
            batch.setdefault(key, []).append(i)
        placed = [""] * len(keys)
        for key, todo in sorted(batch.items(), key=lambda item: -len(item[1])):
            while todo:
                holders = [w for w in self.homes.get(key, ()) if self.load[w] < share[w]]
                worker = min(holders or workers, key=lambda w: (self.load[w] / workers[w], w))
                room = max(1, share[worker] - self.load[worker])
                take, todo = todo[:room], todo[room:]
                for i in take:
                    placed[i] = worker
                self.load[worker] += len(take)
                if worker not in self.homes.setdefault(key, []):
                    self.homes[key].append(worker)
        return placed

    def finished(self, worker: str) -> None:
        """A job placed on ``worker`` is over (done, failed or cancelled)."""
        if self.load[worker] > 0:
            self.load[worker] -= 1

    def _forget_all_but(self, workers: Mapping[str, int]) -> None:
        """Workers that left the cluster hold nothing any more (a dead worker's cache died with it)."""
        for gone in [w for w in self.load if w not in workers]:
            del self.load[gone]
        for key, holders in list(self.homes.items()):
            kept = [w for w in holders if w in workers]
            if kept:
                self.homes[key] = kept
            else:
                del self.homes[key]
