"""Bounded polling for tests that wait on another thread or process: the tests assert on the
state reached, never on how long it took."""

from __future__ import annotations

import time
from collections.abc import Callable


def wait_until(predicate: Callable[[], object], attempts: int = 500) -> bool:
    """True once ``predicate()`` is truthy, polled up to ``attempts`` times 10 ms apart."""
    for _ in range(attempts):
        if predicate():
            return True
        time.sleep(0.01)
    return bool(predicate())
