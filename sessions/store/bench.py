"""Throughput of the session store on this machine: ``python -m sessions.store.bench [--edits N]``.

Measures, in a temporary data directory (deleted afterwards), with the store's real durability
settings (WAL, synchronous=FULL: one fsync per commit):

* single-frame edits per second from one writer (``set_box``, each its own committed transaction);
* frames per second through 100-frame batch edits (``apply_batch``);
* tracker-run records per second appended in batches of 100 (``append_frames``);
* the cost of opening the store (``quick_check`` over the whole file) at the size reached;
* with ``--writers P --threads T``: P processes of T threads each editing one session at once for
  ``--seconds`` (each edit its own transaction, contending for SQLite's write lock, retried with
  back-off inside the store): total edits per second, per-edit latency, and a check that every
  acknowledged edit is in the history.

The sequence reference is a synthetic in-memory sequence, so no dataset is needed.
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
import shutil
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from sessions.frames import UNLABELLED, GroundTruth, Sequence
from sessions.store.api import Store
from sessions.store.types import Label
from tracker.types import BoxXYWH, FrameRecord


class _BlankSequence(Sequence):
    """N grey 64×48 frames; enough for a fingerprint."""

    format = "bench"

    def __init__(self, path: Path, n: int) -> None:
        super().__init__(path, "bench")
        self._n = n

    def __len__(self) -> int:
        return self._n

    @property
    def ground_truth(self) -> list[GroundTruth]:
        return [UNLABELLED] * self._n

    def load_colour(self, index: int) -> np.ndarray:
        return np.full((48, 64, 3), index % 256, np.uint8)


@dataclasses.dataclass(frozen=True)
class _Detail:
    mode: str
    x_post: np.ndarray
    score: float


_WriterResult = tuple[list[int], list[float], list[str]]  # edit ids, latencies (s), errors of one process


def _writer(home: str, proc: int, n_threads: int, n_frames: int, start: float, seconds: float,
            out: multiprocessing.Queue[_WriterResult]) -> None:
    """One writer process: ``n_threads`` threads sharing one Store, each setting boxes on its own
    frames (a distinct box every time, so no edit is skipped as unchanged) until ``start + seconds``."""
    ids: list[int] = []
    latencies: list[float] = []
    errors: list[str] = []
    lock = threading.Lock()
    with Store(home) as s:

        def work(t: int) -> None:
            mine, lat = [], []
            frame = (proc * n_threads + t) % n_frames
            k = 0
            while time.time() < start:
                time.sleep(0.001)
            try:
                while time.time() < start + seconds:
                    t0 = time.perf_counter()
                    e = s.set_box("bench", frame, (proc * 1e6 + t * 1e4 + k, 1.0, 10.0, 10.0), author=f"{proc}.{t}")
                    lat.append(time.perf_counter() - t0)
                    if e is None:
                        raise RuntimeError(f"setting a new box on frame {frame} made no edit")
                    mine.append(e.id)
                    k += 1
            except Exception as err:  # reported by the parent, which fails the run
                errors.append(f"process {proc} thread {t}: {err}")
            with lock:
                ids.extend(mine)
                latencies.extend(lat)

        threads = [threading.Thread(target=work, args=(t,)) for t in range(n_threads)]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
    out.put((ids, latencies, errors))


def _concurrent(home: Path, writers: int, n_threads: int, seconds: float, n_frames: int) -> int:
    ctx = multiprocessing.get_context("spawn")  # fresh interpreters, like separate ctrack processes
    out: multiprocessing.Queue[_WriterResult] = ctx.Queue()
    with Store(home) as s:
        rev0 = s.revision("bench")
    start = time.time() + 2.0  # time for the spawned interpreters to import and open the store
    procs = [ctx.Process(target=_writer, args=(str(home), p, n_threads, n_frames, start, seconds, out))
             for p in range(writers)]
    for p in procs:
        p.start()
    results = [out.get() for _ in procs]
    for p in procs:
        p.join()
    ids = [i for r in results for i in r[0]]
    lat = sorted(x for r in results for x in r[1])
    errors = [e for r in results for e in r[2]]
    with Store(home) as s:
        stored = {e.id for e in s.history("bench", limit=None, with_changes=False)}
        new_revisions = s.revision("bench") - rev0
    lost = len(set(ids) - stored)

    def pct(q: float) -> float:
        """The q-quantile of the latencies, ms (NaN when no edit was made)."""
        return 1e3 * lat[min(len(lat) - 1, int(q * len(lat)))] if lat else float("nan")

    print(f"concurrent       {len(ids) / seconds:8.0f} edits/s   ({writers} processes x {n_threads} threads, "
          f"{len(ids)} acknowledged edits in {seconds:g} s; latency p50 {pct(0.5):.1f} ms, p99 {pct(0.99):.1f} ms, "
          f"max {pct(1.0):.1f} ms)")
    print(f"                 {new_revisions} new revisions, {lost} acknowledged edits missing, {len(errors)} errors"
          + (": " + "; ".join(errors[:3]) if errors else ""))
    return 1 if lost or errors or new_revisions != len(ids) else 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sessions.store.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--edits", type=int, default=500, help="single-frame edits to time")
    ap.add_argument("--batches", type=int, default=20, help="100-frame batch edits to time")
    ap.add_argument("--run-frames", type=int, default=5000, help="run records to append (batches of 100)")
    ap.add_argument("--dir", type=Path, default=None, help="where to put the temporary store (default: system tmp)")
    ap.add_argument("--synchronous", choices=("full", "normal"), default="full",
                    help="SQLite sync mode to time (the store uses full; normal shows what the fsync costs)")
    ap.add_argument("--writers", type=int, default=0,
                    help="also time this many writer processes editing one session at once (0: skip)")
    ap.add_argument("--threads", type=int, default=4, help="threads per writer process (with --writers)")
    ap.add_argument("--seconds", type=float, default=10.0, help="how long the concurrent writers run (with --writers)")
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="ctrack-store-bench-", dir=args.dir))
    n_frames = max(1000, args.run_frames)
    try:
        with Store(tmp, open_sequence=lambda p, f: _BlankSequence(p, n_frames)) as s:
            s.create_session("bench", tmp)
            # This benchmark is single-threaded, so the one per-thread connection is the one to change.
            s._db._conn().execute(f"PRAGMA synchronous = {args.synchronous.upper()}")
            print(f"synchronous={args.synchronous}, store in {tmp}")
            t0 = time.perf_counter()
            for k in range(args.edits):
                s.set_box("bench", k % n_frames, (k, 1.0, 10.0, 10.0), author="bench")
            dt = time.perf_counter() - t0
            print(f"set_box          {args.edits / dt:8.0f} edits/s   ({args.edits} committed edits in {dt:.2f} s)")

            t0 = time.perf_counter()
            for b in range(args.batches):
                s.apply_batch("bench", {f: Label(BoxXYWH(b, f, 10.0, 10.0)) for f in range(100 * b % n_frames,
                              100 * b % n_frames + 100)}, description="bench batch")
            dt = time.perf_counter() - t0
            print(f"apply_batch(100) {args.batches / dt:8.0f} edits/s = {100 * args.batches / dt:.0f} frames/s")

            run = s.start_run("bench", "identity", {}, start_frame=0, init_box=(1, 1, 10, 10))
            t0 = time.perf_counter()
            for start in range(0, args.run_frames, 100):
                s.append_frames(run.id, [FrameRecord(i, BoxXYWH(i, 1, 10, 10), 0.5, 1.0,
                                                     _Detail("track", np.arange(8, dtype=np.float64), 0.5))
                                         for i in range(start, min(start + 100, args.run_frames))])
            dt = time.perf_counter() - t0
            print(f"append_frames    {args.run_frames / dt:8.0f} records/s (batches of 100)")
            t0 = time.perf_counter()
            s.finish_run(run.id)
            print(f"finish_run       {time.perf_counter() - t0:8.3f} s to score {args.run_frames} frames")

            t0 = time.perf_counter()
            n = len(s.annotations("bench"))
            print(f"annotations()    {time.perf_counter() - t0:8.4f} s for {n} labelled frames")
        size = (tmp / "ctrack.db").stat().st_size
        t0 = time.perf_counter()
        Store(tmp).close()
        print(f"open+quick_check {time.perf_counter() - t0:8.3f} s for a {size / 1e6:.1f} MB database")
        status = _concurrent(tmp, args.writers, args.threads, args.seconds, n_frames) if args.writers > 0 else 0
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return status


if __name__ == "__main__":
    raise SystemExit(main())
