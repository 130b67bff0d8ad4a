"""Which worker runs each job: the jobs of one sequence go to the workers that already decoded it.

A worker keeps the sequences it decoded (:data:`app.jobs.work.DECODED`), but Dask hands each job to
whichever worker is free, so on N workers every sequence ends up decoded N times — as much CPU as the
tracking itself for RGB-D frames, and N times the memory. The engine asks Dask for the worker chosen
here, loosely (``allow_other_workers``): Dask's work stealing may still move a queued job to an idle
worker, which keeps the end of a run balanced where the costs used here misjudge the work.

A job's cost is its sequence's frame count when the engine knows it: a table of four sequences of
71–140 frames balanced by job counts gave one of two workers 64 % of the frames.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping, Sequence


class Placement:
    """The sequences each worker holds (or is about to hold) and the jobs it has outstanding."""

    def __init__(self) -> None:
        self.homes: dict[Hashable, list[str]] = {}
        self.load: dict[str, float] = {}

    def place(self, keys: Sequence[Hashable], workers: Mapping[str, int],
              costs: Sequence[float] | None = None) -> list[str]:
        """A worker for each job of a batch, given by its sequence's key, in the batch's order.

        ``workers`` maps address → threads; ``costs`` is each job's work (default 1 each). Each worker
        takes about its share (by threads) of the cost outstanding once the batch is placed — a job is
        taken while less than half of it would go over the share; a sequence goes to a worker that holds it
        while its next job fits there, else to the least loaded worker, which then holds it too. The
        costliest sequences are placed first, so they are the ones kept whole."""
        if not workers:
            raise ValueError("no worker to place jobs on")
        cost = [1.0] * len(keys) if costs is None else [float(c) for c in costs]
        if len(cost) != len(keys):
            raise ValueError(f"{len(keys)} jobs but {len(cost)} costs")
        self._forget_all_but(workers)
        threads = sum(workers.values())
        total = sum(self.load.get(w, 0.0) for w in workers) + sum(cost)
        share = {w: total * n / threads for w, n in workers.items()}

        def fits(worker: str, job: int) -> bool:
            return self.load.get(worker, 0.0) + cost[job] / 2 <= share[worker]

        batch: dict[Hashable, list[int]] = {}
        for i, key in enumerate(keys):
            batch.setdefault(key, []).append(i)
        placed = [""] * len(keys)
        for key, todo in sorted(batch.items(), key=lambda item: -sum(cost[i] for i in item[1])):
            while todo:
                holders = [w for w in self.homes.get(key, ()) if fits(w, todo[0])]
                worker = min(holders or workers, key=lambda w: (self.load.get(w, 0.0) / workers[w], w))
                first = True
                while todo and (first or fits(worker, todo[0])):
                    i, first = todo.pop(0), False
                    placed[i] = worker
                    self.load[worker] = self.load.get(worker, 0.0) + cost[i]
                if worker not in self.homes.setdefault(key, []):
                    self.homes[key].append(worker)
        return placed

    def finished(self, worker: str, cost: float = 1.0) -> None:
        """A job of ``cost`` placed on ``worker`` is over (done, failed or cancelled)."""
        if worker in self.load:
            self.load[worker] = max(0.0, self.load[worker] - cost)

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
