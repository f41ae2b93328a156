"""Waiting in tests without betting on the machine's speed.

Three kinds of wait, never mixed up:

- for something that must happen (a reply, a file, a process's exit): wait for the event
  itself, bounded only by :data:`HANG_S`, a safety net against a hang that no machine, however
  slow or loaded, comes near;
- for a reply that must come, through a driver or a raw port: :data:`REPLY_S`, generous for
  the same reason (a reply that comes returns at once, whatever the timeout);
- to conclude that something does *not* happen (a dropped reply): :data:`NO_REPLY_S`. A slow
  machine can only make such a wait longer than needed, never turn an absent reply into one.
"""

from __future__ import annotations

import time
from typing import Callable

#: Bound on waiting for an event that must happen; a safety net, never a measurement.
HANG_S = 120.0

#: Timeout for a reply that must come (drivers' and raw ports' reads against emulators).
REPLY_S = 10.0

#: How long to listen for a reply that must not come.
NO_REPLY_S = 0.2

#: Pause between two looks at a condition while polling for it.
POLL_S = 0.005


def wait_until(condition: Callable[[], object], what: str, *, hang_s: float = HANG_S, poll_s: float = POLL_S):
    """Poll ``condition`` until it returns something true, and return that.

    ``hang_s`` only guards against a hang: reaching it fails the test naming ``what``.
    """
    guard = time.monotonic() + hang_s
    while True:
        got = condition()
        if got:
            return got
        if time.monotonic() > guard:
            raise AssertionError(f"gave up after {hang_s:g} s waiting for {what}")
        time.sleep(poll_s)
