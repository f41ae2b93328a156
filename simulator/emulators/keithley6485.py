"""Keithley 6485 picoammeter on a pty, speaking its SCPI subset over "RS-232".

What is modelled (Keithley 6485 Instruction Manual, sections on SCPI, ranges, zero check
and zero correct; docs/hardware.md "Photocell and power meters"):

- ``*IDN?``, ``*RST``, ``*CLS``, ``*OPC?``; ``SYST:ERR?`` with an error queue (10 deep,
  ``-350,"Queue overflow"``). An unknown header queues ``-113,"Undefined header"``; a bad
  boolean ``-224,"Illegal parameter value"``; a number out of range
  ``-222,"Parameter data out of range"``; a missing argument ``-109,"Missing parameter"``.
- ``SYST:ZCH ON|OFF`` (zero check: the input is shunted, only the meter's own offset is
  read), ``SYST:ZCOR ON|OFF``, ``SYST:ZCOR:ACQ`` (takes the last reading as the correction;
  only allowed with zero check on, else ``-221,"Settings conflict"`` — an emulator choice
  that keeps a driver honest about the documented order).
- ``RANG <amps>`` (picks the smallest range that holds the value, as the instrument does;
  turns auto range off), ``RANG?``, ``RANG:AUTO ON|OFF``, ``RANG:AUTO?``; optional
  ``SENS:``/``CURR:`` prefixes and long forms (``SYSTem:ZCHeck``) are accepted.
- ``NPLC <n>`` (0.01 ... 60 at 60 Hz, 0.01 ... 50 at 50 Hz: :func:`drivers.keithley6485.nplc_limits`),
  ``NPLC?``. A conversion lasts
  ``nplc / line_frequency_hz`` seconds of the injected clock: a
  :class:`~simulator.clock.VirtualClock` advances, a :class:`~drivers.clock.SystemClock`
  really waits.
- ``INIT`` (one conversion into the reading buffer), ``READ?`` (convert and return),
  ``FETC?`` (the last reading). Replies have the default elements READ, UNIT, TIME, STAT:
  ``+1.040564E-06A,+2.236299E+02,+0.000000E+00``. A reading beyond 105 % of the fixed range
  (or of the 20 mA range under auto range) reads ``±9.9E37`` with status bit 0 (OFLO) set.
  The timestamp is clock seconds since power-on, wrapping at 99,999.99 s as documented.
- The trigger model, as far as a buffered, timed acquisition needs it (the driver's
  :meth:`~drivers.keithley6485.Keithley6485.read_buffered`): ``ARM:SOUR IMM|TIM``,
  ``ARM:TIM <s>`` (0.001 ... 99999.999 s), ``ARM:COUN <n>`` and ``TRIG:COUN <n>`` (1 ... 2500),
  ``TRIG:DEL <s>`` (0 ... 999.9998 s), ``TRIG:SOUR IMM``, and their queries. ``INIT`` and
  ``READ?`` run it: ARM:COUN × TRIG:COUN conversions; with ``ARM:SOUR TIM`` the arm events
  come every ARM:TIM seconds of the clock from the ``INIT`` on (the first at once; an event
  that comes while a conversion is still running is taken when it ends), each conversion
  after TRIG:DEL. ``READ?`` answers all of the run's readings, comma-separated. The run is
  done inside the command, so a command sent meanwhile waits for it to end, as the real
  instrument queues commands while it measures (with a VirtualClock the run takes no real
  time). ``ABOR`` is accepted (the emulated meter is always idle between commands).
- The buffer: ``TRAC:CLE``, ``TRAC:POIN <n>`` (1 ... 2500), ``TRAC:POIN?``,
  ``TRAC:POIN:ACT?``, ``TRAC:FEED SENS``, ``TRAC:FEED:CONT NEXT|NEV`` (NEXT stores the run's
  readings until ``TRAC:POIN`` are held, then turns itself back to NEV, as the manual says),
  ``TRAC:TST:FORM ABS|DELT`` (timestamps from the first reading in the buffer, or from the
  previous one), ``TRAC:DATA?`` (every stored reading; an empty buffer queues
  ``-230,"Data corrupt or stale"``). ``*RST`` does not touch the TRACe settings (the manual's
  note), and resets the trigger model and ``FORM:ELEM``.
- ``FORM:ELEM`` with any of READ, UNIT, TIME, STAT (default all four) shapes the replies of
  ``READ?``, ``FETC?`` and ``TRAC:DATA?``.

Power-on state is the ``*RST`` state as the emulator assumes it: zero check ON, zero correct
OFF, auto range ON, NPLC 6 (5 at 50 Hz).

The signal comes from ``reading_source(now_s) -> amperes``, or, from a source that takes a
window, ``reading_source(now_s, window_s)``: the mean over the integration that ends at
``now_s`` (the EmulatedBench's, which integrates along moving arms, so a fly scan's smear is
real on the wire); the simulated gantry plugs its BRDF model in there. ``offset_a`` is the
meter's input offset, which zero correction removes.
"""

