"""Keithley 6485 picoammeter (photodiode current) over RS-232: the :class:`~drivers.roles.Detector` role.

Protocol (Keithley 6485 Instruction Manual; docs/hardware.md "Photocell and power meters"):
ASCII SCPI over RS-232, 8N1, no handshake, LF terminator (set on the front panel:
COMM → RS-232 → TX TERM LF; the baud rate likewise, 300 ... 57600).

- ``READ?`` triggers one conversion and answers the default elements READ, UNIT, TIME,
  STAT, e.g. ``+1.040564E-06A,+2.236299E+02,+1.380000E+02``: current in amperes with
  the unit suffix ``A``, the instrument's timestamp in seconds since power-on (wraps at
  99,999.99 s), and the 16-bit status word sent as a decimal number. Status bit 0 (OFLO)
  is an overflowed reading; the other bits are kept in ``Reading.meta["status"]``
  undecoded. An overflow reads ``±9.9E37``; invalid data (NAN) reads ``+9.91E37``.
- Zero correction, exactly as the manual orders it: ``*RST``, ``SYST:ZCH ON``,
  ``RANG 2e-9``, ``INIT``, ``SYST:ZCOR:ACQ``, ``SYST:ZCOR ON``, ``RANG:AUTO ON``,
  ``SYST:ZCH OFF``. ``*RST`` also resets NPLC to its default, so call :meth:`set_nplc`
  afterwards.
- Ranges 2 nA ... 20 mA in decades (``RANG 2e-9`` ... ``RANG 2e-2``) or ``RANG:AUTO ON``;
  integration time ``NPLC`` 0.01 ... 60 power-line cycles (the 60 Hz limits; at 50 Hz the
  instrument's maximum is 50 and it will report the error).
- :meth:`Keithley6485.set_integration_s` sets the integration time in seconds, as a campaign's
  exposure: NPLC = seconds × mains frequency (``line_frequency_hz``, 50 or 60, which the
  instrument cannot be asked), validated against :func:`nplc_limits` before anything is sent,
  then set and read back with :meth:`Keithley6485.set_nplc`.
- Configuration commands have no reply; after each one this driver asks ``SYST:ERR?``,
  drains the error queue and raises :class:`Keithley6485Error` if the instrument reports
  anything, then reads the setting back.

Buffered, timed readings (:meth:`Keithley6485.read_buffered`, for fly scans): the arm layer's
timer paces the readings, the buffer keeps them with the instrument's timestamps. Configured
(each command checked with ``SYST:ERR?``): ``TRAC:CLE``, ``TRAC:POIN n``, ``TRAC:FEED SENS``,
``TRAC:TST:FORM ABS``, ``FORM:ELEM READ,UNIT,TIME,STAT``, ``TRIG:SOUR IMM``, ``TRIG:DEL 0``,
``TRIG:COUN 1``, ``ARM:SOUR TIM``, ``ARM:TIM interval``, ``ARM:COUN n``, ``TRAC:FEED:CONT NEXT``;
then ``INIT``, ``TRAC:POIN:ACT?`` until it reads ``n``, ``SYST:ERR?``, ``TRAC:DATA?``
(``reading A,time,status`` per reading; time in seconds from the first stored reading). The
trigger model is put back afterwards (``ARM:SOUR IMM``, ``ARM:COUN 1``; on a failure ``ABOR``
and ``TRAC:FEED:CONT NEV`` first), so :meth:`read` works as before.

Safety on close: :meth:`close` turns zero check ON before closing the port. With zero check
on the input is shunted, which the manual recommends whenever connections are changed; the
next user of the bench therefore cannot put a transient into the input amplifier by
unplugging the photodiode, and a reading taken without reconfiguring reads ~0 rather than
a stale current. :meth:`read` refuses to read while zero check is on (the reading would be
the shunted input, not the photocurrent).
"""

from __future__ import annotations

import logging
import math
import re
import time
from dataclasses import dataclass
from types import ModuleType
from typing import Any, Callable, Mapping

from .clock import SYSTEM_CLOCK, Clock
from .errors import (
    DeviceError,
    DeviceTimeoutError,
    HardwareFault,
    LimitError,
    NotConnectedError,
    OverRangeError,
    ProtocolError,
)
from .line_instrument import LineInstrument
from .readback import readback_deadline_s
from .roles import BufferedReadings, DetectorTiming, Reading  # BufferedReadings: re-exported, its home is drivers.roles

log = logging.getLogger(__name__)

