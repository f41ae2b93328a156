"""What every instrument on a :class:`~drivers.serial_line.SerialLine` shares.

The meters (:mod:`drivers.keithley6485`, :mod:`drivers.newport1830c`) and the serial
shutter (:mod:`drivers.light`) each hold one line-oriented port. :class:`LineInstrument`
keeps their common part in one place:

- the identity: ``name``, ``port`` and the ``device`` label every error names,
  ``"KIND NAME (PORT)"``; the line's ``baudrate`` (for the wire time of what is sent);
- the default timeout ``timeout_s`` (validated) and the :class:`~drivers.clock.Clock`;
- one lock around every exchange, and the :class:`~drivers.serial_line.SerialLine`;
- replies checked for their form: :meth:`~LineInstrument._query_reply` and
  :meth:`~LineInstrument._unexpected_reply` (``"reply to 'CMD' is 'R', expected E"``); a
  buffered run's reading count checked before anything is sent
  (:meth:`~LineInstrument._buffered_count`);
- timeouts: :meth:`~LineInstrument._timeout` (a call's own or the default, validated),
  :meth:`~LineInstrument._deadline` and :meth:`~LineInstrument._left` (wall-clock seconds,
  as the line measures them);
- closing: :meth:`~LineInstrument.close` makes the instrument safe
  (:meth:`~LineInstrument._make_safe`, each instrument's own), then closes the port even if
  that failed, and raises the failure so the caller knows; leaving a ``with`` block closes
  through :class:`~drivers.errors.ClosesSafely` (the original error wins);
  :meth:`~LineInstrument.release` closes the port and leaves the instrument as it is.
"""

from __future__ import annotations

import operator
import threading
import time
from typing import Callable, SupportsIndex

from .clock import SYSTEM_CLOCK, Clock
from .errors import ClosesSafely, LimitError, ProtocolError, check_timeout
from .serial_line import SerialLine

#: The smallest time left that :meth:`LineInstrument._left` hands on: an exhausted budget
#: still gives the line a valid timeout, so it ends in a clean DeviceTimeoutError.
MIN_LEFT_S = 1e-3


class LineInstrument(ClosesSafely):
    """An instrument speaking ASCII lines on one serial port.

    Subclasses set :attr:`kind` (the first word of :attr:`device`), check their own
    settings before calling ``super().__init__`` (which opens the port, so a bad setting
    opens nothing), and override :meth:`_make_safe` when closing must leave the hardware in a
    safe state. Their constructors take ``port, baudrate, timeout_s, terminator, clock`` in
    that order, then keyword-only ``name`` and their own settings; the parameters below are
    documented here once.

    Parameters
    ----------
    port : str
        Device path or pyserial URL.
    name : str
        The instrument's name in the rig.
    baudrate : int
        Bit/s, as set on the instrument.
    timeout_s : float
        Default wall-clock timeout of a command.
    terminator : str
        Appended to every command.
    read_terminator : str
        Ends a reply line (a CR before it is dropped as well).
    clock : Clock
        Time source for readings and waits (share a VirtualClock with an emulator).

    Raises
    ------
    ValueError
        ``timeout_s`` is not a finite number > 0.
    NotConnectedError
        If the port cannot be opened. Nothing is sent on construction.
    """

    kind: str = "instrument"

    def __init__(
        self,
        port: str,
        *,
        name: str,
        baudrate: int = 9600,
        timeout_s: float = 1.0,
        terminator: str = "\n",
        read_terminator: str = "\n",
        clock: Clock = SYSTEM_CLOCK,
    ) -> None:
        self.name = name
        self.port = port
        self.baudrate = int(baudrate)
        self.device = self.label(name, port)
        self.timeout_s = check_timeout(self.device, timeout_s)
        self.clock = clock
        self._lock = threading.RLock()
        self._line = SerialLine(port, device=self.device, baudrate=baudrate, terminator=terminator,
                                read_terminator=read_terminator)

    @classmethod
    def label(cls, name: str, port: str) -> str:
        """The ``device`` label of an instrument ``name`` on ``port``, e.g. ``"keithley6485 pd (/dev/ttyUSB0)"``."""
        return f"{cls.kind} {name} ({port})"

    # -- replies --------------------------------------------------------------------------------
    def _unexpected_reply(self, command: str, reply: str, expected: str) -> ProtocolError:
        """The error for a reply to ``command`` not of the form ``expected`` (e.g. ``"an integer"``)."""
        return ProtocolError(self.device, f"reply to {command!r} is {reply!r}, expected {expected}")

    def _query_reply(self, command: str, timeout_s: float, accepts: Callable[[str], bool], expected: str) -> str:
        """Send ``command``, return its reply line stripped if ``accepts`` it, else raise
        :meth:`_unexpected_reply`'s ProtocolError."""
        reply = self._line.query(command, timeout_s).strip()
        if not accepts(reply):
            raise self._unexpected_reply(command, reply, expected)
        return reply

    def _buffered_count(self, count: object, most: int) -> int:
        """``count`` readings of a buffered run as an int, checked before anything is sent:
        ValueError unless an integer (a bool is not one), LimitError outside 1 ... ``most``."""
        if isinstance(count, bool) or not isinstance(count, SupportsIndex):
            raise ValueError(f"{self.device}: buffered reading count {count!r} must be an integer 1 ... {most}")
        n = operator.index(count)
        if not 1 <= n <= most:
            raise LimitError(self.device, "buffered reading count", n, 1, most)
        return n

    # -- timeouts (wall-clock, as the line measures them) ------------------------------------
    def _timeout(self, timeout_s: float | None) -> float:
        """``timeout_s``, or the default :attr:`timeout_s` when None; validated."""
        return check_timeout(self.device, self.timeout_s if timeout_s is None else timeout_s)

    def _deadline(self, timeout_s: float | None) -> float:
        """The :func:`time.monotonic` instant that :meth:`_timeout` of ``timeout_s`` ends at."""
        return time.monotonic() + self._timeout(timeout_s)

    @staticmethod
    def _left(deadline: float) -> float:
        """Seconds left before ``deadline``, at least :data:`MIN_LEFT_S`."""
        return max(deadline - time.monotonic(), MIN_LEFT_S)

    # -- life cycle -----------------------------------------------------------------------------
    def _make_safe(self) -> None:
        """Leave the hardware safe before the port closes; nothing by default (a passive instrument)."""

    def close(self) -> None:
        """Make the instrument safe (:meth:`_make_safe`), then close the port; idempotent.

        If making it safe fails, the port is closed anyway and the error is raised, so the
        caller knows the instrument may not be safe. A closed instrument sends nothing.
        """
        with self._lock:
            if not self._line.is_open:
                return
            try:
                self._make_safe()
            finally:
                self._line.close()

    def release(self) -> None:
        """Close the port and leave the instrument as it is (no :meth:`_make_safe`): for a
        process that only looked at it, or whose bench failed to open elsewhere and so must
        change nothing here. Idempotent."""
        with self._lock:
            self._line.close()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.port!r}, name={self.name!r})"
