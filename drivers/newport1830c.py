"""Newport 1830-C optical power meter over RS-232: the :class:`~drivers.roles.Detector` role.

The same role as :mod:`drivers.keithley6485` over a quite different command set: single
letters instead of SCPI, set commands that are never answered, errors reported only in a
status byte, and readings without a unit.

Protocol — what we rely on and where it comes from
---------------------------------------------------
Newport 1830-C User's Manual (section on computer interfacing; its ``Q?`` page is
quoted below), docs/hardware.md, and two public drivers that were run against real meters
(rust-daq's hardware notes, pymodaq_plugins_urashg). RS-232 at 9600 baud, 8N1, no
handshake; commands end with LF (hardware-verified; CR LF replies are read as well).

- Set commands (``R0``, ``W633``, ``F2``, ``Z1``, ``U1``, ``C``) get **no reply**
  (hardware-verified). So after each one this driver asks ``Q?`` and reads the setting
  back; the meter's only error report is the status byte.
- ``Q?`` answers the status byte as a decimal number 0 ... 255 (manual: "Returns: 0 -
  255", examples ``01``, ``8``, ``144``). Bits: 0 parameter error, 1 command error,
  2 saturation (input saturates the photodetector), 3 over-range (input exceeds the
  range), 4 message available, 5 busy (auto-ranging or powering up), 6 service request,
  7 read done. ``C`` clears it.
- ``D?`` answers the reading in the present units; in watts, scientific notation as
  ``+.75E-9`` or ``5E-9`` (both seen on hardware). Every :meth:`Newport1830C.read` is
  ``D?`` then ``Q?``: saturation or over-range raise :class:`~drivers.errors.OverRangeError`
  (after ``C``, since we do not know whether those bits are sticky), busy waits and retries.
- ``R0`` auto range, ``R1`` ... ``R8`` fixed; ``R?`` answers the range in use.
- ``W<nm>`` wavelength in whole nanometres (``W633``, unpadded, as the drivers above
  send it); ``W?`` answers it. The valid span is the detector's (818-SL: 400 ... 1100 nm),
  so it is a constructor parameter.
- ``F1`` / ``F2`` / ``F3`` filter slow (average of 16) / medium (average of 4) / fast
  (none); ``F?``. ``Z1`` takes the present reading as zero and subtracts it from then on,
  ``Z0`` switches that off; ``Z?``. ``U1`` watts (``U2`` dB, ``U3`` dBm, ``U4`` REL); ``U?``.
- :meth:`Newport1830C.set_integration_s` sets a campaign's exposure as the averaging
  filter: the one averaging the most samples (:data:`FILTER_SAMPLES`, ``sample_period_s``
  apart) whose window still fits in the exposure (:func:`integration_window_s`, which the
  planner's time estimate uses too), sent with ``F`` and read back with ``F?``.

Assumptions we could not check: there is no identification query (``identify`` reports
the wavelength and units read back instead, which proves a 1830-C answers); command echo
is off (``E0``, the default); the meter samples every ``sample_period_s`` (0.04 s, a
constructor parameter and the rig file's ``[detector] sample_period_s``, as the emulator
does); ``R?`` under auto range answers the range in use, so ``R0``
itself is verified only through the status byte; units changed on the front panel during
a session are not noticed (``U1`` is sent and verified once, before the first use).

Readings at the fastest rate (:meth:`Newport1830C.read_buffered`, the
:class:`~drivers.roles.BufferedDetector` role, for fly scans). The 1830-C has no reading
buffer and no timer of its own that a host can read: the driver sets the fast filter
(``F3``, no averaging, so each reading is one sample of ``sample_period_s``), then asks
``D?`` (and ``Q?`` for the status byte) once per interval on its own clock, and puts the
previous filter back afterwards — also after a failure. The meter refreshes its reading
once per sample period, so an interval shorter than ``sample_period_s`` would only read the
same sample twice: it is refused before anything is sent. Each reading is timestamped by
the driver at the middle of its ``D?`` round trip; the sample it answers ended at most a
sample period before the query arrived, which lies inside the round trip, so the window's
end is estimated at *mid − period/2* with an uncertainty of ±(period/2 + round trip/2)
(at 9600 baud, with the default 0.04 s: about ±30 ms, against the Keithley's ~5 ms).

Nothing is sent on construction. The meter is passive, so :meth:`Newport1830C.close` only
closes the port.
"""