from __future__ import annotations

import math
import re
from typing import Callable, Literal

from drivers.clock import SYSTEM_CLOCK, Clock
from drivers.keithley6485 import nplc_limits

from .line import LineEmulator, best_range, fmt_sci, parse_bool, window_mean

RANGES_A = (2e-9, 2e-8, 2e-7, 2e-6, 2e-5, 2e-4, 2e-3, 2e-2)
OVERRANGE = 1.05  # the 6485 reads up to 105 % of full scale before overflow
OVERFLOW = 9.9e37
TIMER_WRAP_S = 100_000.0
STATUS_OFLO = 1 << 0

DEFAULT_IDN = "KEITHLEY INSTRUMENTS INC.,MODEL 6485,0000000,EMULATED"

# Long SCPI node names -> the short forms the dispatcher uses.
_LONG = {
    "SYSTEM": "SYST", "ZCHECK": "ZCH", "ZCORRECT": "ZCOR", "ACQUIRE": "ACQ", "ERROR": "ERR",
    "RANGE": "RANG", "NPLCYCLES": "NPLC", "INITIATE": "INIT", "FETCH": "FETC", "SENSE": "SENS",
    "CURRENT": "CURR", "SENS1": "SENS",
    "TRIGGER": "TRIG", "COUNT": "COUN", "DELAY": "DEL", "SOURCE": "SOUR", "TIMER": "TIM",
    "TRACE": "TRAC", "POINTS": "POIN", "ACTUAL": "ACT", "CONTROL": "CONT", "TSTAMP": "TST",
    "FORMAT": "FORM", "ELEMENTS": "ELEM", "CLEAR": "CLE", "ABORT": "ABOR", "DATA": "DATA",
}
BUFFER_MAX = 2500  # TRAC:POIN, ARM:COUN and TRIG:COUN: 1 ... 2500
ARM_TIMER_S = (0.001, 99999.999)
TRIG_DELAY_S = (0.0, 999.9998)
_ELEMENTS = ("READ", "UNIT", "TIME", "STAT")
_ELEM_ALIASES = {"READ": "READ", "READING": "READ", "UNIT": "UNIT", "UNITS": "UNIT", "TIME": "TIME", "STAT": "STAT",
                 "STATUS": "STAT"}
_NUM = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


class ScpiError(Exception):
    def __init__(self, code: int, text: str):
        super().__init__(f'{code},"{text}"')
        self.code, self.text = code, text


