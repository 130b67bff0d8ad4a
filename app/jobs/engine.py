"""Running many jobs on Dask distributed: a local cluster of worker processes, or an existing cluster.

``--workers N`` starts a ``LocalCluster`` of N single-threaded worker processes (default: one per
core); ``--scheduler tcp://HOST:PORT`` uses a cluster started with ``dask scheduler`` and
``dask worker`` instead. The same command line works on both. Workers import ctrack and read the
sequences from their paths, so every worker machine needs ctrack installed and the sequences on the
same (shared) path.

What the engine promises:

* on an interactive terminal (or with ``--verbose``): a progress bar over finished jobs, the Dask
  dashboard link on start and the jobs' total time at the end; in pipes and logs a run that goes well
  prints nothing of its own, and a failed one only what went wrong;
* a job that fails on bad input (a :class:`~sessions.errors.DatasetError`: a damaged frame, a
  malformed file) ends the run with that one line (raised, so the CLI exits non-zero with it): every
  other job on that input would fail the same way, and the input must be fixed first;
* a job whose worker died (killed, out of memory, machine lost) is submitted once more; a second
  loss, or a job that raises anything else, is reported as a :class:`Failure` with a one-line reason, and the other
  jobs go on — every finished record has already been handed to the caller (``stream``), which is
  how ``sweep`` and ``tune`` store each one as it arrives, so nothing finished is lost;
* an unreachable scheduler is one clear line (:class:`EngineError`), never a traceback;
* Ctrl+C cancels the outstanding jobs and shuts a local cluster down before ``KeyboardInterrupt``
  propagates.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import dataclasses
import logging
import os
import signal
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

from app.jobs.placement import Placement
from app.jobs.work import Job, run_job
from sessions.errors import DatasetError
from sessions.records import RunRecord

# A job is submitted at most this many times when its worker dies under it (the issue: retried once).
SUBMISSIONS_PER_JOB = 2


class EngineError(ValueError):
    """The cluster cannot be used (scheduler unreachable, no worker joined, scheduler lost). A ValueError
    because, like bad input, the user fixes it: the CLI prints it as one line."""


@dataclass(frozen=True)
class Failure:
    job: Job
    reason: str

    def describe(self) -> str:
        return f"{self.job.describe()}: {self.reason}"


@dataclass(frozen=True)
class Done:
    """A finished job: its record, or the failure that ended it (exactly one of them is set)."""

    job: Job
    tag: Any
    record: RunRecord | None
    failure: Failure | None


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The engine's options, the same on every command that runs jobs."""
    g = p.add_argument_group("parallel jobs (Dask)")
    where = g.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, metavar="N",
                       help="local Dask worker processes (default: one per core, %d here)" % (os.cpu_count() or 1))
    where.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                       help="use a running Dask cluster (`dask scheduler` + `dask worker`) instead; the workers "
                       "read the sequences from the same paths")
    g.add_argument("--dashboard", default=":0", metavar="[HOST]:PORT",
                   help="where a local cluster serves the Dask dashboard (default: a free port)")
    g.add_argument("--connect-timeout", type=float, default=10.0, metavar="S",
                   help="seconds to wait for the scheduler (and, on a cluster, for a first worker)")
    g.add_argument("--verbose", action="store_true", default=None,
                   help="say where the jobs run (with the dashboard link) and how long they took also when "
                   "stderr is not a terminal (on a terminal it is always said)")