RANGES_A: tuple[float, ...] = (2e-9, 2e-8, 2e-7, 2e-6, 2e-5, 2e-4, 2e-3, 2e-2)
NPLC_MIN, NPLC_MAX = 0.01, 60.0
LINE_FREQUENCIES_HZ = (50, 60)
#: The RS-232 baud rates the front panel offers (COMM → RS-232 → BAUD): 115200 is not one.
BAUDRATES = (300, 600, 1200, 2400, 4800, 9600, 19200, 38400, 57600)
OVERFLOW_A = 9.9e37  # the instrument's overflow value; anything this large is not a current
NAN_CODE = 9.91e37  # what the instrument sends for "no valid data"
STATUS_OFLO = 1 << 0
_RANGE_REL_TOL = 1e-6  # "2e-9" vs 2.000000E-09 read back: equal within float formatting
_MAX_ERRORS = 10  # the instrument's queue depth: never loop forever on a babbling device

BUFFER_MAX = 2500  # TRAC:POIN (and ARM:COUN) 1 ... 2500
ARM_TIMER_S = (0.001, 99999.999)  # ARM:TIM, the interval between buffered readings
_POLL_S = 0.05  # pause between two TRAC:POIN:ACT? polls while the buffer fills
_DATA_BYTES = 43  # a buffered reading in TRAC:DATA?: "+1.234567E-07A,+1.234567E+01,+0.000000E+00,"
_DATA_BYTES_MAX = 64  # ... and the most one may take before the reply counts as garbage
_DATA_OVERHEAD_BYTES = len("TRAC:DATA?\n") + 1  # the query, and the reply's terminator
_RUN_BYTES = len("INIT\n") + len("TRAC:POIN:ACT?\n") + len("2500\n")  # INIT, a poll and its reply
#: Seconds a reading costs beyond its integration (the ``READ?`` exchange): the planner's estimate.
READOUT_S = 0.01

_NUMBER = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
_READ_RE = re.compile(rf"^({_NUMBER})([A-Za-z]*),({_NUMBER}),({_NUMBER})$")
_ERR_RE = re.compile(r'^([+-]?\d+),"(.*)"$')


def nplc_limits(line_frequency_hz: int) -> tuple[float, float]:
    """The instrument's NPLC range on ``line_frequency_hz`` mains: 0.01 ... 60 at 60 Hz, 0.01 ... 50 at 50 Hz.

    The one statement of these limits: the driver's :meth:`Keithley6485.set_integration_s`
    and the emulator both use it.
    """
    if line_frequency_hz not in LINE_FREQUENCIES_HZ:
        raise ValueError(f"line_frequency_hz {line_frequency_hz!r} must be 50 or 60")
    return NPLC_MIN, 60.0 if line_frequency_hz == 60 else 50.0


def integration_limits_s(line_frequency_hz: int) -> tuple[float, float]:
    """The integration times [s] the instrument can take on ``line_frequency_hz`` mains (its
    NPLC range over the mains period): what a campaign's exposure is checked against."""
    lo, hi = nplc_limits(line_frequency_hz)
    return lo / line_frequency_hz, hi / line_frequency_hz


def init_transfer_s(baudrate: float) -> float:
    """Wire time [s] of ``INIT`` at ``baudrate`` (10 bits a byte): the first arm event comes as
    it arrives, so a buffered run's first integration starts this long after it is sent."""
    return len("INIT\n") * 10 / baudrate


def readback_s_per_reading(baudrate: float) -> float:
    """Wire time [s] of one buffered reading in ``TRAC:DATA?`` at ``baudrate`` (~43 bytes:
    45 ms at 9600 baud, 7.5 ms at 57600)."""
    return _DATA_BYTES * 10.0 / float(baudrate)


@dataclass(frozen=True)
class NplcTiming(DetectorTiming):
    """A Keithley 6485's timing: it integrates the exposure itself (NPLC = exposure × the
    mains frequency, exact within the NPLC range of :func:`integration_limits_s`)."""

    line_frequency_hz: int = 50

    def integration_limits_s(self) -> tuple[float, float]:
        return integration_limits_s(self.line_frequency_hz)


def _numpy() -> ModuleType:
    """numpy, imported when a buffered reading needs it: ``gonio status`` and single readings
    start without it (tests/test_layering.py)."""
    import numpy

    return numpy


class Keithley6485Error(HardwareFault):
    """The instrument reported errors in ``SYST:ERR?`` after ``command``.

    ``errors`` is the list of ``(code, message)`` pairs drained from the queue.
    """

    def __init__(self, device: str, command: str, errors: list[tuple[int, str]]) -> None:
        self.command, self.errors = command, errors
        shown = "; ".join(f'{c},"{m}"' for c, m in errors)
        super().__init__(device, f"instrument reports {shown} after {command!r}")