class Keithley6485Emulator(LineEmulator):
    """An emulated Keithley 6485.

    Parameters
    ----------
    reading_source : callable(now_s) -> float
        The input current in amperes at clock time ``now_s``.
    clock : Clock
        Time for conversions and timestamps (share a VirtualClock with the driver to make
        integration time virtual).
    line_frequency_hz : {50, 60}
        Mains frequency; sets the NPLC limits and the conversion time.
    offset_a : float
        Input offset current in amperes, seen with or without zero check, removed by zero
        correction.
    idn : str
        The ``*IDN?`` reply.
    """

    name = "keithley6485-emulator"

    def __init__(
        self,
        reading_source: Callable[[float], float] = lambda now_s: 0.0,
        *,
        clock: Clock = SYSTEM_CLOCK,
        line_frequency_hz: int = 60,
        offset_a: float = 0.0,
        idn: str = DEFAULT_IDN,
    ) -> None:
        if line_frequency_hz not in (50, 60):
            raise ValueError(f"{self.name}: line_frequency_hz {line_frequency_hz!r} must be 50 or 60")
        self.reading_source = reading_source
        self.clock = clock
        self.line_frequency_hz = line_frequency_hz
        self.nplc_min, self.nplc_max = nplc_limits(line_frequency_hz)  # the driver's statement of the limits
        self.offset_a = float(offset_a)
        self.idn = idn
        self._t0 = clock.now()
        self.errors: list[tuple[int, str]] = []
        # The buffer's power-on state (*RST leaves it alone). Each entry: (clock time, value, status).
        self.buffer: list[tuple[float, float, int]] = []
        self.trace_points = 100
        self.trace_feed = "SENS"
        self.trace_control = "NEV"
        self.trace_tstamp = "ABS"
        self.runs = 0  # trigger-model runs (INIT or READ?)
        self.reset()
        self.conversions = 0
        super().__init__(terminator=b"\n", reply_terminator=b"\n")

    # -- state ------------------------------------------------------------------------------
    def reset(self) -> None:
        """The ``*RST`` state (also the power-on state); the error queue is kept."""
        self.zero_check = True
        self.zero_correct = False
        self.zcor_value_a = 0.0
        self.auto_range = True
        self.range_a = RANGES_A[-1]
        self.nplc = 6.0 if self.line_frequency_hz == 60 else 5.0
        self.last_reading: str | None = None
        self.last_raw_a: float | None = None  # before zero correction: what SYST:ZCOR:ACQ takes
        # the trigger model and the output format
        self.arm_source = "IMM"
        self.arm_timer_s = 0.1
        self.arm_count = 1
        self.trig_count = 1
        self.trig_delay_s = 0.0
        self.elements: tuple[str, ...] = _ELEMENTS

    def _push_error(self, code: int, text: str) -> None:
        if len(self.errors) >= 10:
            self.errors[-1] = (-350, "Queue overflow")
        else:
            self.errors.append((code, text))

    # -- the measurement ----------------------------------------------------------------------
    def _convert(self, begin_s: float | None = None) -> str:
        """One A/D conversion: wait the integration time, then format the reading: the input
        averaged over the integration (:func:`~simulator.emulators.line.window_mean`).

        ``begin_s``: when the conversion began on the instrument's own timing (an arm timer's
        event): it ends one integration after that, however late this emulator's thread got
        here, and the reading is stamped then. Default: it begins now."""
        integration = self.nplc / self.line_frequency_hz
        if begin_s is None:
            self.clock.sleep(integration)
            now = self.clock.now()
        else:
            now = begin_s + integration
            if now > self.clock.now():
                self.clock.sleep(now - self.clock.now())
        self.conversions += 1
        signal = 0.0 if self.zero_check else window_mean(self.reading_source, now, integration)
        raw = signal + self.offset_a
        self.last_raw_a = raw
        value = raw - (self.zcor_value_a if self.zero_correct else 0.0)
        if self.auto_range:
            fit = best_range(raw, RANGES_A, OVERRANGE)
            if fit is not None:
                self.range_a = fit
            overflow = fit is None
        else:
            overflow = abs(raw) > self.range_a * OVERRANGE
        status = 0
        if overflow or not math.isfinite(value):
            value = math.copysign(OVERFLOW, raw if math.isfinite(raw) else 1.0)
            status |= STATUS_OFLO
        stamp = (now - self._t0) % TIMER_WRAP_S
        self.last_reading = self._format(value, stamp, status)
        if self.trace_control == "NEXT":
            if len(self.buffer) < self.trace_points:
                self.buffer.append((now, value, status))
            if len(self.buffer) >= self.trace_points:
                self.trace_control = "NEV"  # full: the manual's asterisk annunciator goes off
        return self.last_reading

    def _format(self, value: float, stamp: float, status: int) -> str:
        """One reading in the ``FORM:ELEM`` elements (UNIT is the ``A`` after the reading)."""
        parts: list[str] = []
        for e in _ELEMENTS:
            if e not in self.elements:
                continue
            if e == "READ":
                parts.append(fmt_sci(value))
            elif e == "UNIT":
                if parts and "READ" in self.elements:
                    parts[-1] += "A"
                else:
                    parts.append("A")
            elif e == "TIME":
                parts.append(fmt_sci(stamp))
            else:
                parts.append(fmt_sci(float(status)))
        return ",".join(parts)

    def _trigger_run(self) -> list[str]:
        """Run the trigger model once (``INIT``/``READ?``): its readings, formatted.

        With ``ARM:SOUR TIM`` the conversions keep the instrument's own timing: each begins at
        its timer event (or, if a conversion still runs then, when that one ends) plus
        TRIG:DEL, on that schedule and not after whatever time this emulator took to compute
        the previous reading: a loaded host delays the replies, never the meter's clock."""
        self.runs += 1
        start = self.clock.now()
        integration = self.nplc / self.line_frequency_hz
        busy_until = start  # when the previous conversion ends, on the instrument's schedule
        out: list[str] = []
        for k in range(self.arm_count):
            if self.arm_source != "TIM":
                for _ in range(self.trig_count):
                    if self.trig_delay_s > 0:
                        self.clock.sleep(self.trig_delay_s)
                    out.append(self._convert())
                continue
            event = start + k * self.arm_timer_s
            if event > self.clock.now():
                self.clock.sleep(event - self.clock.now())
            for _ in range(self.trig_count):
                begin = max(event, busy_until) + self.trig_delay_s
                out.append(self._convert(begin))
                busy_until = event = begin + integration  # the arm's further triggers follow at once
        return out

    def _trace_data(self) -> str:
        if not self.buffer:
            raise ScpiError(-230, "Data corrupt or stale")
        first = self.buffer[0][0]
        parts = []
        prev = first
        for t, value, status in self.buffer:
            stamp = (t - first) if self.trace_tstamp == "ABS" else (t - prev)
            prev = t
            parts.append(self._format(value, stamp, status))
        return ",".join(parts)

    # -- command dispatch -----------------------------------------------------------------------
    def execute(self, command: str) -> str | None:
        try:
            return self._execute(command)
        except ScpiError as e:
            self._push_error(e.code, e.text)
            return None

    def _execute(self, command: str) -> str | None:
        header, _, arg = command.partition(" ")
        arg = arg.strip()
        h = _normalize(header)
        if h == "*IDN?":
            return self.idn
        if h == "*RST":
            self.reset()
            return None
        if h == "*CLS":
            self.errors.clear()
            return None
        if h == "*OPC?":
            return "1"
        if h in ("SYST:ERR?", "SYST:ERR:NEXT?"):
            code, text = self.errors.pop(0) if self.errors else (0, "No error")
            return f'{code},"{text}"'
        if h in ("SYST:ZCH", "SYST:ZCOR"):
            on = _bool_arg(arg)
            if h == "SYST:ZCH":
                self.zero_check = on
            else:
                self.zero_correct = on
            return None
        if h == "SYST:ZCH?":
            return "1" if self.zero_check else "0"
        if h == "SYST:ZCOR?":
            return "1" if self.zero_correct else "0"
        if h == "SYST:ZCOR:ACQ":
            if not self.zero_check:
                raise ScpiError(-221, "Settings conflict")
            if self.last_raw_a is None:
                self._convert()
            assert self.last_raw_a is not None  # _convert records it
            self.zcor_value_a = self.last_raw_a
            return None
        if h == "RANG":
            value = _num_arg(arg)
            fit = best_range(value, RANGES_A, 1.0)
            if fit is None or value < 0:
                raise ScpiError(-222, "Parameter data out of range")
            self.range_a, self.auto_range = fit, False
            return None
        if h == "RANG?":
            return fmt_sci(self.range_a)
        if h == "RANG:AUTO":
            self.auto_range = _bool_arg(arg)
            return None
        if h == "RANG:AUTO?":
            return "1" if self.auto_range else "0"
        if h == "NPLC":
            n = _num_arg(arg)
            if not self.nplc_min <= n <= self.nplc_max:
                raise ScpiError(-222, "Parameter data out of range")
            self.nplc = n
            return None
        if h == "NPLC?":
            return fmt_sci(self.nplc)
        if h == "INIT":
            self._trigger_run()
            return None
        if h == "READ?":
            return ",".join(self._trigger_run())
        if h == "ABOR":
            return None  # always idle between commands: nothing to stop
        reply = self._trigger_or_trace(h, arg)
        if reply is not False:
            return reply
        if h == "FETC?":
            if self.last_reading is None:
                raise ScpiError(-230, "Data corrupt or stale")
            return self.last_reading
        raise ScpiError(-113, "Undefined header")


    def _trigger_or_trace(self, h: str, arg: str) -> str | None | Literal[False]:
        """The ARM/TRIG, TRAC and FORM commands; False when ``h`` is none of them."""
        if h == "ARM:SOUR":
            self.arm_source = _choice_arg(arg, {"IMM": "IMM", "IMMEDIATE": "IMM", "TIM": "TIM", "TIMER": "TIM"})
            return None
        if h == "ARM:SOUR?":
            return self.arm_source
        if h == "ARM:TIM":
            self.arm_timer_s = _num_in(arg, *ARM_TIMER_S)
            return None
        if h == "ARM:TIM?":
            return fmt_sci(self.arm_timer_s)
        if h in ("ARM:COUN", "TRIG:COUN", "TRAC:POIN"):
            n = _num_in(arg, 1, BUFFER_MAX)
            if not float(n).is_integer():
                raise ScpiError(-222, "Parameter data out of range")
            if h == "ARM:COUN":
                self.arm_count = int(n)
            elif h == "TRIG:COUN":
                self.trig_count = int(n)
            else:
                self.trace_points = int(n)
            return None
        if h == "ARM:COUN?":
            return fmt_sci(float(self.arm_count))
        if h == "TRIG:COUN?":
            return fmt_sci(float(self.trig_count))
        if h == "TRIG:DEL":
            self.trig_delay_s = _num_in(arg, *TRIG_DELAY_S)
            return None
        if h == "TRIG:DEL?":
            return fmt_sci(self.trig_delay_s)
        if h == "TRIG:SOUR":
            _choice_arg(arg, {"IMM": "IMM", "IMMEDIATE": "IMM"})
            return None
        if h == "TRIG:SOUR?":
            return "IMM"
        if h == "TRAC:CLE":
            self.buffer.clear()
            return None
        if h == "TRAC:POIN?":
            return str(self.trace_points)
        if h == "TRAC:POIN:ACT?":
            return str(len(self.buffer))
        if h == "TRAC:FEED":
            self.trace_feed = _choice_arg(arg, {"SENS": "SENS", "SENS1": "SENS", "SENSE": "SENS", "SENSE1": "SENS"})
            return None
        if h == "TRAC:FEED?":
            return self.trace_feed
        if h == "TRAC:FEED:CONT":
            self.trace_control = _choice_arg(arg, {"NEXT": "NEXT", "NEV": "NEV", "NEVER": "NEV"})
            return None
        if h == "TRAC:FEED:CONT?":
            return self.trace_control
        if h == "TRAC:TST:FORM":
            self.trace_tstamp = _choice_arg(arg, {"ABS": "ABS", "ABSOLUTE": "ABS", "DELT": "DELT", "DELTA": "DELT"})
            return None
        if h == "TRAC:TST:FORM?":
            return self.trace_tstamp
        if h == "TRAC:DATA?":
            return self._trace_data()
        if h == "FORM:ELEM":
            if not arg:
                raise ScpiError(-109, "Missing parameter")
            names = [_ELEM_ALIASES.get(x.strip().upper()) for x in arg.split(",")]
            if any(n is None for n in names):
                raise ScpiError(-224, "Illegal parameter value")
            self.elements = tuple(e for e in _ELEMENTS if e in names)
            return None
        if h == "FORM:ELEM?":
            return ",".join(self.elements)
        return False