from __future__ import annotations

import logging
import math
import re
import time
from dataclasses import dataclass
from types import ModuleType
from typing import Any, Mapping

from .clock import SYSTEM_CLOCK, Clock
from .errors import DeviceError, DeviceTimeoutError, HardwareFault, LimitError, OverRangeError, ProtocolError
from .line_instrument import LineInstrument
from .readback import readback_deadline_s
from .roles import BufferedReadings, DetectorTiming, Reading

log = logging.getLogger(__name__)


def _numpy() -> ModuleType:
    """numpy, imported when buffered readings need it: ``gonio status --rig`` starts without it."""
    import numpy

    return numpy

ST_PARAM_ERR, ST_CMD_ERR, ST_SATURATED, ST_OVER_RANGE = 1 << 0, 1 << 1, 1 << 2, 1 << 3
ST_BUSY, ST_READ_DONE = 1 << 5, 1 << 7
FILTERS = {"slow": 1, "medium": 2, "fast": 3}
#: Samples each filter averages: F1 slow 16, F2 medium 4, F3 fast none (one sample).
FILTER_SAMPLES = {1: 16, 2: 4, 3: 1}
#: Seconds between the meter's samples, which its filters average (the emulator's; a real
#: 1830-C's is assumed the same).
SAMPLE_PERIOD_S = 0.04
N_RANGES = 8
#: The RS-232 rate the meter talks at (docs/hardware.md: 9600 8N1; the manual offers no other).
BAUDRATES = (9600,)
#: The fast filter (no averaging): what :meth:`Newport1830C.read_buffered` reads with.
FAST_FILTER = 3
#: Readings one :meth:`Newport1830C.read_buffered` may take (the driver keeps them, not the meter).
BUFFERED_MAX = 100_000
#: The longest interval between buffered readings [s].
BUFFERED_INTERVAL_MAX_S = 3600.0
#: Bytes on the wire per buffered reading: ``D?`` + LF, a reply such as ``+.1234E-6`` + LF,
#: ``Q?`` + LF, a status such as ``128`` + LF (for the default time budget).
_BYTES_PER_READING = 3 + 11 + 3 + 4
#: Seconds a reading costs beyond its integration (``D?`` and ``Q?`` at 9600 baud, the busy
#: check): the planner's estimate.
READOUT_S = 0.1

_NUMBER_RE = re.compile(r"^[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?$")
_INT_RE = re.compile(r"^[+-]?\d+$")


def integration_limits_s(sample_period_s: float = SAMPLE_PERIOD_S) -> tuple[float, float]:
    """The integration times [s] the filters can average over: one sample ... the slow filter's 16."""
    return min(FILTER_SAMPLES.values()) * sample_period_s, max(FILTER_SAMPLES.values()) * sample_period_s


def _within_limits(seconds: float, sample_period_s: float) -> bool:
    lo, hi = integration_limits_s(sample_period_s)
    # a hair of tolerance: 0.16 s is the medium filter's window, whatever 4 × 0.04 rounds to
    return math.isfinite(seconds) and lo * (1 - 1e-9) <= seconds <= hi * (1 + 1e-9)


def filter_for_s(seconds: float, sample_period_s: float = SAMPLE_PERIOD_S) -> int:
    """The filter code (1 slow, 2 medium, 3 fast) that :meth:`Newport1830C.set_integration_s`
    sets for an exposure of ``seconds``: the one averaging the most samples whose window
    (samples × ``sample_period_s``) fits in ``seconds``.

    Raises
    ------
    ValueError
        ``seconds`` outside :func:`integration_limits_s`.
    """
    s = float(seconds)
    if not _within_limits(s, sample_period_s):
        lo, hi = integration_limits_s(sample_period_s)
        raise ValueError(f"integration time {s:g} s is outside the limits [{lo:g}, {hi:g}] s "
                         f"(the filters average 1, 4 or 16 samples {sample_period_s:g} s apart)")
    fits = [(n, code) for code, n in FILTER_SAMPLES.items() if n * sample_period_s <= s * (1 + 1e-9)]
    return max(fits)[1]


