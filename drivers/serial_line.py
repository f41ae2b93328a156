"""A line-oriented serial transport: one command out, one reply line back.

The meters and the shutter speak ASCII lines over RS-232. :class:`SerialLine` keeps the
framing (terminators, decoding) apart from the instrument logic, after pyserial's split of
framing from I/O (what the instruments share above it is
:class:`~drivers.line_instrument.LineInstrument`), and turns every pyserial failure into one of the drivers' errors
(:mod:`drivers.errors`), naming the device and the port:

- the port cannot be opened (missing, busy, bad URL) → :class:`~drivers.errors.NotConnectedError`;
- no complete reply line within the timeout → :class:`~drivers.errors.DeviceTimeoutError`;
- a reply that is not ASCII → :class:`~drivers.errors.ProtocolError`;
- I/O on a lost or closed port → :class:`~drivers.errors.NotConnectedError`.

Ports are chosen by path (``/dev/ttyUSB0``, a pty slave ``/dev/pts/7``) or by pyserial URL
(``loop://``, ``spy:///dev/ttyUSB0?file=traffic.txt``, ``socket://host:port``): everything
goes through :func:`serial.serial_for_url`.

Timeouts here are real (wall-clock) seconds, measured with :func:`time.monotonic`, never the
injectable :class:`~drivers.clock.Clock`: a virtual clock does not advance while we wait for
bytes, so it cannot bound a wait on a wire.
"""

from __future__ import annotations

import logging
import sys
import threading
import time

import serial

from .errors import DeviceTimeoutError, NotConnectedError, ProtocolError, check_timeout
from .ownership import hold_port

log = logging.getLogger(__name__)

# pyserial's own read timeout. Reads return as soon as bytes arrive, so this only sets how
# often the wait loop looks at its deadline; 20 ms keeps timeouts accurate to ~20 ms
# without a busy loop.
_POLL_S = 0.02

# Longest reply line we accept. The longest legitimate replies (a Keithley *IDN?) are under
# 100 characters; a device that streams without terminators must not grow memory unbounded.
MAX_LINE_BYTES = 4096




