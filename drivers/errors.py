"""The drivers' error hierarchy.

Every failure of a device raises a :class:`DeviceError` (never returns False). Messages name
the device, the value and the limit or expectation, so the CLI can print them as one line.
"""

from __future__ import annotations

import logging
import math
from types import TracebackType
from typing import Self


class DeviceError(Exception):
    """Root of every hardware error. ``device`` names the device (e.g. ``"axis light_zenith"``)."""

    def __init__(self, device: str, message: str) -> None:
        self.device = device
        super().__init__(f"{device}: {message}")


class LimitError(DeviceError, ValueError):
    """A requested value lies outside the device's (soft) limits; nothing was sent."""

    def __init__(self, device: str, quantity: str, value: float, low: float, high: float, unit: str = "") -> None:
        self.quantity, self.value, self.low, self.high = quantity, value, low, high
        u = f" {unit}" if unit else ""
        super().__init__(device, f"{quantity} {value:g}{u} is outside the limits [{low:g}, {high:g}]{u}")


class DeviceTimeoutError(DeviceError, TimeoutError):
    """The device did not answer, or did not finish, within the timeout."""


class ProtocolError(DeviceError):
    """The device answered something the protocol does not allow (bad CRC, bad framing, bad reply)."""


class HardwareFault(DeviceError):
    """The device reports a fault of its own (e.g. a servo's latched overload)."""


class MotionStalled(HardwareFault):
    """An axis stopped short of its target and made no progress: it will not arrive by waiting
    (torque on, but not moving: blocked, or a goal it does not follow). Another attempt may help."""


class TorqueOff(MotionStalled):
    """An axis cannot move because its torque is off (switched off by another program or by
    hand, with no hardware error latched): retrying the move cannot help; opening the bus
    again switches the torque back on."""


class MoveAborted(DeviceError):
    """A move or a position stream was cut short because the axes were aborted (a second
    Ctrl-C): the axes were stopped where they were, and no further move is sent."""


class OverRangeError(DeviceError):
    """A meter reading is beyond its current range (e.g. the Keithley's ±9.9E37)."""


class NotConnectedError(DeviceError):
    """The port or device cannot be opened or found."""


def check_timeout(device: str, timeout_s: float) -> float:
    """Return ``timeout_s`` as a float, or raise :class:`ValueError` naming ``device``.

    Parameters
    ----------
    device : str
        The device label for the message.
    timeout_s : float
        A timeout in seconds; must be finite and > 0.
    """
    t = float(timeout_s)
    if not math.isfinite(t) or t <= 0:
        raise ValueError(f"{device}: timeout_s {timeout_s!r} must be a finite number of seconds > 0")
    return t


class ClosesSafely:
    """How every device leaves a ``with`` block: through its own ``close()``.

    ``close()`` is the device's own: it makes the hardware safe (zero check on, shutter
    closed, axes stopped and parked or released) and/or releases the port or capture, and it
    may be called more than once. Leaving the block calls it. If the block ended with an
    exception and closing fails with a :class:`DeviceError` too, the closing error is logged
    and the original exception propagates: the error that ended the work is the one to
    report. Subclasses define ``close()`` and ``device`` (the label errors name).
    """

    device: str

    def close(self) -> None:  # pragma: no cover - every device defines its own
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self.close()
            return
        try:
            self.close()
        except DeviceError:
            logging.getLogger(type(self).__module__).exception(
                "%s: could not leave the device safe while handling %r", self.device, exc)
