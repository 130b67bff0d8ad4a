"""Shared test fixtures: where the shared real data lives, and what a test that needs it does without it.

Real recordings (OTB, UvA, PTB annotations) are not in the repository: CI lays ``shared/`` beside the
clone, ``CTRACK_SHARED`` points elsewhere. A test that reads them is marked ``@pytest.mark.shared_data``
(or takes the ``shared_data`` fixture). Without the data such a test is skipped, all of them under one
line of ``-ra``'s summary naming ``CTRACK_SHARED``; with ``CTRACK_REQUIRE_SHARED=1`` (``.ci/run`` sets
it) it fails instead, so CI cannot pass by silently skipping them.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# CI lays shared/ beside the clone; CTRACK_SHARED overrides for other layouts.
SHARED = Path(os.environ.get("CTRACK_SHARED", REPO.parent / "shared"))
SHARED_DATA = SHARED / "data"
OTB_DIR = SHARED_DATA / "sequences"
OTB_NAMES = ("Coke", "Couple", "Suv", "Deer", "Crossing", "Football1")
PTB_ANNOTATIONS = SHARED_DATA / "ptb_annotations_only"
UVA_RGBD = SHARED_DATA / "rgbd" / "uva_cv2_person_turntable"
REQUIRE_SHARED_ENV = "CTRACK_REQUIRE_SHARED"


_DECODE_CACHE_ENV = "CTRACK_DECODE_CACHE"
_own_decode_cache: Path | None = None


def pytest_configure(config: pytest.Config) -> None:
    """The readers keep decoded images on disk (sessions/readers/_decoded.py, default under ~/.cache): a test
    run gets a folder of its own, removed at its end, so it neither fills the user's cache nor reads what an
    earlier run left there. Set here, before any test, so the servers and Dask workers tests start see it too.
    A ``CTRACK_DECODE_CACHE`` already set is left as it is."""
    global _own_decode_cache
    if _DECODE_CACHE_ENV not in os.environ:
        _own_decode_cache = Path(tempfile.mkdtemp(prefix="ctrack-test-decoded-"))
        os.environ[_DECODE_CACHE_ENV] = str(_own_decode_cache)


def pytest_unconfigure(config: pytest.Config) -> None:
    if _own_decode_cache is not None:
        shutil.rmtree(_own_decode_cache, ignore_errors=True)
        os.environ.pop(_DECODE_CACHE_ENV, None)


def shared_missing_reason() -> str | None:
    """Why the shared data cannot be used, or None when it is there."""
    if SHARED_DATA.is_dir():
        return None
    return f"real-data test: no shared data at {SHARED_DATA} (set CTRACK_SHARED to the folder holding data/)"


def _require_shared() -> None:
    reason = shared_missing_reason()
    if reason is None:
        return
    if os.environ.get(REQUIRE_SHARED_ENV) == "1":
        pytest.fail(f"{reason}; {REQUIRE_SHARED_ENV}=1 makes this a failure", pytrace=False)
    pytest.skip(reason)  # raised here, so -ra folds every such skip into one line


def pytest_runtest_setup(item: pytest.Item) -> None:
    if item.get_closest_marker("shared_data") is not None:
        _require_shared()


@pytest.fixture(scope="session")
def shared_data() -> Path:
    _require_shared()
    return SHARED_DATA
