"""A line-framed device behind a pty, with a command log and fault injection.

:class:`LineEmulator` does the framing for ASCII instruments: bytes arrive in arbitrary
chunks (half a command, or three commands at once), are split at the terminator, and each
complete line goes to :meth:`LineEmulator.handle`, which runs the subclass's
:meth:`LineEmulator.execute` under the device's state lock (one command at a time, as
real instruments do) and returns the reply text (or None for commands that get no reply).

Every command is logged with the reply the device meant to give, so tests can check exact
command/reply exchanges after pymeasure's ``expected_protocol``: :meth:`expect_exchanges`
fails, listing the whole log, if an expected exchange is missing or out of order.

Fault injection (all thread-safe, each applies to replies, in order of arrival):

- :meth:`drop_next_reply` — the next ``n`` replies are never sent (a lost line);
- :meth:`garble_next_reply` — the next reply is corrupted (by default its middle byte gets
  bit 7 set, as line noise would; or replaced by given bytes);
- :attr:`reply_delay_s` — every reply waits this many *real* seconds first, since what it
  tests is the driver's wall-clock timeout. The device handles commands one at a time, as
  real instruments do, so a delayed reply also delays everything behind it.

Line timing: with :attr:`LineEmulator.pace` a reply goes out at the line's baud rate (the
speed the driver set on the pty, 8N1: bytes × 10 / baud of real time, written in chunks of
:data:`PACE_CHUNK` bytes, each when its last byte would have left a UART), after the
command's own bytes' time: a 4 kB ``TRAC:DATA?`` takes its 4.4 s at 9600 baud, as on a wire.
Off by default (replies at once, for tests on a virtual clock); ``gonio emulate`` paces.
Each exchange records the line time its reply took (:attr:`Exchange.wire_s`).
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Iterable, Sequence

from .pty import PtyEmulator

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Exchange:
    """One command as the device received it and the reply it meant to give.

    ``reply`` is None for commands that get no reply; ``fault`` names an injected fault
    (``"dropped"``, ``"garbled"``) applied to the reply on the wire, else None.
    """

    command: str
    reply: str | None
    fault: str | None = None
    #: Real seconds the reply spent on the line when paced (its bytes × 10 / baud), else 0.
    wire_s: float = 0.0


#: Exchanges kept in an emulator's log (for tests and diagnostics).
LOG_EXCHANGES = 100_000
#: Bytes written to the pty at once when pacing a reply (67 ms of line at 9600 baud).
PACE_CHUNK = 64
#: The line speed assumed when the pty's cannot be read.
DEFAULT_BAUD = 9600


class LineEmulator(PtyEmulator):
    """Base class for ASCII line instruments. Subclasses implement :meth:`execute`.

    Parameters
    ----------
    terminator : bytes
        Splits incoming commands. A ``\\r`` before it is ignored, so CR LF senders work too.
    reply_terminator : bytes
        Appended to every reply.
    """

    name = "line-emulator"

    def __init__(self, *, terminator: bytes = b"\n", reply_terminator: bytes = b"\n") -> None:
        # Everything the reader thread touches exists before PtyEmulator starts it.
        self._state_lock = threading.Lock()  # the device's state; held while a command runs
        self.terminator = terminator
        self.reply_terminator = reply_terminator
        self._rx = bytearray()
        self._cond = threading.Condition()
        # bounded: a `gonio emulate` left running for days must not grow without limit
        self._log: deque[Exchange] = deque(maxlen=LOG_EXCHANGES)
        self._drop = 0
        self._garble: list[bytes | None] = []
        self.reply_delay_s = 0.0
        #: Send replies at the line's baud rate (module notes); off: at once.
        self.pace = False
        self.internal_errors: list[str] = []
        super().__init__()

    # -- for subclasses ---------------------------------------------------------------------
    def execute(self, command: str) -> str | None:  # pragma: no cover - abstract
        """Act on one command line (stripped of terminator and surrounding blanks); the
        reply text, or None for no reply. Called with the state lock held."""
        raise NotImplementedError

    def handle(self, command: str) -> str | None:
        """:meth:`execute` ``command`` under the state lock."""
        with self._state_lock:
            return self.execute(command)

    # -- framing ----------------------------------------------------------------------------
    def on_bytes(self, data: bytes) -> None:
        self._rx += data
        while True:
            i = self._rx.find(self.terminator)
            if i < 0:
                return
            raw = bytes(self._rx[:i])
            del self._rx[: i + len(self.terminator)]
            text = raw.decode("ascii", errors="replace").strip()
            if text:
                self._dispatch(text)

    def _dispatch(self, command: str) -> None:
        try:
            reply = self.handle(command)
        except Exception as exc:  # an emulator bug: record it so the test can fail on it
            log.exception("%s: error handling %r", self.name, command)
            self.internal_errors.append(f"{command!r}: {exc!r}")
            reply = None
        fault = None
        wire: bytes | None = None
        if reply is not None:
            wire = reply.encode("ascii", errors="replace") + self.reply_terminator
            with self._cond:
                if self._drop > 0:
                    self._drop -= 1
                    fault, wire = "dropped", None
                elif self._garble:
                    fault, wire = "garbled", _garble(wire[:-len(self.reply_terminator)],
                                                     self._garble.pop(0)) + self.reply_terminator
        byte_s = 10.0 / (self.line_baud() or DEFAULT_BAUD) if self.pace else 0.0
        with self._cond:
            self._log.append(Exchange(command, reply, fault, len(wire) * byte_s if wire else 0.0))
            self._cond.notify_all()
        if wire is None:
            return
        if self.reply_delay_s > 0 and self._closing.wait(self.reply_delay_s):
            return  # closing: the reply would go nowhere
        if not self.pace:
            self.send(wire)
            return
        # the command's own bytes came in at the line's speed too: the reply starts after them
        start = time.monotonic() + (len(command) + len(self.terminator)) * byte_s
        for k in range(0, len(wire), PACE_CHUNK):
            chunk = wire[k:k + PACE_CHUNK]
            wait = start + (k + len(chunk)) * byte_s - time.monotonic()
            if wait > 0 and self._closing.wait(wait):
                return  # closing
            self.send(chunk)

    # -- fault injection ---------------------------------------------------------------------
    def drop_next_reply(self, n: int = 1) -> None:
        """Do not send the next ``n`` replies (the commands are still executed and logged)."""
        with self._cond:
            self._drop += int(n)

    def clear_faults(self) -> None:
        """Forget pending dropped or garbled replies (the device is "repaired")."""
        with self._cond:
            self._drop = 0
            self._garble.clear()

    def garble_next_reply(self, replacement: bytes | None = None) -> None:
        """Corrupt the next reply: bit 7 set on its middle byte, or ``replacement`` sent instead."""
        with self._cond:
            self._garble.append(replacement)

    # -- the log -----------------------------------------------------------------------------
    @property
    def exchanges(self) -> list[Exchange]:
        """A copy of the log, oldest first."""
        with self._cond:
            return list(self._log)

    @property
    def commands(self) -> list[str]:
        """The commands received so far, oldest first."""
        return [e.command for e in self.exchanges]

    def clear_log(self) -> None:
        with self._cond:
            self._log.clear()

    def wait_for_commands(self, n: int, timeout_s: float = 1.0) -> bool:
        """Wait (real time) until at least ``n`` commands are logged; return whether they were."""
        with self._cond:
            return self._cond.wait_for(lambda: len(self._log) >= n, timeout=timeout_s)

    def expect_exchanges(self, expected: Iterable[tuple[str, str | None] | str]) -> None:
        """Assert that the expected exchanges occurred, in this order (others may interleave).

        Parameters
        ----------
        expected : iterable of (command, reply) pairs or bare commands
            ``reply`` is the exact text the device meant to send, or None for "no reply";
            a bare command string matches whatever the reply was.

        Raises
        ------
        AssertionError
            Naming the first missing exchange and showing the whole log.
        """
        log_ = self.exchanges
        pos = 0
        for item in expected:
            cmd, reply, any_reply = (item, None, True) if isinstance(item, str) else (item[0], item[1], False)
            while pos < len(log_) and not (log_[pos].command == cmd and (any_reply or log_[pos].reply == reply)):
                pos += 1
            if pos == len(log_):
                shown = "\n".join(f"  {e.command!r} -> {e.reply!r}" + (f" [{e.fault}]" if e.fault else "")
                                  for e in log_)
                want = repr(cmd) if any_reply else f"{cmd!r} -> {reply!r}"
                raise AssertionError(f"{self.name}: expected exchange {want} not found (in order); "
                                     f"log:\n{shown or '  (empty)'}")
            pos += 1


def _garble(wire: bytes, replacement: bytes | None) -> bytes:
    if replacement is not None:
        return replacement
    if not wire:
        return b"\xff"
    b = bytearray(wire)
    b[len(b) // 2] |= 0x80  # a non-ASCII byte: what a framing error or noise burst leaves
    return bytes(b)


def parse_bool(text: str) -> bool | None:
    """SCPI-style boolean: ON/OFF/1/0 (any case); None if it is none of those."""
    t = text.strip().upper()
    if t in ("ON", "1"):
        return True
    if t in ("OFF", "0"):
        return False
    return None


def fmt_sci(x: float) -> str:
    """Keithley-style number: ``+1.040564E-06``."""
    return f"{x:+.6E}"


def best_range(value: float, ranges: Sequence[float], overrange: float) -> float | None:
    """Smallest range whose full scale times ``overrange`` holds ``|value|``; None if none does."""
    for r in ranges:
        if abs(value) <= r * overrange:
            return r
    return None


def takes_window(source) -> bool:
    """Whether a meter emulator's ``reading_source`` takes a window: ``source(t_s, window_s)``,
    the input's mean over ``[t_s - window_s, t_s]`` (the EmulatedBench's, which integrates
    along moving arms), rather than only ``source(t_s)``, the input at ``t_s`` (a test's
    lambda). The emulators call each kind the way it understands."""
    import inspect

    try:
        inspect.signature(source).bind(0.0, 0.0)
    except TypeError:
        return False
    except ValueError:  # no signature to inspect (a builtin): the old, one-argument kind
        return False
    return True


def window_mean(source, end_s: float, window_s: float) -> float:
    """The input over the window ending at ``end_s``: the source's own mean when it takes a
    window (:func:`takes_window`), else its value at the window's end (as the emulators have
    always sampled it)."""
    if window_s > 0 and takes_window(source):
        return float(source(end_s, window_s))
    return float(source(end_s))