class Engine:
    """A Dask client (and, without ``scheduler``, the local cluster it owns). Use as a context manager."""

    def __init__(self, *, workers: int | None = None, scheduler: str | None = None, dashboard: str = ":0",
                 connect_timeout: float = 10.0, verbose: bool | None = None, label: str = "ctrack") -> None:
        """``verbose``: print the cluster and timing lines (None: only if stderr is a terminal). Warnings (a
        retried job, a wait for workers) are printed either way."""
        if workers is not None and workers < 1:
            raise ValueError(f"--workers: expected >= 1, got {workers}")
        self.requested_workers = workers
        self.scheduler = scheduler
        self.dashboard = dashboard
        self.connect_timeout = connect_timeout
        self.verbose = sys.stderr.isatty() if verbose is None else verbose
        self.label = label
        self.client: Any = None
        self.cluster: Any = None
        self._futures: dict[Any, tuple[Job, Any, int, str | None]] = {}  # job, tag, attempt, placed on
        self._queued: list[tuple[Job, Any, int]] = []  # submitted, not yet handed to Dask
        self._placement = Placement()
        self._pending: Any = None
        self.command = ""  # the command line the records are stamped with (from_args: the CLI's)

    @classmethod
    def from_args(cls, args: argparse.Namespace, **kw: Any) -> Engine:
        eng = cls(workers=args.workers, scheduler=args.scheduler, dashboard=args.dashboard,
                  connect_timeout=args.connect_timeout, verbose=getattr(args, "verbose", None), **kw)
        eng.command = getattr(args, "command_line", "")
        return eng

    # ---- lifecycle -----------------------------------------------------------------------------

    def __enter__(self) -> Engine:
        import dask
        from distributed import Client, LocalCluster

        for name in ("distributed", "bokeh", "tornado"):
            logging.getLogger(name).setLevel(logging.ERROR)
        if self.scheduler is None:
            n = self.requested_workers or os.cpu_count() or 1
            # The scheduler runs in this process: let it give up on a job at its first dead worker, so
            # the one retry is ours (SUBMISSIONS_PER_JOB) and says so.
            try:
                with dask.config.set({"distributed.scheduler.allowed-failures": 0,
                                      "distributed.worker.multiprocessing-method": "forkserver"}):
                    _preload_forkserver()
                    self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                                dashboard_address=self.dashboard, silence_logs=logging.CRITICAL,
                                                env=_ctrack_environment())
            except (OSError, RuntimeError, TimeoutError) as err:
                raise EngineError(f"cannot start a local Dask cluster of {n} workers ({_one_line(err)})") from None
            self.client = Client(self.cluster, set_as_default=False)
            wait_s = max(self.connect_timeout, 60.0)
            try:  # every worker registered, and the client's copy of the worker list says so: the first batch
                self.client.wait_for_workers(n, timeout=wait_s)  # is placed over all of them
            except (OSError, TimeoutError):
                joined = len(self.client.scheduler_info().get("workers", {}))
                self.close()
                raise EngineError(f"only {joined} of {n} local Dask workers started within {wait_s:g} s") from None
            where = f"a local cluster of {n} worker process{'es' if n != 1 else ''}"
        else:
            try:
                self.client = Client(self.scheduler, timeout=self.connect_timeout, set_as_default=False)
            except (OSError, TimeoutError) as err:
                raise EngineError(f"cannot reach the Dask scheduler at {self.scheduler} within "
                                  f"{self.connect_timeout:g} s ({_one_line(err)}); is `dask scheduler` running "
                                  "there?") from None
            n = self._wait_for_workers()
            where = f"the Dask cluster at {self.scheduler} ({n} worker{'s' if n != 1 else ''} now)"
        self._say(f"{self.label}: running on {where}; dashboard {self.client.dashboard_link}", chatter=True)
        return self

    def _wait_for_workers(self) -> int:
        n = len(self.client.scheduler_info().get("workers", {}))
        if n == 0:
            self._say(f"{self.label}: the scheduler has no worker yet; waiting up to {self.connect_timeout:g} s")
            try:
                self.client.wait_for_workers(1, timeout=self.connect_timeout)
            except (OSError, TimeoutError):
                self.close()
                raise EngineError(f"no Dask worker joined the scheduler at {self.scheduler} within "
                                  f"{self.connect_timeout:g} s (start one with `dask worker {self.scheduler}`)") from None
            n = len(self.client.scheduler_info().get("workers", {}))
        return n

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self.client is not None and self._futures:
            try:
                self.client.cancel(list(self._futures), force=True)
            except Exception:  # noqa: BLE001 - closing after a lost scheduler must not mask the real error
                pass
        self._futures.clear()
        self._queued.clear()
        for thing in (self.client, self.cluster):
            if thing is not None:
                try:
                    thing.close(timeout=10) if thing is self.client else thing.close()
                except Exception:  # noqa: BLE001 - as above: shutting down is best effort
                    pass
        self.client = self.cluster = None

    @property
    def n_workers(self) -> int:
        return max(1, len(self.client.scheduler_info().get("workers", {})))

    def _say(self, text: str, *, chatter: bool = False) -> None:
        """Print a line on stderr; ``chatter`` (where and how long) only when verbose."""
        if self.verbose or not chatter:
            print(text, file=sys.stderr, flush=True)

    # ---- jobs ----------------------------------------------------------------------------------

    def submit(self, job: Job, tag: Any = None, *, attempt: int = 1) -> None:
        """Queue ``job``; its :class:`Done` comes out of the running :meth:`stream` (``tag`` with it).

        Jobs are handed to Dask when the stream next looks at it, all queued ones at once, so that a
        batch is placed together: each sequence on the workers that decoded it (:mod:`app.jobs.placement`)."""
        self._queued.append((job, tag, attempt))

    def _send_queued(self) -> None:
        from distributed import as_completed

        if not self._queued:
            return
        batch, self._queued = self._queued, []
        workers = {addr: int(w.get("nthreads", 1) or 1)
                   for addr, w in self.client.scheduler_info().get("workers", {}).items()}
        where = self._placement.place([job.sequence.decoded_key for job, _, _ in batch], workers,
                                      [_cost(job) for job, _, _ in batch]) if workers else [None] * len(batch)
        for (job, tag, attempt), worker in zip(batch, where):
            future = self.client.submit(run_job, job, key=f"ctrack-job-{uuid.uuid4().hex}", pure=False, retries=0,
                                        workers=None if worker is None else [worker], allow_other_workers=True)
            self._futures[future] = (job, tag, attempt, worker)
            if self._pending is None:
                self._pending = as_completed([future], loop=self.client.loop)
            else:
                self._pending.add(future)

    @property
    def outstanding(self) -> int:
        return len(self._futures) + len(self._queued)

    def stream(self, jobs: Iterable[Job] = (), tag: Any = None, *, desc: str = "jobs") -> Iterator[Done]:
        """Submit ``jobs`` and yield each :class:`Done` as it finishes; jobs :meth:`submit`-ted while
        iterating are waited for too. On Ctrl+C the outstanding jobs are cancelled.

        Ctrl+C is held back while the stream runs (a KeyboardInterrupt inside one of Dask's synchronous
        client calls makes distributed print a traceback of its own) and raised between jobs."""
        for job in jobs:
            self.submit(job, tag)
        bar = _Bar(total=self.outstanding, desc=desc, shown=self.verbose and sys.stderr.isatty())
        t0, work_s = time.perf_counter(), 0.0
        ready: collections.deque[Any] = collections.deque()
        try:
            with _ctrl_c_deferred() as pressed:
                while self._futures or self._queued:
                    while not ready:
                        self._send_queued()
                        ready.extend(self._pending.next_batch(block=False))
                        if pressed():
                            raise KeyboardInterrupt
                        if not ready:
                            time.sleep(0.01)
                    future = ready.popleft()
                    job, tag_of, attempt, worker = self._futures.pop(future)
                    if worker is not None:
                        self._placement.finished(worker, _cost(job))
                    done = self._collect(future, job, tag_of, attempt)
                    if done is None:  # resubmitted after a lost worker
                        continue
                    bar.update(self.outstanding)
                    work_s += done.record.job_s if done.record is not None else 0.0
                    if done.record is not None and self.command:
                        done = dataclasses.replace(done, record=dataclasses.replace(done.record, command=self.command))
                    yield done
            if bar.finished:
                self._say(f"{self.label}: {bar.finished} jobs finished in {time.perf_counter() - t0:.2f} s on "
                          f"{self.n_workers} worker{'s' if self.n_workers != 1 else ''} ({work_s:.2f} s of job time)",
                          chatter=True)
        except KeyboardInterrupt:
            with _ctrl_c_deferred():  # a second Ctrl+C while cancelling must not land inside Dask either
                self.client.cancel(list(self._futures), force=True)
            self._futures.clear()
            self._queued.clear()
            raise
        finally:
            self._pending = None
            bar.close()

    def _collect(self, future: Any, job: Job, tag: Any, attempt: int) -> Done | None:
        from distributed import CancelledError
        from distributed.scheduler import KilledWorker

        status = future.status
        if status == "finished":
            return Done(job, tag, future.result(), None)
        if status == "cancelled":
            # Cancelled without our asking: the scheduler went away.
            raise EngineError(f"lost the Dask scheduler{' at ' + self.scheduler if self.scheduler else ''} "
                              "while jobs were running")
        try:
            err = future.exception()
        except CancelledError:
            raise EngineError("lost the Dask scheduler while jobs were running") from None
        if isinstance(err, KilledWorker):
            if attempt < SUBMISSIONS_PER_JOB:
                self._say(f"{self.label}: a worker died running {job.describe()}; submitting it once more")
                self.submit(job, tag, attempt=attempt + 1)
                return None
            return Done(job, tag, None, Failure(job, f"its worker died {attempt} times (last: {_one_line(err)})"))
        if isinstance(err, DatasetError):
            raise err  # bad input: the one line that names file and frame ends the run (see the module's doc)
        return Done(job, tag, None, Failure(job, _one_line(err)))