def _choice_arg(arg: str, choices: dict[str, str]) -> str:
    if not arg:
        raise ScpiError(-109, "Missing parameter")
    got = choices.get(arg.strip().upper())
    if got is None:
        raise ScpiError(-224, "Illegal parameter value")  # or a choice the emulator does not model
    return got


def _num_in(arg: str, lo: float, hi: float) -> float:
    n = _num_arg(arg)
    if not lo <= n <= hi:
        raise ScpiError(-222, "Parameter data out of range")
    return n


def _normalize(header: str) -> str:
    """Upper-case, long forms to short, optional ``SENS:`` / ``CURR:`` prefixes dropped."""
    h = header.strip().upper()
    if h.startswith("*"):
        return h
    q = h.endswith("?")
    nodes = [n for n in h.rstrip("?").split(":") if n]
    nodes = [_LONG.get(n, n) for n in nodes]
    while nodes and nodes[0] in ("SENS", "CURR", "DC") and len(nodes) > 1:
        nodes.pop(0)
    return ":".join(nodes) + ("?" if q else "")


def _bool_arg(arg: str) -> bool:
    if not arg:
        raise ScpiError(-109, "Missing parameter")
    b = parse_bool(arg)
    if b is None:
        raise ScpiError(-224, "Illegal parameter value")
    return b


def _num_arg(arg: str) -> float:
    if not arg:
        raise ScpiError(-109, "Missing parameter")
    if not _NUM.match(arg):
        raise ScpiError(-104, "Data type error")
    return float(arg)
