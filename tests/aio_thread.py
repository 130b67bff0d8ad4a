"""Run a client coroutine to the end on a thread of its own, whatever runs on the test's thread.

A session-scoped Playwright sync browser (tests/e2e) keeps an event loop running on the main thread,
where ``asyncio.run()`` is refused; a test must not depend on whether the e2e tests ran before it.
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable, Coroutine
from typing import Any, TypeVar

T = TypeVar("T")


def run_in_thread(make: Callable[[], Coroutine[Any, Any, T]], timeout_s: float = 120.0) -> T:
    """``asyncio.run(make())`` on a new thread; its result, or its exception re-raised here."""
    result: list[T] = []
    errors: list[BaseException] = []

    def target() -> None:
        try:
            result.append(asyncio.run(make()))
        except BaseException as err:  # noqa: BLE001 - re-raised on the test's thread
            errors.append(err)

    thread = threading.Thread(target=target, name="asyncio client", daemon=True)
    thread.start()
    thread.join(timeout_s)
    if errors:
        raise errors[0]
    if thread.is_alive():
        raise TimeoutError(f"the asyncio client did not finish in {timeout_s:g} s")
    return result[0]
