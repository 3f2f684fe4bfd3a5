"""Waiting for a subscriber's queues to drain after a run: DDS has no completion event, so watch a count."""

from __future__ import annotations

import time
from collections.abc import Callable


def wait_until_quiet(count: Callable[[], int], quiet: float = 1.0, timeout: float = 10.0) -> None:
    """Return once ``count()`` (messages received so far) has not changed for ``quiet`` s, or after
    ``timeout`` s."""
    end = time.monotonic() + timeout
    last, since = -1, time.monotonic()
    while time.monotonic() < end:
        now_count = count()
        if now_count != last:
            last, since = now_count, time.monotonic()
        elif time.monotonic() - since > quiet:
            return
        time.sleep(0.05)  # polling a counter: there is no arrival event to wait on