def _preload_forkserver() -> None:
    """Local workers are forked from one server process that has imported Dask and ctrack's job code once
    (:mod:`app.jobs.preload`) instead of each importing them anew (spawn): a cluster starts in about a
    second, not one import per worker, and a process that starts several clusters (a notebook, the tests)
    pays for the imports once.

    Only the first call in a process counts (the server then runs until the process ends). A worker the
    nanny restarts after a death is spawned as usual."""
    from distributed.utils import get_mp_context

    ctx = get_mp_context()  # under "forkserver": distributed sets its own (longer) preload list first
    ctx.set_forkserver_preload(["distributed", "app.jobs.preload"])


def _cost(job: Job) -> float:
    """A job's work for the placement: its sequence's frames (1 when the reference does not say)."""
    return float(job.sequence.length or 1)


def _ctrack_environment() -> dict[str, str]:
    """ctrack's settings as this process has them now (e.g. ``CTRACK_FRAME_CACHE_MB``): a forked worker
    would otherwise see them as they were when the fork server started."""
    return {k: v for k, v in os.environ.items() if k.startswith("CTRACK_")}


@contextlib.contextmanager
def _ctrl_c_deferred() -> Iterator[Callable[[], bool]]:
    """While inside, SIGINT only records that Ctrl+C was pressed (yields the question "was it?");
    a second Ctrl+C raises at once. Outside the main thread, signals are not ours to handle: no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield lambda: False
        return
    pressed = []

    def handler(signum: int, frame: Any) -> None:
        if pressed:
            raise KeyboardInterrupt
        pressed.append(signum)

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield lambda: bool(pressed)
    finally:
        signal.signal(signal.SIGINT, previous)
    if pressed:
        raise KeyboardInterrupt


class _Bar:
    """tqdm over finished jobs on an interactive terminal; nothing in pipes and CI logs."""

    def __init__(self, total: int, desc: str, shown: bool) -> None:
        self.finished = 0
        self._tqdm = None
        if shown:
            from tqdm import tqdm

            self._tqdm = tqdm(total=total, desc=desc, file=sys.stderr, leave=False, unit="job")

    def update(self, outstanding: int) -> None:
        self.finished += 1
        if self._tqdm is not None:
            self._tqdm.total = self.finished + outstanding
            self._tqdm.update(1)

    def close(self) -> None:
        if self._tqdm is not None:
            self._tqdm.close()


def _one_line(err: BaseException) -> str:
    """The first line of an error: the message alone for the user-facing kinds, else with its type."""
    lines = str(err).strip().splitlines()
    msg = lines[0] if lines else ""
    return msg if isinstance(err, ValueError) and msg else f"{type(err).__name__}: {msg}".rstrip(": ")