def integration_window_s(seconds: float, sample_period_s: float = SAMPLE_PERIOD_S) -> float:
    """The window [s] the meter averages over for an exposure of ``seconds``: the samples of
    :func:`filter_for_s` × ``sample_period_s`` (with 0.04 s: 0.5 s -> 0.16 s, the medium
    filter). What :meth:`Newport1830C.set_integration_s` returns, and what the planner
    estimates a capture with.

    Raises
    ------
    ValueError
        ``seconds`` outside :func:`integration_limits_s`.
    """
    return FILTER_SAMPLES[filter_for_s(seconds, sample_period_s)] * sample_period_s


@dataclass(frozen=True)
class FilterTiming(DetectorTiming):
    """A Newport 1830-C's timing: it integrates over its averaging filter's window
    (:func:`integration_window_s` on ``sample_period_s``), not the whole exposure."""

    sample_period_s: float = SAMPLE_PERIOD_S

    def integration_s(self, exposure_s: float) -> float:
        return integration_window_s(exposure_s, self.sample_period_s)

    def integration_limits_s(self) -> tuple[float, float]:
        return integration_limits_s(self.sample_period_s)


class Newport1830CError(HardwareFault):
    """The status byte reports a parameter or command error after ``command``."""

    def __init__(self, device: str, command: str, status: int) -> None:
        self.command, self.status = command, status
        what = " and ".join(w for b, w in ((ST_PARAM_ERR, "parameter error"), (ST_CMD_ERR, "command error"))
                            if status & b)
        super().__init__(device, f"status byte {status} reports {what} after {command!r}")


def parse_power(device: str, reply: str) -> float:
    """Parse a ``D?`` reply in watts (``+.75E-9``, ``5E-9``, ``1.23E-6``).

    Raises
    ------
    ProtocolError
        Empty or not a plain decimal number (``inf``, ``nan``, units, garbage).
    """
    text = reply.strip()
    if not _NUMBER_RE.match(text):
        what = "empty reply" if not text else "malformed reply"
        raise ProtocolError(device, f"{what} to 'D?': {reply!r} (expected watts, e.g. '+.75E-9')")
    return float(text)