def parse_read_reply(device: str, reply: str,
                     describe_range: Callable[[], str] | None = None) -> tuple[float, float, int]:
    """Parse a ``READ?`` reply into (amperes, device timestamp s, status word).

    Parameters
    ----------
    device : str
        Device label for error messages.
    reply : str
        E.g. ``"+1.040564E-06A,+2.236299E+02,+1.380000E+02"``.
    describe_range : callable, optional
        Called only on overflow, for the range to name in the message (e.g. ``"range 2e-09 A"``).

    Raises
    ------
    ProtocolError
        Malformed or empty reply, a unit other than ``A``, NAN data, a bad status word.
    OverRangeError
        Overflow (``±9.9E37`` or status bit OFLO), naming the range.
    """
    m = _READ_RE.match(reply.strip())
    if m is None:
        what = "empty reply" if not reply.strip() else "malformed reply"
        raise ProtocolError(device, f"{what} to 'READ?': {reply!r} "
                                    "(expected e.g. '+1.040564E-06A,+2.236299E+02,+1.380000E+02')")
    value_s, unit, stamp_s, status_s = m.groups()
    if unit != "A":
        raise ProtocolError(device, f"reading unit {unit!r} is not 'A' (amperes) in reply {reply!r}; "
                                    "is the meter measuring current?")
    value, stamp, status_f = float(value_s), float(stamp_s), float(status_s)
    if not (status_f.is_integer() and 0 <= status_f < 65536):
        raise ProtocolError(device, f"status word {status_s!r} is not a 16-bit integer in reply {reply!r}")
    status = int(status_f)
    if math.isclose(abs(value), NAN_CODE, rel_tol=1e-3):
        raise ProtocolError(device, f"instrument returned NAN (+9.91E37, no valid data) in reply {reply!r}")
    if abs(value) >= OVERFLOW_A or status & STATUS_OFLO:
        where = describe_range() if describe_range is not None else "the present range"
        raise OverRangeError(device, f"reading overflow {value_s} A on {where}")
    return value, stamp, status


