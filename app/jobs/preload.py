"""Imported once by the fork server that local Dask workers are forked from (see engine._preload_forkserver):
what a worker's first job would otherwise import for itself — the readers, the store's version stamp, the
built-in trackers (and with them cv2, numba, scipy) — so each forked worker starts with them loaded. Each
built-in tracker also runs once on two small frames here: CT's kernels (numba's JIT where no ahead-of-time module
was built) and first-run allocations are then paid once for all workers, not on every worker's first job."""

from __future__ import annotations

import signal

import sessions.readers  # noqa: F401 - open_sequence_arg's formats, imported on first open
import sessions.store  # noqa: F401 - run_job's software_version()
from app.jobs.work import prepare_worker
from app.live.run import warm_up
from tracker import registry

prepare_worker()  # one OpenCV thread before any cv2 call: a thread pool started here would hang forked workers
for _name in registry.names():  # imports every built-in tracker module, then runs it once
    warm_up(_name, registry.get(_name).default_params(), seed=0)

# Ctrl+C in a terminal signals the whole foreground group: the ctrack process cancels the jobs and closes
# the cluster, which ends the workers; a worker that took the SIGINT itself printed a KeyboardInterrupt
# traceback. The fork server keeps the dispositions it was started with for every worker it forks.
signal.signal(signal.SIGINT, signal.SIG_IGN)