class SerialLine:
    """One serial port carrying ASCII command lines and reply lines.

    Parameters
    ----------
    port : str
        Device path or pyserial URL (see :func:`serial.serial_for_url`).
    device : str
        Label used in every error message, e.g. ``"keithley6485 pd (/dev/ttyUSB0)"``.
    baudrate : int
        Baud rate in bit/s; 8 data bits, no parity, 1 stop bit, no handshake.
    terminator : str
        Appended to every command written (``"\\n"`` or ``"\\r\\n"`` ...).
    read_terminator : str
        Ends a reply line. A trailing ``"\\r"`` before it is stripped as well, so ``"\\n"``
        also reads CR LF replies.
    write_timeout_s : float
        Seconds a write may block (a wedged USB adapter) before
        :class:`~drivers.errors.DeviceTimeoutError`.
    exclusive : bool
        Lock the port (POSIX ``flock``) so that a second opener gets a clear "busy" error
        instead of silently interleaving traffic.

    Raises
    ------
    Busy
        Another process holds the port (:mod:`drivers.ownership`: its PID, command line and
        since when); nothing was opened or sent.
    NotConnectedError
        When the port cannot be opened; the message names the port and pyserial's reason.
    """

    def __init__(
        self,
        port: str,
        *,
        device: str,
        baudrate: int = 9600,
        terminator: str = "\n",
        read_terminator: str = "\n",
        write_timeout_s: float = 1.0,
        exclusive: bool = True,
    ) -> None:
        if not terminator or not read_terminator:
            raise ValueError(f"{device}: terminators must be non-empty (got {terminator!r}, {read_terminator!r})")
        self.port = port
        self.device = device
        self._term_out = terminator.encode("ascii")
        self._term_in = read_terminator.encode("ascii")
        self._pending = bytearray()
        self._lock = threading.RLock()
        self._ser = None
        self._hold = hold_port(port, device)  # before the port opens: a refusal sends nothing
        try:
            self._ser = serial.serial_for_url(
                port,
                baudrate=baudrate,
                bytesize=serial.EIGHTBITS,
                parity=serial.PARITY_NONE,
                stopbits=serial.STOPBITS_ONE,
                timeout=_POLL_S,
                write_timeout=write_timeout_s,
                xonxoff=False,
                rtscts=False,
                exclusive=exclusive,
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            self._hold.release()
            raise NotConnectedError(device, f"cannot open serial port {port!r}: {exc}") from exc
        log.debug("%s: opened %s at %d baud", device, port, baudrate)

    # -- state ------------------------------------------------------------------------
    @property
    def is_open(self) -> bool:
        return self._ser is not None and self._ser.is_open

    def require_open(self) -> serial.SerialBase:
        """The pyserial port; :class:`~drivers.errors.NotConnectedError` if closed."""
        if not self.is_open:
            raise NotConnectedError(self.device, f"serial port {self.port!r} is closed")
        return self._ser

    # -- I/O ----------------------------------------------------------------------------
    def clear_input(self) -> None:
        """Discard unread input, e.g. a late reply to a command that already timed out."""
        with self._lock:
            ser = self.require_open()
            self._pending.clear()
            try:
                ser.reset_input_buffer()
            except (serial.SerialException, OSError) as exc:
                raise NotConnectedError(self.device, f"I/O error on {self.port!r}: {exc}") from exc

    def write_line(self, command: str) -> None:
        """Send ``command`` followed by the terminator.

        Raises
        ------
        ValueError
            If ``command`` is not ASCII or already contains a line break.
        DeviceTimeoutError
            If the write blocks longer than ``write_timeout_s``.
        NotConnectedError
            If the port is closed or lost.
        """
        if "\n" in command or "\r" in command:
            raise ValueError(f"{self.device}: command {command!r} must not contain line breaks")
        try:
            data = command.encode("ascii") + self._term_out
        except UnicodeEncodeError as exc:
            raise ValueError(f"{self.device}: command {command!r} is not ASCII") from exc
        with self._lock:
            ser = self.require_open()
            try:
                ser.write(data)
                ser.flush()
            except serial.SerialTimeoutException as exc:
                raise DeviceTimeoutError(self.device, f"write of {command!r} to {self.port!r} timed out") from exc
            except (serial.SerialException, OSError) as exc:
                raise NotConnectedError(self.device, f"I/O error writing {command!r} to {self.port!r}: {exc}") from exc
        log.debug("%s: -> %r", self.device, command)

    def read_line(self, timeout_s: float, *, waiting_for: str = "a reply") -> str:
        """Read one reply line, without its terminator.

        Parameters
        ----------
        timeout_s : float
            Wall-clock seconds to wait for the complete line.
        waiting_for : str
            Used in the timeout message, e.g. ``"the reply to 'READ?'"``.

        Raises
        ------
        DeviceTimeoutError
            No complete line within ``timeout_s`` (any partial bytes are shown).
        ProtocolError
            The line is not ASCII, or longer than :data:`MAX_LINE_BYTES`.
        NotConnectedError
            The port is closed or lost.
        """
        timeout_s = check_timeout(self.device, timeout_s)
        deadline = time.monotonic() + timeout_s
        with self._lock:
            ser = self.require_open()
            while True:
                i = self._pending.find(self._term_in)
                if i >= 0:
                    raw = bytes(self._pending[:i])
                    del self._pending[: i + len(self._term_in)]
                    return self._decode(raw)
                if len(self._pending) > MAX_LINE_BYTES:
                    head = bytes(self._pending[:60])
                    self._pending.clear()
                    raise ProtocolError(self.device, f"reply longer than {MAX_LINE_BYTES} bytes without a terminator: "
                                                     f"{head!r}...")
                if time.monotonic() >= deadline:
                    partial = bytes(self._pending)
                    self._pending.clear()
                    got = f"; received only {partial!r}" if partial else ""
                    raise DeviceTimeoutError(self.device,
                                             f"no reply line on {self.port!r} within {timeout_s:g} s "
                                             f"waiting for {waiting_for}{got}")
                try:
                    chunk = ser.read(ser.in_waiting or 1)
                except (serial.SerialException, OSError) as exc:
                    raise NotConnectedError(self.device, f"I/O error reading {self.port!r}: {exc}") from exc
                self._pending += chunk

    def _decode(self, raw: bytes) -> str:
        if raw.endswith(b"\r"):
            raw = raw[:-1]
        try:
            text = raw.decode("ascii")
        except UnicodeDecodeError as exc:
            raise ProtocolError(self.device, f"reply is not ASCII (garbled line?): {raw!r}") from exc
        log.debug("%s: <- %r", self.device, text)
        return text

    def query(self, command: str, timeout_s: float) -> str:
        """Discard stale input, send ``command``, return the reply line.

        Parameters
        ----------
        command : str
            The command line, without terminator.
        timeout_s : float
            Wall-clock seconds to wait for the reply.
        """
        with self._lock:
            self.clear_input()
            self.write_line(command)
            return self.read_line(timeout_s, waiting_for=f"the reply to {command!r}")

    # -- life cycle -----------------------------------------------------------------------
    def close(self) -> None:
        """Close the port; safe to call more than once."""
        with self._lock:
            if self._ser is not None:
                try:
                    self._ser.close()
                finally:
                    _close_spy_log(self._ser)
                    self._ser = None
                    self._hold.release()
                    log.debug("%s: closed %s", self.device, self.port)

    def __enter__(self) -> "SerialLine":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "open" if self.is_open else "closed"
        return f"SerialLine({self.port!r}, device={self.device!r}, {state})"


def _close_spy_log(ser: object) -> None:
    """Close the traffic log of a ``spy://...?file=LOG`` port.

    pyserial 3.5's spy handler opens that file and never closes it, which leaks a file
    (a ResourceWarning) per port; stderr, its default, is left alone.
    """
    out = getattr(getattr(ser, "formatter", None), "output", None)
    if (out is not None and out not in (sys.stderr, sys.stdout, sys.__stderr__, sys.__stdout__)
            and hasattr(out, "close")):
        out.close()
