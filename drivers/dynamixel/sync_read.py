"""Sync Reads of a bus's servos that fall back on plain Reads for the servos whose reply was lost.

A Sync Read is sent once, as each servo's first attempt (:meth:`~.link.SdkLink.sync_read_answers`);
a servo whose reply is missing or garbled is then asked alone, with plain Reads, for the retry
policy's remaining attempts (:meth:`~.link.SdkLink.read_alone`). One bad reply among four
servos so costs one plain Read, not the whole Sync Read again. Only a servo that answers
neither way counts as failed, and the error names it. Every Sync Read of
:class:`~drivers.dynamixel.bus.DynamixelBus` (start positions, goals read back, arrival polls,
positions, stop, streamed samples) goes through here.
"""

from __future__ import annotations

from ..clock import Clock
from ..errors import DeviceError, DeviceTimeoutError, ProtocolError
from .link import SdkLink, StatusRefused
from .servo import Servo

#: {id: (bytes, status ERR byte)} of the servos that answered.
Replies = dict[int, tuple[bytes, int]]


def read_each(link: SdkLink, clock: Clock, address: int, length: int, servos: list[Servo], timeout_s: float = 1.0,
              windows: dict[int, tuple[float, float]] | None = None,
              ) -> tuple[Replies, list[tuple[Servo, DeviceError]]]:
    """One Sync Read, then plain Reads of the servos whose reply was missing or garbled:
    ``({id: (bytes, ERR byte)}, [(servo, error) for those that answered neither way])``.

    Each such servo gets the retry policy's remaining attempts as plain Reads
    (:meth:`~.link.SdkLink.read_alone`; a refusal ends them). Nothing is raised for a servo
    (I/O errors of the port aside), so that the caller knows every servo that answered.
    ``windows``, when given, receives per id that answered the bus clock before the request
    and after the reply that answered it.
    """
    t0 = clock.now()
    replies, missing = link.sync_read_answers(address, length, [s.id for s in servos])
    if windows is not None:
        t1 = clock.now()
        windows.update({i: (t0, t1) for i in replies})
    failed: list[tuple[Servo, DeviceError]] = []
    for s in servos:
        if s.id not in missing:
            continue
        try:
            t0 = clock.now()
            replies[s.id] = link.read_alone(s.id, address, length, timeout_s)
            if windows is not None:
                windows[s.id] = (t0, clock.now())
        except (DeviceTimeoutError, ProtocolError) as exc:
            failed.append((s, exc))
    return replies, failed


def unanswered(link: SdkLink, address: int, length: int, servos: list[Servo],
               failed: list[tuple[Servo, DeviceError]]) -> DeviceError:
    """The error for servos that answered neither a Sync Read nor plain Reads; names them."""
    what = f"sync read {length} byte(s) at {address} from ids {[s.id for s in servos]}: no valid reply, nor alone:"
    details = [(s, str(exc)[len(exc.device) + 2:]) for s, exc in failed]
    if len(failed) == 1:
        (s, detail), = details
        device = link.device(s.id)
        message = f"{what} {detail}"
    else:
        device = (f"axes {', '.join(s.name for s, _ in failed)} (ids {', '.join(str(s.id) for s, _ in failed)} "
                  f"on {link.port_name})")
        message = f"{what} " + "; ".join(f"{s.name}: {detail}" for s, detail in details)
    kind = type(failed[0][1])
    return (ProtocolError if kind is StatusRefused else kind)(device, message)


def sync_read(link: SdkLink, clock: Clock, address: int, length: int, servos: list[Servo], timeout_s: float = 1.0,
              windows: dict[int, tuple[float, float]] | None = None) -> Replies:
    """:func:`read_each`, raising for the servos that answered neither way."""
    replies, failed = read_each(link, clock, address, length, servos, timeout_s, windows)
    if failed:
        raise unanswered(link, address, length, servos, failed)
    return replies
