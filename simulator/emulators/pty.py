"""A pseudo-terminal with a device on the far end.

``PtyEmulator`` opens a pty pair; drivers open :attr:`port` (the slave's path, e.g.
``/dev/pts/7``) with pyserial or the Dynamixel SDK as if it were a serial adapter. A
background thread reads the master side and hands every chunk of bytes to
:meth:`on_bytes`, which subclasses implement (framing is theirs); replies go back with
:meth:`send`.

Pitfalls handled here (docs/hardware.md): reading the master raises EIO once every slave fd is
closed, so we keep our own slave fd open for the emulator's lifetime; ptys buffer unread
data, unlike a UART, so a subclass that wants "a dropped reply" simply does not send one.
"""

from __future__ import annotations

import logging
import os
import pty
import select
import termios
import threading
import tty

log = logging.getLogger(__name__)

_POLL_S = 0.05  # how often the reader thread checks for shutdown while idle
# termios speed constants (B9600, ...) -> bits per second
_TERMIOS_SPEEDS = {getattr(termios, n): int(n[1:]) for n in dir(termios) if n[:1] == "B" and n[1:].isdigit()}


class PtyEmulator:
    """Base class: a device behind a pty. Use as a context manager or call :meth:`close`."""

    name = "emulator"

    def __init__(self) -> None:
        self._master, self._slave = pty.openpty()
        # Raw mode on our side too, so no byte (0x0D, 0x11, 0x13, ...) is translated or eaten.
        tty.setraw(self._master)
        tty.setraw(self._slave)
        attrs = termios.tcgetattr(self._slave)
        attrs[3] &= ~termios.ECHO
        termios.tcsetattr(self._slave, termios.TCSANOW, attrs)
        self.port = os.ttyname(self._slave)
        self._write_lock = threading.Lock()
        self._closing = threading.Event()
        self.bytes_in = 0
        self.bytes_out = 0
        self._thread = threading.Thread(target=self._run, name=f"{self.name}-pty", daemon=True)
        self._thread.start()

    # -- for subclasses -------------------------------------------------------------------
    def on_bytes(self, data: bytes) -> None:  # pragma: no cover - abstract
        """Called from the reader thread with whatever bytes arrived."""
        raise NotImplementedError

    def send(self, data: bytes) -> None:
        """Write bytes towards the driver."""
        with self._write_lock:
            view = memoryview(data)
            while view:
                n = os.write(self._master, view)
                view = view[n:]
            self.bytes_out += len(data)

    def line_baud(self) -> int | None:
        """The line speed the driver set on its end (pyserial and the SDK set the pty's
        termios as a UART's), bits per second; None if it cannot be read."""
        try:
            return _TERMIOS_SPEEDS.get(termios.tcgetattr(self._slave)[4])
        except (termios.error, OSError):
            return None

    # -- life cycle -----------------------------------------------------------------------
    def _run(self) -> None:
        while not self._closing.is_set():
            try:
                ready, _, _ = select.select([self._master], [], [], _POLL_S)
                if not ready:
                    continue
                data = os.read(self._master, 4096)
            except OSError:
                if self._closing.is_set():
                    return
                raise
            if self._closing.is_set():
                return  # the wake-up byte of close(), or bytes nobody will answer
            if data:
                self.bytes_in += len(data)
                try:
                    self.on_bytes(data)
                except Exception:  # an emulator bug must not kill the thread silently
                    log.exception("%s: error handling %r", self.name, data)

    def close(self) -> None:
        """Stop the reader thread and close the pty — at once, not after a poll period.

        One byte written to our slave fd makes the master readable and so wakes the reader's
        ``select`` immediately (it would otherwise notice the shutdown only after its 50 ms
        poll; with one emulator per test that is most of a suite's run time). The reader
        drops it: it checks for shutdown before handling anything it reads.
        """
        if self._closing.is_set():
            return
        self._closing.set()
        try:
            os.write(self._slave, b"\0")
        except OSError:
            pass
        self._thread.join(timeout=2.0)
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self):
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