class Newport1830C(LineInstrument):
    """A Newport 1830-C power meter on a serial port.

    Parameters
    ----------
    port, baudrate, timeout_s, terminator, clock, name
        As :class:`~drivers.line_instrument.LineInstrument`'s: the meter's RS-232 runs at
        9600 baud, its commands end with LF; ``timeout_s`` is the default per query for
        configuration and :meth:`identify`; the clock also times the waits while it is busy.
    wavelength_limits_nm : (int, int)
        The detector's calibrated span, checked before ``W`` is sent.
    busy_poll_s : float
        Clock seconds between retries while the meter reports busy.
    sample_period_s : float
        Seconds between the meter's internal samples, which its filter averages
        (:meth:`set_integration_s`).

    Raises
    ------
    NotConnectedError
        If the port cannot be opened. Nothing is sent on construction.
    """

    kind = "newport1830c"

    @staticmethod
    def timing(options: Mapping[str, Any]) -> FilterTiming:
        """The timing of a Newport 1830-C with the rig file's ``[detector]`` ``options``
        (``sample_period_s``; its default when absent); opens nothing."""
        return FilterTiming(readout_s=READOUT_S, streams_buffered=True,
                            sample_period_s=options.get("sample_period_s", SAMPLE_PERIOD_S))

    def __init__(
        self,
        port: str,
        baudrate: int = 9600,
        timeout_s: float = 1.0,
        terminator: str = "\n",
        clock: Clock = SYSTEM_CLOCK,
        *,
        name: str = "power meter",
        wavelength_limits_nm: tuple[int, int] = (400, 1100),
        busy_poll_s: float = 0.05,
        sample_period_s: float = SAMPLE_PERIOD_S,
    ) -> None:
        self.wavelength_limits_nm = (int(wavelength_limits_nm[0]), int(wavelength_limits_nm[1]))
        self.busy_poll_s = float(busy_poll_s)
        self.sample_period_s = float(sample_period_s)
        if not (math.isfinite(self.sample_period_s) and self.sample_period_s > 0):
            raise ValueError(f"{self.label(name, port)}: sample_period_s {sample_period_s!r} must be > 0")
        self._ready = False  # status cleared and units set to watts
        self._range: int | None = None  # 0 = auto
        self._wavelength_nm: int | None = None
        self._filter: int | None = None
        super().__init__(port, name=name, baudrate=baudrate, timeout_s=timeout_s, terminator=terminator,
                         read_terminator="\n", clock=clock)

    # -- low level -------------------------------------------------------------------------------
    def _query_int(self, command: str, timeout_s: float) -> int:
        return int(self._query_reply(command, timeout_s, lambda r: _INT_RE.match(r) is not None, "an integer"))

    def status(self, timeout_s: float | None = None) -> int:
        """The status byte (``Q?``), 0 ... 255; see the module docstring for its bits."""
        with self._lock:
            value = self._query_int("Q?", self._timeout(timeout_s))
        if not 0 <= value <= 255:
            raise ProtocolError(self.device, f"status byte {value} is outside 0 ... 255")
        return value

    def _command(self, command: str, deadline: float) -> None:
        """Send a set command (no reply), then check the status byte's error bits."""
        self._line.clear_input()
        self._line.write_line(command)
        st = self.status(self._left(deadline))
        if st & (ST_PARAM_ERR | ST_CMD_ERR):
            self._line.write_line("C")  # the error bits stay until cleared
            raise Newport1830CError(self.device, command, st)

    def _setup(self, deadline: float) -> None:
        """Once per session: clear stale status bits, select watts, verify."""
        if self._ready:
            return
        self._line.clear_input()
        self._line.write_line("C")
        self._command("U1", deadline)
        units = self._query_int("U?", self._left(deadline))
        if units != 1:
            raise HardwareFault(self.device, f"units read back {units} after 'U1' (1 = watts)")
        self._ready = True

    def _set(self, letter: str, value: int, timeout_s: float | None) -> int:
        """Send the set command ``<letter><value>`` (after :meth:`_setup`), check the status
        byte, and return what ``<letter>?`` reads back; the caller compares it."""
        deadline = self._deadline(timeout_s)
        with self._lock:
            self._setup(deadline)
            self._command(f"{letter}{value}", deadline)
            return self._query_int(f"{letter}?", self._left(deadline))

    # -- Detector role --------------------------------------------------------------------------
    def identify(self, timeout_s: float = 1.0) -> str:
        """Describe the meter from what it answers (it has no identification query)."""
        deadline = self._deadline(timeout_s)
        with self._lock:
            nm = self._query_int("W?", self._left(deadline))
            units = self._query_int("U?", self._left(deadline))
        unit = {1: "W", 2: "dB", 3: "dBm", 4: "REL"}.get(units, f"units code {units}")
        return f"Newport 1830-C on {self.port}: wavelength {nm} nm, units {unit}"

    def read(self, timeout_s: float) -> Reading:
        """One reading in watts (``D?``, then ``Q?`` for over-range, saturation and busy).

        Returns
        -------
        Reading
            ``unit="W"``; ``meta`` has ``status``, ``range`` (0 = auto, None if unknown),
            ``wavelength_nm``, ``filter`` (1 slow ... 3 fast) as last set here.

        Raises
        ------
        OverRangeError
            The input exceeds the range, or saturates the detector.
        DeviceTimeoutError
            No reply, or the meter still busy at the deadline.
        ProtocolError
            A reply that is not a number.
        """
        deadline = self._deadline(timeout_s)
        busy_st = None  # the status byte of the last busy look, if the meter was busy
        with self._lock:
            self._setup(deadline)
            while True:
                try:
                    value = parse_power(self.device, self._line.query("D?", self._left(deadline)))
                    st = self.status(self._left(deadline))
                except DeviceTimeoutError as exc:
                    if busy_st is None:
                        raise
                    # The deadline passed during the look after a busy one: still busy, as far
                    # as anyone can tell (which look ran out of time depends on the machine).
                    raise DeviceTimeoutError(self.device, "still busy (auto-ranging or settling) after "
                                                          f"{timeout_s:g} s; status byte {busy_st}") from exc
                if st & (ST_SATURATED | ST_OVER_RANGE):
                    self._line.write_line("C")
                    what = "saturates the detector" if st & ST_SATURATED else "exceeds the range"
                    raise OverRangeError(self.device,
                                         f"input {what} ({value:g} W shown) on {self._describe_range(deadline)}; "
                                         f"status byte {st}")
                if st & (ST_PARAM_ERR | ST_CMD_ERR):
                    self._line.write_line("C")
                    raise Newport1830CError(self.device, "D?", st)
                if not st & ST_BUSY:
                    break
                busy_st = st
                if time.monotonic() + self.busy_poll_s >= deadline:
                    raise DeviceTimeoutError(self.device, "still busy (auto-ranging or settling) after "
                                                          f"{timeout_s:g} s; status byte {st}")
                self.clock.sleep(self.busy_poll_s)
            if not math.isfinite(value):
                raise ProtocolError(self.device, f"reading {value!r} is not finite")
            return Reading(value=value, unit="W", time_s=self.clock.now(),
                           meta={"status": st, "range": self._range, "wavelength_nm": self._wavelength_nm,
                                 "filter": self._filter})

    # -- readings at the fastest rate (fly scans) ------------------------------------------------
    def read_buffered(self, count: int, interval_s: float, timeout_s: float | None = None) -> BufferedReadings:
        """``count`` readings ``interval_s`` apart at the meter's fastest rate, host-timed.

        The meter has no buffer: the fast filter (``F3``, one sample per reading) is set, then
        each reading is a ``D?`` and a ``Q?`` at ``t_start + k × interval_s`` on the driver's
        clock (at once when the previous reading ran late), timestamped at the middle of the
        ``D?`` round trip. The filter in force before is set again afterwards, whatever
        happened (see the module notes for the timing and its uncertainty).

        Parameters
        ----------
        count : int
            1 ... :data:`BUFFERED_MAX`.
        interval_s : float
            At least ``sample_period_s`` (the meter shows a new value once per sample period).
        timeout_s : float, optional
            Wall-clock budget of the readings; default: the run's length (``count`` ×
            the longer of ``interval_s`` and the wire time of a reading) at the loaded-host
            margin, with :attr:`timeout_s` as its floor
            (:func:`drivers.readback.readback_deadline_s`). Each query waits at most
            :attr:`timeout_s`.

        Returns
        -------
        BufferedReadings
            ``values`` [W]; ``t_s`` from the first reading's window end; ``t0_s`` that end on
            the driver's clock; ``integration_s`` one sample period; ``status`` the status
            bytes (bit 5, busy, marks a reading taken while the meter auto-ranged: it is not
            to be trusted; ``meta["busy"]`` counts them); ``time_uncertainty_s`` the largest
            ±bound of a window's end; ``meta["max_lag_s"]`` how late the latest query was.

        Raises
        ------
        LimitError, ValueError
            ``count`` or ``interval_s`` outside the limits; nothing is sent.
        OverRangeError
            A reading over range or saturating the detector (names which).
        DeviceTimeoutError, ProtocolError, Newport1830CError
            A missing or malformed reply (names which reading), a command error; the filter
            is put back first, best effort (a failure doing so is noted on the error).
        """
        n = self._buffered_count(count, BUFFERED_MAX)
        dt = float(interval_s)
        if not (math.isfinite(dt) and self.sample_period_s * (1 - 1e-9) <= dt <= BUFFERED_INTERVAL_MAX_S):
            exc = LimitError(self.device, "buffered reading interval", dt, self.sample_period_s,
                             BUFFERED_INTERVAL_MAX_S, "s")
            exc.args = (f"{exc.args[0]} (the meter shows a new reading once per sample period, "
                        f"{self.sample_period_s:g} s)",)
            raise exc
        if timeout_s is not None:
            self._timeout(timeout_s)  # validated before anything is sent
        budget = self._timeout(timeout_s if timeout_s is not None else self.run_deadline_s(n, dt))
        with self._lock:
            self._line.require_open()
            deadline = self._deadline(None)
            self._setup(deadline)
            previous = self._filter if self._filter is not None else self._query_int("F?", self._left(deadline))
            if previous != FAST_FILTER:
                self.set_filter(FAST_FILTER)
            try:
                result = self._buffered_run(n, dt, budget)
            except BaseException as exc:
                self._put_filter_back(previous, exc)
                raise
            self._put_filter_back(previous, None)
        return result

    def run_deadline_s(self, count: int, interval_s: float) -> float:
        """Wall-clock seconds for ``count`` host-timed readings ``interval_s`` apart: each the
        longer of the interval and its queries' wire time (they go out on the interval's
        clock, so the two overlap), at the loaded-host margin, with :attr:`timeout_s` as its
        floor (:func:`drivers.readback.readback_deadline_s`)."""
        wire_s = _BYTES_PER_READING * 10 / self.baudrate
        return readback_deadline_s(count, per_reading_s=max(interval_s, wire_s), floor_s=self.timeout_s)

    def _put_filter_back(self, previous: int, exc: BaseException | None) -> None:
        """Set the filter in force before a buffered read; after a failure best effort, noted on ``exc``."""
        if previous == FAST_FILTER and self._filter == FAST_FILTER:
            return
        try:
            self._line.clear_input()  # a late reply to the failed query must not answer F?
            self.set_filter(previous)
        except DeviceError as e:
            if exc is None:
                raise
            exc.add_note(f"{self.device}: putting the filter back to F{previous} failed too: {e}")
            self._filter = None

    def _buffered_run(self, n: int, dt: float, budget: float) -> BufferedReadings:
        np = _numpy()
        period = self.sample_period_s
        values, mids, status = np.empty(n), np.empty(n), np.zeros(n, dtype=np.int64)
        worst_rtt = max_lag = 0.0
        busy = 0
        t_start = self.clock.now()
        deadline = time.monotonic() + budget
        for k in range(n):
            lag = self.clock.now() - (t_start + k * dt)
            if lag < 0:
                self.clock.sleep(-lag)
            max_lag = max(max_lag, lag)
            try:
                t_send = self.clock.now()
                reply = self._line.query("D?", min(self.timeout_s, self._left(deadline)))
                t_reply = self.clock.now()
                value = parse_power(self.device, reply)
                st = self.status(min(self.timeout_s, self._left(deadline)))
            except (DeviceTimeoutError, ProtocolError) as e:
                raise type(e)(self.device, f"buffered reading {k + 1} of {n}: "
                                           f"{str(e).removeprefix(self.device + ': ')}") from e
            if st & (ST_SATURATED | ST_OVER_RANGE):
                self._line.write_line("C")
                what = "saturates the detector" if st & ST_SATURATED else "exceeds the range"
                raise OverRangeError(self.device, f"buffered reading {k + 1} of {n}: input {what} ({value:g} W shown) "
                                     f"on {self._describe_range(deadline)}; status byte {st}")
            if st & (ST_PARAM_ERR | ST_CMD_ERR):
                self._line.write_line("C")
                raise Newport1830CError(self.device, "D?", st)
            if not math.isfinite(value):
                raise ProtocolError(self.device, f"buffered reading {k + 1} of {n}: {value!r} is not finite")
            busy += bool(st & ST_BUSY)
            values[k], mids[k], status[k] = value, 0.5 * (t_send + t_reply), st
            worst_rtt = max(worst_rtt, t_reply - t_send)
        ends = mids - 0.5 * period  # the answered sample ended within a period before the query came
        return BufferedReadings(values=values, t_s=ends - ends[0], unit="W", status=status, interval_s=dt,
                                host_time_s=t_start, t0_s=float(ends[0]), integration_s=period,
                                time_uncertainty_s=0.5 * period + 0.5 * worst_rtt, suspect=(status & ST_BUSY) != 0,
                                meta={"filter": FAST_FILTER, "range": self._range, "wavelength_nm": self._wavelength_nm,
                                      "busy": busy, "max_lag_s": max_lag, "sample_period_s": period})

    def _describe_range(self, deadline: float) -> str:
        try:  # best effort: the over-range report must not become a different error
            active = self._query_int("R?", self._left(deadline))
        except DeviceError:
            active = None
        mode = {None: "", 0: "auto "}.get(self._range, "fixed ")
        return f"{mode}range R{active if active is not None else '?'}"

    # -- configuration ----------------------------------------------------------------------------
    def set_range(self, rng: int | str, timeout_s: float | None = None) -> int:
        """``"auto"`` (``R0``) or a fixed range 1 ... 8 (``R1`` ... ``R8``); validated before sending.

        Returns the range in use as read back (``R?``).
        """
        if isinstance(rng, str):
            if rng.strip().lower() != "auto":
                raise ValueError(f"{self.device}: range {rng!r} is neither 'auto' nor an integer 1 ... {N_RANGES}")
            n = 0
        else:
            if isinstance(rng, bool) or not float(rng).is_integer():
                raise ValueError(f"{self.device}: range {rng!r} must be 'auto' or an integer 1 ... {N_RANGES}")
            n = int(rng)
            if not 1 <= n <= N_RANGES:
                raise LimitError(self.device, "range", n, 1, N_RANGES)
        with self._lock:
            active = self._set("R", n, timeout_s)
            if n and active != n:
                raise HardwareFault(self.device, f"range reads back R{active} after 'R{n}'")
            self._range = n
        return active

    def set_wavelength(self, nm: float, timeout_s: float | None = None) -> int:
        """Set the wavelength in whole nanometres within ``wavelength_limits_nm``; returns the read-back."""
        value = float(nm)
        lo, hi = self.wavelength_limits_nm
        if not (math.isfinite(value) and lo <= value <= hi):
            raise LimitError(self.device, "wavelength", value, lo, hi, "nm")
        if not value.is_integer():
            raise ValueError(f"{self.device}: wavelength {value:g} nm must be a whole number of nm "
                             "(the meter takes integers)")
        n = int(value)
        with self._lock:
            back = self._set("W", n, timeout_s)
            if back != n:
                raise HardwareFault(self.device, f"wavelength reads back {back} nm after 'W{n}'")
            self._wavelength_nm = n
        return n

    def set_filter(self, mode: str | int, timeout_s: float | None = None) -> int:
        """Averaging filter: ``"slow"`` (16) / ``"medium"`` (4) / ``"fast"`` (none), or 1 / 2 / 3."""
        if isinstance(mode, str):
            code = FILTERS.get(mode.strip().lower())
            if code is None:
                raise ValueError(f"{self.device}: filter {mode!r} is not one of {sorted(FILTERS)} (or 1, 2, 3)")
        elif isinstance(mode, int) and not isinstance(mode, bool) and mode in (1, 2, 3):
            code = mode
        else:
            raise ValueError(f"{self.device}: filter {mode!r} is not one of {sorted(FILTERS)} (or 1, 2, 3)")
        with self._lock:
            back = self._set("F", code, timeout_s)
            if back != code:
                raise HardwareFault(self.device, f"filter reads back F{back} after 'F{code}'")
            self._filter = code
        return code

    def integration_limits_s(self) -> tuple[float, float]:
        """The integration times [s] :meth:`set_integration_s` accepts: one sample ... the slow filter's 16."""
        return integration_limits_s(self.sample_period_s)

    def set_integration_s(self, seconds: float, timeout_s: float | None = None) -> float:
        """Average over as much of ``seconds`` as the filters allow; returns the window set [s].

        The filter averaging the most samples whose window (samples × ``sample_period_s``)
        fits in ``seconds`` (:func:`filter_for_s`): with 0.04 s, 0.04 ... 0.16 s is fast
        (0.04 s), 0.16 ... 0.64 s medium (0.16 s), 0.64 s slow. Set with ``F`` and read back;
        the window returned is :func:`integration_window_s` of ``seconds``.

        Raises
        ------
        LimitError
            ``seconds`` outside :meth:`integration_limits_s`; nothing is sent.
        """
        s = float(seconds)
        if not _within_limits(s, self.sample_period_s):
            lo, hi = self.integration_limits_s()
            exc = LimitError(self.device, "integration time", s, lo, hi, "s")
            exc.args = (f"{exc.args[0]} (the filters average 1, 4 or 16 samples {self.sample_period_s:g} s apart)",)
            raise exc
        back = self.set_filter(filter_for_s(s, self.sample_period_s), timeout_s)  # read back: back is the code sent
        return FILTER_SAMPLES[back] * self.sample_period_s

    def zero_correct(self, timeout_s: float | None = None) -> None:
        """``Z1``: take the present reading as zero. Block the light first (e.g. a shutter)."""
        self._set_zero(True, timeout_s)

    def clear_zero(self, timeout_s: float | None = None) -> None:
        """``Z0``: stop subtracting the zero."""
        self._set_zero(False, timeout_s)

    def _set_zero(self, on: bool, timeout_s: float | None) -> None:
        with self._lock:
            back = self._set("Z", int(on), timeout_s)
            if back != int(on):
                raise HardwareFault(self.device, f"zero reads back Z{back} after 'Z{int(on)}'")

    # The meter is passive: :meth:`close` (LineInstrument's) only closes the port.