class Keithley6485(LineInstrument):
    """A Keithley 6485 picoammeter on a serial port.

    Parameters
    ----------
    port, baudrate, timeout_s, terminator, clock, name
        As :class:`~drivers.line_instrument.LineInstrument`'s: the baud rate must match the
        front panel's, the terminator too (LF recommended); ``timeout_s`` is the default for
        configuration commands and :meth:`identify`.
    line_frequency_hz : {50, 60}
        The mains frequency, for :meth:`set_integration_s` (NPLC = seconds × frequency).

    Raises
    ------
    NotConnectedError
        If the port cannot be opened. Nothing is sent on construction.
    """

    kind = "keithley6485"
    model = "MODEL 6485"

    @staticmethod
    def timing(options: Mapping[str, Any]) -> NplcTiming:
        """The timing of a Keithley 6485 with the rig file's ``[detector]`` ``options``
        (``baudrate``, ``line_frequency_hz``; their defaults when absent); opens nothing."""
        baudrate = options.get("baudrate", 9600)
        return NplcTiming(readout_s=READOUT_S, trigger_latency_s=init_transfer_s(baudrate),
                          readback_s_per_reading=readback_s_per_reading(baudrate), streams_buffered=True,
                          line_frequency_hz=options.get("line_frequency_hz", 50))

    def __init__(
        self,
        port: str,
        baudrate: int = 9600,
        timeout_s: float = 1.0,
        terminator: str = "\n",
        clock: Clock = SYSTEM_CLOCK,
        *,
        name: str = "picoammeter",
        line_frequency_hz: int = 50,
    ) -> None:
        if line_frequency_hz not in LINE_FREQUENCIES_HZ or isinstance(line_frequency_hz, bool):
            raise ValueError(f"{self.label(name, port)}: line_frequency_hz {line_frequency_hz!r} must be 50 or 60")
        self.line_frequency_hz = int(line_frequency_hz)
        # What we know of the instrument's state (None: not known yet).
        self._range: float | str | None = None
        self._nplc: float | None = None
        self._zero_check: bool | None = None
        self._zero_corrected: bool | None = None
        super().__init__(port, name=name, baudrate=baudrate, timeout_s=timeout_s, terminator=terminator,
                         read_terminator=terminator, clock=clock)

    # -- low level ----------------------------------------------------------------------------
    def _forget(self) -> None:
        self._range = self._nplc = self._zero_check = self._zero_corrected = None

    def query(self, command: str, timeout_s: float | None = None) -> str:
        """Send a raw query, return its reply line (escape hatch for commands not wrapped here).

        The driver then forgets what it knew of range, NPLC and zero check, since the raw
        command may have changed them.
        """
        with self._lock:
            self._forget()
            return self._line.query(command, self._timeout(timeout_s))

    def check_errors(self, after: str, timeout_s: float | None = None) -> None:
        """Drain ``SYST:ERR?``; raise :class:`Keithley6485Error` naming ``after`` if any."""
        deadline = self._deadline(timeout_s)
        errors: list[tuple[int, str]] = []
        with self._lock:
            for _ in range(_MAX_ERRORS + 1):
                reply = self._line.query("SYST:ERR?", self._left(deadline))
                m = _ERR_RE.match(reply.strip())
                if m is None:
                    raise ProtocolError(self.device, f"malformed reply to 'SYST:ERR?': {reply!r} "
                                                     "(expected e.g. '0,\"No error\"')")
                code = int(m.group(1))
                if code == 0:
                    break
                errors.append((code, m.group(2)))
        if errors:
            raise Keithley6485Error(self.device, after, errors)

    def command(self, command: str, timeout_s: float | None = None) -> None:
        """Send a raw configuration command (no reply), then check the error queue.

        Like :meth:`query`, this makes the driver forget the state it tracks.
        """
        with self._lock:
            self._forget()
            self._command(command, timeout_s)

    def _command(self, command: str, timeout_s: float | None = None) -> None:
        deadline = self._deadline(timeout_s)
        with self._lock:
            self._line.clear_input()
            self._line.write_line(command)
            self.check_errors(command, self._left(deadline))

    # -- Detector role ----------------------------------------------------------------------------
    def identify(self, timeout_s: float = 1.0) -> str:
        """``*IDN?``; raise :class:`ProtocolError` unless it is a Keithley 6485."""
        with self._lock:  # not self.query: *IDN? changes nothing the driver tracks
            reply = self._line.query("*IDN?", self._timeout(timeout_s)).strip()
        if "KEITHLEY" not in reply.upper() or self.model not in reply.upper():
            raise ProtocolError(self.device, f"*IDN? answered {reply!r}: not a Keithley {self.model.title()}")
        return reply

    def read(self, timeout_s: float) -> Reading:
        """Trigger one conversion (``READ?``) and return the current in amperes.

        Parameters
        ----------
        timeout_s : float
            Wall-clock budget, which must cover the integration time (NPLC / mains
            frequency) plus the serial transfer.

        Returns
        -------
        Reading
            ``unit="A"``; ``meta`` has ``range_a`` (float, ``"auto"`` or None if unknown),
            ``nplc``, ``device_time_s``, ``status``, ``zero_corrected``.

        Raises
        ------
        OverRangeError
            Overflow; the message names the range.
        DeviceError
            Zero check is on (the input is shunted).
        ProtocolError, DeviceTimeoutError
            Bad or missing reply.
        """
        deadline = self._deadline(timeout_s)
        with self._lock:
            self._line.require_open()
            if self._zero_check is None:
                self._zero_check = self._query_bool("SYST:ZCH?", self._left(deadline))
            if self._zero_check:
                raise DeviceError(self.device, "zero check is ON (input shunted): "
                                  "a reading would not be the photocurrent; "
                                  "call zero_correct() or set_zero_check(False) first")
            reply = self._line.query("READ?", self._left(deadline))
            value, stamp, status = parse_read_reply(self.device, reply, lambda: self._describe_range(deadline))
            return Reading(
                value=value,
                unit="A",
                time_s=self.clock.now(),
                meta={"range_a": self._range, "nplc": self._nplc, "device_time_s": stamp, "status": status,
                      "zero_corrected": self._zero_corrected},
            )

    def _describe_range(self, deadline: float) -> str:
        if self._range == "auto":
            return f"auto range (top range {RANGES_A[-1]:g} A)"
        if isinstance(self._range, float):
            return f"range {self._range:g} A"
        try:  # unknown: ask, but an overflow report must not turn into a different error
            auto = self._query_bool("RANG:AUTO?", self._left(deadline))
            rng = float(self._line.query("RANG?", self._left(deadline)))
            return f"{'auto ' if auto else ''}range {rng:g} A"
        except (DeviceError, ValueError):
            return "range (unknown)"

    def _query_bool(self, command: str, timeout_s: float) -> bool:
        return self._query_reply(command, timeout_s, ("0", "1").__contains__, "'0' or '1'") == "1"

    def _query_float(self, command: str, timeout_s: float) -> float:
        return float(self._query_reply(command, timeout_s, lambda r: re.fullmatch(_NUMBER, r) is not None, "a number"))

    # -- buffered, timed readings -------------------------------------------------------------------
    def read_buffered(self, count: int, interval_s: float, timeout_s: float | None = None) -> BufferedReadings:
        """Take ``count`` readings ``interval_s`` apart on the instrument's timer into its buffer.

        Parameters
        ----------
        count : int
            1 ... 2500 (the buffer's size).
        interval_s : float
            The arm timer, 0.001 ... 99999.999 s; it must not be shorter than the integration
            time (NPLC / mains frequency), or the instrument would skip timer events.
        timeout_s : float, optional
            Wall-clock budget from ``INIT`` to the data read; default: :meth:`run_deadline_s`
            (the run's own length, ``count × interval_s`` + one integration, and its bytes,
            at the loaded-host margin of :func:`drivers.readback.readback_deadline_s`) plus
            :attr:`timeout_s` for one more poll.
            Configuration commands each get :attr:`timeout_s`. Whatever the budget, a poll
            unanswered by :meth:`run_deadline_s` is sent once more (its reply line may have
            been lost; the meter idle answers within :attr:`timeout_s`) before the meter
            counts as silent. ``TRAC:DATA?`` gets :meth:`data_deadline_s`.

        Returns
        -------
        BufferedReadings

        Raises
        ------
        LimitError, ValueError
            ``count`` or ``interval_s`` outside the instrument's limits; nothing is sent.
        DeviceError
            Zero check is on; the instrument is not told anything.
        DeviceTimeoutError, ProtocolError, OverRangeError, Keithley6485Error
            A reply missing or garbled, an overflowed reading, an instrument error; the
            instrument is then aborted (``ABOR``, ``TRAC:FEED:CONT NEV``) and its trigger model
            put back, best effort.
        """
        n = self._buffered_count(count, BUFFER_MAX)
        dt = float(interval_s)
        if not (math.isfinite(dt) and ARM_TIMER_S[0] <= dt <= ARM_TIMER_S[1]):
            raise LimitError(self.device, "buffered reading interval", dt, *ARM_TIMER_S, "s")
        if timeout_s is not None:
            self._timeout(timeout_s)  # validated before anything is sent
        with self._lock:
            self._line.require_open()
            if self._zero_check is None:
                self._zero_check = self._query_bool("SYST:ZCH?", self.timeout_s)
            if self._zero_check:
                raise DeviceError(self.device, "zero check is ON (input shunted): buffered readings would not be the "
                                  "photocurrent; call zero_correct() or set_zero_check(False) first")
            if self._nplc is None:
                self._nplc = self._query_float("NPLC?", self.timeout_s)
            integration = self._nplc / self.line_frequency_hz
            if dt < integration * (1 - 1e-9):
                raise ValueError(f"{self.device}: buffered reading interval {dt:g} s "
                                 "is shorter than the integration time "
                                 f"{integration:g} s (NPLC {self._nplc:g} at {self.line_frequency_hz} Hz)")
            # by default the run's deadline, and one more poll's reply timeout (not fatal at once)
            budget = self._timeout(timeout_s if timeout_s is not None else
                                   self.run_deadline_s(n, dt, integration) + self.timeout_s)
            try:
                result = self._buffered_run(n, dt, integration, budget)
            except BaseException as exc:
                self._abort_buffered(exc)
                raise
            self._restore_trigger_model()
        return result

    def run_deadline_s(self, count: int, interval_s: float, integration_s: float) -> float:
        """Wall-clock seconds from ``INIT`` to the poll that finds ``count`` readings stored:
        the arm timer's ``count`` intervals and one integration (the meter's own timing),
        ``INIT``'s, a poll's and its reply's bytes at the baud rate, at the loaded-host margin
        (:func:`drivers.readback.readback_deadline_s`), with :attr:`timeout_s` as its floor."""
        return readback_deadline_s(count, per_reading_s=interval_s, fixed_s=integration_s, overhead_bytes=_RUN_BYTES,
                                   baudrate=self.baudrate, floor_s=self.timeout_s)

    def data_deadline_s(self, count: int) -> float:
        """Wall-clock seconds for ``TRAC:DATA?`` of ``count`` readings to come back: ~43 bytes
        a reading at the baud rate (290 readings, 12.5 kB: 13 s at 9600 baud), at the
        loaded-host margin, with :attr:`timeout_s` as its floor (:func:`drivers.readback.readback_deadline_s`)."""
        return readback_deadline_s(count, bytes_per_reading=_DATA_BYTES, overhead_bytes=_DATA_OVERHEAD_BYTES,
                                   baudrate=self.baudrate, floor_s=self.timeout_s)

    def _buffered_run(self, n: int, dt: float, integration: float, budget: float) -> BufferedReadings:
        """The run of :meth:`read_buffered` once checked: ``integration`` [s] is NPLC / line frequency."""
        for step in ("TRAC:CLE", f"TRAC:POIN {n}", "TRAC:FEED SENS", "TRAC:TST:FORM ABS",
                     "FORM:ELEM READ,UNIT,TIME,STAT", "TRIG:SOUR IMM", "TRIG:DEL 0", "TRIG:COUN 1", "ARM:SOUR TIM",
                     f"ARM:TIM {dt:.6g}", f"ARM:COUN {n}", "TRAC:FEED:CONT NEXT"):
            self._command(step, self.timeout_s)
        host_t0 = self.clock.now()
        deadline = time.monotonic() + budget
        # A meter that has not answered a poll by the run's derived deadline (its own length and
        # bytes, at the loaded-host margin) is asked once more, then it is gone, however generous
        # the caller's budget: say so then, not at the budget's end.
        silent_after = time.monotonic() + self.run_deadline_s(n, dt, integration)
        asked_again = late_reply_possible = False
        self._line.clear_input()
        t_init = time.monotonic()
        self._line.write_line("INIT")
        while True:  # the instrument may hold the reply until the run ends: each poll gets the time left
            wait = min(self._left(deadline), max(silent_after - time.monotonic(), self.timeout_s))
            try:
                reply = self._line.query("TRAC:POIN:ACT?", wait).strip()
            except DeviceTimeoutError:
                if asked_again or time.monotonic() >= deadline:
                    raise
                # Not fatal at once: a poll's reply line lost on the wire leaves the meter idle
                # and answering; one more poll, with the meter's own reply timeout, tells.
                log.warning("%s: no reply to 'TRAC:POIN:ACT?' %.3g s after INIT (a run of %d readings, %g s apart); "
                            "asking once more", self.device, time.monotonic() - t_init, n, dt)
                asked_again = late_reply_possible = True
                silent_after = time.monotonic() + self.timeout_s
                continue
            if late_reply_possible:
                self._swallow_late_reply("TRAC:POIN:ACT?")
                late_reply_possible = False
            if not re.fullmatch(r"[+-]?\d+(?:\.0*)?(?:[eE][+]?\d+)?", reply):
                raise ProtocolError(self.device, f"reply to 'TRAC:POIN:ACT?' is {reply!r}, expected a count")
            stored = int(float(reply))
            if stored >= n:
                break
            if time.monotonic() >= deadline:
                raise DeviceTimeoutError(self.device, f"buffer holds {stored} of {n} readings after {budget:g} s")
            self.clock.sleep(min(_POLL_S, dt))
        self.check_errors("INIT", self._left(deadline))
        data = self._query_data(n)
        fields = data.split(",")
        if len(fields) != 3 * n:
            raise ProtocolError(self.device, f"'TRAC:DATA?' answered {len(fields)} fields, expected {3 * n} "
                                f"(reading A,time,status for {n} readings): {data[:120]!r}")
        np = _numpy()
        # The first arm event comes as INIT arrives (its 5 bytes after host_t0), the first
        # conversion ends one integration later: that is t_s = 0 (ABS stamps count from it).
        transfer = init_transfer_s(self.baudrate)
        values, stamps, status = np.empty(n), np.empty(n), np.empty(n, dtype=np.int64)
        for k in range(n):
            triple = ",".join(fields[3 * k:3 * k + 3])
            try:
                values[k], stamps[k], status[k] = parse_read_reply(self.device, triple,
                                                                   lambda: self._describe_range(deadline))
            except ProtocolError as e:
                why = str(e).removeprefix(self.device + ": ")
                raise ProtocolError(self.device, f"reading {k + 1} of {n} in 'TRAC:DATA?' is bad: {why}") from e
            except OverRangeError as e:
                raise OverRangeError(self.device, f"buffered reading {k + 1} of {n}: "
                                                  f"{str(e).removeprefix(self.device + ': ')}") from e
        return BufferedReadings(values=values, t_s=stamps, unit="A", status=status, interval_s=dt, host_time_s=host_t0,
                                meta={"range_a": self._range, "nplc": self._nplc,
                                      "zero_corrected": self._zero_corrected},
                                t0_s=host_t0 + transfer + integration, integration_s=integration,
                                time_uncertainty_s=transfer)

    def _swallow_late_reply(self, command: str) -> None:
        """After a query was sent again: the first one's reply may have been late, not lost, and
        would then follow the answer just read; read it now (a count, harmless) rather than let
        it answer the next command. Waits at most the line time of a short reply and 50 ms."""
        try:
            extra = self._line.read_line(0.05 + 32 * 10 / self.baudrate, waiting_for=f"a late reply to {command!r}")
            log.info("%s: the late reply to the first %r came too: %r", self.device, command, extra)
        except DeviceTimeoutError:
            pass  # it was lost, not late

    def _query_data(self, n: int) -> str:
        """``TRAC:DATA?`` for ``n`` readings: one line of ~42 bytes per reading (2500 readings
        are ~105 kB, ~110 s at 9600 baud), longer than :class:`~drivers.serial_line.SerialLine`
        takes for a reply, so it is read here with its own bounds: :data:`_DATA_BYTES_MAX`
        per reading, and :meth:`data_deadline_s` (the bytes' wire time at the loaded-host margin)."""
        import serial

        limit = _DATA_BYTES_MAX * n + 64
        timeout = self.data_deadline_s(n)
        self._line.clear_input()  # nothing pending in the line: the bytes are read from the port here
        self._line.write_line("TRAC:DATA?")
        ser = self._line.require_open()
        raw = bytearray()
        end = time.monotonic() + timeout
        while not raw.endswith(b"\n"):
            if len(raw) > limit:
                raise ProtocolError(self.device, f"'TRAC:DATA?' reply longer than {limit} bytes for {n} readings: "
                                                 f"{bytes(raw[:60])!r}...")
            if time.monotonic() >= end:
                raise DeviceTimeoutError(self.device, f"'TRAC:DATA?' for {n} readings incomplete after {timeout:.3g} s "
                                         f"({len(raw)} bytes received)")
            try:
                raw += ser.read(ser.in_waiting or 1)
            except (serial.SerialException, OSError) as exc:
                raise NotConnectedError(self.device, f"I/O error reading {self.port!r}: {exc}") from exc
        try:
            return raw.decode("ascii").strip()
        except UnicodeDecodeError as exc:
            raise ProtocolError(self.device, "'TRAC:DATA?' reply is not ASCII (garbled line?): "
                                             f"{bytes(raw[:60])!r}...") from exc

    def _restore_trigger_model(self) -> None:
        """Back to one reading per trigger (what :meth:`read` expects), the buffer feed off."""
        for step in ("TRAC:FEED:CONT NEV", "ARM:SOUR IMM", "ARM:COUN 1"):
            self._command(step, self.timeout_s)

    def _abort_buffered(self, exc: BaseException) -> None:
        """After a failed buffered read: ``ABOR``, then the trigger model back; best effort, noted on ``exc``."""
        try:
            self._line.clear_input()
            self._line.write_line("ABOR")
            self._restore_trigger_model()
        except DeviceError as e:
            exc.add_note(f"{self.device}: aborting the buffered read failed too, the meter may not be idle: {e}")
            self._forget()

    # -- configuration -----------------------------------------------------------------------------
    def set_range(self, amps: float | str, timeout_s: float | None = None) -> float | str:
        """Select a fixed range (one of :data:`RANGES_A`, amperes full scale) or ``"auto"``.

        The value is validated before anything is sent: outside [2e-9, 2e-2] A is a
        :class:`~drivers.errors.LimitError`; inside but not a decade range a
        :class:`ValueError` listing the ranges. Returns the range read back.
        """
        if isinstance(amps, str):
            if amps.strip().lower() != "auto":
                raise ValueError(f"{self.device}: range {amps!r} is neither 'auto' nor a number of amperes")
            deadline = self._deadline(timeout_s)
            with self._lock:
                self._command("RANG:AUTO ON", self._left(deadline))
                if not self._query_bool("RANG:AUTO?", self._left(deadline)):
                    raise HardwareFault(self.device, "auto range still OFF after 'RANG:AUTO ON'")
                self._range = "auto"
            return "auto"
        value = float(amps)
        inside = RANGES_A[0] * (1 - _RANGE_REL_TOL) <= value <= RANGES_A[-1] * (1 + _RANGE_REL_TOL)
        if not (math.isfinite(value) and inside):
            raise LimitError(self.device, "range", value, RANGES_A[0], RANGES_A[-1], "A")
        match = [r for r in RANGES_A if math.isclose(value, r, rel_tol=_RANGE_REL_TOL)]
        if not match:
            allowed = ", ".join(f"{r:g}" for r in RANGES_A)
            raise ValueError(f"{self.device}: range {value:g} A is not one of the instrument's ranges "
                             f"[{allowed}] A (or 'auto')")
        rng = match[0]
        deadline = self._deadline(timeout_s)
        with self._lock:
            self._command(f"RANG {rng:.0e}".replace("e-0", "e-"), self._left(deadline))
            back = self._query_float("RANG?", self._left(deadline))
            if not math.isclose(back, rng, rel_tol=_RANGE_REL_TOL):
                raise HardwareFault(self.device, f"range reads back {back:g} A after setting {rng:g} A")
            self._range = rng
        return rng

    def set_nplc(self, nplc: float, timeout_s: float | None = None) -> float:
        """Set the integration time in power-line cycles, 0.01 ... 60 (validated before sending).

        Returns the value read back. One conversion lasts ``nplc / f_mains`` seconds.
        """
        n = float(nplc)
        if not (math.isfinite(n) and NPLC_MIN <= n <= NPLC_MAX):
            raise LimitError(self.device, "NPLC", n, NPLC_MIN, NPLC_MAX, "power-line cycles")
        deadline = self._deadline(timeout_s)
        with self._lock:
            self._command(f"NPLC {n:g}", self._left(deadline))
            back = self._query_float("NPLC?", self._left(deadline))
            if not math.isclose(back, n, rel_tol=1e-3):
                raise HardwareFault(self.device, f"NPLC reads back {back:g} after setting {n:g}")
            self._nplc = back
        return back

    def integration_limits_s(self) -> tuple[float, float]:
        """The integration times [s] :meth:`set_integration_s` accepts on this mains frequency."""
        return integration_limits_s(self.line_frequency_hz)

    def set_integration_s(self, seconds: float, timeout_s: float | None = None) -> float:
        """Integrate each reading over ``seconds``: NPLC = seconds × mains frequency, read back.

        Returns the integration time read back [s] (the NPLC read back / mains frequency).

        Raises
        ------
        LimitError
            ``seconds`` outside :meth:`integration_limits_s` (NPLC 0.01 ... 50 at 50 Hz,
            0.01 ... 60 at 60 Hz); nothing is sent.
        Keithley6485Error, HardwareFault
            The instrument refuses the NPLC or reads back another.
        """
        s = float(seconds)
        f = self.line_frequency_hz
        lo_n, hi_n = nplc_limits(f)
        lo, hi = lo_n / f, hi_n / f
        # a hair of tolerance: 1/60 s at 60 Hz is NPLC 1, whatever the float rounding says
        if not (math.isfinite(s) and lo * (1 - 1e-9) <= s <= hi * (1 + 1e-9)):
            exc = LimitError(self.device, "integration time", s, lo, hi, "s")
            exc.args = (f"{exc.args[0]} (NPLC {lo_n:g} ... {hi_n:g} at {f} Hz mains)",)
            raise exc
        nplc = min(max(s * f, lo_n), hi_n)
        back = self.set_nplc(float(f"{nplc:.6g}"), timeout_s)
        return back / f

    def set_zero_check(self, on: bool, timeout_s: float | None = None) -> None:
        """Zero check on (input shunted, safe for changing connections) or off (measuring)."""
        deadline = self._deadline(timeout_s)
        with self._lock:
            self._command(f"SYST:ZCH {'ON' if on else 'OFF'}", self._left(deadline))
            if self._query_bool("SYST:ZCH?", self._left(deadline)) != bool(on):
                raise HardwareFault(self.device, f"zero check did not turn {'ON' if on else 'OFF'}")
            self._zero_check = bool(on)

    def zero_correct(self, timeout_s: float = 10.0) -> None:
        """Run the manual's zero-correction sequence; leaves auto range on, zero check off.

        Each step is followed by ``SYST:ERR?``, so a failing step is named. ``INIT`` takes
        one conversion, so ``timeout_s`` must cover the default integration time.
        The instrument is reset (``*RST``): NPLC returns to its default.
        """
        steps = ("*RST", "SYST:ZCH ON", "RANG 2e-9", "INIT", "SYST:ZCOR:ACQ", "SYST:ZCOR ON", "RANG:AUTO ON",
                 "SYST:ZCH OFF")
        deadline = self._deadline(timeout_s)
        with self._lock:
            self._forget()
            for step in steps:
                self._command(step, self._left(deadline))
            self._range, self._zero_check, self._zero_corrected = "auto", False, True
        log.info("%s: zero correction done", self.device)

    # -- life cycle -------------------------------------------------------------------------------
    def _make_safe(self) -> None:
        """On :meth:`close`: zero check ON (see the module docstring) before the port closes.

        If the instrument does not confirm zero check, the port is closed anyway and the
        error is raised, so the caller knows the meter was not left safe.
        """
        self.set_zero_check(True, self.timeout_s)
