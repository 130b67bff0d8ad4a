"""Imported once by the fork server that local Dask workers are forked from (see engine._preload_forkserver):
what a worker's first job would otherwise import for itself — the readers, the store's version stamp, the
built-in trackers (and with them cv2, numba, scipy) — so each forked worker starts with them loaded."""

from __future__ import annotations

import app.jobs.work  # noqa: F401 - the job function itself
import sessions.readers  # noqa: F401 - open_sequence_arg's formats, imported on first open
import sessions.store  # noqa: F401 - run_job's software_version()
from tracker import registry

registry.names()  # imports every built-in tracker module
